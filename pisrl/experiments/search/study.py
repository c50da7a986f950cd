"""The frontier search's study on Optuna: trials, pruning, storage, workers.

One **trial** is one step-2 run of a point of :mod:`~pisrl.experiments.search.space` (its own
step 1 first, D17), with the safety function on, for the design's budget (:class:`Design`:
6 000 000 simulator steps), on the search's first seed (``search/seed-0``: every trial flies
the same gusts, common random numbers). Every 2 000 000 steps it evaluates its greedy case-base
policy on 20 fixed episodes (the same for every trial) and reports the cost over the teacher's
on them; the pruner stops the trials that are not in the best third of the trials reported at
2 000 000 steps (successive halving: :data:`PRUNER`). A trial that reaches the budget returns
its run's final greedy cost over the teacher's (50 fresh paired episodes), and its crashes
(Monte Carlo episodes included) are the sampler's constraint: at most :data:`CRASH_LIMIT`.

The sampler is TPE (multivariate, grouped for the conditional parameters, a constant liar for
the trials that run side by side, the crash constraint set by each trial), seeded per worker;
the study starts with the space's :data:`~pisrl.experiments.search.space.ANCHORS`. The study
lives in an Optuna journal file in the cache (``<cache>/search/study.journal``), so a stopped
search resumes, and several workers — local processes or Dask workers that see the cache — run
trials of it at once (:func:`run_worker`). Each trial's run keeps its files in
``<cache>/search/runs/<id>-seed-0/`` under a lock, checkpointed every 25 episodes, with its
reported values in ``rungs.json``: a trial interrupted by a stop is failed when the search
starts again (:func:`recover`) and its point enqueued anew; the new trial resumes the run from
its checkpoint and reports the saved values first.

What is reproducible: every trial's run is a pure function of its point and the seed (the same
bytes on every machine, D30). The order in which TPE proposes points is not: it depends on which
trials have finished when a worker asks, and TPE's own arithmetic is numpy's. The study's record
(:mod:`~pisrl.experiments.search.record`) is therefore a committed measurement, and the choice it
leads to is re-run on the reported seeds by the paper profile.

Imports: optuna (the ``search`` extra), :mod:`pisrl.experiments.step2`, ``evaluation``,
``pipeline`` (seeds, the folder lock), ``storage``; the space.
"""

from __future__ import annotations

import contextlib
import math
import sys
import time
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np

from pisrl import portable
from pisrl.experiments import evaluation, step2, storage
from pisrl.experiments.pipeline import PipelineError, folder_lock, unit_seed
from pisrl.experiments.search import space

STUDY_NAME = "pisrl-frontier"
#: at most this many crashes per run (Monte Carlo episodes included) for a point to be safe
CRASH_LIMIT = 4.0
#: the sampler's seed
SAMPLER_SEED = 20_261_220
#: successive halving: rungs at the first and the third report (2 000 000 and, the budget's end,
#: 6 000 000 steps); a trial continues past a rung only in the best third of the trials that
#: reported there
PRUNER = {"min_resource": 1, "reduction_factor": 3, "min_early_stopping_rate": 0}
EPISODE_STEPS = 6000


@dataclass(frozen=True)
class Design:
    """The size of a search: its study and its validation stages."""

    name: str = "search"
    trials: int = 300
    """trials the study runs (complete and pruned; failed ones are retried)"""
    budget_steps: int = 6_000_000
    rung_steps: int = 2_000_000
    """a report every this many simulator steps of step 2 (the pruner's unit of resource)"""
    rung_episodes: int = 20
    """greedy evaluation episodes behind each report (the same fresh gusts for every trial)"""
    eval_episodes: int = 50
    """the final paired evaluation of a run (the reported runs use 100)"""
    startup_trials: int = 20
    """the sampler's first random trials (the anchors included)"""
    checkpoint_every: int = 25
    theta: tuple[float, float] = (0.05, 0.5)
    mc_episodes: tuple[int, int] = (1, 50)
    step1_steps: int = 100 * EPISODE_STEPS
    """the simulator steps of a run's own step 1 (D17: Fig. 3 with its 100-episode budget)"""
    long_budget_steps: int = 30_000_000
    validate: int = 5
    """the best complete trials re-run at ``budget_steps`` on two fresh search seeds"""
    long: int = 3
    """the best of those re-run at ``long_budget_steps`` on two more"""

    @property
    def study_file(self) -> Path:
        """The study's journal, under the cache folder."""
        return Path(self.name) / "study.journal"

    @property
    def runs_dir(self) -> Path:
        return Path(self.name) / "runs"


DESIGNS = {
    "search": Design(),
    # the whole search at toy size, for the tests (a few seconds a trial)
    "search-smoke": Design(
        name="search-smoke", trials=6, budget_steps=8 * EPISODE_STEPS, rung_steps=2 * EPISODE_STEPS,
        rung_episodes=2, eval_episodes=2, startup_trials=3, checkpoint_every=2,
        theta=(0.3, 0.5), mc_episodes=(1, 2), long_budget_steps=12 * EPISODE_STEPS, validate=2,
        long=1,
    ),
}  # fmt: skip
DESIGN = DESIGNS["search"]


def design(name: str | Design) -> Design:
    """The design named ``name`` (:data:`DESIGNS`)."""
    if isinstance(name, Design):
        return name
    if name not in DESIGNS:
        raise PipelineError(f"unknown search design {name!r}; known: {sorted(DESIGNS)}")
    return DESIGNS[name]


def seed_name(replicate: int) -> str:
    """The seed name of search replicate ``replicate`` (every search seed's name starts so)."""
    return f"search/seed-{int(replicate)}"


def _optuna():
    try:
        import optuna
    except ImportError as err:
        raise PipelineError(
            "the frontier search needs Optuna: pip install 'pisrl[search]' (or nox -s search)"
        ) from err
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return optuna


def journal(cache: Path, d: Design = DESIGN):
    """The study's Optuna storage: a journal file in the cache (safe for several processes)."""
    optuna = _optuna()
    path = Path(cache) / d.study_file
    path.parent.mkdir(parents=True, exist_ok=True)
    backend = optuna.storages.journal.JournalFileBackend(str(path))
    return optuna.storages.JournalStorage(backend)


def load_study(cache: Path, d: Design = DESIGN, *, sampler_seed: int = SAMPLER_SEED):
    """The study of design ``d`` in ``cache`` (created on first use), with its sampler and
    pruner."""
    optuna = _optuna()
    with warnings.catch_warnings():  # multivariate and group are "experimental" in Optuna 5
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        sampler = optuna.samplers.TPESampler(
            seed=sampler_seed,
            n_startup_trials=d.startup_trials,
            multivariate=True,
            group=True,
            constant_liar=True,
        )
    pruner = optuna.pruners.SuccessiveHalvingPruner(**PRUNER)
    return optuna.create_study(
        study_name=STUDY_NAME,
        storage=journal(cache, d),
        sampler=sampler,
        pruner=pruner,
        direction="minimize",
        load_if_exists=True,
    )


def prepare(cache: Path, d: Design = DESIGN) -> dict:
    """Before workers start: enqueue the anchors into a new study, fail the trials a stopped
    search left running and enqueue their points again (:func:`recover`). Call it once, from the
    command that starts the workers (never while workers run)."""
    optuna = _optuna()
    study = load_study(cache, d)
    if not study.trials:
        for name, params in space.anchors(d).items():
            study.enqueue_trial(params, user_attrs={"anchor": name})
    retried = recover(study)
    counts = {s.name: 0 for s in optuna.trial.TrialState}
    for t in study.trials:
        counts[t.state.name] += 1
    return {"retried": retried, "counts": counts}


def recover(study) -> list[int]:
    """Fail every trial left running by a stopped search and enqueue its point again (its run
    resumes from its checkpoint); the numbers of the failed trials."""
    optuna = _optuna()
    retried = []
    for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,)):
        study.tell(t.number, state=optuna.trial.TrialState.FAIL)
        attrs = {k: v for k, v in t.user_attrs.items() if k in ("anchor",)}
        study.enqueue_trial(t.params, user_attrs={**attrs, "retry_of": t.number})
        retried.append(t.number)
    return retried


def finished(study) -> int:
    """Trials of ``study`` that count toward its design's trials: complete or pruned."""
    return finished_trials(study.get_trials(deepcopy=False))


def finished_trials(trials) -> int:
    """How many of ``trials`` are complete or pruned."""
    optuna = _optuna()
    states = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)
    return sum(t.state in states for t in trials)


# ---------------------------------------------------------------------------------------------
# A trial
# ---------------------------------------------------------------------------------------------
@cache
def _rung_gusts(root_seed: int, episodes: int) -> np.ndarray:
    """The gust normals of every report's evaluation: the same for every trial."""
    rng = np.random.default_rng(unit_seed(root_seed, "search/rung-episodes"))
    return portable.standard_normal(rng, (episodes, EPISODE_STEPS, 6))


@cache
def _teacher_mean(root_seed: int, episodes: int, mdp) -> float:
    ev = evaluation.evaluate(None, 1.0, "teacher", _rung_gusts(root_seed, episodes), wind=mdp)
    return float(ev.returns.mean())


def rung_cost(case_base, config: step2.ImprovementConfig, root_seed: int, episodes: int) -> float:
    """The greedy case-base policy's cost over the teacher's on the report episodes."""
    ev = evaluation.evaluate(
        case_base, config.theta, "case_base", _rung_gusts(root_seed, episodes), wind=config.mdp,
        full_altitude=config.full_altitude,
    )  # fmt: skip
    return float(ev.returns.mean() / _teacher_mean(root_seed, episodes, config.mdp))


class _Rungs:
    """The reports of one trial: evaluated when the run passes a rung, saved in ``rungs.json``
    (a resumed trial reports the saved ones first), and the pruner asked after each."""

    def __init__(self, trial, folder: Path, config, root_seed: int, d: Design, optuna):
        self.trial, self.folder, self.config, self.root_seed = trial, folder, config, root_seed
        self.design, self.optuna = d, optuna
        self.path = folder / "rungs.json"
        self.saved: dict[int, dict] = {}
        with contextlib.suppress(OSError, ValueError, KeyError, TypeError):
            for r in storage.read_json(self.path)["rungs"]:
                self.saved[int(r["step"])] = r
        self.steps_done = 0
        self.crashes = 0

    def _report(self, step: int, value: float, crashes: int) -> None:
        self.trial.set_user_attr("crashes", float(crashes))
        steps = step * self.design.rung_steps
        self.trial.set_user_attr("last_rung_steps", steps)
        self.trial.report(value, step)
        if self.trial.should_prune():
            set_constraint(self.trial, crashes)
            raise self.optuna.TrialPruned(f"pruned at {steps} steps: cost {value:.3f}")

    def replay(self) -> None:
        for step in sorted(self.saved):
            r = self.saved[step]
            self._report(step, float(r["cost"]), int(r["crashes"]))

    def progress(self, episode, last_return, crashes, steps_done, max_steps) -> None:
        self.steps_done, self.crashes = int(steps_done), int(crashes)

    def snapshot(self, learning_episodes: int, case_base) -> None:
        d = self.design
        step = self.steps_done // d.rung_steps
        if step < 1 or step * d.rung_steps >= d.budget_steps or step in self.saved:
            return
        value = rung_cost(case_base, self.config, self.root_seed, d.rung_episodes)
        if not math.isfinite(value):
            value = math.inf
        self.saved[step] = {"step": step, "cost": value, "crashes": self.crashes}
        storage.atomic_write_json(self.path, {"rungs": [self.saved[k] for k in sorted(self.saved)]})
        self._report(step, value, self.crashes)


def set_constraint(trial, crashes: float) -> None:
    """The sampler's constraint of a finished trial (set once): feasible when its crashes are at
    most :data:`CRASH_LIMIT`."""
    trial.set_constraint("crashes", float(crashes) - CRASH_LIMIT)


def trial_config(params: Mapping, d: Design = DESIGN) -> step2.ImprovementConfig:
    """The configuration a trial with ``params`` runs."""
    return space.config_of(
        params, budget_steps=d.budget_steps, eval_episodes=d.eval_episodes,
        checkpoint_every=d.checkpoint_every,
    )  # fmt: skip


def run_folder(cache: Path, config, d: Design = DESIGN) -> Path:
    return Path(cache) / d.runs_dir / f"{space.config_id(config)}-seed-0"


def run_outcome(result: Mapping) -> dict:
    """(greedy cost over the teacher's, crashes) of one step-2 ``result.json``."""
    return {
        "ratio": float(result["eval"]["cost_ratio_cb_over_baseline"]),
        "crashes": int(result["crashes_learning"]) + int(result.get("crashes_mc", 0)),
    }


def objective(trial, cache: Path, root_seed: int, d: Design = DESIGN) -> float:
    """Run one trial (see the module docstring); its final greedy cost over the teacher's."""
    optuna = _optuna()
    space.suggest(trial, d)
    config = trial_config(trial.params, d)
    folder = run_folder(cache, config, d)
    trial.set_user_attr("config_id", space.config_id(config))
    seed = unit_seed(root_seed, seed_name(0))
    t0 = time.perf_counter()
    with folder_lock(folder):
        rungs = _Rungs(trial, folder, config, root_seed, d, optuna)
        try:
            rungs.replay()
            result = step2.run(
                config, seed, folder, progress=rungs.progress, snapshot=rungs.snapshot
            )
        finally:
            trial.set_user_attr("wall_time_s", round(time.perf_counter() - t0, 1))
            trial.set_user_attr("steps_done", max(rungs.steps_done, _steps_done(folder)))
    outcome = run_outcome(result.summary)
    trial.set_user_attr("crashes", float(outcome["crashes"]))
    set_constraint(trial, outcome["crashes"])
    trial.set_user_attr("steps_done", int(result.summary["steps_done"]))
    return outcome["ratio"]


def _steps_done(folder: Path) -> int:
    with contextlib.suppress(OSError, ValueError, KeyError, TypeError):
        return int(storage.read_json(folder / "checkpoint.json")["counters"]["steps_done"])
    return 0


def worker_seed(worker: int, trials_so_far: int) -> int:
    """The sampler's seed of worker ``worker`` joining a study of ``trials_so_far`` trials: a
    worker of its own (two workers with one seed would propose the same random points) and a
    search restarted after a stop does not repeat the points it already asked."""
    seq = np.random.SeedSequence([SAMPLER_SEED, int(worker), int(trials_so_far)])
    return int(seq.generate_state(1)[0])


def run_worker(cache: str, root_seed: int, design_name: str = DESIGN.name, worker: int = 0) -> int:
    """Run trials of the study of design ``design_name`` in ``cache`` until it has its trials
    complete or pruned (a worker process's task, several at once, each with its own ``worker``
    number); the number this one ran."""
    optuna = _optuna()
    cache = Path(cache)
    d = design(design_name)
    trials = d.trials
    study = load_study(cache, d)
    study = load_study(cache, d, sampler_seed=worker_seed(worker, len(study.trials)))
    ran = 0

    def log(study, trial):
        nonlocal ran
        ran += 1
        steps = trial.user_attrs.get("steps_done", 0)
        if trial.state == optuna.trial.TrialState.PRUNED:
            steps = trial.user_attrs.get("last_rung_steps", steps)
        value = (
            trial.value
            if trial.value is not None
            else trial.intermediate_values.get(max(trial.intermediate_values, default=0))
        )
        print(
            f"search: trial {trial.number} {trial.state.name.lower()} at {steps / 1e6:g}M steps: "
            f"cost {value if value is None else f'{value:.3f}'}, "
            f"{trial.user_attrs.get('crashes', 0):g} crashes "
            f"({finished(study)}/{trials} trials)",
            file=sys.stderr,
            flush=True,
        )

    if finished(study) < trials:
        stop = optuna.study.MaxTrialsCallback(
            trials, states=(optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)
        )
        study.optimize(
            lambda t: objective(t, cache, root_seed, d), callbacks=[stop, log], gc_after_trial=True
        )
    return ran
