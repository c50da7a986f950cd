"""The plan of a profile: every unit it computes, in a fixed order, and what they should cost.

:func:`plan_units` turns a :class:`~pisrl.experiments.profiles.Profile` into its units
(:class:`~pisrl.experiments.units.Unit`): the baseline on every MDP of the profile, step 1 and the
step-2 variants per replicate, the evolutionary comparator from both starts, the shielded learner
(:func:`pisrl.comparators.shield.plan_units`), the journal's experiment (Figs. 21–24) and the
frontier search's re-runs. Each unit names the compute function that runs it — the learner's own
``compute`` (``pisrl.experiments.step2:compute``, ``pisrl.comparators.evolution:compute`` …) —
its JSON configuration, its seed (from its name, :func:`~pisrl.experiments.units.unit_seed`; the
units that share gusts share a seed name) and the units it reads. The order never changes a
number. A learner that is not in the package has no units (:func:`_has`).

:func:`estimate` is the plan's cost before computing (the seconds a simulator step takes per kind
of unit, measured, or from :data:`SECONDS_PER_STEP`); :func:`search_estimate` the frontier
search's.

Imports: the pipeline's :mod:`pisrl.experiments.units` and :mod:`pisrl.experiments.cache`,
:mod:`pisrl.experiments.profiles`, :mod:`pisrl.experiments.storage`; the learners' modules are
imported inside the functions that plan their units (a plan is built without compiling a kernel).
"""

from __future__ import annotations

import contextlib
import importlib
import importlib.util
from collections.abc import Callable, Sequence

from pisrl.experiments import storage
from pisrl.experiments.cache import Plan
from pisrl.experiments.profiles import EPISODE_STEPS, SEARCH_PROFILES, Profile
from pisrl.experiments.units import PipelineError, Unit, unit_seed


# ---------------------------------------------------------------------------------------------
# The units of a profile
# ---------------------------------------------------------------------------------------------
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


def plan_units(profile: Profile, root_seed: int) -> list[Unit]:
    """Every unit of a profile, in a fixed order (the order never affects any number)."""
    p = profile
    if p.name in SEARCH_PROFILES:
        return []  # the study's trials are not units; see pisrl.experiments.cli
    units = []
    for mdp in p.baseline_mdps:
        units.append(
            _unit(
                "baseline",
                f"baseline/{mdp}",
                "pisrl.experiments.baseline:compute",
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
                    "pisrl.experiments.step1:compute",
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
    if _has("pisrl.experiments.generalization", "plan_units", "compute_transfer"):
        from pisrl.experiments import generalization

        units += generalization.plan_units(
            units,
            root_seed,
            transfer_mdps=p.transfer_mdps,
            transfer_episodes=p.transfer_episodes,
            learn_mdps=p.learn_mdps,
            learn_seeds=p.learn_seeds,
        )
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
                    "pisrl.comparators.evolution:compute",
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
                        "pisrl.comparators.evolution:compute",
                        c,
                        root_seed,
                        cost=c["budget_steps"] + eval_cost,
                        seed_name=base,
                    )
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
            "pisrl.experiments.procedures:compute_parameters",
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
                "pisrl.experiments.step1:compute",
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
                    "pisrl.comparators.evolution:compute",
                    evo,
                    root_seed,
                    cost=evo["budget_steps"] + 2 * evo.get("eval_episodes", 100) * p.episode_steps,
                )
            )
    units += _best_units(p, root_seed)
    return units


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


def _best_units(p: Profile, root_seed: int) -> list[Unit]:
    """The search's chosen configurations (``replication/search/chosen.json``, when committed)
    on the profile's step-2 seeds at their budgets, and the ablation of the 6 000 000-step one on
    its ablation seeds. A toy profile scales the budgets by its own budget over 6 000 000."""
    from pisrl.experiments import search

    seeds = p.seeds if p.step2_seeds is None else p.step2_seeds
    return search.best_units(
        root_seed,
        seeds=seeds,
        overrides=p.step2,
        ablation_seeds=min(p.ablation_seeds, seeds),
        budget_scale=p.budget_steps / 6_000_000,
    )


# ---------------------------------------------------------------------------------------------
# What the plan costs
# ---------------------------------------------------------------------------------------------
#: Seconds of one core per unit of cost (a simulator step) for each kind of unit;
#: :func:`estimate` prefers the rates of the units the cache holds. Measured on the paper
#: profile's complete run (806 units: the sum of each kind's ``timing.json`` wall times over the
#: sum of its planned steps, the groups of :data:`SECONDS_PER_STEP_BY_PREFIX` apart) on a 2-core
#: x86-64 machine with both workers busy. A kind's planned steps are full episodes, so kinds whose
#: episodes crash early (the risk-sensitive comparator, Fig. 24's very poor start) cost less per
#: planned step than per step flown.
SECONDS_PER_STEP = {
    "baseline": 2.1e-6,
    "step1": 7.6e-6,
    "step2": 8.8e-6,
    "evolution": 1.1e-6,
    "shield": 1.5e-6,
    "jair_step1": 6.0e-6,
    "jair_step2": 6.8e-6,
    "jair_evolution": 1.2e-6,
    "risk_sensitive": 1.6e-6,
    "fig24": 4.1e-6,
    "known_space": 7.3e-6,
    "initial": 1.3e-6,
    "jair_parameters": 15e-6,
    "transfer": 3.6e-6,
}

#: A kind with no finished unit in the cache takes the measured rate of its kin (the journal's
#: experiment runs the same learners in other configurations; not step 2, whose rate depends on
#: the case base's size, which θ = 0.3, η and σ change).
RATE_KIN = {"jair_step1": "step1", "jair_evolution": "evolution"}

#: Groups of units whose rate differs from the rest of their kind (seconds of one core per planned
#: step, measured like :data:`SECONDS_PER_STEP`), so that their finished units never set the rate
#: of the rest of their kind: the frontier's choice bounds its case base, the safety-shielded
#: learner and Fig. 24's poor start crash and fly the teacher's fallback often, and step 2
#: without the safety function crashes every episode within a few steps.
SECONDS_PER_STEP_BY_PREFIX = {
    # the choice's re-runs and ablation runs (6 000 000 and 30 000 000 steps; its bound of 27 566
    # cases keeps the case base small) and its runs on the sampled MDPs
    "pisrl_best/": 6.5e-6,
    "generalized/learn/pisrl/": 7.5e-6,
    "shield/safety": 11e-6,
    "fig24/poor/": 10e-6,
    "step2/literal-nosafety/": 1.2e-6,
    "step2/variant-nosafety/": 1.0e-6,
}


def rate_family(name: str) -> str:
    """The family of a unit whose rate is measured as one: its name without its seed and its MDP
    (``shield/envelope/2009-3/long/seed-0`` → ``shield/envelope/*/long``)."""
    parts = [p for p in name.split("/") if not p.startswith("seed-")]
    return "/".join("*" if _is_mdp(p) else p for p in parts)


def _is_mdp(part: str) -> bool:
    year, _, k = part.removeprefix("sampled-").partition("-")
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
    of its kind (the units of no group), else of its kind's kin (:data:`RATE_KIN`), else
    :data:`SECONDS_PER_STEP`.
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
            group = ("prefix", prefix) if prefix is not None else ("kind", u.kind)
            keys = [("family", rate_family(n)), group]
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


def search_estimate(state, plan: Plan, workers: int) -> dict:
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
