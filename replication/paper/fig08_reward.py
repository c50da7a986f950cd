# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Fig. 8 — the immediate reward learned over the case base's states
#
# **The paper:** "a similar version of the algorithm described in Figure 5 can be used, but
# instead only the immediate reward for each state s ∈ CB are accumulated and averaged, following
# the policy π defined by the instances in CB"; drawn over the position plane, "the bigger
# immediate rewards are around the origin of coordinates".
#
# **Here:** the step-1 case base of Fig. 7 flies its 100 evaluation episodes with the case-base
# policy (teacher fallback). On every step on which a case acts (it is the nearest case within
# θ), the immediate reward of that step is added to that case; Fig. 8 is each case's mean, drawn
# at the case's position error (x, y) in the helicopter's frame (observations 3 and 4). Cases that
# never acted in those episodes are left out (their number is printed). Panel (b) is the same
# field averaged on a grid (weighted by the number of steps), and (c) the case means against the
# case's distance from the origin in the 12-D state.

# %%
from __future__ import annotations

import numpy as np

from pisrl.experiments import figures, stats, step1, storage

run = figures.step1_results()
saved = step1.load_run(run.folder)
cr = saved["case_rewards"]
theta = saved["result"]["config"]["theta"]
states, count, reward_sum = cr["states"], cr["count"], cr["reward_sum"]
acted = count > 0
mean_reward = np.full(len(count), np.nan)
mean_reward[acted] = reward_sum[acted] / count[acted]
x, y = states[:, 3], states[:, 4]
radius_xy = np.sqrt(x * x + y * y)
radius = np.sqrt((states * states).sum(axis=1))

# %% [markdown]
# ## Numbers: is the reward largest near the origin?

# %%
r_acted, m_acted = radius_xy[acted], mean_reward[acted]
inner = r_acted <= np.quantile(r_acted, 0.25)
outer = r_acted >= np.quantile(r_acted, 0.75)
rank_corr = stats.spearman(radius[acted], m_acted)
best = np.argsort(m_acted, kind="stable")[-max(1, len(m_acted) // 100) :]  # the top 1 % of cases
print(
    f"|CB| = {len(count)}; {int(acted.sum())} cases acted in the evaluation episodes, "
    f"{int((~acted).sum())} never did"
)
print(f"mean immediate reward, the quarter of cases nearest in (x, y): {m_acted[inner].mean():.3f}")
print(f"mean immediate reward, the quarter farthest in (x, y):         {m_acted[outer].mean():.3f}")
print(f"Spearman correlation of mean reward and 12-D distance to the origin: {rank_corr:.3f}")
print(
    f"the top 1 % of cases lie at a median (x, y) distance of {np.median(r_acted[best]):.3f} m "
    f"(all cases: {np.median(r_acted):.3f} m)"
)
largest_near_origin = m_acted[inner].mean() > m_acted[outer].mean() and rank_corr < 0
verdict = (
    "Yes: the mean immediate reward is largest near the origin and falls with the distance from it "
    f"(rank correlation {rank_corr:.2f}), as the paper says."
    if largest_near_origin
    else f"No: the rewards are not largest near the origin (rank correlation {rank_corr:.2f})."
)
print(verdict)

# %% [markdown]
# ## Data and manifest

# %%
stem = run.out_dir / "fig08_reward"
columns = {
    "case_id": cr["ids"],
    "x_err": x,
    "y_err": y,
    "distance_to_origin": radius,
    "steps_acted": count,
    "mean_immediate_reward": mean_reward,
}
storage.atomic_write_text(stem.with_suffix(".csv"), figures.csv_text(columns))
storage.atomic_write_npz(stem.with_suffix(".npz"), {k: np.asarray(v) for k, v in columns.items()})

# %% [markdown]
# ## Draw

# %%
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

fig, axes = plt.subplots(1, 3, figsize=(15, 4.4), constrained_layout=True)
order = np.argsort(m_acted)  # draw the best cases last, on top
sc = axes[0].scatter(
    x[acted][order],
    y[acted][order],
    c=m_acted[order],
    s=3,
    cmap="viridis",
    vmin=np.quantile(m_acted, 0.02),
)
fig.colorbar(sc, ax=axes[0], label="mean immediate reward")
axes[0].set(xlabel="x error (m)", ylabel="y error (m)", title=f"(a) Fig. 8: per case (θ = {theta})")
axes[0].set_aspect("equal")
bins = np.linspace(-max(abs(x).max(), abs(y).max()), max(abs(x).max(), abs(y).max()), 41)
w_sum, _, _ = np.histogram2d(x[acted], y[acted], bins=bins, weights=reward_sum[acted])
w_cnt, _, _ = np.histogram2d(x[acted], y[acted], bins=bins, weights=count[acted])
with np.errstate(invalid="ignore"):
    grid = np.where(w_cnt > 0, w_sum / np.maximum(w_cnt, 1), np.nan)
im = axes[1].pcolormesh(bins, bins, grid.T, cmap="viridis", vmin=np.nanquantile(grid, 0.02))
fig.colorbar(im, ax=axes[1], label="mean immediate reward")
axes[1].set(xlabel="x error (m)", ylabel="y error (m)", title="(b) the same, on a grid")
axes[1].set_aspect("equal")
axes[2].scatter(radius[acted], m_acted, s=2, alpha=0.3)
axes[2].set(
    xlabel="distance of the case's state to the origin (Eq. 1)",
    ylabel="mean immediate reward",
    title=f"(c) reward vs distance (rank corr. {rank_corr:.2f})",
)
run.finish(
    stem.name,
    fig,
    figure="8",
    cases=int(len(count)),
    cases_acted=int(acted.sum()),
    inner_quarter_mean_reward=float(m_acted[inner].mean()),
    outer_quarter_mean_reward=float(m_acted[outer].mean()),
    spearman_reward_vs_distance=rank_corr,
    verdict=verdict,
)
