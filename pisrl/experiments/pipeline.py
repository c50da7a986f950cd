"""Units of work, the result cache, and the executors that run them.

A **unit** is one independent computation: a ``kind`` (``"baseline"``, ``"step1"``, ``"step2"``,
``"evolution"`` …), a ``name`` that is unique in a plan (``"step2/literal/seed-3"``), a JSON
``config``, an integer ``seed`` and the names of the units whose results it reads (``inputs``).

The cache
---------
Every unit has a **key**, the first 16 hex digits of the SHA-256 of the canonical JSON of
``{kind, config, seed, compute_version, inputs: {name: key}}``, and a folder::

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
out-of-date units are computed. Every read of a unit's results goes through that check: a
missing, truncated or altered result file is reported by name and its unit computed again from
scratch (the same bytes, since a unit is a pure function of its key).

A unit's ``compute_version`` (:func:`unit_version`) hashes the source of its compute function and
of every module it imports, transitively, so editing one learner recomputes that learner's
units only, and editing the report, the progress bar or the command line never recomputes
anything. A unit runs inside its folder under an exclusive lock
(``fcntl.flock`` on ``.lock``), so two runs — or a killed run's orphaned worker and its restart —
never write one folder at once; learners resume from the checkpoints they keep there.

Seeds
-----
The seed of a unit depends on the plan's root seed and the unit's own name only::

    seed = int.from_bytes(sha256(f"pisrl:{root_seed}:{name}").digest()[:8], "little") >> 1

(63 bits), and the unit makes its one root ``numpy.random.SeedSequence(seed)`` from it (SPEC 7).
Adding, removing or reordering units never changes another unit's numbers, and the numbers do not
depend on which worker ran the unit or how many workers there were.

Executors
---------
:class:`LocalExecutor` runs units in this process (``jobs=1``) or in ``jobs`` worker processes
(``concurrent.futures.ProcessPoolExecutor`` with the ``forkserver`` start method where it exists,
else ``spawn``); :class:`DaskExecutor` submits them to an existing Dask distributed scheduler
(``pisrl[dask]``; the workers must see the same cache folder and have ``pisrl`` installed). Both
call :func:`run_unit`, so the result files are the same bytes whatever the executor.
"""

from __future__ import annotations

import ast
import concurrent.futures as cf
import contextlib
import hashlib
import importlib
import json
import math
import multiprocessing as mp
import os
import platform
import queue as queue_module
import re
import shutil
import threading
import time
import traceback
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from pisrl.experiments import storage

#: Modules that only present saved results; they are left out of :func:`compute_version`.
#: (stats.py is not one of them: step 2's summaries compute their intervals with it.)
PRESENTATION_MODULES = frozenset({"experiments/report.py", "experiments/progress.py"})
#: Files of a unit folder that are not results.
BOOKKEEPING = frozenset({"unit.json", "timing.json", "timing-partial.json", "error.log", ".lock"})
#: The compute time a unit has spent so far in attempts that did not finish (interrupted, killed
#: or failed), written every :data:`PARTIAL_TIMING_INTERVAL_S` while it runs; the attempt that
#: finishes adds it to its own in ``timing.json`` and removes the file.
PARTIAL_TIMING = "timing-partial.json"
PARTIAL_TIMING_INTERVAL_S = 30.0
#: The root seed of a plan unless the command line gives another (``--seed``).
DEFAULT_ROOT_SEED = 2012
#: Minimum seconds between two progress messages of one unit.
PROGRESS_INTERVAL_S = 0.2

ENV_RESULTS = "PISRL_RESULTS"
ENV_OUT = "PISRL_OUT"
ENV_PROFILE = "PISRL_PROFILE"
#: The output folder a draw's files are published into (``$PISRL_OUT`` may be a staging folder).
ENV_PUBLISH = "PISRL_PUBLISH"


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


class PipelineError(Exception):
    """A user-facing error: printed as one line by the command-line interface."""


# ---------------------------------------------------------------------------------------------
# Units, keys and seeds
# ---------------------------------------------------------------------------------------------
def unit_seed(root_seed: int, name: str) -> int:
    """The seed of unit ``name`` in a plan with ``root_seed`` (see the module docstring)."""
    root_seed = storage.check_seed(root_seed)
    digest = hashlib.sha256(f"pisrl:{root_seed}:{name}".encode()).digest()
    return int.from_bytes(digest[:8], "little") >> 1


def compute_version() -> str:
    """A hash of the package's computing source (all but :data:`PRESENTATION_MODULES`)."""
    h = hashlib.sha256()
    root = storage.PACKAGE_ROOT
    for f in sorted(root.rglob("*")):
        if f.suffix not in {".py", ".json"} or "__pycache__" in f.parts:
            continue
        rel = f.relative_to(root).as_posix()
        if rel in PRESENTATION_MODULES:
            continue
        h.update(rel.encode())
        h.update(b"\0")
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


#: Modules that schedule and present work but compute no result: a unit's version skips them
#: (its compute function's own source is hashed instead when it lives in one of them).
ORCHESTRATION_MODULES = PRESENTATION_MODULES | {
    "experiments/pipeline.py",
    "experiments/replicate.py",
    "__init__.py",
}


def _pisrl_imports(tree: ast.AST) -> set[str]:
    """The ``pisrl`` modules a syntax tree imports anywhere (top level or inside functions)."""
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.startswith("pisrl."))
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module == "pisrl" or node.module.startswith("pisrl."):
                # ``from pisrl.sim import helicopter`` imports the package and its module.
                if node.module != "pisrl":
                    out.add(node.module)
                out.update(
                    f"{node.module}.{a.name}"
                    for a in node.names
                    if _module_file(f"{node.module}.{a.name}") is not None
                )
    return out


def _module_file(module: str) -> Path | None:
    """The source file of a ``pisrl`` module or package, or None if there is none."""
    rel = module.split(".", 1)[1].replace(".", "/") if "." in module else ""
    for f in (storage.PACKAGE_ROOT / f"{rel}.py", storage.PACKAGE_ROOT / rel / "__init__.py"):
        if f.is_file():
            return f
    return None


def _package_path(f: Path) -> str:
    """A source file's path inside the package, as :data:`ORCHESTRATION_MODULES` names it."""
    return f.relative_to(storage.PACKAGE_ROOT).as_posix()


def unit_version(compute: str) -> str:
    """The code version of a unit: its compute function and every module it depends on.

    The hash covers the source of each ``pisrl`` module reachable by static imports from the
    compute function (transitively, imports inside functions included) and the package's data
    files; orchestration and presentation modules (:data:`ORCHESTRATION_MODULES`) are skipped,
    but a compute function defined in one of them contributes its own source. So editing the
    step-2 learner recomputes the step-2 units only, and editing the CLI recomputes nothing.
    """
    module, _, func = compute.partition(":")
    h = hashlib.sha256()
    start = _module_file(module)
    if start is None:
        return compute_version()
    todo: set[str] = set()
    if _package_path(start) in ORCHESTRATION_MODULES:
        tree = ast.parse(start.read_text(encoding="utf-8"))
        for node in tree.body:
            if isinstance(node, ast.FunctionDef) and node.name == func:
                h.update(ast.unparse(node).encode())
                todo |= _pisrl_imports(node)
    else:
        todo.add(module)
    seen: set[str] = set()
    while todo:
        m = todo.pop()
        f = _module_file(m)
        if m in seen or f is None or _package_path(f) in ORCHESTRATION_MODULES:
            continue
        seen.add(m)
        source = f.read_bytes()
        todo |= _pisrl_imports(ast.parse(source))
    for m in sorted(seen):
        f = _module_file(m)
        h.update(f.relative_to(storage.PACKAGE_ROOT).as_posix().encode() + b"\0")
        h.update(f.read_bytes())
    for f in sorted((storage.PACKAGE_ROOT / "sim" / "data").glob("*.json")):
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


@dataclass(frozen=True)
class Unit:
    """One unit of work of a plan.

    ``compute`` names the function that does the work as ``"module:function"``; it is called as
    ``function(config, seed, out_dir, inputs, progress)`` with ``inputs`` mapping each input
    unit's name to its (complete) result folder, and ``progress`` either ``None`` or a callable
    ``progress(episode, last_return, crashes, steps_done, budget_steps)``. It writes its result
    files into ``out_dir`` (atomically, see :mod:`pisrl.experiments.storage`); it may keep
    checkpoints there and must resume from them. ``cost`` is an estimate of the work (simulator
    steps) for the ETA.
    """

    kind: str
    name: str
    compute: str
    config: Mapping = field(default_factory=dict)
    seed: int = 0
    inputs: tuple[str, ...] = ()
    cost: float = 1.0

    def __post_init__(self):
        if not re.fullmatch(r"[a-z0-9_]+", self.kind):
            raise ValueError(
                f"unit kind must be lower-case letters, digits and '_', got {self.kind!r}"
            )
        if not re.fullmatch(r"[A-Za-z0-9_.+=/-]+", self.name) or ".." in self.name:
            raise ValueError(f"bad unit name {self.name!r}")
        if ":" not in self.compute:
            raise ValueError(f"compute must be 'module:function', got {self.compute!r}")
        storage.check_seed(self.seed)
        # The config must be JSON (so that it can be keyed and saved); fail early if it is not.
        json.dumps(storage.to_jsonable(self.config), allow_nan=False)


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
# Running one unit (in any process)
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


def _init_worker(progress_queue, numba_threads: int, parent: int | None = None) -> None:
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
                initializer=_init_worker,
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

    def submit(self, task: Mapping):
        if self.jobs == 1:
            fut = cf.Future()
            try:
                fut.set_result(run_unit(task, self.on_message))
            except BaseException as err:
                fut.set_exception(err)
                if isinstance(err, KeyboardInterrupt):
                    raise
            return fut
        if self._pool is None:
            raise PipelineError("the executor is closed")
        return self._pool.submit(run_unit, dict(task))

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
        if self.jobs == 1:
            fut = cf.Future()
            try:
                fut.set_result(call(spec, dict(kwargs)))
            except BaseException as err:
                fut.set_exception(err)
                if isinstance(err, KeyboardInterrupt):
                    raise
            return fut
        if self._pool is None:
            raise PipelineError("the executor is closed")
        return self._pool.submit(call, spec, dict(kwargs))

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


# ---------------------------------------------------------------------------------------------
# For the draw scripts: finding saved results
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class UnitResult:
    """A unit of a plan as a draw script sees it; ``dir`` is its result folder."""

    name: str
    kind: str
    seed: int
    config: Mapping
    key: str
    dir: Path
    inputs: tuple[str, ...]

    @property
    def complete(self) -> bool:
        return is_complete(self.dir, self.key)

    def timing(self) -> dict:
        try:
            return storage.read_json(self.dir / "timing.json")
        except (OSError, ValueError):
            return {}


@dataclass(frozen=True)
class DrawContext:
    """Where a draw script reads results (``units``) and writes its figure (``out_dir``)."""

    out_dir: Path
    profile: str
    root_seed: int
    units: Mapping[str, UnitResult]
    index_path: Path

    def of_kind(self, kind: str, *, complete_only: bool = True) -> list[UnitResult]:
        """The units of ``kind`` in plan order (by default only the complete ones)."""
        return [
            u for u in self.units.values() if u.kind == kind and (u.complete or not complete_only)
        ]

    def __getitem__(self, name: str) -> UnitResult:
        try:
            return self.units[name]
        except KeyError:
            raise KeyError(f"no unit named {name!r} in {self.index_path}") from None

    def require(self, name: str) -> Path:
        """The result folder of unit ``name``; a clear error when it has not been computed."""
        u = self[name]
        complete, problems = check_unit(u.dir, u.key)
        if not complete:
            why = f" ({'; '.join(problems)})" if problems else ""
            raise FileNotFoundError(
                f"the results of {name!r} are missing in {u.dir}{why}; "
                "run `python -m pisrl.experiments.replicate`"
            )
        return u.dir

    def manifest(self, *, config: Mapping, seeds, units: Iterable[str], extra=None) -> dict:
        """:func:`pisrl.experiments.storage.manifest` plus the keys of the units a figure was drawn
        from.

        The wall time is the sum of the units' compute times (from their ``timing.json``).
        """
        names = list(units)
        wall = sum(float(self[n].timing().get("wall_time_s", 0.0)) for n in names)
        more = {
            "profile": self.profile,
            "root_seed": self.root_seed,
            "units": {n: self[n].key for n in names},
        }
        if extra:
            more.update(extra)
        return output_manifest(
            self.out_dir,
            config=config,
            seeds=seeds,
            wall_time_s=wall,
            command=os.environ.get("PISRL_COMMAND") or "python -m pisrl.experiments.replicate",
            extra=more,
        )


def output_manifest(out_dir: str | os.PathLike, **fields) -> dict:
    """:func:`pisrl.experiments.storage.manifest` for a file drawn into ``out_dir``.

    A draw changes the files of its own output folder (``paper_figures/`` is tracked), so
    ``git_dirty`` says whether the tree has uncommitted changes *outside* the folder the draw
    publishes into (``$PISRL_PUBLISH``, else ``out_dir``): the code and everything else the
    figure depends on.
    """
    out = storage.manifest(**fields)
    folder = Path(os.environ.get(ENV_PUBLISH) or out_dir).resolve()
    top = storage._git("rev-parse", "--show-toplevel")
    if out["git_commit"] is not None and top:
        try:
            rel = folder.relative_to(Path(top).resolve()).as_posix()
        except ValueError:  # the folder is outside the repository
            rel = None
        pathspec = ["--", ".", f":(top,exclude){rel}"] if rel not in (None, ".") else []
        status = storage._git("status", "--porcelain", "--untracked-files=no", *pathspec)
        out["git_dirty"] = None if status is None else bool(status)
    return out


def load_index(path: str | os.PathLike) -> tuple[dict, Path]:
    """Read a plan's index; return it with the cache folder its unit folders are relative to."""
    path = Path(path)
    try:
        index = storage.read_json(path)
    except FileNotFoundError:
        raise FileNotFoundError(
            f"no results index at {path}; run `python -m pisrl.experiments.replicate` first"
        ) from None
    return index, path.resolve().parent.parent


def draw_context(
    index: str | os.PathLike | None = None, out_dir: str | os.PathLike | None = None
) -> DrawContext:
    """The draw context of a ``replication/`` script.

    The pipeline passes the index in ``$PISRL_RESULTS`` and the output folder in ``$PISRL_OUT``;
    a script run by hand falls back to the paper profile's index in ``./.pisrl-cache`` and
    ``./paper_figures``.
    """
    if index is None:
        index = os.environ.get(ENV_RESULTS) or (
            Path(".pisrl-cache") / "runs" / f"paper-{DEFAULT_ROOT_SEED}.json"
        )
    if out_dir is None:
        out_dir = os.environ.get(ENV_OUT) or "paper_figures"
    data, cache = load_index(index)
    units = {
        name: UnitResult(
            name=name,
            kind=u["kind"],
            seed=int(u["seed"]),
            config=u["config"],
            key=u["key"],
            dir=cache / u["dir"],
            inputs=tuple(u.get("inputs", ())),
        )
        for name in data.get("order", sorted(data["units"]))
        for u in (data["units"][name],)
    }
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return DrawContext(
        out_dir=out,
        profile=str(data.get("profile")),
        root_seed=int(data.get("root_seed", 0)),
        units=units,
        index_path=Path(index),
    )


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
