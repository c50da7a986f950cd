# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # What the frontier search found matters (ours, beyond the paper)
#
# The frontier search (`python -m pisrl --profile search`, its record committed under
# `replication/search/`) ran an Optuna study over step 2's parameters and the readings of the
# listings (`pisrl.experiments.search.space`). This figure reads that record only:
#
# * left: the fANOVA importance of each parameter every trial has (Optuna's evaluator, random
#   forests): for the final greedy cost of the trials that reached the budget, and for the cost
#   every trial reported at the pruner's first rung (most trials stop there);
# * right: the study's trials in order, the cost each reported last (hollow: pruned there), and
#   the best complete cost so far.
#
# Writes `search_importances.png`, `search_importances.csv` (one row per parameter) and
# `search_importances.manifest.json`.

# %%
import csv
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from pisrl.experiments import figures, storage
from pisrl.experiments.pipeline import draw_context

ctx = draw_context()
RECORD = Path("replication") / "search"
missing = [
    p for p in ("importances.csv", "trials.csv", "search.json") if not (RECORD / p).is_file()
]
if missing:
    raise SystemExit(f"search_importances: no search record ({', '.join(missing)} in {RECORD})")
with open(RECORD / "importances.csv", newline="") as f:
    importances = list(csv.DictReader(f))
with open(RECORD / "trials.csv", newline="") as f:
    trials = list(csv.DictReader(f))
rec = storage.read_json(RECORD / "search.json")

# %% [markdown]
# ## The figure

# %%
fig, (left, right) = plt.subplots(1, 2, figsize=(15, 6.5), layout="constrained")
names = [r["parameter"] for r in importances]
y = np.arange(len(names))
for k, (target, label, color) in enumerate(
    (
        ("final", "final cost (complete trials)", "tab:blue"),
        ("first_rung", "cost at the first rung (every trial)", "tab:orange"),
    )
):
    values = [float(r.get(f"importance_{target}") or 0.0) for r in importances]
    n = next((r.get(f"trials_{target}") for r in importances if r.get(f"trials_{target}")), "0")
    left.barh(y + (k - 0.5) * 0.4, values, height=0.4, color=color, label=f"{label}, {n} trials")
left.set_yticks(y, names)
left.invert_yaxis()
left.set_xlabel("fANOVA importance (share of the explained variance)")
left.set_title("which parameters matter")
left.legend(fontsize=8, loc="lower right")
left.grid(axis="x", alpha=0.3)

last, state, best = [], [], []
running = np.inf
for t in trials:
    reports = [float(v) for k, v in t.items() if k.startswith("cost_at_") and v]
    final = float(t["cost"]) if t["cost"] else None
    last.append(final if final is not None else (reports[-1] if reports else np.nan))
    state.append(t["state"])
    if t["state"] == "complete" and final is not None and float(t["crashes"] or 0) <= 4:
        running = min(running, final)
    best.append(running)
number = np.array([int(t["number"]) for t in trials])
last = np.array(last)
done = np.array([s == "complete" for s in state])
right.scatter(number[done], last[done], s=16, color="tab:blue", label="complete: final cost")
right.scatter(
    number[~done], last[~done], s=16, facecolors="none", edgecolors="0.5",
    label="pruned: cost at its last report",
)  # fmt: skip
right.step(number, best, where="post", color="k", lw=1, label="best safe complete so far")
right.axhline(1.0, color="0.6", ls=":", lw=0.8)
right.set_yscale("log")
right.set_xlabel("trial")
right.set_ylabel("greedy cost / the teacher's (log)")
counts = rec["study"]["counts"]
right.set_title(
    f"the study: {counts.get('complete', 0)} complete, {counts.get('pruned', 0)} pruned trials"
)
right.legend(fontsize=8)
right.grid(alpha=0.3)
fig.suptitle("The frontier search on Optuna (ours, beyond the paper)")

rows = [
    {k: (float(v) if k.startswith("importance") and v else v) for k, v in r.items()}
    for r in importances
]
storage.atomic_write_text(ctx.out_dir / "search_importances.csv", figures.rows_csv(rows))
figures.finish(
    ctx.out_dir,
    "search_importances",
    ctx.manifest(
        config={"record": RECORD.as_posix(), "design": rec["design"]},
        seeds=rec["seeds"],
        units=[],
        extra={"study": rec["study"], "figure": "What the frontier search found matters"},
    ),
    fig=fig,
)
