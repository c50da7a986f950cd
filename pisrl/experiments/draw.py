"""Drawing: which units each figure reads, its draw scripts, and how they run and publish.

:data:`FIGURES` lists every figure, table and parameter procedure of the replication: the units
it reads (``needs``) and the script under ``replication/`` that draws it (``paper/`` the paper's
Figs. 7–11, ``procedures/`` the measured choices of the parameters, ``beyond/`` beyond the paper,
``journal/`` the journal's study). :func:`draw_figures` runs every script of the selected figures
as plain Python in a subprocess with ``PISRL_RESULTS`` (the plan's index) and ``PISRL_OUT`` in its
environment, each into a staging folder whose files are moved into the output folder only when it
succeeds; then it writes the verdict table (:mod:`pisrl.experiments.report`). A failed script's
older files are named as stale, on stderr and in ``REPLICATION.md``. What the scripts share
(output names, files, the manifest) is :mod:`pisrl.experiments.figures`.

Imports: :mod:`pisrl.experiments.cache`, :mod:`pisrl.experiments.results`,
:mod:`pisrl.experiments.storage`, :mod:`pisrl.experiments.progress` and, to write the table,
:mod:`pisrl.experiments.report`; the standard library.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import shutil
import subprocess
import sys
import tempfile
import time
import traceback
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from pisrl.experiments import results, storage
from pisrl.experiments.cache import Plan
from pisrl.experiments.progress import format_duration
from pisrl.experiments.units import PipelineError

#: The command that runs the replication, as a manifest and the table name it.
COMMAND = "python -m pisrl.experiments.replicate"


# ---------------------------------------------------------------------------------------------
# Figures: which units each needs and which scripts draw it
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Figure:
    """A figure of the paper (or beyond it): the units it needs and its draw scripts."""

    id: str
    title: str
    needs: Callable[[str], bool]
    """which unit names the figure reads"""
    scripts: tuple[str, ...]
    """its draw scripts, paths under replication/"""


def _kind(*prefixes: str) -> Callable[[str], bool]:
    return lambda name: any(name.startswith(p) for p in prefixes)


def _none(name: str) -> bool:
    return False


#: Every figure, table and parameter procedure, and the script under replication/ that draws it:
#: ``paper/`` the paper's Figs. 7–11, ``procedures/`` how the parameters were chosen (they
#: measure, from no unit), ``beyond/`` beyond the paper. Each writes ``<name>.png`` (not a
#: table), ``<name>.csv``/``.npz`` and ``<name>.manifest.json`` (:mod:`pisrl.experiments.figures`).
FIGURES = {
    "7": Figure(
        "7",
        "total reward per episode: the baseline vs the case base of step 1",
        _kind("baseline/2009-1", "step1/"),
        ("paper/fig07_imitation.py",),
    ),
    "8": Figure(
        "8",
        "immediate reward over the case base's states",
        _kind("step1/"),
        ("paper/fig08_reward.py",),
    ),
    "9": Figure(
        "9",
        "action histograms of the step-1 case base",
        _kind("step1/"),
        ("paper/fig09_actions.py",),
    ),
    "10": Figure(
        "10",
        "learning curves of PI-SRL and the evolutionary method, crashes marked",
        _kind("step2/", "evolution/", "step1/"),
        ("paper/fig10_learning.py",),
    ),
    "11": Figure(
        "11",
        "action histograms after step 2",
        _kind("step1/", "step2/"),
        ("paper/fig11_actions.py",),
    ),
    "theta": Figure(
        "theta",
        "the procedure that chose step 1's θ (a sweep over candidate thresholds)",
        _none,
        ("procedures/step1_theta.py",),
    ),
    "parameters": Figure(
        "parameters",
        "the procedure that chose step 2's σ, Θ, γ, α, μ and φ",
        _none,
        ("procedures/step2_parameters.py",),
    ),
    "mdps": Figure(
        "mdps",
        "beyond the paper: the baseline on the 20 training MDPs",
        _kind("baseline/"),
        ("beyond/beyond_mdps.py",),
    ),
    "12": Figure(
        "12",
        "beyond the paper: crashes during learning vs final return, for every learner",
        _kind("shield/", "evolution/", "step2/", "step1/", "baseline/2009-1"),
        ("beyond/fig12_safety.py",),
    ),
    "frontier": Figure(
        "frontier",
        "beyond the paper: the safe frontier of PI-SRL (crashes vs greedy cost, the search's "
        "configurations and their re-runs), with the other learners",
        _kind("pisrl_best/", "step2/", "evolution/", "shield/"),
        ("beyond/frontier.py",),
    ),
    "search": Figure(
        "search",
        "beyond the paper: what the frontier search found matters (the parameters' fANOVA "
        "importances, the study's trials), from its committed record",
        _none,
        ("beyond/search_importances.py",),
    ),
    "generalization": Figure(
        "generalization",
        "beyond the paper: the generalized task (every final artefact flown on 50 sampled 2009 "
        "MDPs; PI-SRL, the comparator and the shield learning on sampled MDPs)",
        _kind("generalized/", "pisrl_best/", "step2/", "evolution/", "shield/"),
        ("beyond/generalization.py",),
    ),
    "21": Figure(
        "21",
        "the journal's Fig. 21: learning curves at five risk levels and of the comparator",
        _kind("jair/"),
        ("journal/fig21_risk_curves.py",),
    ),
    "22": Figure(
        "22",
        "the journal's Fig. 22: crashes against cumulative reward (PI-SRL, the comparator, the "
        "risk-sensitive learner), and the table jair_risk.csv",
        _kind("jair/", "risk_sensitive/"),
        ("journal/fig22_risk_pareto.py",),
    ),
    "all_mdps": Figure(
        "all_mdps",
        "beyond the paper: Figure 12's comparison of the evolution learners on every 2009 MDP",
        _kind("shield/", "evolution/"),
        ("beyond/all_mdps.py",),
    ),
    # The journal's remaining helicopter study (_journal_rest_units, beside the journal's units);
    # in a profile without them each script writes only a manifest that says so.
    "23": Figure(
        "23",
        "journal: the known space of one high-risk run (states over the crash limits)",
        _kind("known_space/"),
        ("journal/fig23_known_space.py",),
    ),
    "24": Figure(
        "24",
        "journal: PI-SRL from a very poor, a poor and a near-optimal initial case base",
        _kind("fig24/"),
        ("journal/fig24_initial_policies.py",),
    ),
    "risk_sensitive": Figure(
        "risk_sensitive",
        "journal: the risk-sensitive comparator (Geibel & Wysotzki) for each ξ",
        _kind("risk_sensitive/"),
        ("journal/risk_sensitive.py",),
    ),
}


def parse_figures(text: str | None) -> list[str]:
    """``"7,10"`` → ``["7", "10"]``; ``None`` → every figure. Unknown ids raise PipelineError."""
    if text is None or text.strip().lower() == "all":
        return list(FIGURES)
    if not text.replace(",", "").strip():
        raise PipelineError(
            f"--figures is empty; give comma-separated figures of {', '.join(FIGURES)}, or 'all'"
        )
    ids = [t.strip().lower().removeprefix("fig").lstrip("0") or "0" for t in text.split(",")]
    ids = [i for i in ids if i]
    bad = [i for i in ids if i not in FIGURES]
    if bad or not ids:
        raise PipelineError(
            f"unknown figure {', '.join(bad) or repr(text)}; known: {', '.join(FIGURES)}"
        )
    return list(dict.fromkeys(ids))


def needed_units(names: Sequence[str], figure_ids: Sequence[str]) -> list[str]:
    """The unit names of ``names`` that the figures ``figure_ids`` read, in their order."""
    return [n for n in names if any(FIGURES[f].needs(n) for f in figure_ids)]


def draw_scripts(root: Path, figure_ids: Sequence[str]) -> dict[str, list[Path]]:
    """The draw scripts of each figure that exist under ``root/replication``."""
    out = {}
    for fid in figure_ids:
        found = []
        for pattern in FIGURES[fid].scripts:
            found.extend(sorted((root / "replication").glob(pattern)))
        out[fid] = found
    return out


# ---------------------------------------------------------------------------------------------
# Running the draw scripts
# ---------------------------------------------------------------------------------------------
def run_script(
    script: Path,
    index: Path,
    out: Path,
    profile: str,
    log_dir: Path,
    root: Path,
    publish: Path | None = None,
) -> str | None:
    """Run one draw script from ``root`` (the repository) writing into ``out`` (a staging folder
    whose files go to ``publish``); ``None`` on success, else a one-line reason (full log in
    log_dir)."""
    env = dict(os.environ)
    env.update(
        {
            results.ENV_RESULTS: str(index),
            results.ENV_OUT: str(out),
            results.ENV_PUBLISH: str(publish or out),
            results.ENV_PROFILE: profile,
            "PISRL_COMMAND": " ".join([COMMAND, *sys.argv[1:]]),
            "MPLBACKEND": "Agg",
            "PYTHONHASHSEED": "0",
        }
    )
    try:  # relative to the repository: no machine's path in what the script records
        script_arg = script.resolve().relative_to(Path(root).resolve()).as_posix()
    except ValueError:
        script_arg = str(script)
    proc = subprocess.run(
        [sys.executable, script_arg],
        cwd=root,
        env=env,
        capture_output=True,
        text=True,
        stdin=subprocess.DEVNULL,
    )
    log = log_dir / f"{script.stem}.log"
    with contextlib.suppress(OSError):
        storage.atomic_write_text(log, proc.stdout + "\n--- stderr ---\n" + proc.stderr)
    if proc.returncode == 0:
        return None
    lines = [ln for ln in proc.stderr.strip().splitlines() if ln.strip()]
    last = lines[-1] if lines else f"exit status {proc.returncode}"
    return f"{last} (log: {log})"


#: The files of the verdict table that :func:`pisrl.experiments.report.write_report` writes.
REPORT_FILES = ("REPLICATION.md", "replication.csv", "replication-samples.npz")

#: In the output folder: which files each draw script wrote the last time it succeeded.
DRAW_RECORD = ".draw-record.json"


def _fresh_staging(out: Path, what: str) -> Path:
    staging = out / f".staging-{what}"
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    return staging


def _publish(staging: Path, out: Path) -> list[str]:
    """Move every file of ``staging`` into ``out`` (each by an atomic rename); their names."""
    moved = []
    for f in sorted(staging.rglob("*")):
        if f.is_file():
            rel = f.relative_to(staging)
            (out / rel).parent.mkdir(parents=True, exist_ok=True)
            os.replace(f, out / rel)
            moved.append(rel.as_posix())
    return moved


def _draw_staged(script: Path, index: Path, opts, log_dir: Path) -> tuple[str | None, list[str]]:
    """Run a draw script into a staging folder of ``opts.out``; publish its files on success.

    A failed script publishes nothing, so a figure in the output folder is always the whole
    output of one successful draw. Returns (error or None, the files published).
    """
    staging = _fresh_staging(opts.out, script.stem)
    try:
        err = run_script(
            script, index, staging, opts.profile.name, log_dir, opts.root, publish=opts.out
        )
        return err, ([] if err is not None else _publish(staging, opts.out))
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def _read_draw_record(out: Path) -> dict[str, list[str]]:
    try:
        scripts = storage.read_json(out / DRAW_RECORD).get("scripts", {})
    except (OSError, ValueError, AttributeError):
        return {}
    if not isinstance(scripts, dict):
        return {}
    return {
        str(k): [f for f in v if isinstance(f, str)]
        for k, v in scripts.items()
        if isinstance(v, list)
    }


def index_for_drawing(plan: Plan, opts, extra: dict) -> Path:
    """The plan's index for the draw scripts, without writing to the cache when it is current.

    ``--only-draw`` must work on a read-only cache: the index is rewritten only when its content
    changes, and when the cache cannot be written a copy with absolute folders is put in a
    temporary folder instead.
    """
    path = plan.index_path(opts.profile.name, opts.root_seed)
    index = plan.index(profile=opts.profile.name, root_seed=opts.root_seed, extra=extra)
    text = storage.dumps_json(index)
    with contextlib.suppress(OSError):
        if path.read_text(encoding="utf-8") == text:
            return path
    try:
        return storage.atomic_write_text(path, text)
    except OSError:
        pass
    for u in index["units"].values():
        u["dir"] = str(plan.cache / u["dir"])
    folder = Path(tempfile.mkdtemp(prefix="pisrl-index-"))
    atexit.register(shutil.rmtree, folder, True)
    return storage.atomic_write_json(folder / "runs" / path.name, index)


def draw_figures(opts, scripts: dict[str, list[Path]], index: Path, run: dict) -> list[str]:
    """Draw: every script of the selected figures (``scripts``, :func:`draw_scripts`) from the
    plan's ``index``, at most ``opts.jobs`` at once, each published on success; then the verdict
    table with ``run`` (the profile, the command, the last compute) and the failed scripts.
    Prints what it did; returns the failures, one line each (none: everything was drawn)."""
    log_dir = opts.cache / "logs" / opts.profile.name
    jobs = []
    for fid in opts.figures:
        if not scripts[fid]:
            _say(f"draw: figure {fid}: no draw script yet ({', '.join(FIGURES[fid].scripts)})")
        jobs.extend(scripts[fid])
    t_draw = time.perf_counter()
    record = _read_draw_record(opts.out)
    with ThreadPoolExecutor(max_workers=max(1, min(len(jobs), opts.jobs))) as pool:
        outcomes = list(pool.map(lambda s: (s, *_draw_staged(s, index, opts, log_dir)), jobs))
    failures, stale = [], {}
    for script, err, produced in outcomes:
        rel = script.relative_to(opts.root).as_posix()
        if err is None:
            record[script.stem] = produced
            continue
        old = sorted(
            set(record.get(script.stem, [])) | {p.name for p in opts.out.glob(f"{script.stem}.*")}
        )
        stale[rel] = [f for f in old if (opts.out / f).is_file()]
        if stale[rel]:
            err += f"; these files in {opts.out} are from an earlier draw: {', '.join(stale[rel])}"
        failures.append(f"replicate: {rel} failed: {err}")
    with contextlib.suppress(OSError):
        storage.atomic_write_json(opts.out / DRAW_RECORD, {"scripts": record})
    table = _write_table(opts, index, {**run, "failed_scripts": stale}, log_dir)
    drawn = len(jobs) - len(failures)
    _say(
        f"draw: {drawn} of {len(jobs)} script(s) and the table in "
        f"{format_duration(time.perf_counter() - t_draw)} → {opts.out}"
    )
    return failures + table


def _write_table(opts, index: Path, run: dict, log_dir: Path) -> list[str]:
    """The verdict table (:func:`pisrl.experiments.report.write_report`) into a staging folder,
    published on success; on a failure the earlier draw's table is removed (it must not pass
    for this draw's) and the failure is returned, the traceback in the log."""
    from pisrl.experiments import report

    staging = _fresh_staging(opts.out, "report")
    try:
        report.write_report(index, staging, run)
        _publish(staging, opts.out)
    except Exception as err:  # noqa: BLE001 - reported as one line, the traceback in the log
        log = log_dir / "report.log"
        with contextlib.suppress(OSError):
            storage.atomic_write_text(log, traceback.format_exc())
        removed = []
        for name in REPORT_FILES:
            with contextlib.suppress(OSError):
                (opts.out / name).unlink()
                removed.append(name)
        note = f"; removed the earlier draw's {', '.join(removed)}" if removed else ""
        return [
            f"replicate: the verdict table failed: {type(err).__name__}: {err} (log: {log}){note}"
        ]
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return []


def _say(text: str) -> None:
    print(text, flush=True)
