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
# # Step 1 of PI-SRL: choosing the safety threshold θ
#
# The paper gives no θ. θ is a distance in the raw 12-D observation space (Eq. 1): a state is
# *known* when its nearest case is nearer than θ. Small θ: many cases, the teacher acts often,
# the case base flies like the teacher. Large θ: few cases, the cases act almost always, and the
# imitation is coarser.
#
# **The rule, fixed before the sweep was run** (`pisrl.experiments.step1.select_theta`): on the
# candidate grid below, choose the **largest θ** whose case-base policy (teacher fallback)
#
# 1. never crashed in the 50 selection episodes, and
# 2. has a mean return at most **5 %** below the teacher's mean return on the same gusts.
#
# That is the coarsest case base that still imitates its teacher closely and safely. The 5 %
# is our tolerance; it is not the paper's gap (−85 130.11 vs −78 035.93 is 9.1 %), and the paper's
# numbers play no part in the choice. The selection episodes use gusts drawn from their own seed,
# disjoint from the 100 episodes of Fig. 7, so Fig. 7 is not evaluated on the episodes θ was
# chosen on.
#
# Evidence printed below: (a) the distance scale of the teacher's own states on 2009 MDP 1 —
# per-observation spread, step lengths, nearest-neighbour distances between episodes; (b) for
# every candidate θ, the case-base size after the imitation budget (and how many cases Fig. 4
# deleted on the way, once the case base outgrew μ), the cases added in the last imitation
# episode, the teacher fraction, the mean return and the crashes of the case-base policy and of
# the pure case-base ablation.
#
# Every other parameter is step 1's default (`pisrl.experiments.step1.Step1Config`): μ = 50 000,
# φ = 10, a budget of 100 imitation episodes (D3), 2009 MDP 1 with gusts.

# %%
from __future__ import annotations

import csv
import io
import os
import sys
import time
from pathlib import Path

import numpy as np

from pisrl.experiments import figures, pipeline, step1, storage

PROFILE = os.environ.get(pipeline.ENV_PROFILE, "paper")
OUT = Path(
    os.environ.get(pipeline.ENV_OUT)
    or ("paper_figures" if PROFILE == "paper" else f".pisrl-cache/figures-{PROFILE}")
)
SEED = pipeline.unit_seed(pipeline.DEFAULT_ROOT_SEED, "step1/theta-selection")
SMOKE = PROFILE == "smoke"
CONFIG = {
    "thetas": list(step1.THETA_CANDIDATES[-3:] if SMOKE else step1.THETA_CANDIDATES),
    "tolerance": step1.THETA_TOLERANCE,
    "selection_episodes": 2 if SMOKE else 50,
    "scale_episodes": 3 if SMOKE else 10,
    # Step 1's other parameters (θ itself is the swept variable, so it is not part of this).
    "step1": {
        k: v
        for k, v in step1.Step1Config(max_episodes=2 if SMOKE else step1.MAX_EPISODES)
        .to_dict()
        .items()
        if k not in ("theta", "eval_episodes")
    },
}
NAME = "step1_theta"
STEM = OUT / NAME
MANIFEST = OUT / f"{NAME}{figures.MANIFEST}"


# %% [markdown]
# ## Compute (skipped when the saved result has the same configuration and seed)


# %%
def compute() -> dict:
    t0 = time.perf_counter()
    scale_seq, sweep_seq = np.random.SeedSequence(SEED).spawn(2)
    scale = step1.distance_scale(scale_seq, CONFIG["scale_episodes"])
    sweep = step1.theta_sweep(
        CONFIG["thetas"],
        sweep_seq,
        selection_episodes=CONFIG["selection_episodes"],
        base=step1.Step1Config(**CONFIG["step1"]),
        progress=lambda k, n, th, size: print(f"  θ = {th:g}: {size} cases ({k}/{n})", flush=True),
    )
    arrays = {f"scale_{k}": v for k, v in scale.items() if k != "observations"}
    arrays.update({f"sweep_{k}": np.asarray(v) for k, v in sweep.items()})
    storage.atomic_write_npz(STEM.with_suffix(".npz"), arrays)
    storage.atomic_write_json(
        MANIFEST,
        pipeline.output_manifest(
            OUT,
            config=CONFIG,
            seeds={"root": SEED, "children": "SeedSequence(root).spawn(2) → (scale, sweep)"},
            wall_time_s=time.perf_counter() - t0,
            command=" ".join([Path(sys.executable).name, *sys.argv]),
        ),
    )
    return arrays


def load_or_compute() -> dict:
    """The saved sweep of this configuration and seed, from the output folder or, for another
    profile at the paper's size, from ``paper_figures/`` (copied into the output folder); else
    :func:`compute`."""
    for folder in dict.fromkeys([OUT, Path("paper_figures")]):
        path, manifest = folder / f"{NAME}.npz", folder / f"{NAME}{figures.MANIFEST}"
        if not (path.exists() and manifest.exists()):
            continue
        saved = storage.read_json(manifest)
        if saved.get("config") == storage.to_jsonable(CONFIG) and saved["seeds"]["root"] == SEED:
            arrays = storage.load_npz(path, what="θ-selection result")
            if "sweep_deleted" in arrays:  # written by this version of the script
                if folder != OUT:
                    storage.atomic_write_npz(STEM.with_suffix(".npz"), arrays)
                    storage.atomic_write_json(MANIFEST, saved)
                return arrays
    return compute()


results = load_or_compute()

# %% [markdown]
# ## (a) The distance scale of the teacher's states

# %%
names = ["u", "v", "w", "x", "y", "z", "p", "q", "r", "qx", "qy", "qz"]
std, share = results["scale_std"], results["scale_variance_share"]
print("per-observation std and share of the mean squared distance between two states:")
for n, s, f in zip(names, std, share, strict=True):
    print(f"  {n:>3}  std {s:8.4f}  share {100 * f:5.1f} %")
print(
    f"  velocity + position: {100 * share[:6].sum():.1f} %, "
    f"angular rate + attitude: {100 * share[6:].sum():.1f} %"
)
q = [5, 25, 50, 75, 95]


def quantiles(x):
    return "  ".join(f"{p}%: {v:.3f}" for p, v in zip(q, np.percentile(x, q), strict=True))


print("step length ‖s_{k+1} − s_k‖:              ", quantiles(results["scale_step"]))
print("distance to the nearest state of episode 0:", quantiles(results["scale_cross"]))

# %% [markdown]
# ## (b) The sweep and the choice

# %%
teacher = float(results["sweep_teacher_mean"])
rows = []
for k, th in enumerate(results["sweep_theta"]):
    cb = results["sweep_cb_mean"][k]
    rows.append(
        {
            "theta": th,
            "case_base_size": int(results["sweep_size"][k]),
            "imitation_episodes": int(results["sweep_imitation_episodes"][k]),
            "added_last_episode": int(results["sweep_added_last"][k]),
            "deleted_by_fig4": int(results["sweep_deleted"][k]),
            "imitation_crashes": int(results["sweep_imitation_crashes"][k]),
            "teacher_fraction": results["sweep_cb_teacher_fraction"][k],
            "cb_mean_return": cb,
            "cb_gap_percent": 100 * (cb - teacher) / abs(teacher),
            "cb_crashes": int(results["sweep_cb_crashes"][k]),
            "pure_mean_return": results["sweep_pure_mean"][k],
            "pure_crashes": int(results["sweep_pure_crashes"][k]),
        }
    )
n_sel = CONFIG["selection_episodes"]
print(
    f"teacher on the {n_sel} selection episodes: mean {teacher:.1f}, "
    f"crashes {int(results['sweep_teacher_crashes'])}"
)
header = (
    f"{'θ':>6} {'|CB|':>6} {'deleted':>7} {'added':>6} {'teacher%':>8} {'CB return':>11} "
    f"{'gap %':>7} {'CB crash':>8} {'pure return':>13} {'pure crash':>10}"
)
print(header)
for r in rows:
    print(
        f"{r['theta']:6.3f} {r['case_base_size']:6d} {r['deleted_by_fig4']:7d} "
        f"{r['added_last_episode']:6d} "
        f"{100 * r['teacher_fraction']:8.2f} {r['cb_mean_return']:11.1f} "
        f"{r['cb_gap_percent']:7.2f} {r['cb_crashes']:8d} {r['pure_mean_return']:13.1f} "
        f"{r['pure_crashes']:10d}"
    )
chosen = step1.select_theta(
    results["sweep_theta"], results["sweep_cb_mean"], results["sweep_cb_crashes"], teacher,
    CONFIG["tolerance"],
)  # fmt: skip
print(f"\nrule: the largest θ with no crash and a gap of at most {100 * CONFIG['tolerance']:g} %")
print(f"chosen θ = {chosen}   (pisrl.experiments.step1.THETA = {step1.THETA})")
if not SMOKE and chosen != step1.THETA:
    print(
        "WARNING: the rule's choice differs from pisrl.experiments.step1.THETA; "
        "update the constant."
    )

buf = io.StringIO()
writer = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
writer.writeheader()
for r in rows:
    writer.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
storage.atomic_write_text(STEM.with_suffix(".csv"), buf.getvalue())

# %% [markdown]
# ## Draw: size and fidelity against θ

# %%
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

th = results["sweep_theta"]
fig, axes = plt.subplots(1, 3, figsize=(12, 3.6), constrained_layout=True)
axes[0].loglog(th, results["sweep_size"], "o-")
axes[0].set(xlabel="θ", ylabel="case-base size |CB|", title="size after the imitation budget")
gap = np.array([r["cb_gap_percent"] for r in rows])
crashed = results["sweep_cb_crashes"] > 0
floor = -30.0
axes[1].semilogx(th[~crashed], gap[~crashed], "o-", label="case base (fallback), no crash")
for k in np.flatnonzero(crashed):
    axes[1].plot(th[k], floor, "v", color="tab:red")
    axes[1].annotate(
        f"{int(results['sweep_cb_crashes'][k])}/{n_sel}\ncrashed",
        (th[k], floor),
        textcoords="offset points",
        xytext=(0, 8),
        ha="center",
        fontsize=7,
    )
axes[1].axhline(-100 * CONFIG["tolerance"], color="k", ls="--", lw=0.8, label="rule: −5 %")
axes[1].set_ylim(floor - 3, 3)
axes[1].set(xlabel="θ", ylabel="mean return vs teacher (%)", title="fidelity of the case base")
axes[1].legend(fontsize=8)
axes[2].semilogx(th, 100 * results["sweep_cb_teacher_fraction"], "o-", label="teacher acts (%)")
axes[2].semilogx(
    th, 100 * results["sweep_pure_crashes"] / n_sel, "s--", label="pure CB: crashed episodes (%)"
)
axes[2].set(xlabel="θ", ylabel="%", title="fallback use, and crashes without it")
axes[2].legend(fontsize=8)
for ax in axes:
    if chosen is not None:
        ax.axvline(chosen, color="tab:red", lw=0.8)
figures.finish(OUT, NAME, storage.read_json(MANIFEST), fig=fig)
