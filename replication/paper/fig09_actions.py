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
# # Fig. 9 — the distribution of the actions stored in the step-1 case base
#
# **The paper:** four histograms, one per action dimension, of the actions of every case in CB;
# "each dimension of actions in CB follows a gaussian distribution", which the paper takes as
# support for Gaussian exploration (Eq. 2) in step 2.
#
# **Here:** the actions of the step-1 case base of Fig. 7 (the teacher's executed, clipped
# actions at the cases' states: Fig. 3 stores a = f(s)). Each histogram carries the normal
# density with the same mean and standard deviation; the printout gives the skewness, the excess
# kurtosis and D'Agostino's K² test per dimension. With tens of thousands of cases such a test
# rejects normality for any visible departure, so the verdict rests on the shape numbers
# (|skew| and |excess kurtosis| below 1 count as "roughly Gaussian"), the tests are reported
# beside them. The spreads also inform D8 (σ per action dimension).

# %%
from __future__ import annotations

import numpy as np
from scipy import stats as sps

from pisrl.experiments import figures, stats, step1, storage

run = figures.step1_results()
saved = step1.load_run(run.folder)
actions = saved["case_rewards"]["actions"]
theta = saved["result"]["config"]["theta"]
labels = ["a1 aileron", "a2 elevator", "a3 rudder", "a4 collective"]

# %% [markdown]
# ## Numbers

# %%
rows = []
for k, label in enumerate(labels):
    a = actions[:, k]
    k2, p = stats.normal_test(a)
    rows.append(
        {
            "dimension": label,
            "mean": float(a.mean()),
            "std": float(a.std(ddof=1)),
            "skewness": stats.skewness(a),
            "excess_kurtosis": stats.excess_kurtosis(a),
            "k2": float(k2),
            "p_value": float(p),
            "clipped_fraction": float(np.mean(np.abs(a) >= 1.0)),
        }
    )
print(f"{len(actions)} cases (θ = {theta})")
print(f"{'':15} {'mean':>9} {'std':>8} {'skew':>7} {'ex.kurt':>8} {'K²':>9} {'p':>9}")
for r in rows:
    print(
        f"{r['dimension']:15} {r['mean']:9.4f} {r['std']:8.4f} {r['skewness']:7.3f} "
        f"{r['excess_kurtosis']:8.3f} {r['k2']:9.1f} {r['p_value']:9.2g}"
    )
gaussian = [abs(r["skewness"]) < 1 and abs(r["excess_kurtosis"]) < 1 for r in rows]
verdict = (
    "Yes: every dimension is unimodal and roughly Gaussian (|skew|, |excess kurtosis| < 1), "
    "though with this many cases the K² test rejects exact normality."
    if all(gaussian) and all(r["p_value"] < 0.05 for r in rows)
    else "Yes: every dimension is roughly Gaussian (|skew|, |excess kurtosis| < 1)."
    if all(gaussian)
    else "Partly: "
    + ", ".join(r["dimension"] for r, g in zip(rows, gaussian, strict=True) if not g)
    + " depart from a Gaussian shape (|skew| or |excess kurtosis| ≥ 1); the others look Gaussian."
)
print(verdict)

# %% [markdown]
# ## Data and manifest

# %%
stem = run.out_dir / "fig09_actions"
edges = [np.histogram_bin_edges(actions[:, k], bins=60) for k in range(4)]
counts = [np.histogram(actions[:, k], bins=edges[k])[0] for k in range(4)]
storage.atomic_write_text(
    stem.with_suffix(".csv"),
    figures.csv_text(
        {
            "dimension": np.repeat(np.arange(1, 5), 60),
            "bin_low": np.concatenate([e[:-1] for e in edges]),
            "bin_high": np.concatenate([e[1:] for e in edges]),
            "count": np.concatenate(counts),
        }
    ),
)
storage.atomic_write_npz(
    stem.with_suffix(".npz"),
    {
        "edges": np.stack(edges),
        "counts": np.stack(counts),
        **{k: np.array([r[k] for r in rows]) for k in rows[0] if k != "dimension"},
    },
)

# %% [markdown]
# ## Draw

# %%
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

fig, axes = plt.subplots(1, 4, figsize=(15, 3.6), constrained_layout=True)
for k, ax in enumerate(axes):
    a = actions[:, k]
    ax.hist(a, bins=edges[k], color="tab:gray")
    grid = np.linspace(edges[k][0], edges[k][-1], 200)
    width = edges[k][1] - edges[k][0]
    ax.plot(
        grid, len(a) * width * sps.norm.pdf(grid, a.mean(), a.std(ddof=1)), color="tab:red", lw=1
    )
    ax.xaxis.set_major_locator(plt.MaxNLocator(4))
    r = rows[k]
    ax.set(
        xlabel=labels[k],
        ylabel="cases" if k == 0 else None,
        title=f"skew {r['skewness']:.2f}, ex. kurt. {r['excess_kurtosis']:.2f}",
    )
fig.suptitle(f"Fig. 9: actions of the step-1 case base ({len(actions)} cases, θ = {theta})")
run.finish(
    stem.name,
    fig,
    figure="9",
    cases=int(len(actions)),
    dimensions=rows,
    verdict=verdict,
)
