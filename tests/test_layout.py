"""The package's layout: its import graph has no circle, its layers import downwards only, no
module grows past 700 lines and every module says what it holds and what it may import.

The graph is built from the source with :mod:`ast`, not by importing: an edge for every
``import a.b`` and every ``from a import b`` (to ``a.b`` when that is a module, else to ``a``),
whether at the top of a module, inside a function or under ``TYPE_CHECKING``. A package's
``__init__`` may re-export its submodules; a submodule never imports its own package back.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "pisrl"
MAX_LINES = 700
#: Modules whose text the layout leaves as it is (none today). The import rules hold for every
#: module.
AS_THEY_ARE: set[str] = set()
#: The layers below the harness and the comparators: none of them imports from those.
LOW_LAYERS = ("pisrl.sim", "pisrl.algorithm", "pisrl.portable", "pisrl.validation", "pisrl.storage")
HIGH_LAYERS = ("pisrl.experiments", "pisrl.comparators")


def _modules() -> dict[str, Path]:
    """Every module of the package by its dotted name (a package by its ``__init__``)."""
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


MODULES = _modules()


def _target(name: str) -> str | None:
    """The module of the package that ``name`` is, or the nearest package holding it."""
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


def _imports(module: str, path: Path) -> set[str]:
    """The modules of the package that ``module`` imports, anywhere in its source."""
    return _imports_in(module, path.read_text(encoding="utf-8"), path.name == "__init__.py")


def _imports_in(module: str, source: str, is_package: bool = False) -> set[str]:
    """The modules of the package that the ``source`` of ``module`` imports."""
    here = module if is_package else module.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # a relative import, from this package (or its parents)
                parent = here.split(".")[: len(here.split(".")) - node.level + 1]
                base = ".".join([*parent, *([node.module] if node.module else [])])
            names = [f"{base}.{a.name}" if f"{base}.{a.name}" in MODULES else base
                     for a in node.names]  # fmt: skip
        else:
            continue
        out |= {t for n in names if n.split(".")[0] == "pisrl" and (t := _target(n))}
    out.discard(module)
    return out


GRAPH = {m: _imports(m, p) for m, p in MODULES.items()}


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One circle of ``graph`` (its modules in order, the first again at the end), or None."""
    state: dict[str, str] = {}
    path: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = "open"
        path.append(m)
        for n in sorted(graph[m]):
            if state.get(n) == "open":
                return path[path.index(n) :] + [n]
            if n not in state and (found := visit(n)):
                return found
        state[m] = "done"
        path.pop()
        return None

    for m in sorted(graph):
        if m not in state and (found := visit(m)):
            return found
    return None


def test_the_modules_left_as_they_are_exist():
    assert AS_THEY_ARE <= set(MODULES)


def test_the_graph_is_built_from_every_kind_of_import():
    source = """
import pisrl.sim.helicopter
from typing import TYPE_CHECKING
from pisrl.algorithm import casebase, config as c
from pisrl.experiments.step2 import variant
from . import fig4_management
if TYPE_CHECKING:
    from pisrl.comparators.evolution import EvolutionConfig
def f():
    from pisrl.experiments import figures
"""
    assert _imports_in("pisrl.algorithm.fig6_improvement", source) == {
        "pisrl.sim.helicopter",  # import a.b
        "pisrl.algorithm.casebase",  # from a import b, b a module
        "pisrl.algorithm.config",
        "pisrl.experiments.step2",  # from a import b, b a name
        "pisrl.algorithm.fig4_management",  # relative
        "pisrl.comparators.evolution",  # under TYPE_CHECKING
        "pisrl.experiments.figures",  # inside a function
    }
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


def test_the_import_graph_has_no_circle():
    assert _cycle(GRAPH) is None


def test_no_submodule_imports_its_own_package():
    back = sorted((m, n) for m, deps in GRAPH.items() for n in deps if m.startswith(n + "."))
    assert back == []


def test_the_low_layers_never_import_the_harness_or_the_comparators():
    wrong = sorted(
        (m, n)
        for m, deps in GRAPH.items()
        if m.startswith(LOW_LAYERS)
        for n in deps
        if n.startswith(HIGH_LAYERS)
    )
    assert wrong == []


@pytest.mark.parametrize("module", sorted(set(MODULES) - AS_THEY_ARE))
def test_every_module_is_at_most_700_lines(module):
    lines = len(MODULES[module].read_text(encoding="utf-8").splitlines())
    assert lines <= MAX_LINES, f"{module}: {lines} lines"


@pytest.mark.parametrize("module", sorted(set(MODULES) - AS_THEY_ARE))
def test_every_module_says_what_it_holds_and_what_it_may_import(module):
    doc = ast.get_docstring(ast.parse(MODULES[module].read_text(encoding="utf-8")))
    assert doc, f"{module} has no docstring"
    summary = doc.splitlines()[0]
    assert len(summary) > 20, f"{module}: the docstring's first line says too little"
    assert "Imports:" in doc, f"{module}: the docstring does not say what it may import"
