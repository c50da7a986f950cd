"""What the draw scripts of ``replication/`` share: their output names, files and inputs.

Every figure (or table) ``<name>`` of the replication writes into the output folder
(``$PISRL_OUT``, :func:`pisrl.experiments.pipeline.draw_context`):

* ``<name>.png`` — the figure (a table has none);
* ``<name>.csv`` and/or ``<name>.npz`` — the data drawn (a table may add ``<name>.md``);
* ``<name>.manifest.json`` — last, naming the units, configurations and seeds it was drawn from
  and the files above (:func:`finish`).

The step-1 figures (Figs. 7–9) read the step-1 units through :func:`step1_results`, which by
hand, with no plan index at all, first computes replicate 0 itself.

Imports: the pipeline (the draw context), :mod:`pisrl.experiments.storage`, the simulator's
episode length; matplotlib only inside the functions that draw.
"""

from __future__ import annotations

import csv
import io
import os
import sys
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pisrl.experiments import pipeline, storage
from pisrl.sim.helicopter import EPISODE_STEPS

MANIFEST = ".manifest.json"
#: the data files a figure may write beside its PNG, in the order its manifest lists them
DATA_SUFFIXES = (".png", ".csv", ".npz", ".md", ".json")


# ---------------------------------------------------------------------------------------------
# Writing
# ---------------------------------------------------------------------------------------------
def csv_text(columns: Mapping[str, np.ndarray]) -> str:
    """A CSV with a header row from equal-length columns (floats with 10 significant digits)."""
    names = list(columns)
    n = len(next(iter(columns.values())))
    buf = io.StringIO()
    buf.write(",".join(names) + "\n")
    for i in range(n):
        cells = []
        for k in names:
            v = columns[k][i]
            if isinstance(v, float | np.floating):
                cells.append(f"{float(v):.10g}")
            elif isinstance(v, bool | np.bool_):
                cells.append(str(int(v)))
            else:
                cells.append(str(v))
        buf.write(",".join(cells) + "\n")
    return buf.getvalue()


def budget_steps(config: Mapping, default: int = 6_000_000) -> int:
    """A learning run's budget in simulator steps: its learning episodes (D23) as that many full
    episodes, else its step budget (``default`` when the configuration names none)."""
    episodes = config.get("budget_episodes")
    if episodes:
        return int(episodes) * EPISODE_STEPS
    return int(config.get("budget_steps", default))


def rows_csv(rows: Iterable[Mapping]) -> str:
    """A CSV of dict rows (the union of their keys, in first-seen order; floats as ``repr``)."""
    rows = list(rows)
    keys = list(dict.fromkeys(k for r in rows for k in r))
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=keys, lineterminator="\n")
    writer.writeheader()
    for r in rows:
        writer.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})
    return buf.getvalue()


def crash_axis(ax, right: float = 2e4) -> None:
    """A crash-count x axis: symmetric-log from 0 (linear below 1) to ``right``, ticked at 0 and
    the powers of ten, with no negative side (a count is never below 0)."""
    ax.set_xscale("symlog", linthresh=1.0)
    ax.set_xlim(-0.4, right)
    ticks = [0] + [10**k for k in range(int(np.log10(right)) + 1)]
    ax.set_xticks(ticks)
    ax.set_xticklabels(["0", "1", "10"] + [f"10{superscript(k)}" for k in range(2, len(ticks) - 1)])


def interval_point(ax, x, y, *, negate_y: bool = False, **style):
    """Mark the means of two summaries (:class:`pisrl.experiments.stats.Summary`: crashes ``x``
    and a return or a cost ``y``) with their 95 % intervals as error bars; ``negate_y`` draws
    −y (a return as a cost). ``style`` goes to ``ax.errorbar`` (marker, colour, label …)."""
    y_lo, y_hi = y.mean - y.ci_low, y.ci_high - y.mean
    return ax.errorbar(
        x.mean,
        -y.mean if negate_y else y.mean,
        xerr=[[x.mean - x.ci_low], [x.ci_high - x.mean]],
        yerr=[[y_hi], [y_lo]] if negate_y else [[y_lo], [y_hi]],
        **style,
    )


_SUPERSCRIPT = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")


def superscript(k: int) -> str:
    """An integer exponent in superscript digits: -5 → "⁻⁵"."""
    return str(int(k)).translate(_SUPERSCRIPT)


def save_png(fig, path: Path, *, dpi: int = 120) -> Path:
    """Write a matplotlib figure atomically, without the software/date metadata; close it."""
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, metadata={"Software": None})
    plt.close(fig)
    return storage.atomic_write_bytes(path, buf.getvalue())


def finish(out_dir: Path, name: str, manifest: dict, *, fig=None, dpi: int = 120) -> Path:
    """Write ``<name>.png`` (when ``fig`` is given), then ``<name>.manifest.json``: ``manifest``
    with ``files``, the figure's outputs found in ``out_dir``. Returns the manifest's path."""
    out_dir = Path(out_dir)
    if fig is not None:
        save_png(fig, out_dir / f"{name}.png", dpi=dpi)
    files = [f"{name}{s}" for s in DATA_SUFFIXES if (out_dir / f"{name}{s}").is_file()]
    path = storage.atomic_write_json(out_dir / f"{name}{MANIFEST}", {**manifest, "files": files})
    print(f"{name}: wrote {', '.join(files + [path.name])} → {out_dir}", flush=True)
    return path


def units_manifest(ctx: pipeline.DrawContext, units: Iterable[str], **extra) -> dict:
    """The manifest of a figure drawn from ``units`` of ``ctx``: each one's config and seed."""
    units = list(units)
    return ctx.manifest(
        config={n: ctx[n].config for n in units},
        seeds={n: ctx[n].seed for n in units},
        units=units,
        extra=extra,
    )


# ---------------------------------------------------------------------------------------------
# The step-1 results (Figs. 7, 8, 9)
# ---------------------------------------------------------------------------------------------
FIRST_STEP1 = "step1/seed-0"
BASELINE = "baseline/2009-1"
#: Seed of the bootstrap intervals drawn in the step-1 figures.
BOOTSTRAP_SEED = 7


@dataclass
class Step1Results:
    """The step-1 runs a figure is drawn from (``runs[0]`` is replicate 0)."""

    runs: list[tuple[str, Path, int]]
    """(unit name, result folder, seed) of every complete step-1 replicate, in plan order"""
    out_dir: Path
    config: dict
    context: pipeline.DrawContext | None
    profile: str = "paper"
    baseline: Path | None = None
    """the result folder of the pipeline's ``baseline/2009-1`` unit, if there is one"""
    timing: dict = field(default_factory=dict)

    @property
    def folder(self) -> Path:
        return self.runs[0][1]

    def manifest(self, *, extra: dict) -> dict:
        seeds = {name: seed for name, _, seed in self.runs}
        seeds["bootstrap"] = BOOTSTRAP_SEED
        units = [name for name, _, _ in self.runs] + ([BASELINE] if self.baseline else [])
        if self.context is not None:
            return self.context.manifest(config=self.config, seeds=seeds, units=units, extra=extra)
        return pipeline.output_manifest(
            os.environ.get(pipeline.ENV_OUT) or "paper_figures",
            config=self.config,
            seeds=seeds,
            wall_time_s=float(self.timing.get("wall_time_s", 0.0)),
            command=" ".join([Path(sys.executable).name, *sys.argv]),
            extra={**extra, "profile": self.profile, "source": "standalone"},
        )

    def finish(self, name: str, fig, **extra) -> Path:
        """:func:`finish` of figure ``name`` drawn from these runs (``extra`` in its manifest)."""
        return finish(self.out_dir, name, self.manifest(extra=extra), fig=fig)


def _standalone(profile: str) -> Step1Results:
    """Replicate 0 of step 1, computed here when no plan index exists (by hand only): the same
    configuration and seed as the pipeline's unit, into ``.pisrl-cache/step1-standalone/``."""
    from pisrl.experiments import profiles, step1

    config = step1.Step1Config(**profiles.PROFILES[profile].step1)
    seed = pipeline.unit_seed(pipeline.DEFAULT_ROOT_SEED, FIRST_STEP1)
    folder = Path(".pisrl-cache") / "step1-standalone" / f"{profile}-{seed}"
    timing_path = folder / "timing.json"
    if not (folder / "result.json").exists():
        print(
            f"no plan index: computing {FIRST_STEP1} here into {folder} (θ = {config.theta}, "
            f"{config.max_episodes} imitation episodes, {config.eval_episodes} evaluation "
            "episodes per policy) …",
            flush=True,
        )
        t0 = time.perf_counter()
        step1.run(config, seed, folder)
        storage.atomic_write_json(timing_path, {"wall_time_s": time.perf_counter() - t0})
    out_dir = Path(os.environ.get(pipeline.ENV_OUT, "paper_figures"))
    out_dir.mkdir(parents=True, exist_ok=True)
    timing = storage.read_json(timing_path) if timing_path.exists() else {}
    return Step1Results(
        [(FIRST_STEP1, folder, seed)],
        out_dir,
        config.to_dict(),
        None,
        profile=profile,
        timing=timing,
    )


def step1_results() -> Step1Results:
    """The step-1 results to draw from: the step-1 units of the plan's index (``$PISRL_RESULTS``,
    else the paper profile's index in ``./.pisrl-cache``); with no index at all, replicate 0
    computed here (:func:`_standalone`)."""
    profile = os.environ.get(pipeline.ENV_PROFILE, "paper")
    index = os.environ.get(pipeline.ENV_RESULTS)
    default_index = Path(".pisrl-cache") / "runs" / f"{profile}-{pipeline.DEFAULT_ROOT_SEED}.json"
    if not index and not default_index.exists():
        return _standalone(profile)
    ctx = pipeline.draw_context(index or default_index)
    units = ctx.of_kind("step1")
    if not units:
        ctx.require(FIRST_STEP1)  # raises: the results of step1/seed-0 are missing
    units.sort(key=lambda u: (u.name != FIRST_STEP1, u.name))
    baseline = ctx.units.get(BASELINE)
    return Step1Results(
        runs=[(u.name, u.dir, u.seed) for u in units],
        out_dir=ctx.out_dir,
        config=dict(units[0].config),
        context=ctx,
        profile=profile,
        baseline=baseline.dir if baseline is not None and baseline.complete else None,
    )
