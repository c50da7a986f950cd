"""The journal's helicopter experiment (JAIR 2012, Figs. 21 and 22): its runs, statistics and
published numbers, shared by the draw scripts of ``replication/journal/`` and the verdict rows.

The units are planned by :func:`pisrl.experiments.replicate._jair_units`: per run r, step 1 at
the journal's θ = 0.3 with LFU removal down to η = 49 735, PI-SRL as listed from it at each risk
level σ (``jair/pisrl-sigma-<σ>/seed-r``, a budget of learning episodes, D23) and the
evolutionary comparator (``jair/evolution/seed-r``, as many full episodes' simulator steps).

A run's numbers are over its first ``episodes`` learning episodes, where ``episodes`` is PI-SRL's
episode budget (the journal's 5 000); the comparator's step budget always holds at least that
many episodes (a crashed episode is short), so both methods are summed over the same number of
episodes; the comparator's whole run (all its episodes within its steps) is reported beside
it. The Monte Carlo episodes of step 2 (Fig. 5) are not among them (D23); their crashes are
reported apart.

Imports: :mod:`pisrl.experiments.stats`, :mod:`pisrl.experiments.storage`, the simulator's
crash penalty.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Mapping

import numpy as np

from pisrl.experiments import stats, storage
from pisrl.sim.helicopter import CRASH_COST, EPISODE_STEPS

#: The journal's cumulative rewards over the 5 000 episodes (the mean of its 10 runs), Fig. 22.
PUBLISHED_TOTAL = {"evolution": -7.13e7, 9e-3: -7.57e7, 9e-4: -18.01e7}
#: The risk levels at which the journal reports no collision.
PUBLISHED_NO_COLLISIONS = (0.0, 9e-5, 9e-4)
#: The conference paper's mean crashes over its 6 000 000-step runs (Fig. 10): PI-SRL, evolution.
CONFERENCE_CRASHES = {"pisrl": 4.0, "evolution": 161.0}
#: The penalty of a crash on the first step: the largest per-step cost times the steps left.
EARLY_CRASH_PENALTY = CRASH_COST * EPISODE_STEPS
TABLE_SEED = 20120521


def method_label(method: str, sigma: float | None) -> str:
    """A configuration's name: the comparator, PI-SRL at σ, or the risk-sensitive learner at ξ
    (its key's second entry is ξ)."""
    if method == "evolution":
        return "evolutionary"
    if method == "risk_sensitive":
        return f"risk-sensitive ξ = {sigma:g}"
    return f"PI-SRL σ = {sigma:g}"


#: The order of the methods in the tables and figures.
METHOD_ORDER = {"pisrl": 0, "risk_sensitive": 1, "evolution": 2}


def _row_rng(key: str) -> np.random.Generator:
    word = int.from_bytes(hashlib.sha256(key.encode()).digest()[:8], "little")
    return np.random.default_rng(np.random.SeedSequence([TABLE_SEED, word]))


def load_runs(ctx, *, risk_sensitive: bool = False) -> dict[tuple[str, float | None], list[dict]]:
    """The complete units of the journal's experiment in a draw context, as runs:
    (method, σ) → [run, …] in plan order; ("evolution", None) for the comparator and, with
    ``risk_sensitive``, ("risk_sensitive", ξ) for the risk-sensitive learner (Fig. 22's axes)."""
    groups: dict[tuple[str, float | None], list] = {}
    for u in ctx.of_kind("jair_step2"):
        sigma = u.config["sigma"]
        groups.setdefault(("pisrl", float(sigma)), []).append(u)
    for u in ctx.of_kind("jair_evolution"):
        groups.setdefault(("evolution", None), []).append(u)
    if risk_sensitive:
        for u in ctx.of_kind("risk_sensitive"):
            groups.setdefault(("risk_sensitive", float(u.config["xi"])), []).append(u)
    episodes = None
    for (method, _), units in groups.items():
        if method == "pisrl":
            episodes = int(units[0].config["budget_episodes"])
    out = {}
    for key in sorted(groups, key=lambda k: (METHOD_ORDER[k[0]], k[1] or 0.0)):
        out[key] = [run_numbers(u, key[0], episodes) for u in groups[key]]
    return out


def run_numbers(u, method: str, episodes: int | None) -> dict:
    """One run's numbers over its first ``episodes`` learning episodes (all, when None)."""
    need = ("returns", "crashed", "steps")
    curve = storage.load_npz(u.dir / "curve.npz", need, "learning curve")
    result = storage.read_json(u.dir / "result.json")
    n = len(curve["returns"]) if episodes is None else min(episodes, len(curve["returns"]))
    returns = np.asarray(curve["returns"][:n], dtype=np.float64)
    crashed = np.asarray(curve["crashed"][:n], dtype=bool)
    steps = np.asarray(curve["steps"][:n], dtype=np.int64)
    mc_crashes = int(np.sum(curve.get("mc_crashed", np.zeros(0, dtype=bool))))  # Fig. 5's
    if method == "pisrl":
        ev = result["eval"]
        greedy = ev["cb_return"]["mean"] / ev["baseline_return"]["mean"]
    elif method == "risk_sensitive":  # no greedy evaluation: it has no teacher to fall back on
        greedy = math.nan
    else:
        greedy = result["best"]["evaluation"]["mean"] / result["teacher_evaluation"]["mean"]
    positions = np.flatnonzero(crashed) / max(1, n)
    return {
        "unit": u.name,
        "seed": u.seed,
        "returns": returns,
        "crashed": crashed,
        "steps": steps,
        "episodes": n,
        "crashes": int(crashed.sum()),
        "cumulative": float(returns.sum()),
        "cumulative_uncrashed": float(returns[~crashed].sum()),
        "mean_uncrashed": float(returns[~crashed].mean()) if (~crashed).any() else math.nan,
        "mean_crashed": float(returns[crashed].mean()) if crashed.any() else math.nan,
        "median_crash_position": float(np.median(positions)) if len(positions) else math.nan,
        "greedy_over_teacher": float(greedy),
        "mc_crashes": mc_crashes,
        "run_episodes": int(len(curve["returns"])),
        "run_cumulative": float(np.sum(curve["returns"])),
    }


def _interval(key: str, x) -> tuple[float, float, float]:
    x = np.asarray(x, dtype=np.float64)
    if not np.isfinite(x).any():  # a quantity the method does not have
        return math.nan, math.nan, math.nan
    s = stats.summarize(x, _row_rng(key))
    return s.mean, s.ci_low, s.ci_high


def risk_table(runs: Mapping[tuple[str, float | None], list[dict]]) -> list[dict]:
    """``jair_risk.csv``: one row per (method, σ), means over the runs with 95 % percentile
    bootstrap intervals (:func:`pisrl.experiments.stats.summarize`)."""
    rows = []
    for (method, sigma), rs in runs.items():
        key = f"{method}/{sigma}"
        c, c_lo, c_hi = _interval(key + "/crashes", [r["crashes"] for r in rs])
        t, t_lo, t_hi = _interval(key + "/cumulative", [r["cumulative"] for r in rs])
        u, u_lo, u_hi = _interval(key + "/uncrashed", [r["cumulative_uncrashed"] for r in rs])
        g, g_lo, g_hi = _interval(key + "/greedy", [r["greedy_over_teacher"] for r in rs])
        risk = method == "risk_sensitive"  # its key's second entry is ξ; nothing published
        published = (
            None if risk else PUBLISHED_TOTAL.get("evolution" if method == "evolution" else sigma)
        )
        rows.append(
            {
                "method": method,
                "sigma": "" if sigma is None or risk else repr(sigma),
                "xi": repr(sigma) if risk else "",
                "runs": len(rs),
                "episodes": int(min(r["episodes"] for r in rs)),
                "crashes_mean": c,
                "crashes_lo": c_lo,
                "crashes_hi": c_hi,
                "cumulative_reward_mean": t,
                "cumulative_reward_lo": t_lo,
                "cumulative_reward_hi": t_hi,
                "cumulative_reward_uncrashed_mean": u,
                "cumulative_reward_uncrashed_lo": u_lo,
                "cumulative_reward_uncrashed_hi": u_hi,
                "final_greedy_over_teacher_mean": g,
                "final_greedy_over_teacher_lo": g_lo,
                "final_greedy_over_teacher_hi": g_hi,
                "mc_crashes": int(sum(r["mc_crashes"] for r in rs)),
                "run_episodes_mean": float(np.mean([r["run_episodes"] for r in rs])),
                "run_cumulative_reward_mean": float(np.mean([r["run_cumulative"] for r in rs])),
                "published_cumulative_reward": "" if published is None else published,
            }
        )
    return rows


def pareto_front(points: Mapping[str, tuple[float, float]]) -> list[str]:
    """The names whose (crashes, cumulative reward) no other point dominates (fewer or equal
    crashes and higher or equal reward, one of them strictly)."""
    front = []
    for a, (ca, ra) in points.items():
        dominated = any(
            (cb <= ca and rb >= ra) and (cb < ca or rb > ra)
            for b, (cb, rb) in points.items()
            if b != a
        )
        if not dominated:
            front.append(a)
    return front


def implied_crashes(total: float, episodes: int, uncrashed_mean: float, crash_mean: float):
    """How many crashed episodes a cumulative reward ``total`` over ``episodes`` can contain
    when an uncrashed episode returns ``uncrashed_mean`` and a crashed one ``crash_mean`` (both
    negative): k with episodes·u + k·(c − u) = total, at least 0 (None when c ≥ u)."""
    if not (crash_mean < uncrashed_mean):
        return None
    return max(0.0, (total - episodes * uncrashed_mean) / (crash_mean - uncrashed_mean))
