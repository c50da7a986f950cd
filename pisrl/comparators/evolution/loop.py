"""The evolutionary learner's run: generations flown and ranked until the budget, checkpointed.

:func:`run` is one run of :mod:`pisrl.comparators.evolution` (steps 1–9 of its docstring with the
search of :mod:`pisrl.comparators.cma`): every candidate flies one real episode and is logged,
the search distribution is updated from the ranked returns, a checkpoint is written every
``checkpoint_every`` episodes (a killed run resumes to the same bytes), and at the end the run's
controller, the final mean and the teacher are evaluated alone on the same fresh episodes.
:func:`run_loop` is that loop with the hooks of :class:`Run`, which the shielded learner
(:mod:`pisrl.comparators.shield`) overrides; :func:`compute` is the pipeline's unit.

Imports: numpy, :mod:`pisrl.portable`, :mod:`pisrl.sim`, the evolution's own modules,
:mod:`pisrl.comparators.cma` and :mod:`pisrl.experiments.storage` (checkpoints, seeds).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pisrl import portable
from pisrl.comparators.cma import FullCMA, SepCMA, TinyGA
from pisrl.comparators.evolution.config import EvolutionConfig
from pisrl.comparators.evolution.controller import Layout, fly, fly_one
from pisrl.experiments import storage
from pisrl.sim import helicopter

Progress = Callable[[int, float, int, int, int], Any]

CHECKPOINT = "checkpoint.json"
CURVE = "curve.npz"
RESULT = "result.json"
BEST = "best.npz"
_FORMAT = 1


# ---------------------------------------------------------------------------------------------
# The search's start
# ---------------------------------------------------------------------------------------------
def initial_mean(config: EvolutionConfig, rng: np.random.Generator) -> np.ndarray:
    """m₀: N(0, init_scale²) weights (random start) or the teacher (teacher start)."""
    layout = Layout(config.network, config.hidden, config.integral)
    if config.start == "teacher":
        return layout.teacher(rng, config.init_scale)
    return config.init_scale * portable.standard_normal(rng, layout.size)


def make_search(config: EvolutionConfig, mean: np.ndarray):
    """The search of ``config.search`` started at ``mean``."""
    if config.search == "tiny-ga":
        return TinyGA(mean, config.initial_sigma, config.lam, config.ga_elite, config.ga_blend)
    scales = None
    if config.steps == "relative":
        scales = np.maximum(np.abs(mean), config.step_floor)
    if config.search == "cma":
        return FullCMA(mean, config.initial_sigma, config.lam, scales)
    return SepCMA(mean, config.initial_sigma, config.lam, scales, config.is_mirrored)


# ---------------------------------------------------------------------------------------------
# A run
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class EvolutionResult:
    """The summary of a finished run (``result.json``); the arrays are in the run's folder."""

    out_dir: Path
    episodes: int
    generations: int
    steps_done: int
    crashes: int
    crash_episodes: tuple[int, ...]
    final_return: float
    best_return: float | None
    best_eval_mean: float
    best_eval_crashes: int
    teacher_eval_mean: float
    wall_time_s: float | None
    """seconds this run computed (summed over resumptions); None when read back finished"""
    summary: dict

    @classmethod
    def from_summary(
        cls, out_dir: Path, s: dict, wall_time_s: float | None = None
    ) -> EvolutionResult:
        return cls(
            out_dir=Path(out_dir),
            episodes=s["episodes"],
            generations=s["generations"],
            steps_done=s["steps_done"],
            crashes=s["crashes"],
            crash_episodes=tuple(s["crash_episodes"]),
            final_return=s["final_return"],
            best_return=s["best"]["return"],
            best_eval_mean=s["best"]["evaluation"]["mean"],
            best_eval_crashes=s["best"]["evaluation"]["crashes"],
            teacher_eval_mean=s["teacher_evaluation"]["mean"],
            wall_time_s=wall_time_s,
            summary=s,
        )

    def curve(self) -> dict[str, np.ndarray]:
        """The per-episode arrays of ``curve.npz``."""
        return storage.load_npz(self.out_dir / CURVE, ("returns", "crashed", "steps"), "curve")


@dataclass
class RunState:
    """Everything a run carries from one generation to the next (the checkpoint's content).

    The next generation's population is sampled from ``es`` and the mutation generator, so the
    search distribution is the population's whole state between generations.
    """

    es: SepCMA
    mutation: np.random.Generator
    gusts: np.random.Generator
    log: dict[str, list]
    per_generation: dict[str, list]
    best: dict
    steps_done: int = 0
    crashes: int = 0
    wall_time_s: float = 0.0

    LOG_KEYS = ("returns", "crashed", "steps", "generation", "candidate")

    @property
    def episodes(self) -> int:
        return len(self.log["returns"])

    @classmethod
    def fresh(cls, config: EvolutionConfig, children) -> RunState:
        init_ss, mutation_ss, gusts_ss, _ = children
        mean = initial_mean(config, np.random.default_rng(init_ss))
        return cls(
            es=make_search(config, mean),
            mutation=np.random.default_rng(mutation_ss),
            gusts=np.random.default_rng(gusts_ss),
            log={k: [] for k in cls.LOG_KEYS},
            per_generation={"sigma": [], "mean_return": []},
            best={"theta": mean.copy(), "return": -math.inf, "episode": -1},
        )

    def to_json(self) -> dict:
        return {
            "es": self.es.state(),
            "generators": {
                "mutation": storage.generator_state(self.mutation),
                "gusts": storage.generator_state(self.gusts),
            },
            "log": self.log,
            "per_generation": self.per_generation,
            "best": {**self.best, "theta": self.best["theta"].tolist()},
            "steps_done": self.steps_done,
            "crashes": self.crashes,
            "wall_time_s": self.wall_time_s,
        }

    @classmethod
    def from_json(cls, config: EvolutionConfig, d: dict) -> RunState:
        es = make_search(config, np.array(d["es"]["mean"]))
        es.restore(d["es"])
        return cls(
            es=es,
            mutation=storage.restore_generator(d["generators"]["mutation"]),
            gusts=storage.restore_generator(d["generators"]["gusts"]),
            log={k: list(d["log"][k]) for k in cls.LOG_KEYS},
            per_generation={k: list(v) for k, v in d["per_generation"].items()},
            best={**d["best"], "theta": np.array(d["best"]["theta"], dtype=np.float64)},
            steps_done=int(d["steps_done"]),
            crashes=int(d["crashes"]),
            wall_time_s=float(d["wall_time_s"]),
        )

    def check(self, config: EvolutionConfig) -> None:
        """Raise ``storage.CheckpointError`` unless a restored state adds up: every log has one
        entry per episode, the counters are the sums of the log, the search distribution has
        the controller's size, a positive finite step size and one generation per logged one."""
        n = self.episodes
        for k in self.LOG_KEYS:
            if len(self.log[k]) != n:
                raise storage.CheckpointError(
                    f"the log {k!r} has {len(self.log[k])} entries, not {n}"
                )
        if self.steps_done != int(np.sum(self.log["steps"], dtype=np.int64)):
            raise storage.CheckpointError("steps_done is not the sum of the episodes' steps")
        if self.crashes != int(np.sum(self.log["crashed"])):
            raise storage.CheckpointError("crashes is not the number of crashed episodes")
        size = Layout(config.network, config.hidden, config.integral).size
        es = self.es
        c_shape = es.C.shape[:1] if es.C.shape == (size, size) else es.C.shape
        shapes = (
            es.mean.shape,
            c_shape,
            es.p_sigma.shape,
            es.p_c.shape,
            self.best["theta"].shape,
        )
        if any(shape != (size,) for shape in shapes):
            raise storage.CheckpointError(f"the search distribution is not of size {size}")
        if not (math.isfinite(es.sigma) and es.sigma > 0 and np.all(np.isfinite(es.C))):
            raise storage.CheckpointError("the step size or the variances are not finite")
        if not 0 <= es.generation == len(self.per_generation["sigma"]):
            raise storage.CheckpointError("the generation does not match the per-generation log")

    def add(self, theta, ret: float, steps: int, crashed: bool, candidate: int) -> None:
        """Log one flown episode; keep the best candidate (strictly higher return replaces)."""
        for k, v in zip(
            self.LOG_KEYS,
            (float(ret), bool(crashed), int(steps), self.es.generation, candidate),
            strict=True,
        ):
            self.log[k].append(v)
        self.steps_done += int(steps)
        self.crashes += bool(crashed)
        if ret > self.best["return"]:
            self.best = {"theta": theta.copy(), "return": float(ret), "episode": self.episodes - 1}


def _identity(config: EvolutionConfig, seed: int) -> dict:
    return {"format": _FORMAT, "config": config.to_dict(), "seed": seed}


def _check_identity(saved: dict, identity: dict, path: Path) -> None:
    for key in ("format", "config", "seed"):
        if saved.get(key) != identity[key]:
            raise ValueError(
                f"{path} holds a run with a different {key} ({saved.get(key)!r}, asked for "
                f"{identity[key]!r}); use another out_dir or delete it"
            )


def _evaluation(returns: np.ndarray, crashed: np.ndarray) -> dict:
    return {
        "mean": float(np.mean(returns)),
        "std": float(np.std(returns)),
        "min": float(np.min(returns)),
        "max": float(np.max(returns)),
        "crashes": int(np.sum(crashed)),
        "episodes": len(returns),
    }


def evaluate(theta, layout: Layout, wind, normals, *, full_altitude: bool = False) -> dict:
    """Greedy evaluation of one controller θ on the episodes ``normals`` (E, steps, 6)."""
    thetas = np.repeat(np.asarray(theta, dtype=np.float64)[None, :], len(normals), 0)
    out = fly(thetas, layout, wind, normals, full_altitude=full_altitude)
    return _evaluation(out.returns, out.crashed)


def crash_deciles(crash_steps_done: np.ndarray, budget_steps: int) -> list[int]:
    """Crashes per tenth of the step budget, from the cumulative steps at each crash's end."""
    tenth = np.minimum((np.asarray(crash_steps_done) - 1) * 10 // budget_steps, 9)
    return np.bincount(tenth.astype(np.int64), minlength=10).tolist()


class Run:
    """One evolutionary run: the run loop and its files, shared with the shielded learner.

    :func:`run_loop` drives it; a learner that flies its candidates otherwise (the shield,
    :mod:`pisrl.comparators.shield`) subclasses it and overrides the hooks below: what a run's
    identity is, how its state starts or is restored, how one candidate is flown and logged, and
    which extra columns, summary entries and files it saves.
    """

    method = "evolution"
    #: ``SeedSequence(seed).spawn(children)``: init, mutation, gusts, evaluation (module docstring)
    children = 4
    #: the per-generation mean of the ranked values is saved as ``generation_mean_<ranked>``
    ranked = "return"
    #: the per-episode log's float and boolean columns (the others are int64)
    FLOAT_COLUMNS = ("returns",)
    BOOL_COLUMNS = ("crashed",)

    def __init__(self, config: EvolutionConfig, seed: int, out_dir: Path):
        self.config, self.seed, self.out_dir = config, seed, out_dir
        self.layout = Layout(config.network, config.hidden, config.integral)
        self.wind = helicopter.as_wind(config.mdp)

    # -- hooks --------------------------------------------------------------------------------
    @staticmethod
    def identity_of(config, seed: int) -> dict:
        """What a saved file must match to belong to this run."""
        return _identity(config, seed)

    def start(self, children, saved: dict | None, paths: dict | None = None) -> RunState:
        """The run state: fresh from the seed's children, or restored from a checkpoint that
        passed :func:`pisrl.experiments.storage.read_checkpoint`'s checks (``paths``: its
        checked files) and is checked here (:meth:`RunState.check`)."""
        if saved is None:
            return RunState.fresh(self.config, children)
        state = RunState.from_json(self.config, saved)
        state.check(self.config)
        return state

    def begin_generation(self, thetas: np.ndarray, normals: np.ndarray) -> None:
        """Before a generation's candidates are flown (batched: all of them at once)."""
        self._flown = None
        if self.config.batched:
            self._flown = fly(
                thetas, self.layout, self.wind, normals, full_altitude=self.config.full_altitude
            )

    def fly_candidate(self, state, k: int, theta, normals) -> tuple[float, float]:
        """Fly candidate k and log its episode; (its return, its fitness for selection)."""
        if self._flown is not None:
            flown = self._flown
            ret, n, hit = flown.returns[k], flown.steps[k], flown.crashed[k]
        else:
            ret, n, hit = fly_one(
                theta, self.layout, self.wind, normals, full_altitude=self.config.full_altitude
            )
        state.add(theta, ret, n, hit, k)
        return float(ret), ret

    def write_checkpoint(self, state, ckpt: dict, files: dict | None = None) -> None:
        """Write ``checkpoint.json`` (:func:`pisrl.experiments.storage.write_checkpoint`: with
        its digest and those of ``files``; the shield writes its visited states beside it)."""
        storage.write_checkpoint(self.out_dir, ckpt, files)

    def summary_extra(self, state, curve: dict, last: slice) -> dict:
        return {}

    def write_extra(self) -> None:
        """Files of a finished run besides the curve and the best controller (none here)."""

    def clean_extra(self) -> None:
        """Remove what the checkpoints left besides ``checkpoint.json`` (nothing here)."""


def run(
    config: EvolutionConfig,
    seed: int,
    out_dir: Path,
    *,
    progress: Progress | None = None,
) -> EvolutionResult:
    """Evolve controllers online on ``config.mdp`` until ``config.budget_steps`` steps are flown.

    Writes ``checkpoint.json`` every ``checkpoint_every`` episodes (at the next generation
    boundary), and at the end ``curve.npz`` (per episode: returns, crashed, steps, generation,
    candidate; per generation: generation_sigma, generation_mean_return), ``best.npz`` and, last,
    ``result.json``; then the checkpoint is deleted. Every file is a pure function of (config,
    seed): no wall time, host or code version is written (the returned result carries the wall
    time). A finished ``out_dir`` is returned as saved; one with a checkpoint of the same
    (config, seed) is resumed and ends with the same bytes as an uninterrupted run.
    ``progress(episode, last_return, crashes, steps_done, budget_steps)`` is called after every
    episode. The generation in which the budget runs out is logged up to the episode that reaches
    the budget and is not used for an update.
    """
    if not isinstance(config, EvolutionConfig):
        raise TypeError(f"config must be an EvolutionConfig, got {type(config).__name__}")
    return run_loop(Run, config, seed, out_dir, progress)


def run_loop(kind: type[Run], config, seed, out_dir, progress) -> EvolutionResult:
    """The run of :func:`run` (and of the shielded learner) with the hooks of ``kind``."""
    seed = storage.check_seed(seed)
    out_dir = Path(out_dir)
    identity = kind.identity_of(config, seed)
    result_path = out_dir / RESULT
    if result_path.exists():  # a finished run is only read back
        saved = storage.read_json(
            result_path, ("format", "config", "seed"), f"{kind.method} result"
        )
        _check_identity(saved, identity, result_path)
        return EvolutionResult.from_summary(out_dir, saved)

    t0 = time.perf_counter()
    learner = kind(config, seed, out_dir)
    lam, budget = config.lam, config.budget_steps
    children = np.random.SeedSequence(seed).spawn(learner.children)
    # A checkpoint is resumed only when it passes its checks; otherwise it is discarded with a
    # warning and the run starts over (the same bytes as a run that never stopped).
    state = storage.read_checkpoint(
        out_dir,
        lambda saved, paths: learner.start(children, saved, paths),
        check_identity=lambda saved, path: _check_identity(saved, identity, path),
    )
    if state is None:
        state = learner.start(children, None)
    elapsed0 = state.wall_time_s
    version = storage.code_version()
    every = config.checkpoint_every
    next_checkpoint = (state.episodes // every + 1) * every
    normals = np.empty((lam, config.episode_steps, 6))

    while state.steps_done < budget:
        z, thetas = state.es.ask(state.mutation)
        if config.gusts == "common":  # one draw per generation, flown by every candidate
            portable.standard_normal(state.gusts, out=normals[0])
            normals[1:] = normals[0]
        else:
            for k in range(lam):  # the fixed order of the gust normals, batched or not
                portable.standard_normal(state.gusts, out=normals[k])
        learner.begin_generation(thetas, normals)
        fitness = np.zeros(lam)
        for k in range(lam):
            ret, fitness[k] = learner.fly_candidate(state, k, thetas[k], normals[k])
            if progress is not None:
                progress(state.episodes, ret, state.crashes, state.steps_done, budget)
            if state.steps_done >= budget:
                break
        else:
            state.per_generation["sigma"].append(state.es.sigma)
            state.per_generation["mean_return"].append(float(np.mean(fitness)))
            state.es.tell(z, fitness, thetas)
            if state.episodes >= next_checkpoint and state.steps_done < budget:
                next_checkpoint = (state.episodes // every + 1) * every
                state.wall_time_s = elapsed0 + time.perf_counter() - t0
                ckpt = {**identity, **state.to_json(), "code_version": version}
                learner.write_checkpoint(state, ckpt)
    state.wall_time_s = elapsed0 + time.perf_counter() - t0
    return _finish(learner, identity, state, children[3])


def _finish(learner: Run, identity: dict, state: RunState, eval_ss) -> EvolutionResult:
    """Evaluate the best candidate, the final mean and the teacher alone; write the run's files."""
    t0 = time.perf_counter()
    config, layout, wind, out_dir = learner.config, learner.layout, learner.wind, learner.out_dir
    eval_normals = portable.standard_normal(
        np.random.default_rng(eval_ss), (config.eval_episodes, config.episode_steps, 6)
    )
    fa = config.full_altitude
    mean_eval = evaluate(state.es.mean, layout, wind, eval_normals, full_altitude=fa)
    if config.champion == "mean":
        champion = {"theta": state.es.mean.copy(), "return": None, "episode": None}
        best_eval = mean_eval
    else:
        champion = state.best
        best_eval = evaluate(champion["theta"], layout, wind, eval_normals, full_altitude=fa)
    teacher_layout = Layout("baseline", 0)
    teacher_theta = teacher_layout.teacher(None, 0.0)
    teacher_eval = evaluate(teacher_theta, teacher_layout, wind, eval_normals, full_altitude=fa)

    curve = {}
    for key in state.LOG_KEYS:
        dtype = (
            np.float64
            if key in learner.FLOAT_COLUMNS
            else np.bool_
            if key in learner.BOOL_COLUMNS
            else np.int64
        )
        curve[key] = np.array(state.log[key], dtype=dtype)
    curve["generation_sigma"] = np.array(state.per_generation["sigma"], dtype=np.float64)
    curve[f"generation_mean_{learner.ranked}"] = np.array(
        state.per_generation["mean_return"], dtype=np.float64
    )
    cum_steps = np.cumsum(curve["steps"])
    crash_idx = np.flatnonzero(curve["crashed"])
    last = slice(-config.final_episodes, None)
    summary = {
        **identity,
        "method": learner.method,
        "episodes": state.episodes,
        "generations": state.es.generation,
        "population": config.lam,
        "n_params": layout.size,
        "steps_done": state.steps_done,
        "crashes": state.crashes,
        "crash_episodes": crash_idx.tolist(),
        "crash_steps_done": cum_steps[crash_idx].tolist(),
        "crashes_by_budget_decile": crash_deciles(cum_steps[crash_idx], config.budget_steps),
        "first_crash_episode": int(crash_idx[0]) if len(crash_idx) else None,
        "last_crash_episode": int(crash_idx[-1]) if len(crash_idx) else None,
        "final_return": float(np.mean(curve["returns"][last])),
        "final_median_return": float(np.median(curve["returns"][last])),
        "final_episodes": len(curve["returns"][last]),
        "final_crashes": int(np.sum(curve["crashed"][last])),
        "best": {
            "controller": config.champion,
            "return": champion["return"],
            "episode": champion["episode"],
            "evaluation": best_eval,
        },
        "mean_evaluation": mean_eval,
        "teacher_evaluation": teacher_eval,
        "final_sigma": state.es.sigma,
        **learner.summary_extra(state, curve, last),
    }
    storage.atomic_write_npz(out_dir / CURVE, curve)
    best = {"theta": champion["theta"], "mean_theta": state.es.mean}
    storage.atomic_write_npz(out_dir / BEST, {**best, **layout.split(champion["theta"])})
    learner.write_extra()
    storage.atomic_write_json(out_dir / RESULT, summary)  # last: the run is finished
    (out_dir / CHECKPOINT).unlink(missing_ok=True)
    learner.clean_extra()
    wall = state.wall_time_s + time.perf_counter() - t0
    return EvolutionResult.from_summary(out_dir, summary, wall_time_s=wall)


def load_best(out_dir: Path) -> dict[str, np.ndarray]:
    """The best controller of a finished run: θ, the final mean θ, and its W, b, U, c, V."""
    return storage.load_npz(Path(out_dir) / BEST, ("theta", "mean_theta", "W", "b"), "best")


def compute(config: dict, seed: int, out_dir: Path, inputs: dict, progress) -> None:
    """The pipeline's unit (Fig. 10's comparator): one :func:`run` from a JSON config."""
    run(EvolutionConfig.from_dict(config), seed, out_dir, progress=progress)
