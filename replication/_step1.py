"""Shared by the step-1 figure scripts (Figs. 7, 8, 9): where their results come from and where
their outputs go.

The results are the step-1 units of the replication plan (``python -m
pisrl.experiments.replicate``): unit ``step1/seed-<r>`` is one :func:`pisrl.experiments.step1.run`
(Fig. 3 imitation with the step-1 defaults, then evaluation episodes of the teacher, the case base
and the pure case base on the same gusts). The figures draw replicate 0 (the paper shows one case
base) and summarise all replicates.

Under the pipeline (``$PISRL_RESULTS`` set) the scripts only read. Run by hand with no plan
index at all, they first compute replicate 0 themselves — exactly as the pipeline would (same
configuration, same seed ``unit_seed(2012, "step1/seed-0")``), into
``.pisrl-cache/step1-standalone/`` — and then read it the same way.
"""

from __future__ import annotations

import io
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pisrl.experiments import pipeline, replicate, step1, storage

PROFILE = os.environ.get(pipeline.ENV_PROFILE, "paper")
ROOT_SEED = pipeline.DEFAULT_ROOT_SEED
FIRST = "step1/seed-0"
BASELINE = "baseline/2009-1"
#: The paper's Fig. 7 numbers (100 episodes each).
PAPER_BASELINE = -78035.93
PAPER_CASE_BASE = -85130.11
#: Seed of the bootstrap intervals drawn in the figures.
BOOTSTRAP_SEED = 7


@dataclass
class Step1Results:
    """The step-1 runs a figure is drawn from (``runs[0]`` is replicate 0)."""

    runs: list[tuple[str, Path, int]]
    """(unit name, result folder, seed) of every complete step-1 replicate, in plan order"""
    out_dir: Path
    config: dict
    context: pipeline.DrawContext | None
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
        return storage.manifest(
            config=self.config,
            seeds=seeds,
            wall_time_s=float(self.timing.get("wall_time_s", 0.0)),
            command=" ".join([Path(sys.executable).name, *sys.argv]),
            extra={
                **extra,
                "profile": PROFILE,
                "source": "standalone",
                "result_dir": str(self.folder),
            },
        )


def _standalone() -> Step1Results:
    """Replicate 0 of step 1, computed here when no plan index exists (by hand only)."""
    config = step1.Step1Config(**replicate.PROFILES[PROFILE].step1)
    seed = pipeline.unit_seed(ROOT_SEED, FIRST)
    folder = Path(".pisrl-cache") / "step1-standalone" / f"{PROFILE}-{seed}"
    timing_path = folder / "timing.json"
    if not (folder / "result.json").exists():
        print(
            f"no plan index: computing {FIRST} here into {folder} (θ = {config.theta}, "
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
    return Step1Results([(FIRST, folder, seed)], out_dir, config.to_dict(), None, timing=timing)


def locate() -> Step1Results:
    """The step-1 results to draw from (see the module docstring)."""
    index = os.environ.get(pipeline.ENV_RESULTS)
    default_index = Path(".pisrl-cache") / "runs" / f"{PROFILE}-{ROOT_SEED}.json"
    if not index and not default_index.exists():
        return _standalone()
    ctx = pipeline.draw_context(index or default_index)
    units = ctx.of_kind("step1")
    if not units:
        ctx.require(FIRST)  # raises: the results of step1/seed-0 are missing
    units.sort(key=lambda u: (u.name != FIRST, u.name))
    baseline = ctx.units.get(BASELINE)
    return Step1Results(
        runs=[(u.name, u.dir, u.seed) for u in units],
        out_dir=ctx.out_dir,
        config=dict(units[0].config),
        context=ctx,
        baseline=baseline.dir if baseline is not None and baseline.complete else None,
    )


def csv_text(columns: dict[str, np.ndarray]) -> str:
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


def save_png(fig, path: Path) -> None:
    """Write a matplotlib figure atomically, without the software/date metadata."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120, metadata={"Software": None})
    storage.atomic_write_bytes(path, buf.getvalue())
