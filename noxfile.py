"""Nox sessions for pisrl: tests, benchmarks, lint, citation, the figures, and the docs.

Every session builds its own virtual environment from the interpreter that runs
nox (Python >= 3.11); nox never downloads an interpreter.

    nox -s tests      # the test suite (not slow, not bench)
    nox -s slow       # the long-running tests
    nox -s bench      # speed measurements, saved under .benchmarks/
    nox -s lint       # ruff check and ruff format --check
    nox -s citation   # validate CITATION.cff against the CFF 1.2.0 schema
    nox -s figures    # the main job: rebuild the paper's figures
    nox -s smoke      # the figures pipeline at smoke-test size (for CI)
    nox -s docs       # build docs/ to HTML (Sphinx + MyST, -W), then check it in Chromium
    nox -s search     # the frontier search (its own profile, Optuna)
    nox -s lock       # refresh the locked requirements in requirements/ (uv)

Every session but ``lint``, ``citation`` and ``lock`` installs the exact versions of
``requirements/<name>.txt`` (hashes checked), then the package itself without dependencies, so a
machine next year gets the versions the manifests record.

Arguments after ``--`` go to pytest, to ``python -m pisrl.experiments.replicate`` or to
``sphinx-build``, e.g. ``nox -s tests -- -x -k teacher``.
"""

from __future__ import annotations

from pathlib import Path

import nox

nox.needs_version = ">=2025.10.14"  # the first release with `download_python`
nox.options.download_python = "never"
nox.options.sessions = ["lint", "tests"]

ROOT = Path(__file__).parent
# None: build each venv from the interpreter that runs nox (any Python >= 3.11).
PYTHON = None
LINT_PATHS = ["pisrl", "tests", "replication", "studies", "noxfile.py"]
RUFF = "ruff==0.17.7"
CFFCONVERT = "cffconvert==2.0.0"
UV = "uv==0.13.15"
#: requirements/<lock>.txt → the extras it locks (``nox -s lock`` writes them)
LOCKS = {
    "tests": ["test", "figures", "dask", "search"],
    "figures": ["figures", "dask"],
    "search": ["figures", "dask", "search"],
    "docs": ["docs"],
}
# pytest exits with 5 when it collects no test; a marker selection may be empty.
PYTEST_OK = [0, 5]


def install(session: nox.Session, lock: str) -> None:
    """The locked requirements ``requirements/<lock>.txt`` (pip checks every hash), then the
    package without its dependencies (they are all in the lock)."""
    session.install("-r", str(ROOT / "requirements" / f"{lock}.txt"))
    session.install("--no-deps", str(ROOT))


@nox.session(python=PYTHON)
def tests(session: nox.Session) -> None:
    """Run the test suite without the slow and bench tests (the README's test command).

    The figures and dask extras are installed too: the redraw tests need matplotlib and the
    executor tests run a real Dask ``LocalCluster`` on loopback.
    """
    install(session, "tests")
    session.run("pytest", "-m", "not slow and not bench", *session.posargs, success_codes=PYTEST_OK)


@nox.session(python=PYTHON)
def slow(session: nox.Session) -> None:
    """Run only the tests marked ``slow``."""
    install(session, "tests")
    session.run("pytest", "-m", "slow", *session.posargs, success_codes=PYTEST_OK)


@nox.session(python=PYTHON)
def bench(session: nox.Session) -> None:
    """Run the benchmarks (marked ``bench``) and save their JSON under ``.benchmarks/``."""
    install(session, "tests")
    session.run(
        "pytest",
        "-m",
        "bench",
        "--benchmark-enable",
        "--benchmark-only",
        "--benchmark-autosave",
        f"--benchmark-storage=file://{ROOT / '.benchmarks'}",
        # With no benchmark selected, pytest-benchmark warns that it saves nothing, and
        # `filterwarnings = ["error"]` would turn that into an internal error.
        "-W",
        "ignore:Not saving anything:pytest_benchmark.logger.PytestBenchmarkWarning",
        *session.posargs,
        success_codes=PYTEST_OK,
    )


@nox.session(python=PYTHON)
def lint(session: nox.Session) -> None:
    """Check the code with ruff: lint rules, then formatting."""
    session.install(RUFF)
    paths = [p for p in LINT_PATHS if (ROOT / p).exists()]
    session.run("ruff", "check", *paths, *session.posargs)
    session.run("ruff", "format", "--check", *paths)


@nox.session(python=PYTHON)
def citation(session: nox.Session) -> None:
    """Validate CITATION.cff against the CFF 1.2.0 schema shipped inside cffconvert (offline)."""
    session.install(CFFCONVERT)
    session.run("cffconvert", "--validate", "--infile", str(ROOT / "CITATION.cff"))


def _replicate(session: nox.Session, *args: str, lock: str = "figures") -> None:
    """Install the figures extra and run the pipeline ``python -m pisrl.experiments.replicate``.

    This is the place to extend the main job: every step that rebuilding Figures 7-11
    needs (computing the results, drawing the figures, writing
    ``paper_figures/REPLICATION.md``) is run from here, so that ``nox -s figures`` on a
    fresh machine does the whole job.
    """
    install(session, lock)
    session.run("python", "-m", "pisrl.experiments.replicate", *args, *session.posargs)


@nox.session(python=PYTHON)
def figures(session: nox.Session) -> None:
    """The main job: every figure with its data and manifest, and the verdict table; then the
    README's headline table from it (only when ``paper_figures/`` was drawn: no arguments)."""
    _replicate(session)
    if not session.posargs:
        session.run("python", "-m", "pisrl.experiments.report.headline", "--write")


@nox.session(python=PYTHON)
def smoke(session: nox.Session) -> None:
    """The figures pipeline with ``--profile smoke``: small and quick, for CI; then a check that
    its verdict table has every row the README's headline table reads (but the goal rows, named
    after the paper's budgets)."""
    _replicate(session, "--profile", "smoke")
    if not session.posargs:
        csv = Path(".pisrl-cache") / "figures-smoke" / "replication.csv"
        session.run(
            "python", "-m", "pisrl.experiments.report.headline", "--missing", "--csv", str(csv),
            "--ignore", "beyond.goal.*",
        )  # fmt: skip


@nox.session(python=PYTHON)
def search(session: nox.Session) -> None:
    """The frontier search (``--profile search``): its study on Optuna, its record written to
    ``replication/search/``."""
    _replicate(session, "--profile", "search", lock="search")


@nox.session(python=PYTHON)
def docs(session: nox.Session) -> None:
    """Build ``docs/`` to HTML in ``docs/_build/html``, then check it in a browser, offline.

    Sphinx with MyST, autodoc of the package; warnings are errors (``-W``), and
    ``--keep-going`` reports all of them in one run. The figure pages show the committed images
    of ``paper_figures/`` and include its verdict table.

    ``docs/check_site.py`` then opens every page from its file:// URL in headless Chromium with
    the network off and fails on an equation left as TeX, a broken image or internal link, a
    listing cut at its edge, a cramped table or a request for a remote file; it writes
    screenshots to ``docs/_build/screenshots/``. Without Chromium (``apt-get install
    chromium``) it says so and skips the browser part; the link checks still run.
    """
    install(session, "docs")
    html = ROOT / "docs" / "_build" / "html"
    session.run(
        "sphinx-build",
        "-b",
        "html",
        "-W",
        "--keep-going",
        "-q",
        str(ROOT / "docs"),
        str(html),
        *session.posargs,
    )
    session.run("python", str(ROOT / "docs" / "check_site.py"), str(html))


@nox.session(python=PYTHON)
def lock(session: nox.Session) -> None:
    """Refresh ``requirements/*.txt`` from ``pyproject.toml``: uv resolves every extra of
    :data:`LOCKS` for every platform and Python >= 3.11 (one version per package), with the
    hashes of every file. Review the diff, run the tests, and commit the locks with the change
    that needed them; a new lock may change results only through a package's own behaviour,
    never its CPU dispatch (D30)."""
    session.install(UV)
    for name, extras in LOCKS.items():
        session.run(
            "uv", "pip", "compile", str(ROOT / "pyproject.toml"),
            *[a for e in extras for a in ("--extra", e)],
            "--universal", "--fork-strategy", "fewest", "--python-version", "3.11",
            "--generate-hashes", "--no-emit-package", "pisrl",
            "--custom-compile-command", "nox -s lock",
            "-o", str(ROOT / "requirements" / f"{name}.txt"),
            *session.posargs,
        )  # fmt: skip
