"""The documentation in ``docs/``: its references resolve, and the project cites only itself.

Sphinx (``nox -s docs``) does not warn about a ``{py:func}`` reference to a name that no longer
exists (it is left as plain text), so the names are checked here by importing them; images and
included files must exist, since the figure pages show the committed ``paper_figures/``.
"""

from __future__ import annotations

import importlib
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
PAGES = sorted(DOCS.rglob("*.md")) if DOCS.is_dir() else []
pytestmark = pytest.mark.skipif(not PAGES, reason="docs/ is not in this tree")

ROLE = re.compile(r"\{py:(?:func|mod|class|data|meth|attr)\}`~?([A-Za-z_][\w.]*)`")
FILE = re.compile(r"^```\{(?:image|include|figure)\} (\S+)", re.MULTILINE)
DECISION = re.compile(r"^\(d(\d+)\)=$", re.MULTILINE)
SCRIPT = re.compile(r"`(replication/[\w/]+\.py)")


def _resolve(name: str) -> object:
    """Import the longest module prefix of ``name`` and look the rest up as attributes."""
    parts = name.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except ModuleNotFoundError:
            continue
        for attr in parts[cut:]:
            obj = getattr(obj, attr)
        return obj
    raise ModuleNotFoundError(name)


def test_every_api_reference_of_the_pages_exists():
    names = {m for page in PAGES for m in ROLE.findall(page.read_text(encoding="utf-8"))}
    assert len(names) > 20  # the pattern still matches the pages' references
    missing = []
    for name in sorted(names):
        try:
            _resolve(name)
        except (ImportError, AttributeError):
            missing.append(name)
    assert missing == []


def test_every_image_and_included_file_exists():
    found = 0
    for page in PAGES:
        for target in FILE.findall(page.read_text(encoding="utf-8")):
            found += 1
            assert (page.parent / target).resolve().is_file(), f"{page.name}: {target}"
    assert found >= 9  # Figs. 7-12, the θ sweep, the other MDPs, the verdict table


def test_every_script_the_pages_name_exists():
    named = {s for page in PAGES for s in SCRIPT.findall(page.read_text(encoding="utf-8"))}
    assert len(named) >= 8  # the figure pages name the scripts that draw them
    assert sorted(s for s in named if not (ROOT / s).is_file()) == []


def test_every_decision_cited_in_the_package_is_defined():
    defined = {int(d) for d in DECISION.findall((DOCS / "decisions.md").read_text("utf-8"))}
    assert defined >= set(range(1, 18))
    cited = set()
    for path in (ROOT / "pisrl").rglob("*.py"):
        cited |= {int(d) for d in re.findall(r"\bD(\d+)\b", path.read_text(encoding="utf-8"))}
    assert cited - defined == set()


def test_the_project_cites_only_itself():
    """No tracker number and no path outside the repository in code, tests, scripts, docs."""
    tracker = re.compile("iss" + r"ue ?[0-9]", re.IGNORECASE)
    outside = "../" + "shared"
    offenders = []
    for top in ("pisrl", "tests", "replication", "docs"):
        for path in (ROOT / top).rglob("*"):
            if (
                path.suffix not in {".py", ".md", ".json", ".toml", ".txt"}
                or "_build" in path.parts
            ):
                continue
            text = path.read_text(encoding="utf-8")
            if tracker.search(text) or outside in text:
                offenders.append(str(path.relative_to(ROOT)))
    for name in ("README.md", "noxfile.py", "pyproject.toml"):
        text = (ROOT / name).read_text(encoding="utf-8")
        if tracker.search(text) or outside in text:
            offenders.append(name)
    assert offenders == []
