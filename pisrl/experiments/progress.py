"""Progress of a plan's units on stderr, for a person at a terminal or reading a log.

Workers report ``(episode, last_return, crashes, steps_done, budget_steps)`` through their
progress callback (:mod:`pisrl.experiments.executors` forwards it here, from any process, through
a queue). Two forms, chosen by whether the stream is a terminal:

* **terminal**: one live line drawn by ``tqdm`` (a well-kept progress-bar library; it handles
  the terminal's width and redrawing): units finished, the unit that reported last with its
  episode, return and crashes, the units running, the crashes so far and the ETA::

    7/24 |███▌      | step2/literal/seed-3 ep 412 return -81 234.5 crashes 2 | 2 running | ...

* **log** (nohup, CI, ``tee``): plain lines, one per finished unit and one at least every
  ``heartbeat_s`` (30 s) while units run, each with the units done/total, the crashes so far,
  the elapsed time and the ETA::

    [ 7/24] done step2/literal/seed-3 | 2 running | crashes so far 5 | 4 min 10 s | ETA 3 min 10 s

The ETA is elapsed time × (work left / work done), with each unit's work its ``cost``
(simulator steps) and a running unit's share from its ``steps_done / budget_steps``;
:func:`format_duration` writes every duration the command line prints.

Imports: the standard library (and ``tqdm`` at a terminal) only: a presentation module, never
part of a unit's key.
"""

from __future__ import annotations

import math
import sys
import threading
import time

#: Seconds between two lines of a log while units run (at most).
HEARTBEAT_S = 30.0


class ProgressDisplay:
    """The progress of one plan; every method is safe to call from any thread."""

    def __init__(
        self,
        stream=None,
        *,
        enabled: bool | None = None,
        min_interval_s: float = 0.1,
        heartbeat_s: float = HEARTBEAT_S,
    ):
        self.stream = sys.stderr if stream is None else stream
        isatty = getattr(self.stream, "isatty", None)
        self.live = bool(isatty and isatty())
        self.enabled = True if enabled is None else enabled
        self.min_interval_s = min_interval_s
        self.heartbeat_s = heartbeat_s
        self._lock = threading.Lock()
        self._bar = None
        self._stop = threading.Event()
        self._beat = None
        self._last_draw = 0.0
        self.begin(total=0, cost={}, executor="", _quiet=True)

    # -- plan-level events ------------------------------------------------------------------
    def begin(self, *, total: int, cost: dict, executor: str = "", _quiet: bool = False) -> None:
        with self._lock:
            self.total = total
            self.cost = dict(cost)
            self.fraction: dict[str, float] = {}
            self.crashes: dict[str, int] = {}
            self.finished = 0
            self.failed = 0
            self.running: set[str] = set()
            self.done: set[str] = set()
            self.latest: tuple | None = None
            self.t0 = time.monotonic()
            self.executor = executor
            if _quiet or not self.enabled or total == 0:
                return
            if self.live:
                from tqdm import tqdm

                self._bar = tqdm(
                    total=total,
                    file=self.stream,
                    leave=False,
                    dynamic_ncols=True,
                    mininterval=0,
                    bar_format="{n_fmt}/{total_fmt} |{bar:10}| {postfix}",
                )
            else:
                self._write(f"compute: {total} unit(s) to compute on {executor or '?'}")
                self._stop.clear()
                self._beat = threading.Thread(target=self._heartbeat, daemon=True)
                self._beat.start()

    def end(self) -> None:
        self._stop.set()
        if self._beat is not None:
            self._beat.join(timeout=1.0)
            self._beat = None
        with self._lock:
            if self._bar is not None:
                self._bar.close()
                self._bar = None

    def unit_queued(self, name: str) -> None:
        pass

    def unit_finished(self, name: str, status: str) -> None:
        with self._lock:
            self.finished += 1
            self.failed += status not in ("done", "cached")
            self.done.add(name)
            self.running.discard(name)
            self.fraction[name] = 1.0
            if self._bar is not None:
                self._bar.update(1)
                self._draw(force=True)
            elif self.enabled and not self.live:
                self._write(f"{self._count()} {status} {name} | {self._status()}")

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
                self.crashes[name] = int(crashes)
                self.latest = (name, episode, last_return, crashes)
            self._draw()

    __call__ = message

    # -- text -------------------------------------------------------------------------------
    def eta_s(self) -> float:
        """Seconds left, from the work done so far (NaN before any work is done)."""
        total = sum(self.cost.values())
        done = sum(self.cost.get(n, 0.0) * f for n, f in self.fraction.items())
        elapsed = time.monotonic() - self.t0
        if total <= 0 or done <= 0:
            return float("nan")
        return elapsed * (total - done) / done

    def _count(self) -> str:
        return f"[{self.finished:>{len(str(self.total))}}/{self.total}]"

    def _status(self) -> str:
        parts = [f"{len(self.running)} running"] if self.running else []
        parts.append(f"crashes so far {sum(self.crashes.values())}")
        if self.failed:
            parts.append(f"{self.failed} failed")
        parts.append(format_duration(time.monotonic() - self.t0))
        parts.append(f"ETA {format_duration(self.eta_s())}")
        return " | ".join(parts)

    def _latest(self) -> str:
        if self.latest is None:
            return ""
        name, episode, ret, crashes = self.latest
        return f"{name}  ep {episode}  return {ret:,.1f}  crashes {crashes}".replace(",", " ")

    def line(self) -> str:
        """The live line's text: units done, the latest report, the running units, the ETA."""
        return " ".join(p for p in (self._count(), self._latest(), "|", self._status()) if p)

    def _write(self, text: str) -> None:
        self.stream.write(text + "\n")
        self.stream.flush()

    def _draw(self, force: bool = False) -> None:
        if self._bar is None:
            return
        now = time.monotonic()
        if not force and now - self._last_draw < self.min_interval_s:
            return
        self._last_draw = now
        self._bar.set_postfix_str(f"{self._latest()} | {self._status()}", refresh=True)

    def _heartbeat(self) -> None:
        """In a log: a line every ``heartbeat_s`` while units run, naming the latest report."""
        while not self._stop.wait(self.heartbeat_s):
            with self._lock:
                latest = f" | latest: {self._latest()}" if self.latest is not None else ""
                self._write(f"{self._count()} running | {self._status()}{latest}")


def format_duration(seconds: float) -> str:
    """``"42 s"``, ``"3 min 05 s"``, ``"1 h 02 min"``."""
    if not math.isfinite(seconds) or seconds < 0:
        return "?"
    s = int(round(seconds))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {(s % 3600) // 60:02d} min"
