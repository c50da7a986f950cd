"""A one-line progress display on stderr for the units of a plan.

Workers report ``(episode, last_return, crashes, steps_done, budget_steps)`` through their
progress callback (:mod:`pisrl.experiments.pipeline` forwards it here, from any process, through a
queue); the line shows the units finished, the unit that reported last with its episode, its current
return and its crashes so far, and the estimated time left::

    [ 7/24] step2/literal/seed-3  ep 412  return -81 234.5  crashes 2  | 2 running | ETA 3 min 10 s

The estimate is elapsed time × (work left / work done), with each unit's work its ``cost``
(simulator steps) and a running unit's share from its ``steps_done / budget_steps``. Nothing is
written when the stream is not a terminal (logs, CI, tests): the caller prints a summary instead.
"""

from __future__ import annotations

import shutil
import sys
import threading
import time

from pisrl.experiments.pipeline import format_duration


class ProgressDisplay:
    """The progress line; every method is safe to call from any thread."""

    def __init__(self, stream=None, *, enabled: bool | None = None, min_interval_s: float = 0.1):
        self.stream = sys.stderr if stream is None else stream
        if enabled is None:
            isatty = getattr(self.stream, "isatty", None)
            enabled = bool(isatty and isatty())
        self.enabled = enabled
        self.min_interval_s = min_interval_s
        self._lock = threading.Lock()
        self._last_draw = 0.0
        self._width = 0
        self.begin(total=0, cost={}, executor="")

    # -- plan-level events ------------------------------------------------------------------
    def begin(self, *, total: int, cost: dict, executor: str = "") -> None:
        with self._lock:
            self.total = total
            self.cost = dict(cost)
            self.fraction: dict[str, float] = {}
            self.finished = 0
            self.running: set[str] = set()
            self.done: set[str] = set()
            self.latest: tuple | None = None
            self.t0 = time.monotonic()
            self.executor = executor

    def end(self) -> None:
        with self._lock:
            if self.enabled and self._width:
                self.stream.write("\r" + " " * self._width + "\r")
                self.stream.flush()
                self._width = 0

    def unit_queued(self, name: str) -> None:
        pass

    def unit_finished(self, name: str, status: str) -> None:
        with self._lock:
            self.finished += 1
            self.done.add(name)
            self.running.discard(name)
            self.fraction[name] = 1.0
            self._draw(force=True)

    # -- worker messages --------------------------------------------------------------------
    def message(self, msg: tuple) -> None:
        """A message from a unit: ``("start", name)`` or ``("progress", name, episode, …)``."""
        with self._lock:
            if msg[1] in self.done:  # a late message of a unit that has finished
                return
            if msg[0] == "start":
                self.running.add(msg[1])
                self.fraction.setdefault(msg[1], 0.0)
            elif msg[0] == "progress":
                _, name, episode, last_return, crashes, steps_done, budget = msg
                self.running.add(name)
                if budget > 0:
                    self.fraction[name] = min(1.0, max(0.0, steps_done / budget))
                self.latest = (name, episode, last_return, crashes)
            self._draw()

    __call__ = message

    # -- drawing ----------------------------------------------------------------------------
    def eta_s(self) -> float:
        """Seconds left, from the work done so far (NaN before any work is done)."""
        total = sum(self.cost.values())
        done = sum(self.cost.get(n, 0.0) * f for n, f in self.fraction.items())
        elapsed = time.monotonic() - self.t0
        if total <= 0 or done <= 0:
            return float("nan")
        return elapsed * (total - done) / done

    def line(self) -> str:
        parts = [f"[{self.finished:>{len(str(self.total))}}/{self.total}]"]
        if self.latest is not None:
            name, episode, ret, crashes = self.latest
            parts.append(
                f"{name}  ep {episode}  return {ret:,.1f}  crashes {crashes}".replace(",", " ")
            )
        if self.running:
            parts.append(f"| {len(self.running)} running")
        parts.append(f"| ETA {format_duration(self.eta_s())}")
        return " ".join(parts)

    def _draw(self, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if not force and now - self._last_draw < self.min_interval_s:
            return
        self._last_draw = now
        cols = shutil.get_terminal_size((100, 20)).columns - 1
        text = self.line()[:cols]
        pad = max(0, self._width - len(text))
        self.stream.write("\r" + text + " " * pad)
        self.stream.flush()
        self._width = len(text)
