"""The harness's storage: checked checkpoints, serialisable random states, seeds, manifests.

The files themselves are written and read by :mod:`pisrl.storage` (atomic writes, checked JSON
and ``.npz`` loads); its names are importable from here too, as the learners and the draw
scripts have always imported them. What this module adds is what a *run* needs:

* checkpoints (:func:`write_checkpoint`, :func:`read_checkpoint`): a checkpoint names its files
  and their digests, and a damaged one is discarded with a warning, never trusted;
* the state of a ``numpy.random.Generator`` as JSON (:func:`generator_state`,
  :func:`restore_generator`) and :func:`check_seed`;
* provenance: :func:`code_version`, :func:`git_commit`, :func:`machine` and the :func:`manifest`
  written beside every drawn figure.

Imports: :mod:`pisrl.storage`, the standard library and numpy.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import subprocess
import sys
from collections.abc import Mapping
from importlib import metadata
from pathlib import Path

import numpy as np

from pisrl.storage import atomic_write_bytes as atomic_write_bytes
from pisrl.storage import atomic_write_json as atomic_write_json
from pisrl.storage import atomic_write_npz as atomic_write_npz
from pisrl.storage import atomic_write_text as atomic_write_text
from pisrl.storage import confined_path as confined_path
from pisrl.storage import dumps_json as dumps_json
from pisrl.storage import load_npz as load_npz
from pisrl.storage import npz_bytes as npz_bytes
from pisrl.storage import read_json as read_json
from pisrl.storage import sha256_file as sha256_file
from pisrl.storage import to_jsonable as to_jsonable

PACKAGE_ROOT = Path(__file__).resolve().parent.parent
REPO_ROOT = PACKAGE_ROOT.parent


# ---------------------------------------------------------------------------------------------
# Checkpoints: checked before they are trusted
# ---------------------------------------------------------------------------------------------
CHECKPOINT = "checkpoint.json"


class CheckpointWarning(UserWarning):
    """A checkpoint failed its checks and was discarded: the run starts over."""


class CheckpointError(ValueError):
    """Raised inside a checkpoint's ``restore`` function for a state that does not add up."""


def _canonical_digest(body: Mapping) -> str:
    text = json.dumps(to_jsonable(body), sort_keys=True, separators=(",", ":"), allow_nan=True)
    return hashlib.sha256(text.encode()).hexdigest()


def write_checkpoint(
    out_dir: str | os.PathLike,
    state: Mapping,
    files: Mapping[str, str | os.PathLike] | None = None,
    *,
    name: str = CHECKPOINT,
) -> Path:
    """Write a run's checkpoint (atomically) into ``out_dir/name``.

    ``state`` is the run's JSON state (identity, counters, random states…); ``files`` maps a
    role to a file inside ``out_dir`` that was written before (a case base, a curve). The file
    names are stored relative to ``out_dir`` with their SHA-256, and the whole checkpoint gets
    the SHA-256 of its canonical JSON, so that :func:`read_checkpoint` finds any change.
    """
    out_dir = Path(out_dir)
    table = {}
    for role, path in (files or {}).items():
        rel = Path(path).resolve().relative_to(out_dir.resolve()).as_posix()
        table[role] = {"name": rel, "sha256": sha256_file(out_dir / rel)}
    body = {k: v for k, v in to_jsonable(state).items() if k not in ("files", "digest")}
    body["files"] = table
    body["digest"] = _canonical_digest(body)
    return atomic_write_text(out_dir / name, json.dumps(body, sort_keys=True, allow_nan=True))


def update_checkpoint(out_dir: str | os.PathLike, changes: Mapping, *, name: str = CHECKPOINT):
    """Rewrite a checkpoint written by :func:`write_checkpoint` with ``changes`` merged into its
    state (its files, which must not have changed, are recorded again)."""
    out_dir = Path(out_dir)
    saved = _sound_checkpoint(out_dir / name)
    files = {role: out_dir / e["name"] for role, e in saved.pop("files").items()}
    return write_checkpoint(out_dir, {**saved, **to_jsonable(changes)}, files, name=name)


def read_checkpoint(
    out_dir: str | os.PathLike,
    restore,
    *,
    check_identity=None,
    name: str = CHECKPOINT,
):
    """The restored state of a run's checkpoint, or None when there is none or it is unsound.

    The checks, in order: the file is a JSON object; its recorded digest matches its content
    (an edited counter or random state fails here); it belongs to this run
    (``check_identity(saved, path)`` raises a ``ValueError`` for another run's folder, which is
    a mistake of the caller, not damage, and is not caught); every file it names
    lies inside ``out_dir`` and has the recorded SHA-256; then ``restore(state, paths)`` (with
    ``paths`` the role → checked path of each file) rebuilds the run's objects and may raise any
    exception for a state that does not add up. A checkpoint that fails a check is discarded
    with a :class:`CheckpointWarning` naming it and the reason, and None is returned: the
    caller starts the run over, which gives the same bytes as a run that never stopped.
    """
    out_dir = Path(out_dir)
    path = out_dir / name
    if not path.exists():
        return None
    try:
        saved = _sound_checkpoint(path)
    except CheckpointError as err:
        return _discard_checkpoint(path, err)
    if check_identity is not None:
        check_identity(saved, path)
    try:
        paths = _checkpoint_files(out_dir, saved["files"])
        return restore(saved, paths)
    except Exception as err:  # noqa: BLE001 - any failure to restore discards the checkpoint
        why = err if isinstance(err, CheckpointError) else f"{type(err).__name__}: {err}"
        return _discard_checkpoint(path, why)


def _sound_checkpoint(path: Path) -> dict:
    try:
        saved = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise CheckpointError(f"not readable JSON ({err})") from None
    if not isinstance(saved, dict):
        raise CheckpointError("not a JSON object")
    digest = saved.pop("digest", None)
    if digest != _canonical_digest(saved):
        raise CheckpointError("its content does not match its recorded digest (edited?)")
    if not isinstance(saved.get("files"), dict):
        raise CheckpointError("no table of files")
    return saved


def _checkpoint_files(out_dir: Path, table: Mapping) -> dict[str, Path]:
    paths = {}
    for role, entry in table.items():
        file = confined_path(out_dir, entry.get("name")) if isinstance(entry, dict) else None
        if file is None:
            raise CheckpointError(f"its {role} file is not a name inside {out_dir}")
        try:
            actual = sha256_file(file)
        except OSError as err:
            raise CheckpointError(f"its {role} file {entry['name']} is unreadable: {err}") from None
        if actual != entry.get("sha256"):
            raise CheckpointError(
                f"its {role} file {entry['name']} does not match its SHA-256 (truncated or altered)"
            )
        paths[role] = file
    return paths


def _discard_checkpoint(path: Path, why) -> None:
    import warnings

    warnings.warn(
        f"{path}: {why}; the checkpoint is discarded and the run starts over",
        CheckpointWarning,
        stacklevel=3,
    )
    path.unlink(missing_ok=True)
    return None


# ---------------------------------------------------------------------------------------------
# Random states (SPEC 7): one root SeedSequence per run, spawned into children
# ---------------------------------------------------------------------------------------------
def generator_state(rng: np.random.Generator) -> dict:
    """The JSON-serialisable state of a Generator's bit generator."""
    return to_jsonable(rng.bit_generator.state)


def restore_generator(state: Mapping) -> np.random.Generator:
    """A Generator whose bit generator continues exactly from ``state``."""
    name = state["bit_generator"] if isinstance(state, Mapping) else None
    if name not in {"PCG64", "PCG64DXSM", "MT19937", "Philox", "SFC64"}:
        raise ValueError(f"not the state of a numpy bit generator: {name!r}")
    bit_generator = getattr(np.random, name)()
    bit_generator.state = dict(state)
    return np.random.Generator(bit_generator)


def check_seed(seed) -> int:
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    return int(seed)


# ---------------------------------------------------------------------------------------------
# Provenance
# ---------------------------------------------------------------------------------------------
def code_version() -> str:
    """A hash of the package's source files; results are keyed by it (a code change recomputes)."""
    h = hashlib.sha256()
    for f in sorted(PACKAGE_ROOT.rglob("*")):
        if f.suffix in {".py", ".json"} and "__pycache__" not in f.parts:
            h.update(f.relative_to(PACKAGE_ROOT).as_posix().encode())
            h.update(f.read_bytes())
    return h.hexdigest()[:16]


def _git(*args: str) -> str | None:
    """Ask git in the current folder (the pipeline runs from the repository's root, also when
    the package is installed elsewhere), then in the package's source tree."""
    for cwd in dict.fromkeys((Path.cwd(), REPO_ROOT)):
        try:
            out = subprocess.run(
                ["git", *args], cwd=cwd, capture_output=True, text=True, timeout=10, check=True
            )
        except (OSError, subprocess.SubprocessError):
            continue
        return out.stdout.strip()
    return None


def git_commit() -> tuple[str | None, bool | None]:
    """(commit hash, whether the tree has uncommitted changes), or (None, None) outside git."""
    commit = _git("rev-parse", "HEAD")
    if commit is None:
        return None, None
    status = _git("status", "--porcelain", "--untracked-files=no")
    return commit, bool(status)


def package_versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    names = ("pisrl", "numpy", "numba", "llvmlite", "scipy", "gymnasium", "matplotlib", "optuna")
    for name in names:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pass
    return out


def cpu_model() -> str:
    """The CPU's model name (Linux: ``/proc/cpuinfo``), else what :mod:`platform` knows."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            if key.strip() in ("model name", "Model", "Hardware", "cpu model"):
                return value.strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def dispatch() -> dict:
    """What a CPU changes in the libraries below the package: numpy's SIMD extensions, the BLAS
    library and the kernel set it chose (threadpoolctl), the CPU numba compiles for, the C
    library. The results do not depend on them (:mod:`pisrl.portable`); a manifest records them
    so that a mismatch between two machines could be explained."""
    import numpy as np

    out: dict = {"libc": " ".join(platform.libc_ver()).strip() or None}
    simd = np.__config__.CONFIG.get("SIMD Extensions", {})
    out["numpy_simd"] = {"baseline": simd.get("baseline"), "found": simd.get("found")}
    try:
        import threadpoolctl

        out["blas"] = [
            {k: info.get(k) for k in ("internal_api", "version", "architecture", "threading_layer")}
            for info in threadpoolctl.threadpool_info()
            if info.get("user_api") == "blas"
        ]
    except ImportError:
        out["blas"] = None
    try:
        import llvmlite.binding

        out["numba_cpu"] = os.environ.get("NUMBA_CPU_NAME") or llvmlite.binding.get_host_cpu_name()
    except ImportError:  # pragma: no cover - numba needs llvmlite
        out["numba_cpu"] = None
    return out


def machine() -> dict:
    return {
        "platform": platform.platform(),
        "processor": platform.machine(),
        "cpu_model": cpu_model(),
        "cpus": os.cpu_count() or 0,
        "dispatch": dispatch(),
    }


def manifest(
    *,
    config: Mapping,
    seeds,
    wall_time_s: float,
    command: str | None = None,
    extra: Mapping | None = None,
) -> dict:
    """The manifest written beside every result: configuration, seeds, versions, commit, time."""
    commit, dirty = git_commit()
    out = {
        "config": to_jsonable(config),
        "seeds": to_jsonable(seeds),
        "versions": package_versions(),
        "code_version": code_version(),
        "git_commit": commit,
        "git_dirty": dirty,
        "wall_time_s": round(float(wall_time_s), 3),
        "command": command if command is not None else " ".join(sys.argv),
        "machine": machine(),
    }
    if extra:
        out.update(to_jsonable(extra))
    return out
