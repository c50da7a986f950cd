# %% [markdown]
# # Step 2's parameters, chosen by a documented procedure
#
# The paper gives none of σ, Θ, γ, α, μ, φ. Each is chosen here from a measurement of the
# step-1 case base and of the simulator, never from the paper's figures; the script prints its
# evidence and writes it to `step2_parameters.json` (the chosen values and the measurements
# behind them) and `step2_parameters.manifest.json` in the output folder (`$PISRL_OUT`, by hand
# `paper_figures/`). A saved result of the same configuration and seed is not recomputed.
#
# * **θ** — step 1's (`pisrl.experiments.step1.THETA`): step 2 explores inside the region step 1
#   made known; the step-1 case base is `pisrl.experiments.step1.Step1Config()`'s.
# * **M** (`mc_episodes`) = 10 — Fig. 5's values get a standard error of sd/√10; 1 % of the
#   budget.
# * **σ** (D8) = κ·sd_i, sd_i the spread of action dimension i in the step-1 case base (Fig. 9):
#   "small amounts of Gaussian noise" on each dimension's own scale; κ the largest of the grid
#   1/8, 1/4, 1/2, 1 (capped at 1: the noise never exceeds the actions' own spread) whose
#   exploration episodes (Fig. 6 (b) without updates) neither crash nor lose more than one
#   gust spread (Θ) of mean return, in both noise modes (per step, and per episode, D9).
# * **Θ** = the standard deviation of the M Monte Carlo returns: "similar quality to the best
#   episode" is within one gust-induced spread of it.
# * **γ, γ_MC** = 1 — the task is undiscounted (the competition's task spec).
# * **α** = 1/M — a TD update weighs like one more Monte Carlo return.
# * **μ** = 2·|CB₁| rounded up to 1000 — room for step 2 to add cases (the paper's Fig. 11 has
#   more); `tests/bench` measures the speed at that size.
# * **φ** = the smallest φ with (1 − p₁₀)^φ < 0.05, p₁₀ the 10th percentile of the per-episode
#   visit rate of the visited cases: 90 % of the cases in use survive φ unvisited episodes with
#   95 % probability.
#
# Run: `python -m pisrl.experiments.replicate --figures parameters` (the smoke profile measures
# at toy size), or by hand `python replication/procedures/step2_parameters.py [--seed S]
# [--out paper_figures]`.

# %%
from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from pisrl import portable
from pisrl.algorithm import fig3_imitation as imitation
from pisrl.algorithm import fig5_montecarlo as montecarlo
from pisrl.algorithm import fig6_improvement as improvement
from pisrl.experiments import figures, pipeline, step1, step2, storage
from pisrl.sim.helicopter import EPISODE_STEPS

NAME = "step2_parameters"
PROFILE = os.environ.get(pipeline.ENV_PROFILE, "paper")
SMOKE = PROFILE == "smoke"  # toy sizes: the procedure runs, its numbers mean nothing
#: Step 1's θ: `pisrl.experiments.step1.THETA` (the rule of
#: `replication/procedures/step1_theta.py`).
STEP1_THETA = step1.THETA
MC_EPISODES = 2 if SMOKE else 10
#: κ grid, capped at 1: Eq. 2's noise is "small", never more than the actions' own spread.
KAPPAS = (0.25, 1.0) if SMOKE else (0.125, 0.25, 0.5, 1.0)
PROBE_EPISODES = 2 if SMOKE else 10
#: step 1's defaults (a shorter imitation budget at toy size)
STEP1 = step1.Step1Config(max_episodes=2) if SMOKE else step1.Step1Config()
#: gust sequences × exploration draws of the return-spread diagnostic
SPREAD = (2, 2) if SMOKE else (8, 4)

# %%
parser = argparse.ArgumentParser(description=__doc__)
parser.add_argument("--seed", type=int, default=20240)
parser.add_argument(
    "--out",
    type=Path,
    default=Path(
        os.environ.get(pipeline.ENV_OUT)
        or ("paper_figures" if PROFILE == "paper" else f".pisrl-cache/figures-{PROFILE}")
    ),
)
args = parser.parse_args([] if "ipykernel" in sys.modules else None)
CONFIG = {
    "theta": STEP1_THETA,
    "mc_episodes": MC_EPISODES,
    "kappas": KAPPAS,
    "probe_episodes": PROBE_EPISODES,
    "step1": STEP1.to_dict(),
    "spread": SPREAD,
}
# A result saved for this configuration and seed (in the output folder or, for another profile
# at the paper's size, in paper_figures/, then copied) is not measured again.
for folder in dict.fromkeys([args.out, Path("paper_figures")]):
    manifest, data = folder / f"{NAME}{figures.MANIFEST}", folder / f"{NAME}.json"
    if not (manifest.exists() and data.exists()):
        continue
    saved = storage.read_json(manifest)
    if saved.get("config") == storage.to_jsonable(CONFIG) and saved.get("seeds") == [args.seed]:
        if folder != args.out:
            args.out.mkdir(parents=True, exist_ok=True)
            storage.atomic_write_json(args.out / data.name, storage.read_json(data))
            storage.atomic_write_json(args.out / manifest.name, saved)
        print(f"{NAME}: saved for this configuration and seed:", saved.get("chosen"))
        raise SystemExit(0)
t0 = time.perf_counter()
children = np.random.SeedSequence(args.seed).spawn(4)
rng_step1, rng_mc, rng_probe, rng_eval = (np.random.default_rng(c) for c in children)
evidence: dict = {"seed": args.seed}

# %% [markdown]
# ## Step 1's case base (Fig. 3), the starting point

# %%
step1_result = imitation.imitate(STEP1.imitation(), rng_step1)  # step 1's defaults
cb1 = step1_result.case_base
sd = cb1.actions.std(axis=0)
print(f"step 1: θ = {STEP1_THETA}, {len(cb1)} cases after {step1_result.episodes} episodes")
print("action sd per dimension (aileron, elevator, rudder, collective):", np.round(sd, 5))
evidence["step1"] = {
    "config": STEP1.to_dict(),
    "cases": len(cb1),
    "episodes": step1_result.episodes,
}
evidence["action_sd"] = sd

# %% [markdown]
# ## Fig. 5: Monte Carlo returns of the case-base policy (the gust spread)

# %%
cb = cb1.copy()
mc = montecarlo.monte_carlo_values(cb, theta=STEP1_THETA, episodes=MC_EPISODES, rng=rng_mc)
ok = mc.visits > 0
clock = portable.correlation(mc.values[ok], mc.first_visit_mean[ok])
print(
    f"MC returns: mean {mc.returns.mean():.0f}, sd {mc.returns.std(ddof=1):.0f}, "
    f"best {mc.returns.max():.0f}; cases visited {ok.mean():.3f}; "
    f"corr(V, first-visit step) = {clock:.4f}"
)
Theta = float(mc.returns.std(ddof=1))
evidence["mc"] = {
    "returns": mc.returns,
    "sd": Theta,
    "best": mc.best_return,
    "visited_fraction": float(ok.mean()),
    "value_first_visit_corr": clock,
}

# %% [markdown]
# ## σ: exploration probes (Fig. 6 (b) without updates) for κ·sd

# %%
never = -1e30  # a maxTotalRwEpisode no episode can approach: test (d) never passes
probe = {}
buffers = improvement.EpisodeBuffers()
gusts = portable.standard_normal(rng_probe, (PROBE_EPISODES, EPISODE_STEPS, 6))
explore = portable.standard_normal(rng_probe, (PROBE_EPISODES, EPISODE_STEPS, 4))
for kappa in KAPPAS:
    for noise in step2.NOISE_MODES:
        cfg = step2.ImprovementConfig(
            theta=STEP1_THETA, sigma=tuple(kappa * sd), Theta=0.0, noise=noise
        )
        rets, crashes = [], 0
        for e in range(PROBE_EPISODES):
            o = improvement.learning_episode(
                cb.copy(), cfg, -never, 0, gusts[e], explore[e], buffers
            )
            rets.append(o.total_reward)
            crashes += int(o.crashed)
        drop = float(np.mean(mc.returns) - np.mean(rets))
        probe[(kappa, noise)] = {"mean": float(np.mean(rets)), "crashes": crashes, "drop": drop}
        print(
            f"κ = {kappa:<5} {noise:<11}: mean {np.mean(rets):>12.0f}, crashes {crashes}, "
            f"drop {drop:>10.0f} (Θ = {Theta:.0f})"
        )
safe = [
    k
    for k in KAPPAS
    if all(
        probe[(k, n)]["crashes"] == 0 and probe[(k, n)]["drop"] <= Theta
        for n in ("per_step", "per_episode")
    )
]
kappa = max(safe) if safe else min(KAPPAS)
sigma = kappa * sd
print(f"chosen κ = {kappa}: σ = {np.round(sigma, 5)}")
evidence["probe"] = {f"{k}/{n}": v for (k, n), v in probe.items()}
evidence["kappa"] = kappa

# %% [markdown]
# ## μ and φ: case-base size and how often cases are visited

# %%
mu = int(math.ceil(2 * len(cb1) / 1000) * 1000)
p = mc.visits[ok] / MC_EPISODES
p10 = float(np.quantile(p, 0.10))
phi = int(math.ceil(math.log(0.05) / math.log(1 - p10))) if p10 < 1 else 1
print(f"μ = {mu} (|CB₁| = {len(cb1)}); visit rate p10 = {p10:.3f} → φ = {phi}")
alpha = 1.0 / MC_EPISODES
evidence["visit_rate_quantiles"] = np.quantile(p, [0.1, 0.25, 0.5, 0.75, 0.9])

# %% [markdown]
# ## Diagnostic (the reason for D9): what test (d) sees — gusts or exploration?
#
# With G gust sequences × X exploration draws (σ as chosen, no updates), the spread of the
# episode return across exploration draws at fixed gusts (what exploration can show test (d))
# against the spread across gusts at fixed exploration seed (what test (d) also sees).

# %%
G, X = SPREAD
g_all = portable.standard_normal(rng_probe, (G, EPISODE_STEPS, 6))
x_all = portable.standard_normal(rng_probe, (X, EPISODE_STEPS, 4))
spread = {}
for noise in step2.NOISE_MODES:
    cfg = step2.ImprovementConfig(theta=STEP1_THETA, sigma=tuple(sigma), noise=noise)
    R = np.array(
        [
            [
                improvement.learning_episode(
                    cb.copy(), cfg, -never, 0, g_all[g], x_all[x], buffers
                ).total_reward
                for x in range(X)
            ]
            for g in range(G)
        ]
    )
    within = float(np.sqrt(R.var(axis=1, ddof=1).mean()))  # exploration, gusts fixed
    across = float(np.sqrt(R.var(axis=0, ddof=1).mean()))  # gusts, exploration fixed
    spread[noise] = {"exploration_sd": within, "gust_sd": across}
    print(
        f"{noise:<11}: return sd from exploration {within:7.0f}, from gusts {across:7.0f} "
        f"(ratio {within / across:.2f})"
    )
evidence["return_spread"] = spread

# %%
chosen = {
    "theta": STEP1_THETA,
    "sigma": [float(x) for x in sigma],
    "Theta": round(Theta, 1),
    "gamma": 1.0,
    "gamma_mc": 1.0,
    "alpha": alpha,
    "mu": mu,
    "phi": phi,
    "mc_episodes": MC_EPISODES,
}
print("chosen:", chosen)
evidence["chosen"] = chosen
wall = time.perf_counter() - t0
args.out.mkdir(parents=True, exist_ok=True)
storage.atomic_write_json(args.out / f"{NAME}.json", evidence)
figures.finish(
    args.out,
    NAME,
    pipeline.output_manifest(
        args.out, config=CONFIG, seeds=[args.seed], wall_time_s=wall, extra={"chosen": chosen}
    ),
)
