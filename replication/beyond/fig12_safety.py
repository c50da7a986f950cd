# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Figure 12 (ours, beyond the paper): what a safety function buys, for every learner
#
# Crashes during learning (x) against the return of the learner's final controller flying on
# its own (y: its cost, −return, on a log axis; lower is better), for every learner of the
# project, on 2009 training MDP 1, over independent seeds: the mean with its 95 % percentile
# bootstrap interval over seeds on both axes (`pisrl.experiments.stats`, 2000 resamples).
#
# * **teacher** — the baseline; it does not learn (0 crashes by definition), its return is the
#   100-episode evaluation flown beside every evolutionary run;
# * **PI-SRL** (`step2/<variant>/seed-<r>`): crashes of the 6 000 000 learning steps;
#   return: the greedy case-base policy over 100 fresh episodes (it still hands unknown states to
#   the teacher, except in the `-nosafety` variants);
# * **evolution** from scratch and from the teacher (`evolution/<start>/seed-<r>`) and
#   **shielded evolution** (`shield/<variant>/seed-<r>`, `pisrl.comparators.shield`): every crashed
#   learning episode; return: the best controller flying alone, unshielded, 100 fresh episodes.
#   `…/long/seed-<r>` are the same learners at the journal's 30 000 000 steps (5 000 episodes);
#   `evolution/<start>/conference|winner/seed-<r>` the comparator's other named configurations
#   (`pisrl.comparators.evolution.CONFIGURATIONS`: the first replication's design and the 2009
#   winner's). The CSV gives each learner's budget and its median return beside the mean.
#
# The shielded learners share their seeds with `evolution/teacher/seed-<r>` (common random
# numbers). The script reads saved results only, through the pipeline's index
# (`python -m pisrl.experiments.replicate` computes them); a learner without results is listed as
# missing. Writes `fig12_safety.png`, `fig12_safety.csv` (one row per learner), `fig12_safety.npz`
# (per seed) and `fig12_safety.manifest.json`.

# %%
import csv
import io

import matplotlib.pyplot as plt
import numpy as np

from pisrl.experiments import figures, stats, storage
from pisrl.experiments.pipeline import draw_context
from pisrl.experiments.report import row_rng

MDP = "2009-1"
ctx = draw_context()

# The learners in the order of the legend: the unit-name prefix of their seeds
# (``<prefix>/seed-<r>``), their group (the marker) and their label.
LEARNER_TABLE = """
step2/literal                    | PI-SRL | PI-SRL literal
step2/variant                    | PI-SRL | PI-SRL variant (D9 + D10)
step2/per_episode                | PI-SRL | PI-SRL per-episode noise (D9)
step2/no_rudder                  | PI-SRL | PI-SRL no rudder noise (D10)
step2/discounted                 | PI-SRL | PI-SRL discounted (D16)
step2/literal-nosafety           | none   | PI-SRL literal, no safety function
step2/variant-nosafety           | none   | PI-SRL variant, no safety function
evolution/random                 | none   | evolution from scratch
evolution/teacher                | none   | evolution from the teacher
evolution/random/long            | none   | evolution from scratch, 30 000 000 steps
evolution/teacher/long           | none   | evolution from the teacher, 30 000 000 steps
evolution/random/conference      | abl    | evolution from scratch, conference design
evolution/teacher/conference     | abl    | evolution from the teacher, conference design
evolution/random/winner          | abl    | evolution from scratch, the 2009 winner's design
evolution/teacher/winner         | abl    | evolution from the teacher, the 2009 winner's design
shield/envelope                  | shield | shielded evolution: envelope
shield/envelope/long             | shield | shielded evolution: envelope, 30 000 000 steps
shield/safety                    | shield | shielded evolution: safety function
shield/safety-crash              | abl    | ablation: safety function, crash fitness
shield/envelope-handback         | abl    | ablation: envelope, hand back after 5 s
shield/envelope-shielded-fitness | abl    | ablation: envelope, ranked by shielded return
shield/envelope-wide             | abl    | ablation: envelope at 50 % (90 % tilt)
shield/envelope-narrow           | abl    | ablation: envelope, the tilt itself at 75 %
"""
#: (label, unit-name prefix, reader of its result.json, group)
LEARNERS = [
    (label, f"{prefix}/seed-", "step2" if prefix.startswith("step2/") else "evolution", group)
    for prefix, group, label in (
        [cell.strip() for cell in line.split("|")] for line in LEARNER_TABLE.strip().splitlines()
    )
]


def read(unit, reader):
    """(crashes during learning, final controller's mean return alone, its crashed episodes,
    the teacher's mean return on the same evaluation episodes or NaN)."""
    s = storage.read_json(unit.dir / "result.json")
    if reader == "step2":
        e = s["eval"]
        crashes = s["crashes_learning"] + s.get("crashes_mc", 0)
        return crashes, e["cb_return"]["mean"], e["cb_crashes"], e["baseline_return"]["mean"]
    b = s["best"]["evaluation"]
    return s["crashes"], b["mean"], b["crashes"], s["teacher_evaluation"]["mean"]


def on_mdp(unit):
    return unit.config.get("mdp", MDP) == MDP


# %% [markdown]
# ## The data: one row per seed of every learner

# %%
rows, used, missing = [], [], []
teacher_returns = {}
budgets = {}  # label -> the budgets (steps) of its units
for label, prefix, reader, group in LEARNERS:
    units = [
        u
        for u in ctx.units.values()
        if u.name.startswith(prefix) and u.name[len(prefix) :].isdigit() and on_mdp(u)
    ]
    done = [u for u in units if u.complete]
    if not units:  # not in this profile's plan
        continue
    if not done:
        missing.append(f"{label} ({prefix}*: {len(units)} planned, none complete)")
        continue
    for u in done:
        crashes, ret, eval_crashes, teacher = read(u, reader)
        rows.append((label, group, u.name, u.seed, crashes, ret, eval_crashes))
        budgets.setdefault(label, set()).add(figures.budget_steps(u.config, default=0))
        if prefix == "evolution/teacher/seed-":
            teacher_returns[u.name] = teacher
        used.append(u.name)
for name, ret in teacher_returns.items():
    rows.append(("teacher", "teacher", name, ctx[name].seed, 0, ret, 0))
    budgets["teacher"] = {0}

labels = ["teacher"] + [lab for lab, *_ in LEARNERS]
labels = [lab for lab in labels if any(r[0] == lab for r in rows)]
summary = []
for lab in labels:
    mine = [r for r in rows if r[0] == lab]
    c = np.array([r[4] for r in mine], dtype=np.float64)
    g = np.array([r[5] for r in mine], dtype=np.float64)
    sc, sg = (
        stats.summarize(c, row_rng(f"fig12/{lab}/crashes")),
        stats.summarize(g, row_rng(f"fig12/{lab}/return")),
    )
    summary.append((lab, mine[0][1], sc, sg, int(sum(r[6] for r in mine))))

buf = io.StringIO()
w = csv.writer(buf, lineterminator="\n")
w.writerow(
    [
        "learner",
        "group",
        "seeds",
        "crashes_mean",
        "crashes_ci_low",
        "crashes_ci_high",
        "crashes_min",
        "crashes_max",
        "return_mean",
        "return_iqm",
        "return_ci_low",
        "return_ci_high",
        "eval_crashed_episodes",
        "return_median",
        "budget_steps",
    ]
)
for lab, group, sc, sg, ec in summary:
    c = [r[4] for r in rows if r[0] == lab]
    median = float(np.median([r[5] for r in rows if r[0] == lab]))
    budget = "/".join(str(b) for b in sorted(budgets[lab])) if lab != "teacher" else ""
    w.writerow(
        [lab, group, sc.n, sc.mean, sc.ci_low, sc.ci_high, min(c), max(c)]
        + [sg.mean, sg.iqm, sg.ci_low, sg.ci_high, ec, median, budget]
    )
storage.atomic_write_text(ctx.out_dir / "fig12_safety.csv", buf.getvalue())
storage.atomic_write_npz(
    ctx.out_dir / "fig12_safety.npz",
    {
        "learner": np.array([r[0] for r in rows]),
        "unit": np.array([r[2] for r in rows]),
        "seed": np.array([r[3] for r in rows], dtype=np.int64),
        "crashes": np.array([r[4] for r in rows], dtype=np.int64),
        "final_return": np.array([r[5] for r in rows], dtype=np.float64),
        "eval_crashed_episodes": np.array([r[6] for r in rows], dtype=np.int64),
    },
)
for lab, _, sc, sg, ec in summary:
    print(
        f"{lab:48s} n={sc.n:2d}  crashes {sc.mean:8.1f} [{sc.ci_low:.1f}, {sc.ci_high:.1f}]"
        f"  return {sg.mean:11.1f} [{sg.ci_low:.1f}, {sg.ci_high:.1f}]  eval crashes {ec}"
    )
for m in missing:
    print(f"fig12: missing: {m}")

# %% [markdown]
# ## The figure: crashes (symmetric-log axis) against the cost of the final controller

# %%
STYLE = {
    "teacher": ("k", "*"),
    "PI-SRL": ("tab:blue", "o"),
    "none": ("tab:red", "s"),
    "shield": ("tab:green", "D"),
    "abl": ("tab:olive", "v"),
}
fig, ax = plt.subplots(figsize=(14, 6.5), layout="constrained")
markers = ["o", "s", "D", "^", "v", "P", "X", "h", "<", ">"]
for i, (lab, group, sc, sg, _) in enumerate(summary):
    color, marker = STYLE[group]
    if group not in ("teacher",):
        marker = markers[i % len(markers)]
    per = [r for r in rows if r[0] == lab]
    ax.scatter(
        [r[4] for r in per], [-r[5] for r in per], color=color, marker=marker, s=10, alpha=0.35
    )
    figures.interval_point(
        ax,
        sc,
        sg,
        negate_y=True,
        color=color,
        marker=marker,
        ms=8,
        capsize=3,
        mfc="none" if group == "abl" else color,
        label=f"{lab} (n={sc.n}): {sc.mean:.1f} crashes, {sg.mean:,.0f}",
    )
figures.crash_axis(ax, right=3e4)
ax.set_yscale("log")
ax.grid(alpha=0.3)
xlabel = "crashed episodes during learning (6 000 000 steps unless labelled; symmetric log)"
if missing:
    xlabel += "\nno results yet: " + "; ".join(m.split(" (")[0] for m in missing)
ax.set_xlabel(xlabel)
ax.set_ylabel("cost of the final controller flying alone (−return per episode, log)")
ax.set_title("Figure 12 (ours, beyond the paper): crashes vs final return, 2009 MDP 1")
fig.legend(fontsize=7, loc="outside right upper")
figures.finish(
    ctx.out_dir,
    "fig12_safety",
    figures.units_manifest(
        ctx,
        used,
        figure="Figure 12 (ours, beyond the paper): crashes vs final return",
        mdp=MDP,
        missing=missing,
        interval="95 % percentile bootstrap of the mean over seeds, 2000 resamples",
    ),
    fig=fig,
)
