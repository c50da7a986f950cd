"""Files written safely and read back checked: atomic writes, JSON and ``.npz`` loads.

Every result the project writes goes through :func:`atomic_write_bytes` (write to a temporary file
in the same folder, flush, ``fsync``, then ``os.replace``), so an interrupted run never leaves a
half-written file behind: a file either holds the old content or the new. Arrays are stored as
``.npz`` and read back with ``allow_pickle=False``; everything else is deterministic JSON
(:func:`dumps_json`). A damaged file is a ``ValueError`` naming it.

This is the lowest layer of the package, beside :mod:`pisrl.portable` and :mod:`pisrl.validation`:
the case base (:mod:`pisrl.algorithm.casebase`) saves itself with it, and the harness's
checkpoints and manifests (:mod:`pisrl.experiments.storage`) are built on it.

Imports: the standard library and numpy only (no other module of the package).
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import tempfile
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np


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


def read_json(path: str | os.PathLike, required: Iterable[str] = (), what: str = "file"):
    """Read a JSON file; with ``required``, it must be an object holding those keys.

    A damaged file is a ``ValueError`` naming it (never a bare ``KeyError`` later on).
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"{path} is not valid JSON ({err}); delete it to recompute") from err
    required = list(required)
    if required:
        if not isinstance(data, dict):
            raise ValueError(
                f"{path} is not a {what}: a JSON {type(data).__name__}, not an object; "
                "delete it to recompute"
            )
        missing = [k for k in required if k not in data]
        if missing:
            raise ValueError(
                f"{path} is not a {what}: it lacks the keys {missing}; delete it to recompute"
            )
    return data


def sha256_file(path: str | os.PathLike) -> str:
    """The SHA-256 (hex) of a file's bytes, read in blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def confined_path(folder: str | os.PathLike, name) -> Path | None:
    """``folder / name`` if ``name`` is a plain relative path that stays inside ``folder``
    (no ``..``, not absolute, no symbolic link leading out); otherwise None."""
    if not isinstance(name, str) or not name or "\\" in name or "\0" in name:
        return None
    rel = Path(name)
    if rel.is_absolute() or any(p in ("..", ".") for p in rel.parts):
        return None
    folder = Path(folder)
    path = folder / rel
    try:
        if not path.resolve().is_relative_to(folder.resolve()):
            return None
    except (OSError, RuntimeError):
        return None
    return path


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
