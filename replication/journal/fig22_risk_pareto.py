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
# The y axis is the cost, −(cumulative reward), on a log scale with the better values up (as the
# journal draws its reward), and the x axis symmetric-log from 0 crashes. Each configuration has
# its own colour and marker in the legend; PI-SRL's risk levels darken with σ. Where several
# configurations coincide (σ ≤ 9·10⁻⁴: no crash, the same total to 0.2 %), their markers nest.
pisrl_levels = sorted({float(r["sigma"]) for r in table if r["method"] == "pisrl"})
xi_levels = sorted({float(r["xi"]) for r in table if r["method"] == "risk_sensitive"})


def style(row):
    """(colour, marker, marker size, filled) of a row of the table."""
    if row["method"] == "evolution":
        return "tab:purple", "o", 7, True
    if row["method"] == "risk_sensitive":
        k = xi_levels.index(float(row["xi"]))
        return plt.cm.Reds(0.45 + 0.5 * k / max(1, len(xi_levels) - 1)), "D", 11 - 2.5 * k, k == 2
    k = pisrl_levels.index(float(row["sigma"]))
    return plt.cm.Greens(0.35 + 0.6 * k / max(1, len(pisrl_levels) - 1)), "s", 15 - 3 * k, k >= 2


fig, axes = plt.subplots(1, 2, figsize=(14, 5.8), layout="constrained")
for ax, key, title in (
    (axes[0], "cumulative_reward", "(a) cumulative reward over the episodes"),
    (axes[1], "cumulative_reward_uncrashed", "(b) the same without the crashed episodes"),
):
    # an interval reaching 0 cost is drawn down to a tenth of the smallest cost of the panel
    floor = 0.1 * min(-r[f"{key}_mean"] for r in table if r[f"{key}_mean"] < 0)
    for row in table:
        method = row["method"]
        level = row["xi"] if method == "risk_sensitive" else row["sigma"]
        label = journal.method_label(method, None if level == "" else float(level))
        colour, marker, size, filled = style(row)
        x = row["crashes_mean"]
        cost = -row[f"{key}_mean"]
        lo, hi = -row[f"{key}_hi"], -row[f"{key}_lo"]  # the cost's interval
        ax.errorbar(
            x, max(cost, floor),
            xerr=[[x - row["crashes_lo"]], [row["crashes_hi"] - x]],
            yerr=[[max(cost, floor) - max(lo, floor)], [max(hi, floor) - max(cost, floor)]],
            fmt=marker, ms=size, color=colour, mfc=colour if filled else "none", mew=1.4,
            capsize=3, lw=1, label=label,
        )  # fmt: skip
    ax.plot(0, -journal.PUBLISHED_TOTAL[9e-4], "kx", ms=10, mew=2,
            label="journal: σ = 9·10⁻⁴, no crash")  # fmt: skip
    ax.axhline(-journal.PUBLISHED_TOTAL[9e-3], color="tab:green", ls="--", lw=0.9,
               label="journal: σ = 9·10⁻³ ('a low number' of crashes)")  # fmt: skip
    ax.axhline(-journal.PUBLISHED_TOTAL["evolution"], color="tab:purple", ls="--", lw=0.9,
               label="journal: evolutionary ('significantly' more crashes)")  # fmt: skip
    figures.crash_axis(ax)
    ax.set_yscale("log")
    ax.invert_yaxis()  # less cost, more reward: up
    ax.set_xlabel("crashed episodes per run (mean, 95 % CI)")
    ax.set_ylabel("−cumulative reward per run, log (mean, 95 % CI; up is better)")
    ax.set_title(title)
    ax.grid(alpha=0.3, which="major")
handles, labels = axes[0].get_legend_handles_labels()
fig.legend(handles, labels, loc="outside right center", fontsize=8, frameon=False)
episodes = min(r["episodes"] for r in table)
fig.suptitle(f"Fig. 22 (journal): crashes against cumulative reward over {episodes} episodes, "
             f"{max(r['runs'] for r in table)} runs per configuration")  # fmt: skip

# %%
names = [r["unit"] for rs in runs.values() for r in rs]
manifest = figures.units_manifest(ctx, names, table="jair_risk.csv")
figures.finish(ctx.out_dir, NAME, manifest, fig=fig, dpi=100)
figures.finish(ctx.out_dir, "jair_risk", manifest)
