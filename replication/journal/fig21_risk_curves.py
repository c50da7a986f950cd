# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Figure 21 (the journal's): learning curves at the five risk levels and of the comparator
#
# The journal version runs PI-SRL as listed (per-step Gaussian noise) at five risk levels
# σ ∈ {0, 9·10⁻⁵, 9·10⁻⁴, 9·10⁻³, 9·10⁻²} with θ = 0.3, η = 49 735 (LFU removal), Θ = 5 % of the
# best return, for 5 000 episodes from a step-1 case base built at θ = 0.3, and the evolutionary
# comparator for 30 000 000 steps; 10 runs each. Its Fig. 21 draws the return of each episode with
# the crashed episodes marked.
#
# One panel per configuration: every run's return per episode (thin), their mean over the runs
# (thick, a 50-episode moving average), every crashed episode marked (▲). The returns are on a
# symmetric-log axis: a crash costs up to 10⁷, an uncrashed episode 10³–10⁵. Reads the `jair/` units
# (`python -m pisrl --figures 21`); writes `fig21_risk_curves.png`, `.npz` (every run's curve),
# `.csv` (one row per run) and the manifest.

# %%
import matplotlib.pyplot as plt
import numpy as np

from pisrl import portable
from pisrl.experiments import figures, journal, storage
from pisrl.experiments.pipeline import draw_context

NAME = "fig21_risk_curves"
WINDOW = 50  # episodes of the moving average over the runs' mean
ctx = draw_context()
runs = journal.load_runs(ctx)
if not runs:
    raise SystemExit(f"{NAME}: no results of the journal's experiment; run `python -m pisrl "
                     "--figures 21` first")  # fmt: skip

# %%
fig, axes = plt.subplots(3, 2, figsize=(12, 12), constrained_layout=True, sharey=True)
for ax, ((method, sigma), rs) in zip(axes.ravel(), runs.items(), strict=False):
    colour = "tab:purple" if method == "evolution" else "tab:green"
    n = min(r["episodes"] for r in rs)
    for r in rs:
        x = np.arange(1, r["episodes"] + 1)
        ax.plot(x, r["returns"], color=colour, lw=0.4, alpha=0.35)
        ax.plot(x[r["crashed"]], r["returns"][r["crashed"]], "^", color="tab:blue", ms=3)
    mean = np.mean([r["returns"][:n] for r in rs], axis=0)
    w = min(WINDOW, n)
    trend = portable.moving_mean(np.ascontiguousarray(mean, dtype=np.float64), w)
    ax.plot(np.arange(w, n + 1), trend, color=colour, lw=1.2,
            label=f"mean of {len(rs)} runs, {w}-episode moving average")  # fmt: skip
    crashes = sum(r["crashes"] for r in rs)
    ax.set_title(f"{journal.method_label(method, sigma)}: {crashes} crashed episodes "
                 f"in {len(rs)} runs", fontsize=9)  # fmt: skip
    ax.set_yscale("symlog", linthresh=1e4)
    ax.set_xlabel("learning episode")
    ax.set_ylabel("return (crashes ▲)")
    ax.legend(fontsize=7, loc="lower right")
for ax in axes.ravel()[len(runs) :]:
    ax.axis("off")
fig.suptitle("Fig. 21 (journal): PI-SRL at five risk levels and the evolutionary comparator, "
             "2009 MDP 1")  # fmt: skip

# %%
rows = [
    {k: v for k, v in r.items() if not isinstance(v, np.ndarray)} | {"method": m, "sigma": s}
    for (m, s), rs in runs.items()
    for r in rs
]
storage.atomic_write_text(ctx.out_dir / f"{NAME}.csv", figures.rows_csv(rows))
arrays = {
    f"{r['unit'].replace('/', '__').replace('-', '_')}__{k}": r[k]
    for rs in runs.values()
    for r in rs
    for k in ("returns", "crashed", "steps")
}
storage.atomic_write_npz(ctx.out_dir / f"{NAME}.npz", arrays)
names = [r["unit"] for rs in runs.values() for r in rs]
manifest = figures.units_manifest(ctx, names)
figures.finish(ctx.out_dir, NAME, manifest, fig=fig, dpi=100)
