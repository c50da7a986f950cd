"""The whole replication from one command: compute every result, draw every figure, write the table.

Usage (``python -m pisrl.experiments.replicate`` followed by)::

    (no option)                         # the paper profile → paper_figures/
    --profile smoke                     # tiny budgets, → .pisrl-cache/figures-smoke/
    --figures 7,10                      # only what Figures 7 and 10 need
    --only-draw                         # redraw from saved results
    --jobs 2                            # worker processes (default: one per CPU)
    --scheduler tcp://127.0.0.1:8786    # an existing Dask scheduler
    --list                              # the plan: units, keys, done or not

Two steps. **Compute**: the plan's units (:mod:`pisrl.experiments.pipeline`) that are missing or out
of date are run and saved in the cache (``.pisrl-cache/`` or ``--cache``). **Draw**: the draw script
of every selected figure (:data:`FIGURES`, under ``replication/``) runs as plain Python in a
subprocess with ``PISRL_RESULTS`` (the plan's index) and ``PISRL_OUT`` (the output folder) in its
environment, reads the saved results and writes its PNG, data and manifest
(:mod:`pisrl.experiments.figures`); then :mod:`pisrl.experiments.report` writes ``REPLICATION.md``
and ``replication.csv``. Run from the repository root (the scripts are found in ``./replication``).

Errors are one line on stderr (exit status 2 for bad input). Progress goes to stderr
(:mod:`pisrl.experiments.progress`): a live line in a terminal, plain lines in a log. Each draw
script writes into a staging folder whose files are moved into the output folder only when it
succeeds; a failed script's older files are named as stale, on stderr and in ``REPLICATION.md``.
:func:`cli` sets ``NUMBA_CACHE_DIR`` to a per-user folder when it is unset.

The plan of a profile is built from the modules that exist: a learner that is not in the package
yet simply has no units, and the table says so.
"""

from __future__ import annotations

import argparse
import atexit
import contextlib
import fnmatch
import importlib
import importlib.util
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from pisrl import portable
from pisrl.experiments import pipeline, storage
from pisrl.experiments.pipeline import PipelineError, Plan, Unit, unit_seed

#: The root seed of both profiles (the unit seeds follow from it, :func:`pipeline.unit_seed`).
ROOT_SEED = pipeline.DEFAULT_ROOT_SEED
EPISODE_STEPS = 6000


# ---------------------------------------------------------------------------------------------
# Profiles
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Profile:
    """The scale of a replication run."""

    name: str
    description: str
    eval_episodes: int
    """episodes of every evaluation (the paper: 100, Fig. 7)"""
    baseline_mdps: tuple[str, ...]
    """MDPs the baseline is evaluated on (2009-1 is Fig. 7's; the rest go beyond the paper)"""
    seeds: int
    """independent replicates of every learner, for the intervals over seeds (≥ 10 wanted)"""
    curve_runs: int
    """replicates drawn as learning curves in Fig. 10 (the paper: 2); the first of the seeds"""
    budget_steps: int
    """simulator steps of every learning run (the competition's 6 000 000)"""
    step1: dict = field(default_factory=dict)
    """overrides of :class:`pisrl.experiments.step1.Step1Config` (its defaults otherwise)"""
    step2: dict = field(default_factory=dict)
    """overrides of :class:`pisrl.experiments.step2.ImprovementConfig` shared by every variant"""
    step2_variants: tuple[str, ...] = ("literal", "variant", "literal-nosafety", "variant-nosafety")
    """named step-2 configurations (:func:`pisrl.experiments.step2.variant`): Fig. 10 draws the
    first two; the ``-nosafety`` ones are the safety ablation of the table"""
    step2_episodes: int | None = None
    """learning episodes of each of those step-2 runs (D23; the journal's 5 000, so that Figs. 10
    and 11 are at the journal's length); None: the profile's ``budget_steps`` (D13, the
    competition's 6 000 000 steps)"""
    step2_seeds: int | None = None
    """replicates of the step-2 learners (None: ``seeds``); one step-2 run costs 1–3 minutes"""
    ablation_seeds: int = 3
    """replicates of the ablations (step 2 without the safety function, the shield variants
    other than the envelope): they only have to show a gap of orders of magnitude"""
    mdp_seeds: int = 2
    """replicates per other 2009 MDP of the beyond-the-paper all-MDP table"""
    evolution: dict = field(default_factory=dict)
    """overrides of :class:`pisrl.comparators.evolution.EvolutionConfig` shared by both starts"""
    long_budget_steps: int | None = None
    """the journal's length (5 000 episodes, 30 000 000 steps) for the comparator from either start
    and the envelope-shielded learner (``…/long/seed-<r>``, ``seeds`` each); None: none"""
    evolution_configurations: tuple[str, ...] = ()
    """named configurations of the comparator (:data:`pisrl.comparators.evolution.CONFIGURATIONS`)
    flown beside the default from both starts (``evolution/<start>/<name>/seed-<r>``, ``seeds``
    each): the first replication's design and the 2009 winner's"""
    jair_runs: int = 10
    """independent runs of each configuration of the journal's experiment (Figs. 21, 22)"""
    jair_sigmas: tuple[float, ...] = (0.0, 9e-5, 9e-4, 9e-3, 9e-2)
    """the journal's risk levels σ (very low … very high), one PI-SRL configuration each"""
    jair_episodes: int = 5_000
    """learning episodes of each PI-SRL run of the journal's experiment; the comparator flies
    as many full episodes' steps (5 000 · 6 000 = 30 000 000)"""
    episode_steps: int = EPISODE_STEPS
    default_out: str | None = None
    """output folder when --out is not given; None: paper_figures/"""

    def to_dict(self) -> dict:
        return asdict(self)


ALL_MDPS = tuple(f"{y}-{i}" for y in (2009, 2008) for i in range(10))

#: The paper's scale.
PAPER = Profile(
    name="paper",
    description="the paper's scale: 100-episode evaluations, PI-SRL's step-2 runs at the "
    "journal's 5 000 episodes, the comparator and the shield at 6 000 000 and at 30 000 000 "
    "steps (the journal's length, drawn in Fig. 10), "
    "10 seeds per learner (the first 2 drawn in Fig. 10), 5 per ablation and 3 per other MDP; "
    "the comparator's conference and 2009-winner configurations, 10 seeds each; "
    "the journal's experiment at its size: 10 runs of 5 000 episodes per risk level",
    eval_episodes=100,
    baseline_mdps=ALL_MDPS,
    seeds=10,
    curve_runs=2,
    budget_steps=6_000_000,
    ablation_seeds=5,
    mdp_seeds=3,
    step1={"eval_episodes": 100},
    step2={"budget_steps": 6_000_000, "eval_episodes": 100},
    step2_episodes=5_000,
    evolution={"budget_steps": 6_000_000, "eval_episodes": 100, "final_episodes": 100},
    long_budget_steps=30_000_000,
    evolution_configurations=("conference", "winner"),
)

PROFILES = {
    "paper": PAPER,
    "quick": replace(
        PAPER,
        name="quick",
        description="the paper profile's figures and budgets with 3 seeds per learner, 1 per "
        "ablation and per other MDP, 3 runs of the journal's experiment: a first look (the "
        "journal's runs take hours)",
        seeds=3,
        ablation_seeds=1,
        mdp_seeds=1,
        long_budget_steps=None,
        evolution_configurations=(),
        jair_runs=3,
        default_out="figures-quick",  # relative to the cache folder
    ),
    "smoke": replace(
        PAPER,
        name="smoke",
        description="every figure and the table at toy size, for CI (under two minutes on two "
        "cores); its numbers mean nothing",
        eval_episodes=4,
        seeds=2,
        budget_steps=36_000,
        ablation_seeds=1,
        mdp_seeds=1,
        step1={"eval_episodes": 2, "max_episodes": 2},
        step2={"budget_steps": 36_000, "mc_episodes": 2, "eval_episodes": 2, "checkpoint_every": 2},
        evolution={"budget_steps": 36_000, "eval_episodes": 2, "final_episodes": 2},
        long_budget_steps=72_000,
        step2_episodes=3,
        jair_runs=2,
        jair_episodes=3,
        default_out="figures-smoke",  # relative to the cache folder
    ),
    "search": replace(
        PAPER,
        name="search",
        description="the frontier search over step-2 parameters (pisrl.experiments.search): "
        "an Optuna study of 300 trials pruned by successive halving, then its best points "
        "validated at 6 000 000 and 30 000 000 steps; its record goes to replication/search/, "
        "which the paper profile reads",
        default_out="search-record",  # relative to the cache folder; see _main_search
    ),
}
PROFILES["search-smoke"] = replace(
    PROFILES["search"],
    name="search-smoke",
    description="the frontier search at toy size (for the tests): 6 trials of 8 episodes",
    default_out="search-smoke-record",
)
#: the profiles that run a frontier search (each the design of its name)
SEARCH_PROFILES = ("search", "search-smoke")


# ---------------------------------------------------------------------------------------------
# Units: the compute functions of each kind (thin adapters over the learners' own `run`)
# ---------------------------------------------------------------------------------------------
def compute_baseline(config: dict, seed: int, out_dir: Path, inputs: dict, progress) -> None:
    """Fig. 7's baseline half: the teacher over ``episodes`` seeded episodes of ``mdp``.

    Episode e's gust normals are ``portable.standard_normal(default_rng(SeedSequence(seed)
    .spawn(E)[e]), (steps, 6))``, so the first k episodes do not depend on E. Writes
    ``evaluation.npz`` (returns, steps, crashed; each (E,)) and ``result.json``.
    """
    from pisrl.sim.helicopter import evaluate_linear

    episodes, steps, mdp = int(config["episodes"]), int(config["steps"]), config["mdp"]
    children = np.random.SeedSequence(seed).spawn(episodes)
    returns = np.zeros(episodes)
    lengths = np.zeros(episodes, dtype=np.int64)
    crashed = np.zeros(episodes, dtype=np.bool_)
    chunk = 10
    for lo in range(0, episodes, chunk):
        hi = min(episodes, lo + chunk)
        normals = np.stack(
            [
                portable.standard_normal(np.random.default_rng(c), (steps, 6))
                for c in children[lo:hi]
            ]
        )
        out = evaluate_linear(mdp, normals, steps=steps)
        returns[lo:hi], lengths[lo:hi], crashed[lo:hi] = out.returns, out.steps, out.crashed
        if progress is not None:
            progress(
                hi, float(returns[hi - 1]), int(crashed[:hi].sum()), hi * steps, episodes * steps
            )
    storage.atomic_write_npz(
        out_dir / "evaluation.npz", {"returns": returns, "steps": lengths, "crashed": crashed}
    )
    storage.atomic_write_json(
        out_dir / "result.json",
        {
            "controller": "baseline",
            "mdp": mdp,
            "episodes": episodes,
            "mean_return": float(returns.mean()),
            "crashes": int(crashed.sum()),
        },
    )


def compute_step1(config: dict, seed: int, out_dir: Path, inputs: dict, progress) -> None:
    """Step 1 (Fig. 3) and its evaluations: :func:`pisrl.experiments.step1.run`."""

    from pisrl.experiments import step1

    step1.run(step1.Step1Config.from_dict(config), seed, out_dir, progress=progress)


def compute_jair_parameters(config: dict, seed: int, out_dir: Path, inputs: dict, progress) -> None:
    """The journal's parameter procedures on the simulator (Eq. 5, Eq. 6; D22): ``executions``
    seeded executions of the baseline on ``mdp`` (:func:`pisrl.experiments.procedures.
    baseline_trajectories`); θ by Eq. 5 on each, and η by Eq. 6 from the first and the next m,
    for each m of ``ms``, at Eq. 5's θ (the first execution's) and at the published θ. Writes
    ``result.json``."""
    from pisrl.experiments import procedures

    executions, steps = int(config["executions"]), int(config["steps"])
    traj = procedures.baseline_trajectories(seed, executions, mdp=config["mdp"], steps=steps)
    ref, rest = traj[0], traj[1:]
    thetas = [procedures.theta_eq5(t) for t in traj]
    ms = sorted({int(m) for m in config["ms"] if 1 <= int(m) <= len(rest)} | {len(rest)})
    storage.atomic_write_json(
        out_dir / "result.json",
        {
            "mdp": config["mdp"],
            "executions": executions,
            "steps": steps,
            "theta_eq5": thetas[0],
            "theta_eq5_executions": thetas,
            "eta_eq6": {str(m): procedures.eta_eq6(ref, rest[:m], thetas[0]) for m in ms},
            "eta_eq6_published_theta": {
                str(m): procedures.eta_eq6(ref, rest[:m], procedures.THETA) for m in ms
            },
            "published": {"theta": procedures.THETA, "eta": procedures.ETA},
        },
    )
    if progress is not None:
        progress(executions, 0.0, 0, executions * steps, executions * steps)


def compute_evolution(config: dict, seed: int, out_dir: Path, inputs: dict, progress) -> None:
    """Fig. 10's comparator: one run of :func:`pisrl.comparators.evolution.run`."""
    from pisrl.comparators import evolution

    evolution.run(evolution.EvolutionConfig.from_dict(config), seed, out_dir, progress=progress)


#: Seconds of one core per unit of cost (a simulator step) for each kind of unit;
#: :func:`estimate` prefers the rates of the units the cache holds. Measured from the paper
#: profile's own finished units (the sum of their ``timing.json`` wall times over the sum of their
#: planned steps, 1–131 units a kind, the groups of :data:`SECONDS_PER_STEP_BY_PREFIX` apart) on a
#: 2-core x86-64 machine with both workers busy. A kind's planned steps are full episodes, so
#: kinds whose episodes crash early (the risk-sensitive comparator, Fig. 24's very poor start)
#: cost less per planned step than per step flown.
SECONDS_PER_STEP = {
    "baseline": 0.75e-6,
    "step1": 4.4e-6,
    "step2": 11.3e-6,
    "evolution": 1.3e-6,
    "shield": 2e-6,  # the bench: a whole envelope-shielded run of 30 000 000 steps, 1.8 µs a step
    "jair_step1": 6.7e-6,
    "jair_step2": 11.9e-6,
    "jair_evolution": 1.3e-6,
    "risk_sensitive": 3.7e-6,
    "fig24": 4.7e-6,
    "known_space": 24e-6,
    "initial": 1.6e-6,
    "jair_parameters": 10e-6,
}
#: A kind with no finished unit in the cache takes the measured rate of its kin (the journal's
#: experiment runs the same learners in other configurations; not step 2, whose rate depends on
#: the case base's size, which θ = 0.3, η and σ change).
RATE_KIN = {"jair_step1": "step1", "jair_evolution": "evolution"}

#: Groups of units, by name prefix, whose rate is far from their kind's (seconds per planned
#: step, measured like :data:`SECONDS_PER_STEP`): the frontier's choice keeps up to 100 000 cases
#: and holds its noise per episode, the safety-shielded learner and Fig. 24's poor start crash
#: and fly the teacher's fallback often, and step 2 without the safety function crashes every
#: episode within a few steps.
SECONDS_PER_STEP_BY_PREFIX = {
    "pisrl_best/": 20e-6,
    "shield/safety": 16e-6,
    "fig24/poor/": 15e-6,
    "step2/literal-nosafety/": 1.3e-6,
    "step2/variant-nosafety/": 0.8e-6,
}


def rate_family(name: str) -> str:
    """The family of a unit whose rate is measured as one: its name without its seed and its MDP
    (``shield/envelope/2009-3/long/seed-0`` → ``shield/envelope/*/long``)."""
    parts = [p for p in name.split("/") if not p.startswith("seed-")]
    return "/".join("*" if _is_mdp(p) else p for p in parts)


def _is_mdp(part: str) -> bool:
    year, _, k = part.partition("-")
    return year in ("2008", "2009") and k.isdigit()


def _rate_prefix(name: str) -> str | None:
    """The longest prefix of :data:`SECONDS_PER_STEP_BY_PREFIX` that ``name`` starts with."""
    hits = [p for p in SECONDS_PER_STEP_BY_PREFIX if name.startswith(p)]
    return max(hits, key=len) if hits else None


def estimate(plan: Plan, names: Sequence[str], workers: int) -> dict:
    """The plan's cost before computing: for the units of ``names`` still to compute, their
    simulator steps and the seconds of work they should take, per kind and in all, and the wall
    time on ``workers`` parallel workers (the work divided among them, at least the longest unit).

    A unit's rate (seconds per simulator step) is the one measured from the finished units in the
    cache (their ``timing.json``) nearest to it: those of its family (:func:`rate_family`: the
    same configuration on other seeds or MDPs), else of its group
    (:data:`SECONDS_PER_STEP_BY_PREFIX`), else the group's default rate, else the measured rate
    of its kind, else of its kind's kin (:data:`RATE_KIN`), else :data:`SECONDS_PER_STEP`.
    """
    todo = [n for n in plan.subset(names) if not plan.is_complete(n)]
    done_time: dict[tuple[str, str], float] = {}
    done_cost: dict[tuple[str, str], float] = {}
    for n in plan.subset(names):
        if n in todo:
            continue
        with contextlib.suppress(OSError, ValueError, KeyError, TypeError):
            wall = float(storage.read_json(plan.folder(n) / "timing.json")["wall_time_s"])
            u = plan.units[n]
            prefix = _rate_prefix(n)
            keys = [("family", rate_family(n)), ("kind", u.kind)]
            keys += [("prefix", prefix)] if prefix is not None else []
            for key in keys:
                done_time[key] = done_time.get(key, 0.0) + wall
                done_cost[key] = done_cost.get(key, 0.0) + u.cost
    kinds: dict[str, dict] = {}
    longest = 0.0
    for n in todo:
        u = plan.units[n]
        prefix = _rate_prefix(n)
        kin = RATE_KIN.get(u.kind, u.kind)
        chain = [("family", rate_family(n))]
        if prefix is not None:
            chain += [("prefix", prefix), ("default", prefix)]
        chain += [("kind", u.kind), ("kind", kin)]
        rate, measured = None, False
        for key in chain:
            if key[0] == "default":
                rate = SECONDS_PER_STEP_BY_PREFIX[key[1]]
                break
            if done_cost.get(key, 0.0) > 0 and done_time[key] > 0:
                rate, measured = done_time[key] / done_cost[key], True
                break
        rate = rate or SECONDS_PER_STEP.get(u.kind, max(SECONDS_PER_STEP.values()))
        k = kinds.setdefault(u.kind, {"units": 0, "steps": 0.0, "seconds": 0.0})
        k["units"] += 1
        k["steps"] += u.cost
        k["seconds"] += u.cost * rate
        k["rate"] = "measured" if measured else "default"
        longest = max(longest, u.cost * rate)
    work = sum(k["seconds"] for k in kinds.values())
    return {
        "units": len(todo),
        "steps": sum(k["steps"] for k in kinds.values()),
        "work_s": work,
        "wall_s": max(work / max(1, workers), longest),
        "kinds": kinds,
    }


def _has(module: str, *attrs: str) -> bool:
    """Whether ``module`` exists and has every one of ``attrs`` (a learner not written yet has no
    units); a module that exists but fails to import is an error, not a silent absence."""
    if importlib.util.find_spec(module) is None:
        return False
    try:
        mod = importlib.import_module(module)
    except Exception as err:  # noqa: BLE001 - reported as one line
        raise PipelineError(f"{module} does not import: {type(err).__name__}: {err}") from None
    return all(hasattr(mod, a) for a in attrs)


def _unit(kind, name, compute, config, root_seed, *, inputs=(), cost=1.0, seed_name=None) -> Unit:
    return Unit(
        kind=kind,
        name=name,
        compute=compute,
        config=config,
        seed=unit_seed(root_seed, seed_name or name),
        inputs=tuple(inputs),
        cost=float(cost),
    )


def _journal_rest_units(
    root_seed: int,
    step1_unit: Callable[[int], str],
    *,
    seeds: int = 10,
    budget_episodes: int = 5000,
    step2: dict | None = None,
) -> list[Unit]:
    """The journal's remaining helicopter units: the risk-sensitive comparator (D24) for each ξ
    of the journal, and Fig. 24's three initial case bases (D25) with a PI-SRL step-2 run from
    each (σ = 9·10⁻³, the journal's configuration ``step2`` otherwise), ``seeds`` replicates of
    each; ``step1_unit(r)`` names replicate r's step-1 unit (the journal's configuration).
    The Fig. 24 runs and Fig. 23's run share replicate r's gusts with the journal's PI-SRL runs
    (``jair/seed-r``); Fig. 23's is the σ = 9·10⁻³ run of replicate 0 again, with snapshots."""
    from pisrl.comparators import risk_sensitive
    from pisrl.experiments import initial_policies

    units = []
    for r in range(seeds):
        s1 = step1_unit(r)
        for xi in risk_sensitive.XIS:
            config = risk_sensitive.RiskConfig(
                xi=xi,
                budget_episodes=budget_episodes,
                mc_episodes=int((step2 or {}).get("mc_episodes", 10)),
            )
            units.append(
                _unit(
                    "risk_sensitive",
                    f"risk_sensitive/xi-{xi:g}/seed-{r}",
                    "pisrl.comparators.risk_sensitive:compute",
                    config.to_dict(),
                    root_seed,
                    inputs=(s1,),
                    cost=budget_episodes * EPISODE_STEPS,
                    seed_name=f"risk_sensitive/seed-{r}",  # every ξ flies the same gusts
                )
            )
        for start in initial_policies.STARTS:
            name = f"fig24/initial-{start}/seed-{r}"
            # the tuner's candidates scale with the run (400 at the journal's 5 000 episodes)
            evaluations = max(4, min(400, budget_episodes // 12))
            episodes = int((step2 or {}).get("eval_episodes", 20))
            tuning = 4 * evaluations if start == "near_optimal" else 0
            units.append(
                _unit(
                    "initial",
                    name,
                    "pisrl.experiments.initial_policies:compute",
                    {"start": start, "episodes": episodes, "evaluations": evaluations},
                    root_seed,
                    inputs=(s1,),
                    cost=(episodes + tuning) * EPISODE_STEPS,
                )
            )
            if step2 is not None:
                units.append(
                    _unit(
                        "fig24",  # not jair_step2: Fig. 22 reads every jair_step2 unit
                        f"fig24/{start}/seed-{r}",
                        "pisrl.experiments.step2:compute",
                        step2,
                        root_seed,
                        inputs=(name,),
                        cost=budget_episodes * EPISODE_STEPS,
                        seed_name=f"jair/seed-{r}",
                    )
                )
    if step2 is not None and seeds:
        # Fig. 23: the known space of one high-risk run (the journal's episodes 0, 500, 4 000)
        units.append(
            _unit(
                "known_space",
                "known_space/seed-0",
                "pisrl.experiments.known_space:compute",
                {
                    "step2": step2,
                    "episodes": sorted({min(e, budget_episodes) for e in (0, 500, 4000)}),
                },
                root_seed,
                inputs=(step1_unit(0),),
                cost=budget_episodes * EPISODE_STEPS,
                seed_name="jair/seed-0",
            )
        )
    return units


def plan_units(profile: Profile, root_seed: int) -> list[Unit]:
    """Every unit of a profile, in a fixed order (the order never affects any number)."""
    p = profile
    if p.name in SEARCH_PROFILES:
        return []  # the study's trials are not units; see _main_search
    units = []
    for mdp in p.baseline_mdps:
        units.append(
            _unit(
                "baseline",
                f"baseline/{mdp}",
                "pisrl.experiments.replicate:compute_baseline",
                {"mdp": mdp, "episodes": p.eval_episodes, "steps": p.episode_steps},
                root_seed,
                cost=p.eval_episodes * p.episode_steps,
            )
        )
    eval_cost = 3 * p.eval_episodes * p.episode_steps
    has_step1 = _has("pisrl.experiments.step1", "run", "Step1Config")
    if has_step1:
        from pisrl.experiments import step1

        config = step1.Step1Config(**p.step1).to_dict()
        cost = (config["max_episodes"] + 3 * config["eval_episodes"]) * config["steps"]
        for r in range(p.seeds):
            name = f"step1/seed-{r}"
            units.append(
                _unit(
                    "step1",
                    name,
                    "pisrl.experiments.replicate:compute_step1",
                    config,
                    root_seed,
                    cost=cost,
                )
            )
    if _has("pisrl.experiments.step2", "compute", "ImprovementConfig", "variant"):
        from pisrl.experiments import step2

        base = step2.ImprovementConfig(**p.step2)
        if p.step2_episodes is not None:  # D23: the journal's length, counted in episodes
            base = base.replace(
                budget_steps=step2.ImprovementConfig().budget_steps,
                budget_episodes=p.step2_episodes,
            )
        step2_seeds = p.seeds if p.step2_seeds is None else p.step2_seeds
        for r in range(step2_seeds):  # replicates outer: the first seeds of every variant first
            for v in p.step2_variants:
                if v.endswith("-nosafety") and r >= p.ablation_seeds:
                    continue
                units.append(
                    _unit(
                        "step2",
                        f"step2/{v}/seed-{r}",
                        "pisrl.experiments.step2:compute",
                        step2.variant(v, base).to_dict(),
                        root_seed,
                        inputs=(f"step1/seed-{r}",) if has_step1 else (),
                        cost=base.max_steps + eval_cost,
                        # every variant of replicate r flies the same gusts (common random numbers)
                        seed_name=f"step2/seed-{r}",
                    )
                )
    if _has("pisrl.comparators.evolution", "run", "EvolutionConfig"):
        units += _evolution_units(p, root_seed, eval_cost)
    if _has("pisrl.comparators.shield", "plan_units", "compute", "ShieldConfig"):
        from pisrl.comparators import shield

        units += shield.plan_units(
            root_seed,
            seeds=p.seeds,
            ablation_seeds=p.ablation_seeds,
            mdp_seeds=p.mdp_seeds,
            overrides=p.evolution,
            long_budget_steps=p.long_budget_steps,
        )
    units += _jair_units(p, root_seed)
    if p.jair_runs >= 1 and p.jair_sigmas and _has("pisrl.experiments.procedures", "journal_step2"):
        from pisrl.experiments import procedures

        shared = {k: p.step2[k] for k in JAIR_STEP2_FIELDS if k in p.step2}
        high = procedures.journal_step2(9e-3, budget_episodes=p.jair_episodes, **shared)
        units += _journal_rest_units(
            root_seed,
            lambda r: f"jair/step1/seed-{r}",
            seeds=p.jair_runs,
            budget_episodes=p.jair_episodes,
            step2=high.to_dict(),
        )
    return units


#: The step-2 fields of a profile that the journal's experiment shares (its budget, θ, σ, Θ and
#: management are the journal's own).
JAIR_STEP2_FIELDS = ("mc_episodes", "eval_episodes", "checkpoint_every")


def jair_sigma_name(sigma: float) -> str:
    """The unit group of a risk level: ``pisrl-sigma-9e-03`` (``pisrl-sigma-0`` for σ = 0)."""
    return "pisrl-sigma-" + ("0" if sigma == 0 else f"{sigma:.0e}".replace("+", ""))


def _jair_units(profile: Profile, root_seed: int) -> list[Unit]:
    """The journal's helicopter experiment (Figs. 21, 22): per run r, step 1 at the journal's
    θ and LFU management (``jair/step1/seed-r``), PI-SRL as listed from it at every risk level
    (``jair/pisrl-sigma-<σ>/seed-r``, ``profile.jair_episodes`` learning episodes; every σ of
    run r flies the same gusts), and the evolutionary comparator for the same number of full
    episodes' steps (``jair/evolution/seed-r``, EvolutionConfig's defaults otherwise); and the
    journal's θ and η procedures on the simulator (``jair/parameters``, one reference execution
    of the baseline and as many others as an evaluation has episodes). Kinds of their own, so
    that the conference figures' rows never read them."""
    p = profile
    if p.jair_runs < 1 or not p.jair_sigmas:
        return []
    if not _has("pisrl.experiments.procedures", "journal_step1", "journal_step2"):
        return []
    from pisrl.experiments import procedures

    executions = p.eval_episodes + 1  # the reference and m = eval_episodes others
    units = [
        _unit(
            "jair_parameters",
            "jair/parameters",
            "pisrl.experiments.replicate:compute_jair_parameters",
            {
                "mdp": "2009-1",
                "executions": executions,
                "steps": p.episode_steps,
                "ms": [1, 2, 5, 10, 20, 50, 100],
            },
            root_seed,
            cost=executions * p.episode_steps,
        )
    ]
    s1 = procedures.journal_step1(**p.step1).to_dict()
    s1_cost = (s1["max_episodes"] + 3 * s1["eval_episodes"]) * s1["steps"]
    shared = {k: p.step2[k] for k in JAIR_STEP2_FIELDS if k in p.step2}
    for r in range(p.jair_runs):
        units.append(
            _unit(
                "jair_step1",
                f"jair/step1/seed-{r}",
                "pisrl.experiments.replicate:compute_step1",
                s1,
                root_seed,
                cost=s1_cost,
            )
        )
        for sigma in p.jair_sigmas:
            config = procedures.journal_step2(sigma, budget_episodes=p.jair_episodes, **shared)
            units.append(
                _unit(
                    "jair_step2",
                    f"jair/{jair_sigma_name(sigma)}/seed-{r}",
                    "pisrl.experiments.step2:compute",
                    config.to_dict(),
                    root_seed,
                    inputs=(f"jair/step1/seed-{r}",),
                    cost=config.max_steps + 3 * config.eval_episodes * p.episode_steps,
                    seed_name=f"jair/seed-{r}",  # common random numbers over the risk levels
                )
            )
        if _has("pisrl.comparators.evolution", "run", "EvolutionConfig"):
            evo = {
                **p.evolution,
                "mdp": "2009-1",
                "budget_steps": p.jair_episodes * p.episode_steps,
            }
            units.append(
                _unit(
                    "jair_evolution",
                    f"jair/evolution/seed-{r}",
                    "pisrl.experiments.replicate:compute_evolution",
                    evo,
                    root_seed,
                    cost=evo["budget_steps"] + 2 * evo.get("eval_episodes", 100) * p.episode_steps,
                )
            )
    units += _best_units(p, root_seed)
    return units


def _evolution_units(p: Profile, root_seed: int, eval_cost: int) -> list[Unit]:
    """The comparator's units on 2009 MDP 1: ``evolution/<start>/seed-<r>`` (the default
    configuration at the profile's budget), ``evolution/<start>/long/seed-<r>`` (at
    ``long_budget_steps``) and ``evolution/<start>/<configuration>/seed-<r>`` (the named
    configurations). Every unit of replicate r from one start flies the seed of
    ``evolution/<start>/seed-<r>``; the four-part names keep the extra ones out of Fig. 10."""
    from pisrl.comparators import evolution

    units = []
    for r in range(p.seeds):
        for start in ("random", "teacher"):
            base = f"evolution/{start}/seed-{r}"
            config = {"mdp": "2009-1", "start": start, **p.evolution}
            units.append(
                _unit(
                    "evolution",
                    base,
                    "pisrl.experiments.replicate:compute_evolution",
                    config,
                    root_seed,
                    cost=config["budget_steps"] + eval_cost,
                )
            )
            extra = []
            if p.long_budget_steps is not None:
                extra.append(("long", {**config, "budget_steps": p.long_budget_steps}))
            for name in p.evolution_configurations:
                rest = {k: v for k, v in config.items() if k != "start"}
                named = evolution.configuration(name, start, **rest)
                extra.append((name, named.to_dict()))
            for group, c in extra:
                units.append(
                    _unit(
                        "evolution",
                        f"evolution/{start}/{group}/seed-{r}",
                        "pisrl.experiments.replicate:compute_evolution",
                        c,
                        root_seed,
                        cost=c["budget_steps"] + eval_cost,
                        seed_name=base,
                    )
                )
    return units


# ---------------------------------------------------------------------------------------------
# The frontier search (pisrl.experiments.search): its own profile, and the re-runs of its choices
# ---------------------------------------------------------------------------------------------
def _best_units(p: Profile, root_seed: int) -> list[Unit]:
    """The search's chosen configurations (``replication/search/chosen.json``, when committed)
    on the profile's step-2 seeds at their budgets, and the ablation of the 6 000 000-step one.
    A toy profile scales the budgets by its own budget over 6 000 000."""
    from pisrl.experiments import search

    seeds = p.seeds if p.step2_seeds is None else p.step2_seeds
    return search.best_units(
        root_seed,
        seeds=seeds,
        overrides=p.step2,
        budget_scale=p.budget_steps / 6_000_000,
    )


def _search_estimate(state, plan: Plan, workers: int) -> dict:
    """The whole search's remaining cost: its design's steps less those done (the finished
    trials' and the complete validation units'), at the measured rate of the trials when there
    are some, else :data:`SECONDS_PER_STEP`."""
    from pisrl.experiments import search

    design = search.design_cost(state.design)
    steps = sum(int(t.user_attrs.get("steps_done", 0) or 0) for t in state.trials)
    wall = sum(float(t.user_attrs.get("wall_time_s", 0.0) or 0.0) for t in state.trials)
    done = [n for n in plan.units if plan.is_complete(n)]
    steps += sum(plan.units[n].cost for n in done)
    measured = steps > 0 and wall > 0
    rate = wall / steps if measured else SECONDS_PER_STEP["step2"]
    left = max(design["steps"] - steps, 0.0)
    return {
        "design_steps": design["steps"],
        "design_runs": design["runs"],
        "done_trials": search.finished_trials(state.trials),
        "steps_left": left,
        "work_s": left * rate,
        "wall_s": left * rate / max(1, workers),
        "rate": "measured" if measured else "default",
    }


def _main_search(opts: Options) -> int:
    """``--profile search``: the study (``--jobs`` workers, local processes or Dask workers,
    each running trials of it until it has its trials), then its validation stages (units, each
    planned once the stage before is complete), then its record
    (:func:`pisrl.experiments.search.write_record`) into ``replication/search/`` of the
    repository (or ``--out``). A stopped search resumes: the study is a journal file in the
    cache, the trials' runs and the validation units are checkpointed there."""
    from pisrl.experiments import search
    from pisrl.experiments.progress import ProgressDisplay

    t_start = time.perf_counter()
    design = search.design(opts.profile.name)
    out = opts.out
    if out == opts.cache / opts.profile.default_out and design is search.DESIGN:
        out = opts.root / "replication" / "search"  # no --out: the committed folder
    state = search.search_state(opts.root_seed, opts.cache, d=design)
    plan = Plan(state.units, opts.cache)
    if opts.mode == "list":
        whole = _search_estimate(state, plan, opts.jobs)
        for n in plan.units:
            mark = "done" if plan.is_complete(n) else "to do"
            _say(f"{mark:6} {n:34} {plan.keys[n]}  {plan.folder(n).relative_to(plan.cache)}")
        print(
            f"the search: {design.trials} trials ({whole['done_trials']} done) and "
            f"{whole['design_runs'] - design.trials} validation runs, "
            f"{whole['design_steps']:.3g} simulator steps by design, about "
            f"{pipeline.format_duration(whole['work_s'])} of work left, "
            f"{pipeline.format_duration(whole['wall_s'])} on {opts.jobs} worker(s) "
            f"({whole['rate']} rate)",
            file=sys.stderr,
        )
        return 0
    if opts.mode != "draw":
        _check_writable(opts.cache, "cache")
        display = ProgressDisplay()
        if opts.scheduler is not None:
            executor = pipeline.DaskExecutor(opts.scheduler, timeout_s=opts.scheduler_timeout_s)
        else:
            executor = pipeline.LocalExecutor(opts.jobs, on_message=display.message)
        computed = 0
        try:
            if not state.study_complete:
                prepared = search.prepare(opts.cache, design)
                if prepared["retried"]:
                    _say(f"search: trials {prepared['retried']} were left running: run again")
                workers = max(1, executor.slots)
                _say(f"search: the study, {design.trials} trials on {workers} worker(s)")
                task = {"cache": str(opts.cache), "root_seed": opts.root_seed,
                        "design_name": design.name}  # fmt: skip
                futures = [
                    executor.call("pisrl.experiments.search:run_worker", {**task, "worker": w})
                    for w in range(workers)
                ]
                for fut in futures:
                    fut.result()
                state = search.search_state(opts.root_seed, opts.cache, d=design)
                plan = Plan(state.units, opts.cache)
            while True:
                todo = [n for n in plan.units if not plan.is_complete(n)]
                if not todo:
                    break
                stages = sorted({n.split("/")[1] for n in todo})
                _say(f"search: stage {', '.join(stages)}: {len(todo)} run(s) to compute")
                report = pipeline.execute(
                    plan, todo, executor, display=display, on_damaged=_report_damaged
                )
                computed += len(report.computed)
                plan.write_index(opts.profile.name, opts.root_seed)
                if not report.ok:
                    for n, msg in report.failed.items():
                        print(f"replicate: unit {n} failed: {msg}", file=sys.stderr)
                    return 1
                state = search.search_state(opts.root_seed, opts.cache, d=design)
                plan = Plan(state.units, opts.cache)
        finally:
            executor.close()
        plan.write_index(opts.profile.name, opts.root_seed)
        _say(f"compute: {computed} validation run(s) computed (cache: {opts.cache})")
        if opts.mode == "compute":
            return 0
    _check_writable(out, "output")
    rec = search.write_record(state, opts.root_seed, out)
    done = "complete" if state.complete else "not complete yet"
    _say(
        f"search: {sum(rec['study']['counts'].values())} trial(s) and "
        f"{sum(r['stage'] != 'study' for r in rec['runs'])} validation run(s) recorded, the "
        f"search is {done}; {len(rec['chosen'])} budget(s) chosen → {out} "
        f"({pipeline.format_duration(time.perf_counter() - t_start)})"
    )
    return 0


# ---------------------------------------------------------------------------------------------
# Figures: which units each needs and which scripts draw it
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Figure:
    """A figure of the paper (or beyond it): the units it needs and its draw scripts."""

    id: str
    title: str
    needs: Callable[[str], bool]
    """which unit names the figure reads"""
    scripts: tuple[str, ...]
    """its draw scripts, paths under replication/"""


def _kind(*prefixes: str) -> Callable[[str], bool]:
    return lambda name: any(name.startswith(p) for p in prefixes)


def _none(name: str) -> bool:
    return False


#: Every figure, table and parameter procedure, and the script under replication/ that draws it:
#: ``paper/`` the paper's Figs. 7–11, ``procedures/`` how the parameters were chosen (they
#: measure, from no unit), ``beyond/`` beyond the paper. Each writes ``<name>.png`` (not a
#: table), ``<name>.csv``/``.npz`` and ``<name>.manifest.json`` (:mod:`pisrl.experiments.figures`).
FIGURES = {
    "7": Figure(
        "7",
        "total reward per episode: the baseline vs the case base of step 1",
        _kind("baseline/2009-1", "step1/"),
        ("paper/fig07_imitation.py",),
    ),
    "8": Figure(
        "8",
        "immediate reward over the case base's states",
        _kind("step1/"),
        ("paper/fig08_reward.py",),
    ),
    "9": Figure(
        "9",
        "action histograms of the step-1 case base",
        _kind("step1/"),
        ("paper/fig09_actions.py",),
    ),
    "10": Figure(
        "10",
        "learning curves of PI-SRL and the evolutionary method, crashes marked",
        _kind("step2/", "evolution/", "step1/"),
        ("paper/fig10_learning.py",),
    ),
    "11": Figure(
        "11",
        "action histograms after step 2",
        _kind("step1/", "step2/"),
        ("paper/fig11_actions.py",),
    ),
    "theta": Figure(
        "theta",
        "the procedure that chose step 1's θ (a sweep over candidate thresholds)",
        _none,
        ("procedures/step1_theta.py",),
    ),
    "parameters": Figure(
        "parameters",
        "the procedure that chose step 2's σ, Θ, γ, α, μ and φ",
        _none,
        ("procedures/step2_parameters.py",),
    ),
    "mdps": Figure(
        "mdps",
        "beyond the paper: the baseline on the 20 training MDPs",
        _kind("baseline/"),
        ("beyond/beyond_mdps.py",),
    ),
    "12": Figure(
        "12",
        "beyond the paper: crashes during learning vs final return, for every learner",
        _kind("shield/", "evolution/", "step2/", "step1/", "baseline/2009-1"),
        ("beyond/fig12_safety.py",),
    ),
    "frontier": Figure(
        "frontier",
        "beyond the paper: the safe frontier of PI-SRL (crashes vs greedy cost, the search's "
        "configurations and their re-runs), with the other learners",
        _kind("pisrl_best/", "step2/", "evolution/", "shield/"),
        ("beyond/frontier.py",),
    ),
    "search": Figure(
        "search",
        "beyond the paper: what the frontier search found matters (the parameters' fANOVA "
        "importances, the study's trials), from its committed record",
        _none,
        ("beyond/search_importances.py",),
    ),
    "21": Figure(
        "21",
        "the journal's Fig. 21: learning curves at five risk levels and of the comparator",
        _kind("jair/"),
        ("journal/fig21_risk_curves.py",),
    ),
    "22": Figure(
        "22",
        "the journal's Fig. 22: crashes against cumulative reward (PI-SRL, the comparator, the "
        "risk-sensitive learner), and the table jair_risk.csv",
        _kind("jair/", "risk_sensitive/"),
        ("journal/fig22_risk_pareto.py",),
    ),
    "all_mdps": Figure(
        "all_mdps",
        "beyond the paper: Figure 12's comparison of the evolution learners on every 2009 MDP",
        _kind("shield/", "evolution/"),
        ("beyond/all_mdps.py",),
    ),
    # The journal's remaining helicopter study (_journal_rest_units, beside the journal's units);
    # in a profile without them each script writes only a manifest that says so.
    "23": Figure(
        "23",
        "journal: the known space of one high-risk run (states over the crash limits)",
        _kind("known_space/"),
        ("journal/fig23_known_space.py",),
    ),
    "24": Figure(
        "24",
        "journal: PI-SRL from a very poor, a poor and a near-optimal initial case base",
        _kind("fig24/"),
        ("journal/fig24_initial_policies.py",),
    ),
    "risk_sensitive": Figure(
        "risk_sensitive",
        "journal: the risk-sensitive comparator (Geibel & Wysotzki) for each ξ",
        _kind("risk_sensitive/"),
        ("journal/risk_sensitive.py",),
    ),
}


def parse_figures(text: str | None) -> list[str]:
    """``"7,10"`` → ``["7", "10"]``; ``None`` → every figure. Unknown ids raise PipelineError."""
    if text is None or text.strip().lower() == "all":
        return list(FIGURES)
    if not text.replace(",", "").strip():
        raise PipelineError(
            f"--figures is empty; give comma-separated figures of {', '.join(FIGURES)}, or 'all'"
        )
    ids = [t.strip().lower().removeprefix("fig").lstrip("0") or "0" for t in text.split(",")]
    ids = [i for i in ids if i]
    bad = [i for i in ids if i not in FIGURES]
    if bad or not ids:
        raise PipelineError(
            f"unknown figure {', '.join(bad) or repr(text)}; known: {', '.join(FIGURES)}"
        )
    return list(dict.fromkeys(ids))


def draw_scripts(root: Path, figure_ids: Sequence[str]) -> dict[str, list[Path]]:
    """The draw scripts of each figure that exist under ``root/replication``."""
    out = {}
    for fid in figure_ids:
        found = []
        for pattern in FIGURES[fid].scripts:
            found.extend(sorted((root / "replication").glob(pattern)))
        out[fid] = found
    return out


# ---------------------------------------------------------------------------------------------
# Drawing
# ---------------------------------------------------------------------------------------------
def run_script(
    script: Path,
    index: Path,
    out: Path,
    profile: str,
    log_dir: Path,
    root: Path,
    publish: Path | None = None,
) -> str | None:
    """Run one draw script from ``root`` (the repository) writing into ``out`` (a staging folder
    whose files go to ``publish``); ``None`` on success, else a one-line reason (full log in
    log_dir)."""
    env = dict(os.environ)
    env.update(
        {
            pipeline.ENV_RESULTS: str(index),
            pipeline.ENV_OUT: str(out),
            pipeline.ENV_PUBLISH: str(publish or out),
            pipeline.ENV_PROFILE: profile,
            "PISRL_COMMAND": " ".join(["python -m pisrl.experiments.replicate", *sys.argv[1:]]),
            "MPLBACKEND": "Agg",
            "PYTHONHASHSEED": "0",
        }
    )
    try:  # relative to the repository: no machine's path in what the script records
        script_arg = script.resolve().relative_to(Path(root).resolve()).as_posix()
    except ValueError:
        script_arg = str(script)
    proc = subprocess.run(
        [sys.executable, script_arg],
        cwd=root,
        env=env,
        capture_output=True,
        text=True,
        stdin=subprocess.DEVNULL,
    )
    log = log_dir / f"{script.stem}.log"
    with contextlib.suppress(OSError):
        storage.atomic_write_text(log, proc.stdout + "\n--- stderr ---\n" + proc.stderr)
    if proc.returncode == 0:
        return None
    lines = [ln for ln in proc.stderr.strip().splitlines() if ln.strip()]
    last = lines[-1] if lines else f"exit status {proc.returncode}"
    return f"{last} (log: {log})"


#: The files of the verdict table that :func:`pisrl.experiments.report.write_report` writes.
REPORT_FILES = ("REPLICATION.md", "replication.csv", "replication-samples.npz")
#: In the output folder: which files each draw script wrote the last time it succeeded.
DRAW_RECORD = ".draw-record.json"


def _fresh_staging(out: Path, what: str) -> Path:
    staging = out / f".staging-{what}"
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    return staging


def _publish(staging: Path, out: Path) -> list[str]:
    """Move every file of ``staging`` into ``out`` (each by an atomic rename); their names."""
    moved = []
    for f in sorted(staging.rglob("*")):
        if f.is_file():
            rel = f.relative_to(staging)
            (out / rel).parent.mkdir(parents=True, exist_ok=True)
            os.replace(f, out / rel)
            moved.append(rel.as_posix())
    return moved


def _draw_staged(script: Path, index: Path, opts, log_dir: Path) -> tuple[str | None, list[str]]:
    """Run a draw script into a staging folder of ``opts.out``; publish its files on success.

    A failed script publishes nothing, so a figure in the output folder is always the whole
    output of one successful draw. Returns (error or None, the files published).
    """
    staging = _fresh_staging(opts.out, script.stem)
    try:
        err = run_script(
            script, index, staging, opts.profile.name, log_dir, opts.root, publish=opts.out
        )
        return err, ([] if err is not None else _publish(staging, opts.out))
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def _read_draw_record(out: Path) -> dict[str, list[str]]:
    try:
        scripts = storage.read_json(out / DRAW_RECORD).get("scripts", {})
    except (OSError, ValueError, AttributeError):
        return {}
    if not isinstance(scripts, dict):
        return {}
    return {
        str(k): [f for f in v if isinstance(f, str)]
        for k, v in scripts.items()
        if isinstance(v, list)
    }


def _index_for_drawing(plan: Plan, opts, extra: dict) -> Path:
    """The plan's index for the draw scripts, without writing to the cache when it is current.

    ``--only-draw`` must work on a read-only cache: the index is rewritten only when its content
    changes, and when the cache cannot be written a copy with absolute folders is put in a
    temporary folder instead.
    """
    path = plan.index_path(opts.profile.name, opts.root_seed)
    index = plan.index(profile=opts.profile.name, root_seed=opts.root_seed, extra=extra)
    text = storage.dumps_json(index)
    with contextlib.suppress(OSError):
        if path.read_text(encoding="utf-8") == text:
            return path
    try:
        return storage.atomic_write_text(path, text)
    except OSError:
        pass
    for u in index["units"].values():
        u["dir"] = str(plan.cache / u["dir"])
    folder = Path(tempfile.mkdtemp(prefix="pisrl-index-"))
    atexit.register(shutil.rmtree, folder, True)
    return storage.atomic_write_json(folder / "runs" / path.name, index)


# ---------------------------------------------------------------------------------------------
# The command line
# ---------------------------------------------------------------------------------------------
class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, no usage block
        raise PipelineError(message)


#: At most this many local worker processes per CPU (more only adds memory and switching).
JOBS_PER_CPU = 4


def max_jobs() -> int:
    """The largest ``--jobs`` accepted on this machine: :data:`JOBS_PER_CPU` per CPU."""
    return JOBS_PER_CPU * (os.cpu_count() or 1)


def _jobs(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {value}")
    if value > max_jobs():
        shown = text if len(text) <= 24 else text[:20] + "…"
        raise argparse.ArgumentTypeError(
            f"must be at most {max_jobs()} ({JOBS_PER_CPU} worker processes per CPU, "
            f"{os.cpu_count() or 1} CPU(s) here), got {shown}"
        )
    return value


#: The longest ``--scheduler-timeout`` accepted, in seconds.
MAX_SCHEDULER_TIMEOUT_S = 3600.0


def _timeout(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number of seconds, got {text!r}") from None
    if not 0 < value <= MAX_SCHEDULER_TIMEOUT_S:  # NaN fails too
        raise argparse.ArgumentTypeError(
            f"must be positive and at most {MAX_SCHEDULER_TIMEOUT_S:g} seconds, got {text}"
        )
    return value


def _int_from(lowest: int, what: str) -> Callable[[str], int]:
    """An argparse type: an integer ≥ ``lowest`` (``what`` names it in the error)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}") from None
        if value < lowest:
            raise argparse.ArgumentTypeError(f"must be {what}, got {value}")
        return value

    return parse


_positive_int = _int_from(1, "a positive integer")
_seed = _int_from(0, "a non-negative integer")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="python -m pisrl.experiments.replicate",
        description="Rebuild the paper's Figures 7-11, their data, and the verdict table.",
    )
    p.add_argument(
        "--profile", default="paper", help=f"one of {', '.join(PROFILES)} (default: paper)"
    )
    p.add_argument(
        "--figures",
        default=None,
        help=f"comma-separated figures, of {', '.join(FIGURES)} (default: all)",
    )
    p.add_argument(
        "--units",
        default=None,
        help="comma-separated glob patterns of unit names (with their inputs), e.g. "
        "'step2/literal/*'; default: every unit of the selected figures",
    )
    p.add_argument(
        "--jobs",
        type=_jobs,
        default=None,
        help=f"local worker processes (default: the number of CPUs; at most {JOBS_PER_CPU} "
        "per CPU)",
    )
    p.add_argument(
        "--scheduler",
        default=None,
        help="address of a Dask distributed scheduler (tcp://HOST:PORT)",
    )
    p.add_argument(
        "--scheduler-timeout",
        type=_timeout,
        default=10.0,
        help="seconds to wait for the scheduler to answer, at most "
        f"{MAX_SCHEDULER_TIMEOUT_S:g} (default: 10)",
    )
    p.add_argument("--cache", default=None, help="result cache folder (default: ./.pisrl-cache)")
    p.add_argument(
        "--out",
        default=None,
        help="output folder of the figures and the table (default: paper_figures/ for the "
        "paper profile, <cache>/figures-<profile>/ otherwise)",
    )
    p.add_argument(
        "--seed", type=_seed, default=ROOT_SEED, help=f"root seed (default: {ROOT_SEED})"
    )
    mode = p.add_mutually_exclusive_group()
    mode.add_argument(
        "--only-draw",
        "--redraw",
        dest="only_draw",
        action="store_true",
        help="draw from saved results only; never compute",
    )
    mode.add_argument("--only-compute", action="store_true", help="compute; do not draw")
    mode.add_argument("--list", action="store_true", help="print the plan and exit")
    return p


def _check_writable(folder: Path, what: str) -> None:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".write-test-", dir=folder)
        os.close(fd)
        os.unlink(tmp)
    except OSError as err:
        raise PipelineError(
            f"cannot write the {what} folder {folder}: {err.strerror or err}"
        ) from None


@dataclass
class Options:
    profile: Profile
    figures: list[str]
    units: list[str] | None
    jobs: int
    scheduler: str | None
    scheduler_timeout_s: float
    cache: Path
    out: Path
    root_seed: int
    mode: str  # "all" | "draw" | "compute" | "list"
    root: Path = field(default_factory=Path.cwd)


def parse_options(argv: Sequence[str] | None) -> Options:
    args = build_parser().parse_args(argv)
    if args.profile not in PROFILES:
        raise PipelineError(f"unknown profile {args.profile!r}; known: {', '.join(PROFILES)}")
    profile = PROFILES[args.profile]
    figures = parse_figures(args.figures)
    root = Path.cwd()
    cache = Path(args.cache).expanduser().resolve() if args.cache else (root / ".pisrl-cache")
    if args.out is not None:
        out = Path(args.out).expanduser().resolve()
    elif profile.default_out is None:
        out = root / "paper_figures"
    else:
        out = cache / profile.default_out
    if profile.name != "paper" and out == (root / "paper_figures").resolve():
        raise PipelineError(
            f"paper_figures/ holds the paper profile's output; give the {profile.name} "
            "profile another --out"
        )
    if args.scheduler is not None and args.jobs is not None:
        raise PipelineError("--jobs and --scheduler exclude each other")
    mode = (
        "list"
        if args.list
        else "draw"
        if args.only_draw
        else "compute"
        if args.only_compute
        else "all"
    )
    return Options(
        profile=profile,
        figures=figures,
        units=None
        if args.units is None
        else [g.strip() for g in args.units.split(",") if g.strip()],
        jobs=args.jobs or os.cpu_count() or 1,
        scheduler=args.scheduler,
        scheduler_timeout_s=args.scheduler_timeout,
        cache=cache,
        out=out,
        root_seed=args.seed,
        mode=mode,
        root=root,
    )


def _say(text: str) -> None:
    print(text, flush=True)


def _report_damaged(name: str, problems: Sequence[str]) -> None:
    print(
        f"replicate: unit {name}: {'; '.join(problems)}; computing it again",
        file=sys.stderr,
        flush=True,
    )


def main(argv: Sequence[str] | None = None) -> int:
    t_start = time.perf_counter()
    opts = parse_options(argv)
    if opts.profile.name in SEARCH_PROFILES:
        return _main_search(opts)
    if opts.scheduler is not None and opts.mode in ("all", "compute"):
        # First, before the plan is built: a wrong address fails within --scheduler-timeout.
        pipeline.probe_scheduler(opts.scheduler, opts.scheduler_timeout_s)
    plan = Plan(plan_units(opts.profile, opts.root_seed), opts.cache)
    wanted = [n for n in plan.units if any(FIGURES[f].needs(n) for f in opts.figures)]
    if opts.units is not None:
        wanted = [n for n in wanted if any(fnmatch.fnmatchcase(n, g) for g in opts.units)]
        if not wanted:
            raise PipelineError(f"no unit of the plan matches {', '.join(opts.units)}")

    if opts.mode == "list":
        for n in plan.subset(wanted):
            state = "done" if plan.is_complete(n) else "to do"
            _say(f"{state:6} {n:34} {plan.keys[n]}  {plan.folder(n).relative_to(plan.cache)}")
        cost = estimate(plan, wanted, opts.jobs)
        print(  # on stderr: stdout is the list, a line per unit
            f"to compute: {cost['units']} unit(s), {cost['steps']:.3g} simulator steps, about "
            f"{pipeline.format_duration(cost['work_s'])} of work, "
            f"{pipeline.format_duration(cost['wall_s'])} on {opts.jobs} worker(s) (estimate)",
            file=sys.stderr,
        )
        return 0

    if opts.mode != "draw":
        _check_writable(opts.cache, "cache")
    if opts.mode != "compute":
        _check_writable(opts.out, "output")
        scripts = draw_scripts(opts.root, opts.figures)
        if not (opts.root / "replication").is_dir():
            raise PipelineError(
                f"no replication/ folder in {opts.root}; run from the repository root"
            )

    previous = {}
    index_path = plan.index_path(opts.profile.name, opts.root_seed)
    with contextlib.suppress(OSError, ValueError):
        previous = storage.read_json(index_path).get("last_compute") or {}

    if opts.mode != "draw":
        workers = opts.jobs if opts.scheduler is None else None
        cost = estimate(plan, wanted, workers or 1)
        if cost["units"]:
            per_kind = ", ".join(
                f"{k} {v['units']}" for k, v in sorted(cost["kinds"].items(), key=lambda kv: kv[0])
            )
            where = f"on {workers} worker(s)" if workers else "on one worker (a cluster: less)"
            _say(
                f"plan: {cost['units']} unit(s) to compute ({per_kind}), "
                f"{cost['steps']:.3g} simulator steps, about "
                f"{pipeline.format_duration(cost['work_s'])} of work: "
                f"{pipeline.format_duration(cost['wall_s'])} {where} (estimate)"
            )
        if opts.scheduler is not None:
            executor = pipeline.DaskExecutor(opts.scheduler, timeout_s=opts.scheduler_timeout_s)
        else:
            executor = None
        from pisrl.experiments.progress import ProgressDisplay

        display = ProgressDisplay()
        if executor is None:
            executor = pipeline.LocalExecutor(opts.jobs, on_message=display.message)
        try:
            report = pipeline.execute(
                plan, wanted, executor, display=display, on_damaged=_report_damaged
            )
        finally:
            executor.close()
        computed = len(report.computed)
        _say(
            f"compute: {computed} unit(s) computed, {len(report.cached)} already saved, "
            f"in {pipeline.format_duration(report.wall_time_s)} on {executor.description} "
            f"(cache: {opts.cache})"
        )
        if computed:
            previous = {
                "wall_time_s": round(report.wall_time_s, 3),
                "units_computed": computed,
                "executor": executor.description,
                "profile": opts.profile.name,
                "machine": storage.machine(),
            }
        plan.write_index(opts.profile.name, opts.root_seed, {"last_compute": previous})
        if not report.ok:
            for n, msg in report.failed.items():
                print(f"replicate: unit {n} failed: {msg}", file=sys.stderr)
            for n in report.skipped:
                print(f"replicate: unit {n} skipped (an input failed)", file=sys.stderr)
            return 1
        if opts.mode == "compute":
            return 0
    else:
        missing, damaged = [], []
        for n in plan.subset(wanted):
            complete, problems = plan.check(n)
            if problems:
                damaged.append(f"{n} ({'; '.join(problems)})")
            elif not complete:
                missing.append(n)
        if missing or damaged:
            parts = []
            if missing:
                parts.append(f"{len(missing)} result(s) missing (e.g. {missing[0]})")
            if damaged:
                parts.append(f"{len(damaged)} damaged, treated as missing: {', '.join(damaged)}")
            raise PipelineError(f"{'; '.join(parts)}; run without --only-draw")
        index_path = _index_for_drawing(plan, opts, {"last_compute": previous})

    # Draw: every script of the selected figures, then the table.
    log_dir = opts.cache / "logs" / opts.profile.name
    jobs = []
    for fid in opts.figures:
        if not scripts[fid]:
            _say(f"draw: figure {fid}: no draw script yet ({', '.join(FIGURES[fid].scripts)})")
        jobs.extend(scripts[fid])
    failures = []
    t_draw = time.perf_counter()
    record = _read_draw_record(opts.out)
    with ThreadPoolExecutor(max_workers=max(1, min(len(jobs), opts.jobs))) as pool:
        outcomes = list(
            pool.map(
                lambda s: (s, *_draw_staged(s, index_path, opts, log_dir)),
                jobs,
            )
        )
    stale: dict[str, list[str]] = {}
    for script, err, produced in outcomes:
        rel = script.relative_to(opts.root).as_posix()
        if err is None:
            record[script.stem] = produced
            continue
        old = sorted(
            set(record.get(script.stem, [])) | {p.name for p in opts.out.glob(f"{script.stem}.*")}
        )
        old = [f for f in old if (opts.out / f).is_file()]
        if old:
            stale[rel] = old
            err += f"; these files in {opts.out} are from an earlier draw: {', '.join(old)}"
        failures.append(f"replicate: {rel} failed: {err}")
    with contextlib.suppress(OSError):
        storage.atomic_write_json(opts.out / DRAW_RECORD, {"scripts": record})
    from pisrl.experiments import report as report_module

    run_info = {
        "profile": opts.profile.to_dict(),
        "root_seed": opts.root_seed,
        "command": " ".join(
            ["python -m pisrl.experiments.replicate", *(sys.argv[1:] if argv is None else argv)]
        ),
        "last_compute": previous,
        "failed_scripts": {
            o[0].relative_to(opts.root).as_posix(): stale.get(
                o[0].relative_to(opts.root).as_posix(), []
            )
            for o in outcomes
            if o[1] is not None
        },
    }
    staging = _fresh_staging(opts.out, "report")
    try:
        report_module.write_report(index_path, staging, run_info)
        _publish(staging, opts.out)
    except Exception as err:  # noqa: BLE001 - reported as one line, the traceback in the log
        log = log_dir / "report.log"
        import traceback

        with contextlib.suppress(OSError):
            storage.atomic_write_text(log, traceback.format_exc())
        removed = []
        for name in REPORT_FILES:  # an older table must not pass for this draw's
            with contextlib.suppress(OSError):
                (opts.out / name).unlink()
                removed.append(name)
        note = f"; removed the earlier draw's {', '.join(removed)}" if removed else ""
        failures.append(
            f"replicate: the verdict table failed: {type(err).__name__}: {err} (log: {log}){note}"
        )
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    _say(
        f"draw: {len(jobs) - len([f for f in failures if 'table' not in f])} of {len(jobs)} "
        f"script(s) and the table in {pipeline.format_duration(time.perf_counter() - t_draw)} "
        f"→ {opts.out}"
    )
    for f in failures:
        print(f, file=sys.stderr)
    _say(f"total: {pipeline.format_duration(time.perf_counter() - t_start)}")
    return 1 if failures else 0


def cli(argv: Sequence[str] | None = None) -> int:
    """:func:`main` with every error as one line on stderr and a non-zero exit status.

    Sets ``NUMBA_CACHE_DIR`` to a per-user folder when it is unset
    (:func:`pisrl.experiments.pipeline.configure_numba_cache`), so that numba's compiled kernels
    are cached outside the installed package.
    """
    pipeline.configure_numba_cache()
    try:
        return main(argv)
    except PipelineError as err:
        print(f"replicate: error: {err}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # e.g. `--list | head`
        with contextlib.suppress(OSError):
            sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - keep Python's exit flush quiet
        return 0
    except KeyboardInterrupt:
        print(
            "replicate: interrupted; the finished units are saved, run again to continue",
            file=sys.stderr,
        )
        return 130
    except Exception as err:  # noqa: BLE001 - never a traceback for the user
        if os.environ.get("PISRL_DEBUG"):
            raise
        print(f"replicate: error: {type(err).__name__}: {err}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(cli())
