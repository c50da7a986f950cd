"""The generalized task (beyond the paper): every learner on MDPs the competition's sampler draws.

The competition scored an agent on MDPs drawn from a distribution of winds
(:func:`pisrl.sim.mdps.sample_mdp`), not on its training MDP. Two questions, two kinds of unit:

* **Transfer, flown without learning** (``generalized/transfer/<artefact>/seed-<r>``): the final
  artefact of a reported run on 2009 MDP 1 — a PI-SRL case base flown greedily with the teacher
  in its unknown states, an evolved controller flown alone, the shield's controller flown alone
  and inside its shield — or the teacher itself, flown on :data:`TRANSFER_MDPS` sampled 2009
  MDPs (``sampled-2009-0`` …, the sampler's own draws with seeds 0, 1, …: no training MDP among
  them) for :data:`TRANSFER_EPISODES` episodes each. Every unit flies the same gusts on the same
  MDP (the seed of the name ``generalized/transfer``: common random numbers), so an artefact's
  cost over the teacher's is paired episode by episode.
* **Learning on sampled MDPs** (``generalized/learn/<learner>/<mdp>/seed-<r>``): PI-SRL (the
  frontier search's 6 000 000-step choice), the comparator from the teacher and the shielded
  learner, each from scratch on the first :data:`LEARN_MDPS` of those MDPs, :data:`LEARN_SEEDS`
  seeds each: ordinary step-2, evolution and shield units with the configuration of the same
  learner's unit on MDP 1 but a sampled MDP (the three learners of one MDP and replicate fly the
  same gusts).

:func:`plan_units` adds both to a profile's plan.

:func:`compute_transfer` is the transfer unit; :func:`summarize_transfer` reduces a group of them
to the numbers of the table (crashed episodes, the MDPs with any crash, the cost over the
teacher's per MDP with its median and 95 % interval over MDPs, the teacher's share of the steps).

Imports: numpy, :mod:`pisrl.portable`, ``sim`` (helicopter, mdps), the case base, the comparators
and :mod:`pisrl.experiments` (evaluation, stats, storage).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from pisrl import portable
from pisrl.algorithm.casebase import CaseBase
from pisrl.comparators import evolution as ev
from pisrl.comparators import shield as sh
from pisrl.experiments import evaluation, stats, storage
from pisrl.experiments.pipeline import Unit, unit_seed
from pisrl.sim import helicopter, mdps
from pisrl.sim.helicopter import EPISODE_STEPS

#: sampled 2009 MDPs of the transfer (``sampled-2009-0`` … ``sampled-2009-49``)
TRANSFER_MDPS = 50
TRANSFER_EPISODES = 10
#: the first of those that every learner also learns on, and the seeds of each
LEARN_MDPS = 10
LEARN_SEEDS = 3
#: the seed name every transfer unit's gusts come from (the same episodes for every artefact)
GUST_SEED_NAME = "generalized/transfer"
ARTEFACTS = ("teacher", "case_base", "controller", "shielded")
RESULT_FORMAT = "pisrl.transfer"


def sampled_mdps(n: int = TRANSFER_MDPS) -> list[str]:
    """The names of the sampled MDPs: the sampler's draws with seeds 0 … n − 1."""
    return [mdps.sampled_name(2009, k) for k in range(n)]


def _gusts(seed: int, m: int, episodes: int) -> np.ndarray:
    """The gust normals of MDP number ``m`` (episodes, 6000, 6): the m-th child of the seed."""
    child = np.random.SeedSequence(seed).spawn(m + 1)[m]
    return portable.standard_normal(np.random.default_rng(child), (episodes, EPISODE_STEPS, 6))


def _flyer(config: Mapping, inputs: Mapping[str, str]):
    """The function that flies the artefact on (wind, gusts): (returns, crashed, assisted)."""
    artefact = config["artefact"]
    if artefact not in ARTEFACTS:
        raise ValueError(f"artefact must be one of {ARTEFACTS}, got {artefact!r}")
    if artefact == "teacher":
        if inputs:
            raise ValueError("the teacher's transfer unit reads no input")

        def fly(wind, gusts):
            e = evaluation.evaluate(None, 1.0, "teacher", gusts, wind=wind)
            return e.returns, e.crashed, np.ones(len(gusts))

        return fly
    if len(inputs) != 1:
        raise ValueError(f"a transfer unit of {artefact!r} reads one unit, got {sorted(inputs)}")
    folder = Path(next(iter(inputs.values())))
    source = storage.read_json(folder / "result.json")
    if artefact == "case_base":
        cb = CaseBase.load(folder / "case_base.npz")
        theta = float(source["identity"]["config"]["theta"])

        def fly(wind, gusts):
            e = evaluation.evaluate(cb, theta, "case_base", gusts, wind=wind)
            return e.returns, e.crashed, e.teacher_fraction

        return fly
    best = ev.load_best(folder)
    cls = sh.ShieldConfig if source.get("method") == "shield" else ev.EvolutionConfig
    run_config = cls.from_dict(source["config"])
    layout = ev.Layout(run_config.network, run_config.hidden, run_config.integral)
    if artefact == "controller":

        def fly(wind, gusts):
            thetas = np.repeat(best["theta"][None, :], len(gusts), 0)
            out = ev.fly(thetas, layout, helicopter.as_wind(wind), gusts)
            return out.returns, out.crashed, np.zeros(len(gusts))

        return fly
    if not isinstance(run_config, sh.ShieldConfig) or run_config.shield == "safety":
        raise ValueError("a shielded transfer flies an envelope shield's controller")
    shield = sh.Shield(run_config)

    def fly(wind, gusts):
        rows = [shield.fly(best["theta"], layout, helicopter.as_wind(wind), g) for g in gusts]
        returns = np.array([r[0] for r in rows])
        crashed = np.array([r[3] for r in rows], dtype=np.bool_)
        assisted = np.array([r[5] / r[2] for r in rows])  # the teacher's share of the steps
        return returns, crashed, assisted

    return fly


def compute_transfer(config: dict, seed: int, out_dir: Path, inputs: dict, progress) -> None:
    """The transfer unit: fly the artefact of ``config["artefact"]`` (read from the one input,
    none for the teacher) on every MDP of ``config["mdps"]`` for ``config["episodes"]`` episodes;
    writes ``transfer.npz`` (returns, crashed, assisted: (M, E) each; the teacher's share of the
    steps, or the shield's) and ``result.json``."""
    names = list(config["mdps"])
    for n in names:
        mdps.check_mdp(n, "mdps")
    episodes = int(config["episodes"])
    fly = _flyer(config, inputs)
    m_total = len(names)
    returns = np.zeros((m_total, episodes))
    crashed = np.zeros((m_total, episodes), dtype=np.bool_)
    assisted = np.zeros((m_total, episodes))
    for m, name in enumerate(names):
        r, c, a = fly(name, _gusts(seed, m, episodes))
        returns[m], crashed[m], assisted[m] = r, c, a
        if progress is not None:
            progress(m + 1, float(r.mean()), int(crashed[: m + 1].sum()), 0, m_total)
    storage.atomic_write_npz(
        Path(out_dir) / "transfer.npz",
        {"returns": returns, "crashed": crashed, "assisted": assisted, "mdps": np.array(names)},
    )
    storage.atomic_write_json(
        Path(out_dir) / "result.json",
        {
            "format": RESULT_FORMAT,
            "config": config,
            "seed": seed,
            "crashed_episodes": int(crashed.sum()),
            "mdps_with_a_crash": [names[m] for m in np.flatnonzero(crashed.any(axis=1))],
            "mean_return": float(returns.mean()),
        },
    )


#: transfer label → (the artefact, the name pattern of its source units: ``{r}`` the replicate)
SOURCES = {
    "pisrl-literal": ("case_base", "step2/literal/seed-{r}"),
    "pisrl-variant": ("case_base", "step2/variant/seed-{r}"),
    "pisrl-best-6M": ("case_base", "pisrl_best/6M/best/seed-{r}"),
    "pisrl-best-30M": ("case_base", "pisrl_best/30M/best/seed-{r}"),
    "evolution-teacher": ("controller", "evolution/teacher/seed-{r}"),
    "evolution-random": ("controller", "evolution/random/seed-{r}"),
    "shield-alone": ("controller", "shield/envelope/seed-{r}"),
    "shield": ("shielded", "shield/envelope/seed-{r}"),
}
#: learner → its unit on MDP 1, whose kind, compute and configuration it flies elsewhere
LEARNERS = {
    "pisrl": "pisrl_best/6M/best/seed-0",
    "evolution": "evolution/teacher/seed-0",
    "shield": "shield/envelope/seed-0",
}


def plan_units(
    planned: Sequence[Unit],
    root_seed: int,
    *,
    transfer_mdps: int = TRANSFER_MDPS,
    transfer_episodes: int = TRANSFER_EPISODES,
    learn_mdps: int = LEARN_MDPS,
    learn_seeds: int = LEARN_SEEDS,
) -> list[Unit]:
    """The generalized task's units over a plan's ``planned`` units: a transfer unit for the
    teacher and for every source unit of :data:`SOURCES` (and of the journal's risk levels,
    ``jair/pisrl-sigma-*``) the plan holds, and the learning units of :data:`LEARNERS` whose MDP-1
    unit it holds, each the same configuration on a sampled MDP."""
    if transfer_mdps < 1:
        return []
    by_name = {u.name: u for u in planned}
    names = sampled_mdps(transfer_mdps)
    config = {"mdps": names, "episodes": transfer_episodes}
    cost = float(transfer_mdps * transfer_episodes * EPISODE_STEPS)
    gust_seed = unit_seed(root_seed, GUST_SEED_NAME)
    units = [
        Unit("transfer", "generalized/transfer/teacher", "pisrl.experiments.generalization:"
             "compute_transfer", {"artefact": "teacher", **config}, gust_seed, (), cost)
    ]  # fmt: skip
    sources = dict(SOURCES)
    for u in planned:
        parts = u.name.split("/")
        if len(parts) == 3 and parts[0] == "jair" and parts[1].startswith("pisrl-sigma-"):
            sources[f"journal-{parts[1]}"] = ("case_base", f"jair/{parts[1]}/seed-{{r}}")
    for label, (artefact, pattern) in sources.items():
        r = 0
        while pattern.format(r=r) in by_name:
            source = pattern.format(r=r)
            units.append(
                Unit("transfer", f"generalized/transfer/{label}/seed-{r}",
                     "pisrl.experiments.generalization:compute_transfer",
                     {"artefact": artefact, "source": source, **config}, gust_seed, (source,),
                     cost)
            )  # fmt: skip
            r += 1
    for learner, reference in LEARNERS.items():
        if reference not in by_name:
            continue
        ref = by_name[reference]
        for mdp in names[:learn_mdps]:
            for r in range(learn_seeds):
                units.append(
                    Unit(ref.kind, f"generalized/learn/{learner}/{mdp}/seed-{r}", ref.compute,
                         {**ref.config, "mdp": mdp},
                         unit_seed(root_seed, f"generalized/learn/{mdp}/seed-{r}"), (), ref.cost)
                )  # fmt: skip
    return units


def load_transfer(folder: Path) -> dict[str, np.ndarray]:
    return storage.load_npz(
        Path(folder) / "transfer.npz", ("returns", "crashed", "assisted", "mdps"), "transfer"
    )


def summarize_transfer(
    runs: Sequence[Mapping[str, np.ndarray]], teacher: Mapping[str, np.ndarray], rng
) -> dict:
    """One artefact group on the sampled MDPs: ``runs`` (one :func:`load_transfer` per source
    run) beside ``teacher`` (the teacher's on the same episodes).

    Per MDP, the cost over the teacher's is the artefact's mean return over every run and episode
    over the teacher's mean return on the same episodes; the summary gives its median over the
    MDPs with a 95 % percentile-bootstrap interval (``rng``), the crashed episodes, the MDPs on
    which any episode crashed, and the mean assisted share (the teacher's steps)."""
    names = [str(n) for n in teacher["mdps"]]
    for r in runs:
        if [str(n) for n in r["mdps"]] != names:
            raise ValueError("every transfer run must fly the teacher's MDPs, in its order")
    returns = np.stack([r["returns"] for r in runs])  # (runs, M, E)
    crashed = np.stack([r["crashed"] for r in runs])
    assisted = np.stack([r["assisted"] for r in runs])
    teacher_mean = teacher["returns"].mean(axis=1)  # (M,)
    cost = returns.mean(axis=(0, 2)) / teacher_mean
    low, high = stats.bootstrap_ci(cost, rng, lambda a: np.median(a, axis=1))
    any_crash = crashed.any(axis=(0, 2))
    return {
        "runs": len(runs),
        "mdps": len(names),
        "episodes": int(crashed.size),
        "crashed_episodes": int(crashed.sum()),
        "mdps_with_a_crash": [names[m] for m in np.flatnonzero(any_crash)],
        "mdp_crash_fraction": float(any_crash.mean()),
        "cost_median": float(np.median(cost)),
        "cost_ci": [low, high],
        "cost_per_mdp": cost.tolist(),
        "assisted_mean": float(assisted.mean()),
    }
