"""Digests of result folders, for the tests that pin bytes (imported by them; not a test module)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

#: keys of ``result.json`` left out of a digest: timings are state, not results
SKIP_KEYS = ("wall", "time")


def array_digest(h, name: str, arr) -> None:
    """Feed ``name``, dtype, shape and bytes of ``arr`` to the hash ``h``."""
    arr = np.asarray(arr)
    h.update(name.encode())
    h.update(str(arr.dtype).encode())
    h.update(str(arr.shape).encode())  # before ascontiguousarray, which makes a 0-d array 1-d
    h.update(np.ascontiguousarray(arr).tobytes())


def _clean(x):
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items() if not any(s in k for s in SKIP_KEYS)}
    if isinstance(x, list):
        return [_clean(v) for v in x]
    return x


def folder_digest(folder: Path) -> str:
    """SHA-256 over every array of every ``.npz`` and every ``result.json`` under ``folder``
    (timing fields left out), in path order; checkpoints and the pipeline's state excluded."""
    h = hashlib.sha256()
    for path in sorted(Path(folder).rglob("*")):
        rel = path.relative_to(folder).as_posix()
        if "checkpoint" in rel or not path.is_file():
            continue
        if path.suffix == ".npz":
            with np.load(path, allow_pickle=False) as z:
                for k in sorted(z.files):
                    array_digest(h, f"{rel}:{k}", z[k])
        elif path.name == "result.json":
            h.update(rel.encode())
            h.update(json.dumps(_clean(json.loads(path.read_text())), sort_keys=True).encode())
    return h.hexdigest()
