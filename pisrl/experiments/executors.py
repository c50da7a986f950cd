"""The executors that run a plan's units: worker processes on this machine, or a Dask cluster.

:class:`LocalExecutor` runs units in this process (``jobs=1``) or in ``jobs`` worker processes
(``concurrent.futures.ProcessPoolExecutor`` with the ``forkserver`` start method where it exists,
else ``spawn``); :class:`DaskExecutor` submits them to an existing Dask distributed scheduler
(``pisrl[dask]``; the workers must see the same cache folder and have ``pisrl`` installed). Both
call :func:`pisrl.experiments.cache.run_unit`, so the result files are the same bytes whatever the
executor. :func:`execute` schedules a plan: every unit whose inputs are complete is submitted, a
failed unit's readers are skipped, the rest still runs; :func:`configure_numba_cache` keeps
numba's compiled kernels outside the installed package for every worker.

Imports: :mod:`pisrl.experiments.cache`, :mod:`pisrl.experiments.units` and the standard library
(Dask only when a scheduler is used).
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import multiprocessing as mp
import os
import queue as queue_module
import re
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from pisrl.experiments.cache import Plan, call, init_worker, run_unit
from pisrl.experiments.units import PipelineError


def numba_cache_dir(environ: Mapping[str, str] | None = None) -> Path:
    """Where numba keeps its compiled kernels for this user: ``$XDG_CACHE_HOME/pisrl/numba``
    (``~/.cache/pisrl/numba`` when ``XDG_CACHE_HOME`` is unset)."""
    environ = os.environ if environ is None else environ
    base = environ.get("XDG_CACHE_HOME") or str(Path("~/.cache").expanduser())
    return Path(base) / "pisrl" / "numba"


def configure_numba_cache(environ: dict | None = None) -> str:
    """Set ``NUMBA_CACHE_DIR`` to :func:`numba_cache_dir` unless it is set already; return it.

    Without it numba writes its on-disk cache beside the compiled sources, i.e. inside the
    installed package. Call it before numba is imported; worker processes and draw scripts
    inherit it through the environment.
    """
    environ = os.environ if environ is None else environ
    if not environ.get("NUMBA_CACHE_DIR"):
        environ["NUMBA_CACHE_DIR"] = str(numba_cache_dir(environ))
    return environ["NUMBA_CACHE_DIR"]


# ---------------------------------------------------------------------------------------------
# Executors
# ---------------------------------------------------------------------------------------------
class LocalExecutor:
    """Run units in this process (``jobs == 1``) or in ``jobs`` worker processes."""

    def __init__(self, jobs: int, on_message: Callable[[tuple], None] | None = None):
        if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
            raise PipelineError(f"jobs must be a positive integer, got {jobs!r}")
        self.jobs = jobs
        self.on_message = on_message
        self.description = "this process" if jobs == 1 else f"{jobs} local worker processes"
        #: ``submit`` runs the unit before it returns (``jobs == 1``): the caller reports each
        #: unit as it finishes instead of submitting the next one first
        self.synchronous = jobs == 1
        self._pool = None
        self._queue = None
        self._reader = None
        self._stop = threading.Event()
        if jobs > 1:
            methods = mp.get_all_start_methods()
            ctx = mp.get_context("forkserver" if "forkserver" in methods else "spawn")
            self._queue = ctx.Queue()
            threads = max(1, (os.cpu_count() or 1) // jobs)
            self._pool = cf.ProcessPoolExecutor(
                max_workers=jobs,
                mp_context=ctx,
                initializer=init_worker,
                initargs=(self._queue, threads, os.getpid()),
            )
            self._reader = threading.Thread(target=self._read, daemon=True)
            self._reader.start()

    def _read(self):
        while not self._stop.is_set():
            try:
                msg = self._queue.get(timeout=0.1)
            except queue_module.Empty:
                continue
            except (EOFError, OSError, ValueError):
                return
            if self.on_message is not None:
                with contextlib.suppress(Exception):
                    self.on_message(msg)

    def _run(self, fn: Callable, here: tuple, there: tuple) -> cf.Future:
        """``fn(*here)`` in this process (one job: done when this returns) or ``fn(*there)`` in
        a worker; its result or exception in the future (Ctrl-C still stops this process)."""
        if self.jobs == 1:
            fut = cf.Future()
            try:
                fut.set_result(fn(*here))
            except BaseException as err:
                fut.set_exception(err)
                if isinstance(err, KeyboardInterrupt):
                    raise
            return fut
        if self._pool is None:
            raise PipelineError("the executor is closed")
        return self._pool.submit(fn, *there)

    def submit(self, task: Mapping):
        return self._run(run_unit, (task, self.on_message), (dict(task),))

    def wait(self, futures: Sequence) -> set:
        done, _ = cf.wait(futures, return_when=cf.FIRST_COMPLETED)
        return done

    @property
    def slots(self) -> int:
        """How many tasks run at once."""
        return self.jobs

    def call(self, spec: str, kwargs: Mapping) -> cf.Future:
        """Run ``module:function(**kwargs)`` in a worker (here, with one job) — a task that is not
        a unit, such as a frontier-search worker; its result or exception in the future."""
        return self._run(call, (spec, dict(kwargs)), (spec, dict(kwargs)))

    def close(self, cancel: bool = False) -> None:
        """Stop the workers (at once with ``cancel``: queued units are dropped); idempotent."""
        if self._pool is not None:
            self._pool.shutdown(wait=not cancel, cancel_futures=cancel)
            self._pool = None
        self._stop.set()
        if self._reader is not None:
            self._reader.join(timeout=1.0)
            self._reader = None
        if self._queue is not None:
            self._queue.close()
            self._queue.join_thread()
            self._queue = None


#: Bytes that the first message of a Dask scheduler (its handshake) holds.
_DASK_HANDSHAKE_MARKERS = (b"compression", b"pickle-protocol")


def probe_scheduler(address: str, timeout_s: float) -> None:
    """Fail with a one-line PipelineError unless a Dask scheduler answers at ``address`` within
    ``timeout_s`` seconds.

    ``address`` is ``[tcp://|tls://]host:port``. A Dask scheduler sends its handshake as soon as
    a connection opens, so over ``tcp://`` the probe waits (until the deadline) for those bytes:
    a closed port, an HTTP server or a socket that accepts and never answers are all told apart
    from a scheduler without ever starting a ``distributed.Client`` (which would wait for ever
    on them, and whose finaliser prints a traceback). Over ``tls://`` only the connection is
    probed.
    """
    import socket

    m = re.fullmatch(r"(?:(tcp|tls)://)?(\[[^\]]+\]|[^:/\[\]]+):(\d+)/?", address.strip())
    if m is None:
        raise PipelineError(
            f"bad scheduler address {address!r}; expected tcp://HOST:PORT, e.g. tcp://127.0.0.1:8786"
        )
    host, port = m.group(2).strip("[]"), int(m.group(3))
    if port > 65535:
        raise PipelineError(f"bad scheduler address {address!r}: port {port} is above 65535")
    deadline = time.monotonic() + timeout_s
    try:
        with socket.create_connection((host, port), timeout=timeout_s) as sock:
            if m.group(1) == "tls":
                return
            received = b""
            while not any(k in received for k in _DASK_HANDSHAKE_MARKERS):
                left = deadline - time.monotonic()
                if left <= 0 or len(received) > 65536:
                    break
                sock.settimeout(left)
                try:
                    chunk = sock.recv(4096)
                except TimeoutError:
                    break
                if not chunk:
                    break
                received += chunk
    except OSError as err:
        why = err.strerror or str(err) or type(err).__name__
        if isinstance(err, TimeoutError):
            why = f"no connection within {timeout_s:g} s"
        raise PipelineError(f"cannot reach the Dask scheduler at {address}: {why}") from None
    if not any(k in received for k in _DASK_HANDSHAKE_MARKERS):
        what = "it answered with something else" if received else "nothing answered"
        raise PipelineError(
            f"no Dask scheduler at {address}: the port is open but {what} within "
            f"{timeout_s:g} s (--scheduler-timeout)"
        )


def _client_within(distributed, address: str, timeout_s: float):
    """``distributed.Client(address)``, or a PipelineError when it is not up within the time."""
    box: dict = {}

    def connect():
        try:
            box["client"] = distributed.Client(
                address, timeout=f"{timeout_s}s", set_as_default=False
            )
        except BaseException as err:  # noqa: BLE001 - handed to the caller's thread
            box["error"] = err

    worker = threading.Thread(target=connect, name="pisrl-dask-connect", daemon=True)
    worker.start()
    worker.join(timeout_s + 5.0)
    if worker.is_alive():
        raise PipelineError(
            f"cannot reach the Dask scheduler at {address!r}: no answer within {timeout_s:g} s"
        )
    if "error" in box:
        err = box["error"]
        msg = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise PipelineError(f"cannot reach the Dask scheduler at {address!r}: {msg}") from None
    return box["client"]


class DaskExecutor:
    """Submit units to an existing Dask distributed scheduler at ``address``.

    The workers need ``pisrl`` importable and the cache folder at the same path (a shared file
    system, or one machine). Progress is reported per finished unit.
    """

    def __init__(self, address: str, *, timeout_s: float = 10.0):
        try:
            import distributed
        except ImportError as err:
            raise PipelineError(
                "--scheduler needs Dask distributed; install it with: pip install 'pisrl[dask]'"
            ) from err
        self._distributed = distributed
        probe_scheduler(address, timeout_s)
        self.client = _client_within(distributed, address, timeout_s)
        self.description = f"the Dask scheduler at {address}"

    def submit(self, task: Mapping):
        return self.client.submit(
            run_unit, dict(task), None, key=f"pisrl-{task['name']}-{task['key']}", pure=False
        )

    def wait(self, futures: Sequence) -> set:
        with self.client.as_current():
            done = self._distributed.wait(list(futures), return_when="FIRST_COMPLETED").done
        return set(done)

    @property
    def slots(self) -> int:
        """How many tasks the cluster runs at once (its workers' threads)."""
        workers = self.client.scheduler_info().get("workers", {})
        return sum(int(w.get("nthreads", 1)) for w in workers.values()) or 1

    def call(self, spec: str, kwargs: Mapping):
        """Run ``module:function(**kwargs)`` on a worker (see :meth:`LocalExecutor.call`)."""
        return self.client.submit(call, spec, dict(kwargs), pure=False)

    def close(self, cancel: bool = False) -> None:
        with contextlib.suppress(Exception):
            self.client.close()


# ---------------------------------------------------------------------------------------------
# Running a plan
# ---------------------------------------------------------------------------------------------
def interleave_kinds(plan: Plan, names: Sequence[str]) -> list[str]:
    """``names`` reordered round-robin over their kinds (the first of each kind, then the second…).

    Units of different kinds start side by side, so that worker processes compile different
    numba kernels at once instead of the same ones twice (a fresh machine has no numba cache).
    The order never changes a result.
    """
    by_kind: dict[str, list[str]] = {}
    for n in names:
        by_kind.setdefault(plan.units[n].kind, []).append(n)
    out = []
    for i in range(max((len(v) for v in by_kind.values()), default=0)):
        out.extend(v[i] for v in by_kind.values() if i < len(v))
    return out


@dataclass
class RunReport:
    """What :func:`execute` did: names of cached, computed, failed and skipped units."""

    cached: list[str] = field(default_factory=list)
    computed: list[str] = field(default_factory=list)
    damaged: dict[str, list[str]] = field(default_factory=dict)
    """finished units whose saved files failed their SHA-256 check (recomputed): name → problems"""
    failed: dict[str, str] = field(default_factory=dict)
    skipped: list[str] = field(default_factory=list)
    wall_time_s: float = 0.0
    unit_wall_time_s: dict[str, float] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return not self.failed and not self.skipped


def execute(
    plan: Plan,
    names: Sequence[str] | None,
    executor,
    *,
    display=None,
    on_damaged: Callable[[str, list[str]], None] | None = None,
) -> RunReport:
    """Compute every unit of ``names`` (default: all) that is not complete, inputs first.

    Units whose inputs are all complete run concurrently; a failed unit is reported and the units
    that read it are skipped; everything else still runs. ``display`` (optional) gets
    ``begin/unit_queued/unit_finished/end`` calls from this thread. A finished unit whose saved
    files fail their SHA-256 check (:func:`check_unit`) is recomputed, and reported first to
    ``on_damaged(name, problems)`` and in :attr:`RunReport.damaged`.
    """
    t0 = time.perf_counter()
    names = plan.subset(plan.units) if names is None else plan.subset(names)
    report = RunReport()
    done: set[str] = set()
    todo: list[str] = []
    for n in names:
        complete, problems = plan.check(n)
        if complete:
            done.add(n)
            report.cached.append(n)
        else:
            todo.append(n)
            if problems:
                report.damaged[n] = problems
                if on_damaged is not None:
                    on_damaged(n, problems)
    todo = interleave_kinds(plan, todo)
    if display is not None:
        display.begin(
            total=len(todo),
            cost={n: plan.units[n].cost for n in todo},
            executor=getattr(executor, "description", ""),
        )
    running: dict = {}
    bad: set[str] = set()
    try:
        while todo or running:
            for n in list(todo):
                deps = plan.units[n].inputs
                if any(d in bad for d in deps):
                    todo.remove(n)
                    bad.add(n)
                    report.skipped.append(n)
                elif all(d in done for d in deps):
                    todo.remove(n)
                    if display is not None:
                        display.unit_queued(n)
                    running[executor.submit(plan.task(n))] = n
                    if getattr(executor, "synchronous", False):
                        break  # it has finished: report it before the next one runs
            if not running:
                break
            for fut in executor.wait(list(running)):
                n = running.pop(fut)
                try:
                    outcome = fut.result()
                except Exception as err:  # a worker that died (BrokenProcessPool, lost worker)
                    outcome = {"status": "failed", "error": f"{type(err).__name__}: {err}"}
                status = outcome.get("status")
                if status in ("done", "cached"):
                    done.add(n)
                    (report.computed if status == "done" else report.cached).append(n)
                    report.unit_wall_time_s[n] = float(outcome.get("wall_time_s", 0.0))
                else:
                    bad.add(n)
                    msg = outcome.get("error") or "unknown error"
                    if outcome.get("log"):
                        msg += f" (traceback in {outcome['log']})"
                    report.failed[n] = msg
                if display is not None:
                    display.unit_finished(n, status or "failed")
    except BaseException:
        executor.close(cancel=True)
        raise
    finally:
        if display is not None:
            display.end()
    report.wall_time_s = time.perf_counter() - t0
    return report
