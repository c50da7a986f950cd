"""The result cache: a plan's units and their folders, when a unit is complete, how it is computed.

Every unit of a :class:`Plan` has a key (:mod:`pisrl.experiments.units`) and a folder::

    <cache>/<kind>/<name with "/" as "~">-<key>/
        unit.json       written last: key, kind, name, config, seed, inputs, and the SHA-256 of
                        every result file (the unit is complete iff unit.json holds its key and
                        every file it records is there with that digest, :func:`check_unit`)
        timing.json     compute time (summed over the attempts that resumed the unit), machine,
                        worker (the only file that differs between runs)
        error.log       the traceback of the last failed attempt (removed on success)
        …               the unit's own result files, each written atomically
    <cache>/runs/<profile>-<root seed>.json
                        the index of a plan: unit name → kind, seed, config, key, folder; the
                        draw scripts and the report find results through it
    <cache>/logs/       the output of each draw script

A changed configuration, seed, input or code gives a new key, hence a new folder: only missing or
out-of-date units are computed. Every read of a unit's results goes through :func:`check_unit`: a
missing, truncated or altered result file is reported by name and its unit computed again from
scratch (the same bytes, since a unit is a pure function of its key). :func:`run_unit` computes
one unit into its folder, in any process, under an exclusive lock (``fcntl.flock`` on ``.lock``),
so two runs — or a killed run's orphaned worker and its restart — never write one folder at once;
learners resume from the checkpoints they keep there. Where a run is checkpointed inside its
folder is each learner's own business (:mod:`pisrl.experiments.storage`).

Imports: :mod:`pisrl.experiments.units`, :mod:`pisrl.experiments.storage` and the standard
library only.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib
import json
import math
import os
import platform
import re
import shutil
import threading
import time
import traceback
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path

from pisrl.experiments import storage
from pisrl.experiments.units import PipelineError, Unit, compute_version, unit_version

#: Files of a unit folder that are not results.
BOOKKEEPING = frozenset({"unit.json", "timing.json", "timing-partial.json", "error.log", ".lock"})
#: The compute time a unit has spent so far in attempts that did not finish (interrupted, killed
#: or failed), written every :data:`PARTIAL_TIMING_INTERVAL_S` while it runs; the attempt that
#: finishes adds it to its own in ``timing.json`` and removes the file.
PARTIAL_TIMING = "timing-partial.json"
PARTIAL_TIMING_INTERVAL_S = 30.0
#: Minimum seconds between two progress messages of one unit.
PROGRESS_INTERVAL_S = 0.2


# ---------------------------------------------------------------------------------------------
# A plan: units, their keys and their folders
# ---------------------------------------------------------------------------------------------
def _slug(name: str) -> str:
    return name.replace("/", "~")


class Plan:
    """An ordered set of units with unique names, their keys and their folders in a cache."""

    def __init__(
        self, units: Iterable[Unit], cache: str | os.PathLike, *, version: str | None = None
    ):
        self.units: dict[str, Unit] = {}
        for u in units:
            if u.name in self.units:
                raise ValueError(f"two units are named {u.name!r}")
            self.units[u.name] = u
        for u in self.units.values():
            for d in u.inputs:
                if d not in self.units:
                    raise ValueError(f"unit {u.name!r} reads {d!r}, which is not in the plan")
        self.cache = Path(cache).resolve()
        self.version = compute_version() if version is None else version
        self.versions: dict[str, str] = {}
        self.keys: dict[str, str] = {}
        by_compute: dict[str, str] = {}  # units of one compute function share their version
        for name in self._topological():
            u = self.units[name]
            if version is not None:
                self.versions[name] = version
            else:
                if u.compute not in by_compute:
                    by_compute[u.compute] = unit_version(u.compute)
                self.versions[name] = by_compute[u.compute]
            ident = {
                "kind": u.kind,
                "config": u.config,
                "seed": u.seed,
                "compute_version": self.versions[name],
                "inputs": {d: self.keys[d] for d in u.inputs},
            }
            self.keys[name] = hashlib.sha256(storage.dumps_json(ident).encode()).hexdigest()[:16]

    def _topological(self) -> list[str]:
        order, state = [], {}

        def visit(name, path):
            if state.get(name) == "done":
                return
            if state.get(name) == "active":
                raise ValueError(
                    f"the inputs of the plan form a cycle: {' -> '.join(path + [name])}"
                )
            state[name] = "active"
            for d in self.units[name].inputs:
                visit(d, path + [name])
            state[name] = "done"
            order.append(name)

        for name in self.units:
            visit(name, [])
        return order

    def folder(self, name: str) -> Path:
        u = self.units[name]
        return self.cache / u.kind / f"{_slug(name)}-{self.keys[name]}"

    def is_complete(self, name: str) -> bool:
        return is_complete(self.folder(name), self.keys[name])

    def check(self, name: str) -> tuple[bool, list[str]]:
        """:func:`check_unit` of unit ``name``: (complete, problems of its saved files)."""
        return check_unit(self.folder(name), self.keys[name])

    def subset(self, names: Iterable[str]) -> list[str]:
        """``names`` and every unit they read, transitively, in plan order."""
        want: set[str] = set()
        stack = list(names)
        while stack:
            n = stack.pop()
            if n not in self.units:
                raise ValueError(f"no unit named {n!r} in the plan")
            if n not in want:
                want.add(n)
                stack.extend(self.units[n].inputs)
        return [n for n in self.units if n in want]

    def task(self, name: str) -> dict:
        """The picklable description of a unit that :func:`run_unit` executes."""
        u = self.units[name]
        return {
            "kind": u.kind,
            "name": u.name,
            "compute": u.compute,
            "config": storage.to_jsonable(u.config),
            "seed": u.seed,
            "key": self.keys[name],
            "compute_version": self.versions[name],
            "dir": str(self.folder(name)),
            "inputs": {d: str(self.folder(d)) for d in u.inputs},
            "input_keys": {d: self.keys[d] for d in u.inputs},
        }

    def index(self, *, profile: str, root_seed: int, extra: Mapping | None = None) -> dict:
        """The plan's index (what :func:`draw_context` reads), folders relative to the cache."""
        units = {}
        for name, u in self.units.items():
            units[name] = {
                "kind": u.kind,
                "seed": u.seed,
                "config": storage.to_jsonable(u.config),
                "key": self.keys[name],
                "compute_version": self.versions[name],
                "inputs": list(u.inputs),
                "dir": self.folder(name).relative_to(self.cache).as_posix(),
            }
        out = {
            "profile": profile,
            "root_seed": root_seed,
            "compute_version": self.version,
            "order": list(self.units),
            "units": units,
        }
        if extra:
            out.update(storage.to_jsonable(extra))
        return out

    def index_path(self, profile: str, root_seed: int) -> Path:
        return self.cache / "runs" / f"{profile}-{root_seed}.json"

    def write_index(self, profile: str, root_seed: int, extra: Mapping | None = None) -> Path:
        return storage.atomic_write_json(
            self.index_path(profile, root_seed),
            self.index(profile=profile, root_seed=root_seed, extra=extra),
        )


# ---------------------------------------------------------------------------------------------
# A unit's folder: complete or not, and computed into it (in any process)
# ---------------------------------------------------------------------------------------------
#: Verified unit folders of this process: folder → (stat signature, key, problems). A folder
#: whose unit.json and result files have the same sizes and modification times is not hashed
#: again (the draw scripts ask whether a unit is complete many times).
_VERIFIED: dict[str, tuple] = {}
_VERIFIED_LOCK = threading.Lock()
_HEX64 = re.compile(r"[0-9a-f]{64}")


def _signature(paths: Iterable[Path]) -> tuple:
    out = []
    for p in paths:
        try:
            st = p.stat()
        except OSError:
            out.append((str(p), None))
        else:
            out.append((str(p), st.st_size, st.st_mtime_ns, st.st_ino))
    return tuple(out)


def check_unit(folder: str | os.PathLike, key: str) -> tuple[bool, list[str]]:
    """Whether ``folder`` holds the finished, intact results of the unit with ``key``.

    Returns ``(complete, problems)``. A folder without ``unit.json`` is simply unfinished
    (``problems`` empty). Otherwise every result file that ``unit.json`` records must exist
    inside the folder and have the SHA-256 recorded there; each one that does not is a problem
    (``"evaluation.npz: missing"``, ``"curve.npz: altered or truncated (its SHA-256 differs
    from unit.json)"``) and the unit is not complete.
    """
    folder = Path(folder)
    meta_path = folder / "unit.json"
    try:
        raw = meta_path.read_bytes()
    except FileNotFoundError:
        return False, []
    except OSError as err:
        return False, [f"unit.json: unreadable ({err.strerror or err})"]
    try:
        meta = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, ValueError):
        return False, ["unit.json: not valid JSON"]
    if not isinstance(meta, dict) or not isinstance(meta.get("files"), dict):
        return False, ["unit.json: not a unit record (no 'files' table)"]
    if meta.get("key") != key:
        return False, [f"unit.json: belongs to another key ({meta.get('key')!r}, not {key!r})"]
    files = meta["files"]
    paths = {}
    problems = []
    for rel, digest in files.items():
        path = storage.confined_path(folder, rel)
        if path is None:
            problems.append(f"{rel!r}: a file name outside the unit's folder")
        elif not isinstance(digest, str) or not _HEX64.fullmatch(digest):
            problems.append(f"{rel}: no valid SHA-256 recorded in unit.json")
        else:
            paths[rel] = path
    if problems:
        return False, problems
    signature = _signature([meta_path, *paths.values()])
    memo_key = str(folder.resolve())
    with _VERIFIED_LOCK:
        memo = _VERIFIED.get(memo_key)
    if memo is not None and memo[0] == signature and memo[1] == key:
        return not memo[2], list(memo[2])
    for rel, path in paths.items():
        try:
            actual = storage.sha256_file(path)
        except FileNotFoundError:
            problems.append(f"{rel}: missing")
            continue
        except OSError as err:
            problems.append(f"{rel}: unreadable ({err.strerror or err})")
            continue
        if actual != files[rel]:
            problems.append(f"{rel}: altered or truncated (its SHA-256 differs from unit.json)")
    with _VERIFIED_LOCK:
        _VERIFIED[memo_key] = (signature, key, tuple(problems))
    return not problems, problems


def is_complete(folder: Path, key: str) -> bool:
    """Whether ``folder`` holds the finished and intact results of the unit with ``key``."""
    return check_unit(folder, key)[0]


def discard_results(folder: Path) -> None:
    """Remove ``unit.json``, the result files it records and any ``checkpoint*`` left by the
    finished run, so that the unit is computed again from scratch."""
    folder = Path(folder)
    try:
        meta = json.loads((folder / "unit.json").read_text(encoding="utf-8"))
        files = list(meta.get("files", {})) if isinstance(meta, dict) else []
    except (OSError, ValueError, AttributeError):
        files = []
    (folder / "unit.json").unlink(missing_ok=True)  # first: the folder is unfinished from now on
    for rel in files:
        path = storage.confined_path(folder, rel)
        if path is not None and path.is_file():
            path.unlink(missing_ok=True)
    for leftover in folder.glob("checkpoint*"):
        if leftover.is_dir() and not leftover.is_symlink():
            shutil.rmtree(leftover, ignore_errors=True)
        else:
            leftover.unlink(missing_ok=True)
    (folder / PARTIAL_TIMING).unlink(missing_ok=True)
    with _VERIFIED_LOCK:
        _VERIFIED.pop(str(folder.resolve()), None)


def result_files(folder: Path) -> dict[str, str]:
    """SHA-256 of every result file of a unit folder.

    Bookkeeping files, hidden files and a learner's ``checkpoint*`` files (the state of an
    unfinished run, not a result) are left out.
    """
    out = {}
    for f in sorted(Path(folder).rglob("*")):
        rel = f.relative_to(folder)
        if not f.is_file() or rel.as_posix() in BOOKKEEPING:
            continue
        if any(part.startswith((".", "checkpoint")) for part in rel.parts):
            continue
        out[rel.as_posix()] = hashlib.sha256(f.read_bytes()).hexdigest()
    return out


@contextlib.contextmanager
def folder_lock(folder: Path):
    """An exclusive lock on ``folder`` (created if missing) for the ``with`` block: a unit, or a
    search trial's run, is written by one process at a time."""
    folder.mkdir(parents=True, exist_ok=True)
    fd = os.open(folder / ".lock", os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not POSIX: no locking
            fcntl = None
        if fcntl is not None:
            fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # closing the descriptor releases the lock


def resolve(spec: str) -> Callable:
    """The function named ``"module:function"``."""
    module, _, attr = spec.partition(":")
    return getattr(importlib.import_module(module), attr)


def call(spec: str, kwargs: Mapping):
    """``module:function(**kwargs)``: an executor's task that is not a unit."""
    return resolve(spec)(**kwargs)


class _Clocked:
    """A unit's progress callback that also keeps :data:`PARTIAL_TIMING` up to date (at most every
    :data:`PARTIAL_TIMING_INTERVAL_S`), then forwards to ``inner`` (None: nothing more)."""

    def __init__(self, folder: Path, prior_s: float, t0: float, inner):
        self.folder, self.prior_s, self.t0, self.inner = folder, prior_s, t0, inner
        self.last = time.perf_counter()

    def spent(self) -> float:
        return self.prior_s + time.perf_counter() - self.t0

    def save(self) -> None:
        with contextlib.suppress(OSError):
            storage.atomic_write_json(
                self.folder / PARTIAL_TIMING, {"wall_time_s": round(self.spent(), 3)}
            )

    def __call__(self, *args):
        now = time.perf_counter()
        if now - self.last >= PARTIAL_TIMING_INTERVAL_S:
            self.last = now
            self.save()
        if self.inner is not None:
            self.inner(*args)


def _prior_time(folder: Path) -> float:
    """The seconds a unit folder's :data:`PARTIAL_TIMING` records (0: none, or unreadable)."""
    try:
        value = float(storage.read_json(folder / PARTIAL_TIMING)["wall_time_s"])
    except (OSError, ValueError, KeyError, TypeError):
        return 0.0
    return value if math.isfinite(value) and value > 0 else 0.0


class _Throttled:
    """A unit's progress callback: forwards at most one message per PROGRESS_INTERVAL_S."""

    def __init__(self, name: str, sink: Callable[[tuple], None]):
        self.name = name
        self.sink = sink
        self.last = 0.0

    def __call__(self, episode, last_return, crashes, steps_done, budget_steps):
        now = time.monotonic()
        if now - self.last < PROGRESS_INTERVAL_S and steps_done < budget_steps:
            return
        self.last = now
        try:
            msg = (
                "progress",
                self.name,
                int(episode),
                float(last_return),
                int(crashes),
                float(steps_done),
                float(budget_steps),
            )
            self.sink(msg)
        except Exception:  # progress must never break a computation
            pass


_WORKER_QUEUE = None
#: How often a worker process checks that the command that started it still runs.
PARENT_CHECK_S = 2.0


def _exit_with(parent: int) -> None:
    """End this worker process once process ``parent`` (the command) has gone: a stopped or
    killed command leaves no worker computing on (its unit resumes from its checkpoint)."""
    while True:
        time.sleep(PARENT_CHECK_S)
        try:
            os.kill(parent, 0)
        except ProcessLookupError:
            os._exit(1)
        except OSError:  # it exists, but is not ours to signal
            pass


def init_worker(progress_queue, numba_threads: int, parent: int | None = None) -> None:
    """A worker process's initializer: where its units' progress goes, its share of the CPUs
    for numba's parallel kernels (results do not depend on it), and a watch on the command
    ``parent`` that started it."""
    global _WORKER_QUEUE
    _WORKER_QUEUE = progress_queue
    if parent is not None:
        threading.Thread(target=_exit_with, args=(parent,), daemon=True).start()
    # Share the CPUs between the workers (numba's parallel kernels); results do not depend on it.
    with contextlib.suppress(Exception):
        import numba

        numba.set_num_threads(max(1, min(numba_threads, numba.config.NUMBA_NUM_THREADS)))


def _queue_sink(msg: tuple) -> None:
    if _WORKER_QUEUE is not None:
        _WORKER_QUEUE.put_nowait(msg)


def run_unit(task: Mapping, sink: Callable[[tuple], None] | None = None) -> dict:
    """Compute one unit into its folder unless it is complete; return an outcome dict.

    The outcome is ``{"name", "status": "done"|"cached"|"failed", "wall_time_s", "error"}``;
    a failure never raises (its traceback is kept in the folder's ``error.log``).
    """
    folder = Path(task["dir"])
    name = task["name"]
    sink = sink if sink is not None else (_queue_sink if _WORKER_QUEUE is not None else None)
    t0 = time.perf_counter()
    try:
        with folder_lock(folder):
            complete, problems = check_unit(folder, task["key"])
            if complete:
                return {"name": name, "status": "cached", "wall_time_s": 0.0, "error": None}
            if problems:  # a finished unit whose files do not match: computed again from scratch
                discard_results(folder)
            for d, path in task["inputs"].items():
                ok, why = check_unit(Path(path), task["input_keys"][d])
                if not ok:
                    detail = f" ({'; '.join(why)})" if why else ""
                    raise PipelineError(f"input {d!r} of {name!r} is not complete{detail}")
            clock = _Clocked(
                folder, _prior_time(folder), t0, _Throttled(name, sink) if sink else None
            )
            if sink is not None:
                sink(("start", name))
            fn = resolve(task["compute"])
            try:
                fn(
                    dict(task["config"]),
                    int(task["seed"]),
                    folder,
                    {d: Path(p) for d, p in task["inputs"].items()},
                    clock,
                )
            except BaseException:
                clock.save()  # under the lock: its time counts when the unit is resumed
                raise
            wall = time.perf_counter() - t0
            storage.atomic_write_json(
                folder / "timing.json",
                {
                    "wall_time_s": round(clock.spent(), 3),
                    "attempt_s": round(wall, 3),
                    "machine": storage.machine(),
                    "host": platform.node(),
                    "pid": os.getpid(),
                },
            )
            meta = {
                "key": task["key"],
                "kind": task["kind"],
                "name": name,
                "config": task["config"],
                "seed": task["seed"],
                "compute_version": task["compute_version"],
                "inputs": task["input_keys"],
                "files": result_files(folder),
            }
            (folder / "error.log").unlink(missing_ok=True)
            storage.atomic_write_json(folder / "unit.json", meta)
            (folder / PARTIAL_TIMING).unlink(missing_ok=True)
    except BaseException as err:  # noqa: BLE001 - a unit's failure is reported, not raised
        if isinstance(err, KeyboardInterrupt | SystemExit):
            raise
        with contextlib.suppress(OSError):
            storage.atomic_write_text(folder / "error.log", traceback.format_exc())
        line = f"{type(err).__name__}: {err}".splitlines()[0] if str(err) else type(err).__name__
        return {
            "name": name,
            "status": "failed",
            "wall_time_s": time.perf_counter() - t0,
            "error": line,
            "log": str(folder / "error.log"),
        }
    return {"name": name, "status": "done", "wall_time_s": wall, "error": None}
