"""The journal version's parameter procedures for θ (Eq. 5) and η (Eq. 6), and its published values.

The journal version of PI-SRL derives two of its parameters from executions of the baseline
policy instead of choosing them by a sweep (the conference version's θ procedure is
:func:`pisrl.experiments.step1.theta_sweep`):

* **Eq. 5, θ:** the mean Euclidean distance between consecutive states of one baseline
  execution s_1, …, s_n: θ = (d(s_1, s_2) + … + d(s_{n−1}, s_n)) / (n − 1);
* **Eq. 6, η (the case base's maximum size):** from a reference execution s_{0,1…n} and m
  further executions from the same start, η = n + Σ_i ⌊max_j d(s_{0i}, s_{ji}) / θ⌋: the
  reference's n states plus, at every step i, the number of θ-balls the other executions spread
  over.

:func:`theta_eq5` and :func:`eta_eq6` are pure functions of the trajectories;
:func:`baseline_trajectories` flies the baseline (the teacher) on seeded gusts and
:func:`baseline_parameters` applies both. The published helicopter values are :data:`THETA`,
:data:`ETA`, :data:`THETA_RELATIVE` and :data:`SIGMAS`; :func:`journal_step1` and
:func:`journal_step2` are the step-1 and step-2 configurations with them.

Decision D22 (what the equations leave open, the procedures decide):

* The state is the 12-value observation on which Eq. 1 measures distances (raw, unscaled), taken
  at every step at which the baseline acts: s_1 is the start state and n = 6000 for a full
  episode (the state after the last action is not part of the execution's decisions).
* Eq. 6's reference is the first execution and j runs over the m others (m + 1 executions in
  all). An execution shorter than the reference (a crash; the teacher does not crash on the
  training MDPs) contributes only to the steps it reached; a step no other execution reached
  contributes 0.
* Eq. 6 uses θ as given (the published procedure takes Eq. 5's θ; the experiment runs the
  published θ = 0.3 and η = 49 735, so :func:`baseline_parameters` reports η at both θ).
* The executions fly independent seeded gust sequences
  (:func:`~pisrl.experiments.evaluation.episode_normals`): without gusts every execution from the
  same start is the same and η = n. The journal gives no m; η grows with m (a maximum over the
  executions), so :func:`main` reports it for several m.

Imports: the evaluations, :mod:`pisrl.sim`, :mod:`pisrl.experiments.storage`; the step-1 and
step-2 configurations inside the functions that build them.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from pisrl.experiments import storage
from pisrl.experiments.evaluation import episode_normals, trace_episode
from pisrl.sim.helicopter import EPISODE_STEPS, OBS_SIZE

#: The journal's helicopter θ (Eq. 5).
THETA = 0.3
#: The journal's helicopter η (Eq. 6), the case base's maximum size under LFU removal (D19).
ETA = 49_735
#: The journal's Θ: 5 % of the best episode's return (D20).
THETA_RELATIVE = 0.05
#: The journal's risk levels σ (one scalar for the four actions): very low … very high.
SIGMAS = (0.0, 9e-5, 9e-4, 9e-3, 9e-2)
#: The journal's learning run: 5 000 episodes (30 000 000 simulator steps).
EPISODES = 5_000


def _trajectory(states, name: str) -> np.ndarray:
    arr = np.asarray(states, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[0] < 2 or arr.shape[1] < 1:
        raise ValueError(f"{name} must be an (n, d) array of n >= 2 states, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite")
    return arr


def theta_eq5(states) -> float:
    """Eq. 5: the mean Euclidean distance between consecutive states of one execution ``states``
    (n, d), n ≥ 2: Σ_{k<n} ‖s_{k+1} − s_k‖ / (n − 1)."""
    s = _trajectory(states, "states")
    return float(np.sqrt((np.diff(s, axis=0) ** 2).sum(axis=1)).mean())


def eta_eq6(reference, others, theta: float) -> int:
    """Eq. 6: η = n + Σ_{i=1..n} ⌊max_j d(s_{0i}, s_{ji}) / θ⌋.

    ``reference`` (n, d) is the first execution s_0; ``others`` a sequence of m ≥ 1 executions
    (n_j, d) from the same start (an (m, n, d) array or a list); step i's maximum runs over the
    executions that reached step i (D22). ``theta`` > 0.
    """
    ref = _trajectory(reference, "reference")
    if not (isinstance(theta, int | float | np.integer | np.floating) and not isinstance(
        theta, bool
    ) and math.isfinite(theta) and theta > 0):  # fmt: skip
        raise ValueError(f"theta must be a finite number > 0, got {theta!r}")
    others = list(others)
    if not others:
        raise ValueError("others must hold at least one execution (m >= 1)")
    n, dim = ref.shape
    spread = np.zeros(n)
    for j, traj in enumerate(others):
        t = _trajectory(traj, f"others[{j}]")
        if t.shape[1] != dim:
            raise ValueError(f"others[{j}] has {t.shape[1]} state values, the reference {dim}")
        k = min(n, t.shape[0])
        d = np.sqrt(((t[:k] - ref[:k]) ** 2).sum(axis=1))
        np.maximum(spread[:k], d, out=spread[:k])
    return int(n + np.floor(spread / float(theta)).astype(np.int64).sum())


def baseline_trajectories(
    seed, executions: int, *, mdp="2009-1", steps: int = EPISODE_STEPS
) -> np.ndarray:
    """``executions`` seeded executions of the baseline (the teacher) from the start state: the
    observations (executions, steps, 12) at the steps it acts on; execution e flies the gusts of
    child e of ``SeedSequence(seed)`` (:func:`episode_normals`). ValueError if one crashed (its
    trajectory would be short; Eq. 5/6 then need :func:`eta_eq6`'s per-trajectory form)."""
    if isinstance(executions, bool) or not isinstance(executions, int) or executions < 1:
        raise ValueError(f"executions must be an integer >= 1, got {executions!r}")
    normals = episode_normals(seed, executions, steps)
    out = np.empty((executions, steps, OBS_SIZE))
    for e in range(executions):
        tr = trace_episode(None, 1.0, "teacher", normals[e], wind=mdp, steps=steps)
        if tr.crashed or tr.observations.shape[0] != steps:
            raise ValueError(f"baseline execution {e} of seed {seed!r} crashed on {mdp!r}")
        out[e] = tr.observations
    return out


def baseline_parameters(
    seed, others: int = 100, *, mdp="2009-1", steps: int = EPISODE_STEPS
) -> dict:
    """θ by Eq. 5 and η by Eq. 6 on the simulator: one reference execution of the baseline and
    ``others`` (m) further executions, seeded gusts (``SeedSequence(seed)`` children 0 … m).

    Returns ``theta`` (Eq. 5 on the reference), ``theta_executions`` (Eq. 5 on each of the m + 1
    executions, to show its spread), ``eta`` (Eq. 6 at Eq. 5's θ), ``eta_published_theta`` (Eq. 6
    at the published θ = 0.3), ``spread`` (n,) max_j d(s_0i, s_ji), ``n`` and ``m``.
    """
    traj = baseline_trajectories(seed, others + 1, mdp=mdp, steps=steps)
    ref, rest = traj[0], traj[1:]
    theta = theta_eq5(ref)
    spread = np.sqrt(((rest - ref[None]) ** 2).sum(axis=2)).max(axis=0)
    return {
        "theta": theta,
        "theta_executions": np.array([theta_eq5(t) for t in traj]),
        "eta": eta_eq6(ref, rest, theta),
        "eta_published_theta": eta_eq6(ref, rest, THETA),
        "spread": spread,
        "n": int(ref.shape[0]),
        "m": int(others),
    }


def journal_step1(**overrides):
    """The step-1 configuration of the journal's helicopter experiment: θ = :data:`THETA`, LFU
    removal down to η = :data:`ETA` after every episode (D19); ``overrides`` replace fields."""
    from pisrl.experiments.step1 import Step1Config

    return Step1Config(**{"theta": THETA, "management": "lfu", "eta": ETA, **overrides})


def journal_step2(sigma: float, **overrides):
    """The step-2 configuration of the journal's helicopter experiment at risk level ``sigma``
    (one of :data:`SIGMAS`, or any σ ≥ 0): θ = :data:`THETA`, LFU down to η = :data:`ETA` after
    each addition (D19), Θ = 5 % of the best return (D20), the literal per-step noise, a budget
    of :data:`EPISODES` learning episodes after the Monte Carlo episodes (D23). α, γ and the
    Monte Carlo episodes (the journal gives no values) stay this project's; ``overrides``
    replace fields."""
    from pisrl.algorithm.config import ImprovementConfig

    fields = {
        "theta": THETA,
        "sigma": float(sigma),
        "management": "lfu",
        "eta": ETA,
        "Theta_relative": THETA_RELATIVE,
        "budget_episodes": EPISODES,
        **overrides,
    }
    return ImprovementConfig(**fields)


def compute_parameters(config: dict, seed: int, out_dir: Path, inputs: dict, progress) -> None:
    """The pipeline's unit ``jair/parameters``: the journal's parameter procedures on the
    simulator (Eq. 5, Eq. 6; D22). ``executions`` seeded executions of the baseline on ``mdp``
    (:func:`baseline_trajectories`); θ by Eq. 5 on each, and η by Eq. 6 from the first and the
    next m, for each m of ``ms``, at Eq. 5's θ (the first execution's) and at the published θ.
    Writes ``result.json``."""
    executions, steps = int(config["executions"]), int(config["steps"])
    traj = baseline_trajectories(seed, executions, mdp=config["mdp"], steps=steps)
    ref, rest = traj[0], traj[1:]
    thetas = [theta_eq5(t) for t in traj]
    ms = sorted({int(m) for m in config["ms"] if 1 <= int(m) <= len(rest)} | {len(rest)})
    storage.atomic_write_json(
        out_dir / "result.json",
        {
            "mdp": config["mdp"],
            "executions": executions,
            "steps": steps,
            "theta_eq5": thetas[0],
            "theta_eq5_executions": thetas,
            "eta_eq6": {str(m): eta_eq6(ref, rest[:m], thetas[0]) for m in ms},
            "eta_eq6_published_theta": {str(m): eta_eq6(ref, rest[:m], THETA) for m in ms},
            "published": {"theta": THETA, "eta": ETA},
        },
    )
    if progress is not None:
        progress(executions, 0.0, 0, executions * steps, executions * steps)


def main(argv=None) -> None:
    """``python -m pisrl.experiments.procedures [--seed S] [--others M] [--mdp NAME]``: θ by
    Eq. 5 and η by Eq. 6 on the simulator beside the published values, and η for the first
    1, 2, 5, … of the m other executions (η grows with m: it is a maximum over them)."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m pisrl.experiments.procedures")
    parser.add_argument("--seed", type=int, default=2012)
    parser.add_argument("--others", type=int, default=100, help="m, executions besides the first")
    parser.add_argument("--mdp", default="2009-1")
    args = parser.parse_args(argv)
    traj = baseline_trajectories(args.seed, args.others + 1, mdp=args.mdp)
    ref, rest = traj[0], traj[1:]
    theta = theta_eq5(ref)
    each = np.array([theta_eq5(t) for t in traj])
    print(f"baseline on {args.mdp}, seed {args.seed}: 1 reference + m = {args.others} executions")
    print(
        f"Eq. 5  θ = {theta:.4f} (reference execution); over all {len(traj)} executions: mean "
        f"{each.mean():.4f}, min {each.min():.4f}, max {each.max():.4f}; published {THETA}"
    )
    print(f"Eq. 6  η (published {ETA}), n = {ref.shape[0]}:")
    print("       m    η at Eq. 5's θ    η at θ = 0.3    mean max_j d(s_0i, s_ji)")
    for m in sorted({k for k in (1, 2, 5, 10, 20, 50, 100, 200, 500) if k <= args.others}
                    | {args.others}):  # fmt: skip
        spread = np.sqrt(((rest[:m] - ref[None]) ** 2).sum(axis=2)).max(axis=0)
        print(f"    {m:4d}    {eta_eq6(ref, rest[:m], theta):14d}    "
              f"{eta_eq6(ref, rest[:m], THETA):12d}    {spread.mean():.4f}")  # fmt: skip


if __name__ == "__main__":
    main()
