# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Step 2's headline numbers: literal algorithm, variants and the safety ablation
#
# For every variant of `pisrl.experiments.step2.VARIANTS` and all its complete replicates: crashed
# episodes during learning (the paper: a mean of 4 per run), the return at the start and end of
# learning (mean of the first and last 20 learning episodes), and the greedy case-base policy's
# return over 100 fresh seeded episodes against the baseline's on the same gusts (paired), with
# the mean, the IQM and a 95 % percentile-bootstrap CI over replicates
# (`pisrl.experiments.stats.summarize`, 2000 resamples; n stated). Reads saved results only; writes
# `step2_table.{csv,json,md}` and `step2_table.manifest.json`.

# %%
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from pisrl.experiments import pipeline, stats, step2, storage

RUNS = Path(".pisrl-cache") / "runs"
STEP2_INDEXES = [
    RUNS / f"{n}-{pipeline.DEFAULT_ROOT_SEED}.json"
    for n in ("step2", "step2-seeds", "step2-extra", "step2-seeds-more", "step2-seeds-more2")
]
BOOTSTRAP_SEED = 4  # the bootstrap's only randomness


def contexts() -> list[pipeline.DrawContext]:
    """The pipeline's index when it runs this script; by hand, the step-2 runner's indexes."""
    found = [p for p in STEP2_INDEXES if p.exists()]
    if os.environ.get(pipeline.ENV_RESULTS) or not found:
        return [pipeline.draw_context()]
    return [pipeline.draw_context(p) for p in found]


# %%
ctxs = contexts()
ctx = ctxs[0]
per_run: dict[str, list[dict]] = {}
used = []
units = {u.name: u for c in ctxs for u in c.of_kind("step2")}  # one entry per unit name
for unit in units.values():
    _, name, seed = unit.name.split("/")
    s = storage.read_json(unit.dir / "result.json")
    c = storage.load_npz(unit.dir / "curve.npz", ("returns", "crashed"))
    n = len(c["returns"])
    crash_at = np.flatnonzero(c["crashed"]) / max(n, 1)
    e = s["eval"]
    per_run.setdefault(name, []).append(
        {
            "run": int(seed.split("-")[1]),
            "learning_episodes": n,
            "crashes": s["crashes_learning"],
            "crash_fraction": s["crashes_learning"] / max(n, 1),
            "crash_position_median": float(np.median(crash_at)) if len(crash_at) else float("nan"),
            "return_start": s["return_start"]["mean"],
            "return_end": s["return_end"]["mean"],
            "cb_eval": e["cb_return"]["mean"],
            "cb_eval_crashes": e["cb_crashes"],
            "initial_cb_eval": e["initial_cb_return"]["mean"],
            "baseline_eval": e["baseline_return"]["mean"],
            "cb_minus_baseline": e["cb_minus_baseline"]["mean"],
            "cb_minus_initial_cb": e["cb_minus_initial_cb"]["mean"],
            "cost_ratio": e["cost_ratio_cb_over_baseline"],
            "teacher_fraction_eval": e["cb_teacher_fraction"],
            "cb_size_final": s["cb_size_final"],
            "updates": s["updates"],
            "value_clock_corr": s["mc_value_first_visit_corr"],
        }
    )
    used.append(unit.name)

QUANTITIES = (
    "learning_episodes",
    "crashes",
    "crash_fraction",
    "return_start",
    "return_end",
    "cb_eval",
    "initial_cb_eval",
    "baseline_eval",
    "cb_minus_baseline",
    "cb_minus_initial_cb",
    "cost_ratio",
    "teacher_fraction_eval",
    "cb_size_final",
    "updates",
)
rng = np.random.default_rng(BOOTSTRAP_SEED)
table = {}
for name in [
    *[v for v in step2.VARIANTS if v in per_run],
    *sorted(set(per_run) - set(step2.VARIANTS)),
]:
    runs = sorted(per_run[name], key=lambda x: x["run"])
    table[name] = {"runs": runs, "n": len(runs)}
    for subset, label in ((runs[:2], "first_two"), (runs, "all")):
        table[name][label] = {
            q: stats.summarize(np.array([r[q] for r in subset], dtype=float), rng)._asdict()
            for q in QUANTITIES
        }
out = ctx.out_dir
storage.atomic_write_json(out / "step2_table.json", table)
header = "variant,n,quantity,mean,iqm,ci_low,ci_high\n"
storage.atomic_write_text(
    out / "step2_table.csv",
    header
    + "".join(
        f"{v},{t['n']},{q},{s['mean']:.6g},{s['iqm']:.6g},{s['ci_low']:.6g},{s['ci_high']:.6g}\n"
        for v, t in table.items()
        for q, s in t["all"].items()
    ),
)


def fmt(s, digits=0):
    return f"{s['mean']:.{digits}f} [{s['ci_low']:.{digits}f}, {s['ci_high']:.{digits}f}]"


lines = [
    "| variant | n | learning episodes | crashes / run (fraction) | return start → end | "
    "greedy CB, 100 ep. | step-1 CB | baseline | CB − baseline | CB − step-1 CB | "
    "cost CB / baseline | teacher fraction |",
    "|---|---|---|---|---|---|---|---|---|---|---|---|",
]
for name, t in table.items():
    a = t["all"]
    lines.append(
        f"| {name} | {t['n']} | {a['learning_episodes']['mean']:.0f} | "
        f"{fmt(a['crashes'], 1)} ({a['crash_fraction']['mean']:.3f}) | "
        f"{a['return_start']['mean']:.0f} → {a['return_end']['mean']:.0f} | {fmt(a['cb_eval'])} | "
        f"{a['initial_cb_eval']['mean']:.0f} | {a['baseline_eval']['mean']:.0f} | "
        f"{fmt(a['cb_minus_baseline'])} | {fmt(a['cb_minus_initial_cb'])} | "
        f"{fmt(a['cost_ratio'], 3)} | {a['teacher_fraction_eval']['mean']:.3f} |"
    )
md = "\n".join(lines) + "\n\nMean [95 % percentile-bootstrap CI over replicates, 2000 resamples].\n"
storage.atomic_write_text(out / "step2_table.md", md)
print(md)
for name, t in table.items():
    print(
        name,
        "per run:",
        [
            (r["run"], r["crashes"], round(r["cb_eval"]), round(r["cost_ratio"], 3))
            for r in t["runs"]
        ],
    )
storage.atomic_write_json(
    out / "step2_table.manifest.json",
    ctx.manifest(
        config={"variants": list(table)},
        seeds=sorted({units[u].seed for u in used}),
        units=[u for u in used if u in ctx.units],
        extra={"indexes": [str(c.index_path) for c in ctxs]},
    ),
)
