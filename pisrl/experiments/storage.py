"""Safe storage: atomic writes, checked loads, manifests and serialisable random states.

Every result the project writes goes through :func:`atomic_write_bytes` (write to a temporary file
in the same folder, flush, ``fsync``, then ``os.replace``), so an interrupted run never leaves a
half-written file behind: a file either holds the old content or the new. Arrays are stored as
``.npz`` and read back with ``allow_pickle=False``; everything else is JSON.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import platform
import subprocess
import sys
import tempfile
from collections.abc import Iterable, Mapping
from importlib import metadata
from pathlib import Path

import numpy as np

PACKAGE_ROOT = Path(__file__).resolve().parent.parent
REPO_ROOT = PACKAGE_ROOT.parent


def _current_umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


_UMASK = _current_umask()


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (temporary file, fsync, rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600; results are ordinary files
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    return atomic_write_bytes(path, text.encode("utf-8"))


def to_jsonable(obj):
    """Convert numpy scalars/arrays, paths and tuples to plain JSON types (recursively)."""
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    if isinstance(obj, Path):
        return str(obj)
    return obj


def dumps_json(obj) -> str:
    """Deterministic JSON (sorted keys, fixed indentation, trailing newline)."""
    return json.dumps(to_jsonable(obj), indent=1, sort_keys=True, allow_nan=True) + "\n"


def atomic_write_json(path: str | os.PathLike, obj) -> Path:
    return atomic_write_text(path, dumps_json(obj))


def read_json(path: str | os.PathLike):
    path = Path(path)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as err:
        raise ValueError(f"{path} is not valid JSON ({err}); delete it to recompute") from err


def npz_bytes(arrays: Mapping[str, np.ndarray]) -> bytes:
    """The bytes of an uncompressed ``.npz`` holding ``arrays`` (deterministic for equal input)."""
    buf = io.BytesIO()
    clean = {k: np.asarray(v) for k, v in arrays.items()}
    for k, v in clean.items():
        if v.dtype == object:
            raise TypeError(f"array {k!r} has dtype object, which cannot be stored without pickle")
    np.savez(buf, **clean)
    return buf.getvalue()


def atomic_write_npz(path: str | os.PathLike, arrays: Mapping[str, np.ndarray]) -> Path:
    return atomic_write_bytes(path, npz_bytes(arrays))


def load_npz(path: str | os.PathLike, required: Iterable[str] = (), what: str = "file") -> dict:
    """Load an ``.npz`` (never with pickle) into a dict; a clear error for a damaged file."""
    path = Path(path)
    try:
        with open(path, "rb") as f, np.load(f, allow_pickle=False) as z:
            out = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise
    except Exception as err:  # zipfile.BadZipFile, ValueError, OSError, EOFError …
        raise ValueError(f"{path} is not a readable {what} (.npz): {err}") from err
    missing = [k for k in required if k not in out]
    if missing:
        raise ValueError(f"{path} is not a {what}: it lacks the arrays {missing}")
    return out


# ---------------------------------------------------------------------------------------------
# Random states (SPEC 7): one root SeedSequence per run, spawned into children
# ---------------------------------------------------------------------------------------------
def generator_state(rng: np.random.Generator) -> dict:
    """The JSON-serialisable state of a Generator's bit generator."""
    return to_jsonable(rng.bit_generator.state)


def restore_generator(state: Mapping) -> np.random.Generator:
    """A Generator whose bit generator continues exactly from ``state``."""
    name = state["bit_generator"]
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
    for name in ("pisrl", "numpy", "numba", "scipy", "gymnasium", "matplotlib"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pass
    return out


def machine() -> dict[str, str | int]:
    return {
        "platform": platform.platform(),
        "processor": platform.machine(),
        "cpus": os.cpu_count() or 0,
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
