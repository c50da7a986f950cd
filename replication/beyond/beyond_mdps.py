# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Beyond the paper: the baseline controller on the 20 training MDPs
#
# The paper evaluates everything on one MDP, 2009 training MDP 1, where the competition's
# baseline (the teacher of PI-SRL) scores a mean of −78 035.93 per episode over 100 episodes
# (Fig. 7). This figure shows the same evaluation on every training MDP of the 2008 and 2009
# competitions: the mean total reward per episode with its 95 % bootstrap interval over the
# episodes, and the crashed episodes. It says how representative MDP 1 is, and whether the
# teacher "never crashes" (the paper's premise for the safety function) beyond it.
#
# It reads the saved `baseline/<mdp>` units of the pipeline (`python -m pisrl.experiments.replicate`
# computes them; this script only draws) and writes `beyond_mdps.png`, its data
# (`beyond_mdps.csv`, `beyond_mdps.npz`) and `beyond_mdps.manifest.json`.

# %%
import csv
import io

import matplotlib.pyplot as plt
import numpy as np

from pisrl.experiments import figures, stats, storage
from pisrl.experiments.pipeline import draw_context
from pisrl.experiments.report import PAPER_BASELINE, row_rng

ctx = draw_context()
units = ctx.of_kind("baseline")
if not units:
    raise SystemExit(
        "beyond_mdps: no baseline results; run `python -m pisrl.experiments.replicate` first"
    )

# %% [markdown]
# ## The data: per MDP, the returns of every episode

# %%
names = [u.name.split("/", 1)[1] for u in units]
evaluations = [storage.load_npz(u.dir / "evaluation.npz", ("returns", "crashed")) for u in units]
returns = np.stack([e["returns"] for e in evaluations])
crashed = np.stack([e["crashed"] for e in evaluations])
summaries = [
    stats.summarize(r, row_rng(f"beyond_mdps/{n}")) for n, r in zip(names, returns, strict=True)
]

buf = io.StringIO()
w = csv.writer(buf, lineterminator="\n")
w.writerow(
    ["mdp", "episodes", "mean_return", "iqm_return", "ci_low", "ci_high", "crashed_episodes"]
)
for n, s, c in zip(names, summaries, crashed, strict=True):
    w.writerow([n, s.n, repr(s.mean), repr(s.iqm), repr(s.ci_low), repr(s.ci_high), int(c.sum())])
storage.atomic_write_text(ctx.out_dir / "beyond_mdps.csv", buf.getvalue())
storage.atomic_write_npz(
    ctx.out_dir / "beyond_mdps.npz",
    {"mdp": np.array(names), "returns": returns, "crashed": crashed},
)

# %% [markdown]
# ## The figure: 2009-1 (orange) is the paper's MDP; the dashed line is the paper's baseline

# %%
fig, ax = plt.subplots(figsize=(9, 4.2), layout="constrained")
x = np.arange(len(names))
means = np.array([s.mean for s in summaries])
err = np.array([[s.mean - s.ci_low for s in summaries], [s.ci_high - s.mean for s in summaries]])
colors = ["tab:orange" if n == "2009-1" else "tab:blue" for n in names]
ax.bar(x, means, color=colors, yerr=err, capsize=2)
ax.axhline(PAPER_BASELINE, color="k", ls="--", lw=1, label="the paper's baseline on 2009-1")
for i, c in enumerate(crashed.sum(axis=1)):
    if c:
        ax.annotate(f"{c} crashed", (i, means[i]), ha="center", va="top", fontsize=7, color="red")
ax.set_xticks(x, names, rotation=60, fontsize=8)
ax.set_ylabel("total reward per episode")
ax.set_title(
    f"The baseline on the training MDPs ({returns.shape[1]} episodes each; "
    "2009-1, orange, is the paper's)"
)
ax.legend(loc="lower left", fontsize=8)
figures.finish(
    ctx.out_dir,
    "beyond_mdps",
    figures.units_manifest(
        ctx,
        [u.name for u in units],
        figure="beyond the paper: the baseline on the training MDPs",
    ),
    fig=fig,
)
