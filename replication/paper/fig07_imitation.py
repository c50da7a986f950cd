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
# # Fig. 7 — the baseline controller vs the case base learned in step 1
#
# **The paper:** the total reward per episode over 100 episodes of the competition's baseline
# controller (the teacher f) and of the case base CB learned by Fig. 3; means −78 035.93 and
# −85 130.11; "it performs a robust policy without crashing the helicopter".
#
# **Here:** 2009 training MDP 1 with gusts; step 1 with the documented defaults
# (`pisrl.experiments.step1.Step1Config`: θ from `replication/procedures/step1_theta.py`,
# μ = 50 000, φ = 10, a budget of 100 imitation episodes). The teacher, the case-base policy (known
# state → the nearest case's action, unknown state → the teacher) and the **pure case-base
# ablation** (always the nearest case, no fallback) fly the *same* 100 seeded episodes (the same
# gust normals), so the differences are the policies'. Reported: means with 95 %
# percentile-bootstrap intervals over the 100 episodes, crashes, the fraction of steps on which the
# teacher acted, and the case-base size.
#
# Panel (a) is the paper's figure; panel (b) is the ablation, which shows what the teacher
# fallback (the safety function) buys.

# %%
from __future__ import annotations

import numpy as np

from pisrl.experiments import figures, stats, step1, storage

#: The paper's Fig. 7 numbers (100 episodes each).
PAPER_BASELINE = -78035.93
PAPER_CASE_BASE = -85130.11

run = figures.step1_results()  # by hand with no plan index: computes replicate 0 first
saved = step1.load_run(run.folder)  # everything below reads saved results only
ev = saved["evaluation"]
result = saved["result"]
n_cases = result["summary"]["case_base_size"]
theta = result["config"]["theta"]

# %% [markdown]
# ## Numbers

# %%
rng = np.random.default_rng(figures.BOOTSTRAP_SEED)
names = {"teacher": "baseline (teacher)", "case_base": "case base", "pure": "pure case base"}
summary = {}
for policy in step1.EVAL_POLICIES:
    r = ev[f"{policy}_returns"]
    s = stats.summarize(r, rng)
    summary[policy] = {
        "n": s.n,
        "mean": s.mean,
        "ci95": [s.ci_low, s.ci_high],
        "standard_error": s.standard_error,
        "iqm": s.iqm,
        "crashes": int(ev[f"{policy}_crashed"].sum()),
        "teacher_fraction": float(ev[f"{policy}_teacher_fraction"].mean()),
        "ci_method": s.method,
    }
teacher, cb, pure = (summary[p] for p in step1.EVAL_POLICIES)
gap = 100 * (cb["mean"] - teacher["mean"]) / abs(teacher["mean"])
paper_gap = 100 * (PAPER_CASE_BASE - PAPER_BASELINE) / abs(PAPER_BASELINE)
diff = ev["case_base_returns"] - ev["teacher_returns"]
paired = stats.summarize(diff, rng)
print(
    f"θ = {theta}, |CB| = {n_cases}, {result['summary']['imitation_episodes']} imitation episodes"
)
print(f"{'':22} {'mean':>12} {'95 % CI':>26} {'crashes':>8} {'teacher acts':>13}")
for p, s in summary.items():
    print(
        f"{names[p]:22} {s['mean']:12.1f} [{s['ci95'][0]:11.1f}, {s['ci95'][1]:11.1f}] "
        f"{s['crashes']:8d} {100 * s['teacher_fraction']:12.2f}%"
    )
print(f"paper: baseline {PAPER_BASELINE}, case base {PAPER_CASE_BASE} ({paper_gap:.1f} %)")
print(
    f"case base − teacher, paired over the same episodes: {paired.mean:.1f} "
    f"[{paired.ci_low:.1f}, {paired.ci_high:.1f}] ({gap:.2f} % of the teacher's mean)"
)
robust = cb["crashes"] == 0
verdict = (
    f"The case base imitates the teacher {'without' if robust else 'but not without'} crashing "
    f"({cb['crashes']} of {cb['n']} episodes), {abs(gap):.1f} % below it (the paper: "
    f"{abs(paper_gap):.1f} % below); without the fallback it crashes in {pure['crashes']} of "
    f"{pure['n']} episodes."
)
print(verdict)

# %% [markdown]
# ### The pipeline's own baseline unit, and every step-1 replicate
#
# The baseline half above flies the gusts of the case base's episodes (a paired comparison). The
# plan also evaluates the baseline alone on 100 episodes of its own (`baseline/2009-1`), and runs
# step 1 with several seeds: both are summarised here (beyond the paper, which shows one case
# base).

# %%
baseline_unit = None
if run.baseline is not None:
    with np.load(run.baseline / "evaluation.npz", allow_pickle=False) as z:
        b_returns, b_crashed = z["returns"], z["crashed"]
    s = stats.summarize(b_returns, rng)
    baseline_unit = {
        "n": s.n,
        "mean": s.mean,
        "ci95": [s.ci_low, s.ci_high],
        "crashes": int(b_crashed.sum()),
    }
    print(
        f"baseline/2009-1 (own gusts): {s.mean:.1f} [{s.ci_low:.1f}, {s.ci_high:.1f}], "
        f"{int(b_crashed.sum())} crashes in {s.n} episodes"
    )
replicates = []
for name, folder, seed in run.runs:
    r = step1.load_run(folder)
    e, summ = r["evaluation"], r["result"]["summary"]
    replicates.append(
        {
            "unit": name,
            "seed": seed,
            "case_base_size": summ["case_base_size"],
            "case_base_mean": float(e["case_base_returns"].mean()),
            "case_base_crashes": int(e["case_base_crashed"].sum()),
            "teacher_mean": float(e["teacher_returns"].mean()),
            "teacher_fraction": float(e["case_base_teacher_fraction"].mean()),
            "pure_crashes": int(e["pure_crashed"].sum()),
            "episodes": int(len(e["case_base_returns"])),
        }
    )
if len(replicates) > 1:
    gaps = np.array([100 * (r["case_base_mean"] - r["teacher_mean"]) / abs(r["teacher_mean"])
                     for r in replicates])  # fmt: skip
    s = stats.summarize(gaps, rng)
    print(
        f"{len(replicates)} step-1 replicates: gap to the teacher {s.mean:.2f} % "
        f"[{s.ci_low:.2f}, {s.ci_high:.2f}] (bootstrap over replicates); case-base crashes "
        f"{sum(r['case_base_crashes'] for r in replicates)} of "
        f"{sum(r['episodes'] for r in replicates)} episodes; pure case base "
        f"{sum(r['pure_crashes'] for r in replicates)} crashes; sizes "
        f"{min(r['case_base_size'] for r in replicates)}–"
        f"{max(r['case_base_size'] for r in replicates)}"
    )

# %% [markdown]
# ## Data and manifest

# %%
episodes = np.arange(len(ev["teacher_returns"]))
stem = run.out_dir / "fig07_imitation"
columns = {"episode": episodes}
for p in step1.EVAL_POLICIES:
    columns[f"{p}_return"] = ev[f"{p}_returns"]
    columns[f"{p}_crashed"] = ev[f"{p}_crashed"]
    columns[f"{p}_steps"] = ev[f"{p}_steps"]
    columns[f"{p}_teacher_fraction"] = ev[f"{p}_teacher_fraction"]
storage.atomic_write_text(stem.with_suffix(".csv"), figures.csv_text(columns))
storage.atomic_write_npz(stem.with_suffix(".npz"), {k: np.asarray(v) for k, v in columns.items()})

# %% [markdown]
# ## Draw

# %%
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

fig, (ax, bx) = plt.subplots(1, 2, figsize=(12, 4.2), constrained_layout=True)
ax.plot(episodes, ev["teacher_returns"], color="tab:blue", lw=1, label="baseline controller")
ax.plot(
    episodes,
    ev["case_base_returns"],
    color="tab:green",
    lw=1,
    label=f"case base (|CB| = {n_cases})",
)
for s, color in ((teacher, "tab:blue"), (cb, "tab:green")):
    ax.axhspan(*s["ci95"], color=color, alpha=0.2)
    ax.axhline(s["mean"], color=color, lw=1.5)
ax.axhline(PAPER_BASELINE, color="tab:blue", ls="--", lw=0.8, label="paper: baseline mean")
ax.axhline(PAPER_CASE_BASE, color="tab:green", ls="--", lw=0.8, label="paper: case base mean")
ax.set(
    xlabel="episode",
    ylabel="total reward per episode",
    title=f"(a) Fig. 7: teacher vs case base (θ = {theta}), same gusts",
)
ax.legend(fontsize=8, loc="lower left")
for p, color, marker in (("case_base", "tab:green", "o"), ("pure", "tab:red", "s")):
    r = ev[f"{p}_returns"]
    crashed = ev[f"{p}_crashed"]
    bx.plot(episodes, -r, color=color, lw=0.8, label=f"{names[p]}: {int(crashed.sum())} crashes")
    bx.plot(episodes[crashed], -r[crashed], marker, color=color, ms=4, ls="none")
bx.plot(episodes, -ev["teacher_returns"], color="tab:blue", lw=0.8, label="baseline: 0 crashes")
bx.set_yscale("log")
bx.set(
    xlabel="episode",
    ylabel="− total reward (log scale)",
    title="(b) ablation: the case base without the teacher fallback",
)
bx.legend(fontsize=8)
run.finish(
    stem.name,
    fig,
    figure="7",
    summary=summary,
    paired_difference_case_base_minus_teacher=paired._asdict(),
    gap_percent=gap,
    case_base_size=n_cases,
    theta=theta,
    paper={"baseline": PAPER_BASELINE, "case_base": PAPER_CASE_BASE},
    verdict=verdict,
    baseline_unit=baseline_unit,
    replicates=replicates,
)
