"""What a unit of work is: its kind, name, configuration, seed and inputs; its key and its seed.

A **unit** is one independent computation: a ``kind`` (``"baseline"``, ``"step1"``, ``"step2"``,
``"evolution"`` …), a ``name`` that is unique in a plan (``"step2/literal/seed-3"``), a JSON
``config``, an integer ``seed`` and the names of the units whose results it reads (``inputs``).

Its **key** (:class:`pisrl.experiments.cache.Plan`) is the first 16 hex digits of the SHA-256 of
the canonical JSON of ``{kind, config, seed, compute_version, inputs: {name: key}}``. Its
``compute_version`` (:func:`unit_version`) hashes the source of its compute function and of every
module it imports, transitively, so editing one learner recomputes that learner's units only; the
modules that only schedule or present work (:data:`ORCHESTRATION_MODULES`: the pipeline, the
plan, the command line, the report, the progress line) are never part of it.

Its **seed** depends on the plan's root seed and the unit's own name only::

    seed = int.from_bytes(sha256(f"pisrl:{root_seed}:{name}").digest()[:8], "little") >> 1

(63 bits), and the unit makes its one root ``numpy.random.SeedSequence(seed)`` from it (SPEC 7).
Adding, removing or reordering units never changes another unit's numbers.

Imports: :mod:`pisrl.experiments.storage` and the standard library only.
"""

from __future__ import annotations

import ast
import hashlib
import json
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from pisrl.experiments import storage

#: Modules (paths in the package, without ``.py``; a package: every module in it) that only
#: present saved results; they are left out of :func:`compute_version`. (stats.py is not one of
#: them: step 2's summaries compute their intervals with it.)
PRESENTATION_MODULES = frozenset({"experiments/report", "experiments/progress"})
#: Modules that schedule and present work but compute no result: a unit's version skips them
#: (its compute function's own source is hashed instead when it lives in one of them, and a
#: compute function one of them re-exports is followed to the module that defines it).
ORCHESTRATION_MODULES = PRESENTATION_MODULES | {
    "experiments/pipeline",
    "experiments/units",
    "experiments/cache",
    "experiments/executors",
    "experiments/results",
    "experiments/replicate",
    "experiments/cli",
    "experiments/profiles",
    "experiments/plan",
    "experiments/draw",
    "__init__",
}
#: The root seed of a plan unless the command line gives another (``--seed``).
DEFAULT_ROOT_SEED = 2012


class PipelineError(Exception):
    """A user-facing error: printed as one line by the command-line interface."""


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
        if in_modules(rel, PRESENTATION_MODULES):
            continue
        h.update(rel.encode())
        h.update(b"\0")
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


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
    """A source file's path inside the package (``experiments/step2.py``)."""
    return f.relative_to(storage.PACKAGE_ROOT).as_posix()


def in_modules(rel: str, modules) -> bool:
    """Whether the package file ``rel`` (``experiments/report/rules.py``) is one of ``modules``
    or lies in one of them (paths without ``.py``, as :data:`ORCHESTRATION_MODULES`)."""
    path = rel.removesuffix(".py")
    return any(path == m or path.startswith(m + "/") for m in modules)


def _defined_or_imported(tree: ast.Module, func: str) -> ast.FunctionDef | tuple | None:
    """The definition of ``func`` at the top of a module, else ``(M, name)`` when a top-level
    ``from M import name [as func]`` re-exports it, else None."""
    for node in tree.body:
        if isinstance(node, ast.FunctionDef) and node.name == func:
            return node
    for node in tree.body:
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            for a in node.names:
                if (a.asname or a.name) == func:
                    return node.module, a.name
    return None


def unit_version(compute: str) -> str:
    """The code version of a unit: its compute function and every module it depends on.

    The hash covers the source of each ``pisrl`` module reachable by static imports from the
    compute function (transitively, imports inside functions included) and the package's data
    files; orchestration and presentation modules (:data:`ORCHESTRATION_MODULES`) are skipped,
    but a compute function defined in one of them contributes its own source (one they
    re-export is followed to the module that defines it). So editing the
    step-2 learner recomputes the step-2 units only, and editing the CLI recomputes nothing.
    """
    module, _, func = compute.partition(":")
    h = hashlib.sha256()
    start = _module_file(module)
    if start is None:
        return compute_version()
    todo: set[str] = set()
    followed: set[str] = set()
    while in_modules(_package_path(start), ORCHESTRATION_MODULES) and module not in followed:
        followed.add(module)
        found = _defined_or_imported(ast.parse(start.read_text(encoding="utf-8")), func)
        if isinstance(found, ast.FunctionDef):
            h.update(ast.unparse(found).encode())
            todo |= _pisrl_imports(found)
            break
        if found is None or _module_file(found[0]) is None:
            break
        (module, func), start = found, _module_file(found[0])  # a re-export: where it lives
    else:
        todo.add(module)
    seen: set[str] = set()
    while todo:
        m = todo.pop()
        f = _module_file(m)
        if m in seen or f is None or in_modules(_package_path(f), ORCHESTRATION_MODULES):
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
