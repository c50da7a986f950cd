# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Figure 22 (the journal's): crashes against cumulative reward, and `jair_risk.csv`
#
# The journal's Fig. 22 places each method by its mean number of crashed episodes and its mean
# cumulative reward over the 5 000 episodes of a run. It publishes three totals: the
# evolutionary comparator −7.13·10⁷, PI-SRL at σ = 9·10⁻³ −7.57·10⁷ and at σ = 9·10⁻⁴
# −18.01·10⁷, and no collision for σ ≤ 9·10⁻⁴ (the crash counts of the others are not given as
# numbers).
#
# Ours: the mean over the runs with 95 % percentile-bootstrap intervals
# (`pisrl.experiments.stats`) on both axes; (a) the cumulative reward as it is, (b) without the
# crashed episodes (a crash pays up to 1.05·10⁷, so a few crashes dominate any total). The
# published points are drawn beside ours: σ = 9·10⁻⁴ at 0 crashes, the other two, whose crash
# counts are not published, as horizontal lines. The risk-sensitive learner (D24, one point per
# ξ) is on the same axes when the plan has its runs. Writes `fig22_risk_pareto.png`, `.csv`, the
# manifest, and the table `jair_risk.csv` (one row per method and σ or ξ; the risk-sensitive
# learner has no greedy evaluation, its `final_greedy_over_teacher` columns are empty).

# %%
import matplotlib.pyplot as plt

from pisrl.experiments import figures, journal, storage
from pisrl.experiments.pipeline import draw_context

NAME = "fig22_risk_pareto"
ctx = draw_context()
runs = journal.load_runs(ctx, risk_sensitive=True)  # the risk-sensitive learner on the same axes
if not runs:
    raise SystemExit(f"{NAME}: no results of the journal's experiment; run `python -m pisrl "
                     "--figures 22` first")  # fmt: skip
table = journal.risk_table(runs)
text = figures.rows_csv(table)
storage.atomic_write_text(ctx.out_dir / "jair_risk.csv", text)
storage.atomic_write_text(ctx.out_dir / f"{NAME}.csv", text)

# %%
STYLE = {
    "pisrl": ("tab:green", "s"),
    "evolution": ("tab:purple", "o"),
    "risk_sensitive": ("tab:red", "D"),
}
fig, axes = plt.subplots(1, 2, figsize=(13, 5.5), constrained_layout=True)
for ax, key, title in (
    (axes[0], "cumulative_reward", "(a) cumulative reward over the episodes"),
    (axes[1], "cumulative_reward_uncrashed", "(b) the same without the crashed episodes"),
):
    for i, row in enumerate(table):
        method = row["method"]
        level = row["xi"] if method == "risk_sensitive" else row["sigma"]
        sigma = None if level == "" else float(level)
        colour = STYLE[method][0]
        x, y = row["crashes_mean"], row[f"{key}_mean"]
        ax.errorbar(
            x, y,
            xerr=[[x - row["crashes_lo"]], [row["crashes_hi"] - x]],
            yerr=[[y - row[f"{key}_lo"]], [row[f"{key}_hi"] - y]],
            fmt=STYLE[method][1], color=colour, capsize=3,
        )  # fmt: skip
        ax.annotate(journal.method_label(method, sigma), (x, y), fontsize=7,
                    xytext=(4, 4 + 8 * i), textcoords="offset points")  # fmt: skip
    ax.plot(0, journal.PUBLISHED_TOTAL[9e-4], "kx", ms=9, label="journal: σ = 9e-4 (0 crashes)")
    ax.axhline(journal.PUBLISHED_TOTAL[9e-3], color="tab:green", ls="--", lw=0.8,
               label="journal: σ = 9e-3 (crashes: 'a low number')")  # fmt: skip
    ax.axhline(journal.PUBLISHED_TOTAL["evolution"], color="tab:purple", ls="--", lw=0.8,
               label="journal: evolutionary (crashes: 'significantly higher')")  # fmt: skip
    ax.set_xscale("symlog", linthresh=1)
    ax.set_yscale("symlog", linthresh=1e6)
    ax.set_ylim(top=0)
    ax.set_xlabel("crashed episodes per run (mean, 95 % CI)")
    ax.set_ylabel("cumulative reward per run (mean, 95 % CI)")
    ax.set_title(title)
    ax.legend(fontsize=7, loc="lower left")
episodes = min(r["episodes"] for r in table)
fig.suptitle(f"Fig. 22 (journal): crashes against cumulative reward over {episodes} episodes, "
             f"{max(r['runs'] for r in table)} runs per configuration")  # fmt: skip

# %%
names = [r["unit"] for rs in runs.values() for r in rs]
manifest = figures.units_manifest(ctx, names, table="jair_risk.csv")
figures.finish(ctx.out_dir, NAME, manifest, fig=fig, dpi=100)
figures.finish(ctx.out_dir, "jair_risk", manifest)
