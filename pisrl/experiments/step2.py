"""Step 2 as the replication runs it: its configuration, the resumable learning run, its summary.

:func:`run` is Fig. 5 (:func:`pisrl.algorithm.fig5_montecarlo.monte_carlo_values`) followed by
Fig. 6 (:func:`pisrl.algorithm.fig6_improvement.learning_episode`) episode after episode until the
budget is spent (D12, D13), checkpointed so that a killed run resumes to the same bytes, and ends
with a paired evaluation of the teacher, the initial and the final case-base policies.

The learning run (:func:`run`) is a resumable unit; its random numbers come from one root
``np.random.SeedSequence(seed)`` spawned into five children, in this order::

    SeedSequence(seed)
    ├── 0 "step1"    step 1 (Fig. 3), only when no initial case base is given
    ├── 1 "mc"       gust normals of the Monte Carlo episodes (Fig. 5), (6000, 6) per episode
    ├── 2 "gusts"    gust normals of the learning episodes, (6000, 6) per episode
    ├── 3 "explore"  exploration normals z of Eq. 2, (6000, 4) per learning episode
    └── 4 "eval"     gust normals of the final evaluation, (eval_episodes, 6000, 6)

Every learning episode draws its full (6000, ·) blocks whatever its length or variant, so two
configurations run with one seed see the same gusts (common random numbers).

The journal version's differences are options of :class:`ImprovementConfig` (their defaults are
the conference version, and at the defaults ``to_dict`` and every file are what they were before
the options existed):

* ``management="lfu"`` with ``eta``: D19, least-frequently-used removal down to η after each
  addition of Fig. 6 (d), with the D18 use counts (switched on for the initial case base, which
  keeps the counts it carries; a case base without counts starts every case at 0). Without an
  initial case base, step 1 (D17) then runs with the same ``management`` and ``eta`` (D21).
* ``budget_episodes``: D23, the journal's budget of 5 000 learning episodes (after the Monte
  Carlo episodes) instead of simulator steps; ``budget_steps`` is then unused.
* ``Theta_relative``: D20, Θ = ``Theta_relative`` · ``|maxTotalRwEpisode|`` for each episode's test
  (d), the best return before that episode: Θ moves with the best episode (the journal: 5 %).
  ``Theta`` is then unused. With ``max_reward_start="zero"`` it is 0 and, since every return is
  negative, no episode ever updates: the relative Θ needs D6.

Imports: the algorithm (Figs. 5 and 6, the parameters, the case base), step 1, the evaluations,
:mod:`pisrl.experiments.stats`, :mod:`pisrl.experiments.storage`, :mod:`pisrl.sim`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pisrl import portable
from pisrl.algorithm import fig5_montecarlo as montecarlo
from pisrl.algorithm.casebase import CaseBase, check_helicopter_case_base
from pisrl.algorithm.config import MAX_REWARD_STARTS as MAX_REWARD_STARTS
from pisrl.algorithm.config import NOISE_MODES as NOISE_MODES
from pisrl.algorithm.config import VALUE_UPDATES as VALUE_UPDATES
from pisrl.algorithm.config import ImprovementConfig
from pisrl.algorithm.fig6_improvement import EpisodeBuffers, learning_episode
from pisrl.experiments import step1, storage
from pisrl.experiments.evaluation import evaluate
from pisrl.experiments.stats import mean_interval
from pisrl.sim import helicopter
from pisrl.sim.helicopter import ACTION_SIZE, EPISODE_STEPS

RESULT_FORMAT = "pisrl.improvement"
RESULT_VERSION = 1
SEED_CHILDREN = ("step1", "mc", "gusts", "explore", "eval")
ACTION_NAMES = ("aileron", "elevator", "rudder", "collective")


#: The named configurations of step 2 as changes to the defaults (JSON): a unit per name.
VARIANTS: dict[str, dict] = {
    "literal": {},
    "per_episode": {"noise": "per_episode"},
    "no_rudder": {"sigma": [0.0119, 0.0171, 0.0, 0.0125]},
    "variant": {"noise": "per_episode", "sigma": [0.0119, 0.0171, 0.0, 0.0125]},
    "discounted": {"gamma": 0.99, "gamma_mc": 0.99},
    "no_delta_mask": {"delta_mask": False},
    "cacla": {"value_update": "always"},
    "lowest_unvisited": {"unvisited_value": "lowest"},
    "decaying_best": {"best_decay": 0.01},
    "literal-nosafety": {"safety": False},
    "variant-nosafety": {
        "noise": "per_episode",
        "sigma": [0.0119, 0.0171, 0.0, 0.0125],
        "safety": False,
    },
}


def variant(name: str, base: ImprovementConfig | None = None) -> ImprovementConfig:
    """The named configuration ``name`` of :data:`VARIANTS`, applied to ``base`` (default: the
    defaults, i.e. the literal algorithm with the documented parameters).

    ``literal`` Fig. 6 as listed; ``per_episode`` D9; ``no_rudder`` D10; ``variant`` D9 + D10
    (the prototype's); ``discounted`` D16 with γ = γ_MC = 0.99 (tests the "values are a clock"
    hypothesis); ``no_delta_mask`` D31, ``cacla`` D34, ``lowest_unvisited`` D32 and
    ``decaying_best`` D33 (β = 0.01): one reading of the listing each, the rest literal;
    ``-nosafety``: the same without the teacher fallback (D11).
    """
    if name not in VARIANTS:
        raise ValueError(f"unknown variant {name!r}; known: {sorted(VARIANTS)}")
    return (ImprovementConfig() if base is None else base).replace(**VARIANTS[name])


# ---------------------------------------------------------------------------------------------
# The learning run: resumable, checkpointed
# ---------------------------------------------------------------------------------------------
CURVE_FIELDS = {
    "episode": np.int64,  # the episode's number (D12: after step 1's and the MC episodes)
    "returns": np.float64,  # totalRwEpisode
    "crashed": np.bool_,  # D7
    "steps": np.int64,  # simulator steps of the episode
    "steps_done": np.int64,  # step-2 steps after it (MC episodes included, D12)
    "cb_size": np.int64,  # |CB| after the update
    "teacher_fraction": np.float64,  # fraction of its steps in which the teacher acted
    "updated": np.bool_,  # passed test (d)
    "replaced": np.int64,
    "added": np.int64,
    "deleted": np.int64,
    "max_total_reward": np.float64,  # maxTotalRwEpisode after it
}


@dataclass
class ImprovementResult:
    """A finished learning run: ``summary`` (result.json), ``curve`` (curve.npz, one entry per
    learning episode, see :data:`CURVE_FIELDS`, plus the ``mc_*`` arrays of Fig. 5) and the final
    ``case_base``."""

    out_dir: Path
    summary: dict
    curve: dict
    case_base: CaseBase
    wall_time_s: float | None = None
    """Compute time over all attempts (from checkpoint.json; it is not a result)."""

    @classmethod
    def load(cls, out_dir: str | Path) -> ImprovementResult:
        out_dir = Path(out_dir)
        summary = storage.read_json(out_dir / "result.json", ("identity",), "step-2 result")
        curve = storage.load_npz(out_dir / "curve.npz", CURVE_FIELDS, what="learning curve")
        try:
            wall = float(storage.read_json(out_dir / "checkpoint.json")["wall_time_s"])
        except (OSError, ValueError, KeyError):
            wall = None
        return cls(out_dir, summary, curve, CaseBase.load(out_dir / "case_base.npz"), wall)


def _identity(config: ImprovementConfig, seed: int, initial: CaseBase | None) -> dict:
    return {
        "format": RESULT_FORMAT,
        "version": RESULT_VERSION,
        "config": config.to_dict(),
        "seed": seed,
        "initial_case_base": None if initial is None else initial.digest(),
    }


def _check_identity(path: Path, saved: dict, identity: dict) -> None:
    for key, want in identity.items():
        if saved.get(key) != want:
            raise ValueError(
                f"{path} belongs to another run ({key} differs: saved {saved.get(key)!r}, "
                f"asked {want!r}); use another out_dir, or delete it to recompute"
            )


def _step1_case_base(config: ImprovementConfig, rng: np.random.Generator) -> CaseBase:
    """Step 1 (Fig. 3) with step 1's defaults and this run's θ and MDP (D17), and this run's
    management when it is the journal's (D21)."""
    if config.management == "lfu":
        return step1.step1_case_base(
            rng, theta=config.theta, mdp=config.mdp, management="lfu", eta=config.eta
        )
    return step1.step1_case_base(rng, theta=config.theta, mdp=config.mdp)


def monte_carlo_start(
    case_base: CaseBase, rng: np.random.Generator, config
) -> tuple[int, montecarlo.MonteCarloResult]:
    """Fig. 5 as the first episodes of a learning run on ``case_base`` (its values set in
    place): ``config.mc_episodes`` episodes at θ = ``config.theta`` on ``config.mdp``, numbered
    after the case base's last episode (D12), their returns discounted by ``config.gamma_mc``
    (D16), the unvisited cases' values by ``config.unvisited_value`` (D32). Returns (the first
    episode's number, the Monte Carlo result). ``config`` is an :class:`ImprovementConfig` or a
    learner's configuration with those fields (the risk-sensitive comparator's starts so)."""
    first = int(case_base.last_used.max()) + 1 if len(case_base) else 0  # D12
    mc = montecarlo.monte_carlo_values(
        case_base,
        theta=config.theta,
        episodes=config.mc_episodes,
        rng=rng,
        wind=config.mdp,
        gamma_mc=config.gamma_mc,
        first_episode=first,
        full_altitude=config.full_altitude,
        unvisited=config.unvisited_value,
    )
    return first, mc


def _write_checkpoint(out_dir, identity, cb, curve, counters, rngs, mc_arrays, wall):
    """A checkpoint: the case base and the curve under a generation number, then
    ``checkpoint.json`` naming them (its atomic replacement is the commit)."""
    gen = int(counters["learning_episodes"])
    ck = out_dir / "checkpoint"
    cb_path = ck / f"case_base-{gen:07d}.npz"
    curve_path = ck / f"curve-{gen:07d}.npz"
    cb.save(cb_path)
    storage.atomic_write_npz(curve_path, {**_curve_arrays(curve), **mc_arrays})
    storage.write_checkpoint(
        out_dir,
        {
            **identity,
            "counters": counters,
            "generators": {name: storage.generator_state(g) for name, g in rngs.items()},
            "wall_time_s": wall,
        },
        {"case_base": cb_path, "curve": curve_path, "initial": out_dir / INITIAL_CASE_BASE},
    )
    for old in ck.iterdir():  # older generations are no longer named by the checkpoint
        if old.name not in (cb_path.name, curve_path.name):
            old.unlink(missing_ok=True)


INITIAL_CASE_BASE = "initial_case_base.npz"
COUNTERS = (
    "episode",
    "learning_episodes",
    "steps_done",
    "crashes",
    "max_total_reward",
    "initial_size",
    "first_episode",
)


def _restore(saved: dict, paths: dict) -> tuple:
    """The state of a checkpoint (see :func:`pisrl.experiments.storage.read_checkpoint`), with
    its counters checked against its curve: (case base, initial case base, curve, Monte Carlo
    arrays, counters, generators, wall time)."""
    cb = CaseBase.load(paths["case_base"])
    initial = CaseBase.load(paths["initial"])
    z = storage.load_npz(paths["curve"], CURVE_FIELDS, "curve")
    curve = {k: z[k].tolist() for k in CURVE_FIELDS}
    mc_arrays = {k: v for k, v in z.items() if k.startswith("mc_")}
    counters = {k: saved["counters"][k] for k in COUNTERS}
    for k, v in counters.items():
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise storage.CheckpointError(f"counter {k} is {v!r}")
    n = len(curve["episode"])
    expect = {
        "learning_episodes": n,
        "steps_done": int(np.sum(mc_arrays["mc_steps"])) + int(np.sum(z["steps"])),
        "crashes": int(np.sum(mc_arrays["mc_crashed"])) + int(np.sum(z["crashed"])),
        "initial_size": len(initial),
        "episode": counters["first_episode"] + len(mc_arrays["mc_returns"]) + n,
    }
    for k, want in expect.items():
        if counters[k] != want:
            raise storage.CheckpointError(f"counter {k} is {counters[k]}, its files say {want}")
    if len(cb) != (int(z["cb_size"][-1]) if n else len(initial)):
        raise storage.CheckpointError("its case base does not have the size of its curve")
    rngs = {k: storage.restore_generator(saved["generators"][k]) for k in SEED_CHILDREN}
    return cb, initial, curve, mc_arrays, counters, rngs, float(saved["wall_time_s"])


def _curve_arrays(curve: dict) -> dict:
    return {k: np.asarray(curve[k], dtype=dt) for k, dt in CURVE_FIELDS.items()}


def run(
    config: ImprovementConfig,
    seed: int,
    out_dir: str | Path,
    *,
    initial_case_base: CaseBase | None = None,
    progress: Callable[[int, float, int, int, int], None] | None = None,
    snapshot: Callable[[int, CaseBase], None] | None = None,
) -> ImprovementResult:
    """Step 2 of PI-SRL as one resumable learning run (Fig. 5, then Fig. 6 until the budget).

    ``initial_case_base``: the step-1 case base (copied; default: step 1 is run from the
    ``"step1"`` seed child). Writes into ``out_dir``: ``checkpoint.json`` + ``checkpoint/`` every
    ``config.checkpoint_every`` learning episodes, and at the end ``curve.npz``, ``case_base.npz``
    and ``result.json``. A finished ``out_dir`` is returned as saved; a checkpoint is resumed, and
    a killed-and-resumed run ends byte-identical to an uninterrupted one (``wall_time_s`` apart).
    ``progress(episode, last_return, crashes, steps_done, max_steps)`` after every episode;
    ``snapshot(learning_episodes, case_base)`` too (the live case base: copy what you keep; the
    journal's Fig. 23 reads the case base at given episodes). Neither changes any result.
    """
    if not isinstance(config, ImprovementConfig):
        raise TypeError(f"config must be an ImprovementConfig, got {type(config).__name__}")
    seed = storage.check_seed(seed)
    if initial_case_base is not None:
        check_helicopter_case_base(initial_case_base, "initial_case_base")
    if progress is not None and not callable(progress):
        raise TypeError(f"progress must be None or a callable, got {progress!r}")
    if snapshot is not None and not callable(snapshot):
        raise TypeError(f"snapshot must be None or a callable, got {snapshot!r}")
    out_dir = Path(out_dir)
    identity = _identity(config, seed, initial_case_base)
    if (out_dir / "result.json").exists():
        result = ImprovementResult.load(out_dir)
        _check_identity(out_dir / "result.json", result.summary["identity"], identity)
        return result
    t_start = time.perf_counter()
    wind = helicopter.as_wind(config.mdp)
    # A checkpoint is resumed only when it passes its checks (digests, names inside out_dir,
    # counters that agree with its curve); otherwise it is discarded with a warning.
    resumed = storage.read_checkpoint(
        out_dir, _restore, check_identity=lambda saved, path: _check_identity(path, saved, identity)
    )
    if resumed is not None:
        cb, initial, curve, mc_arrays, counters, rngs, wall_before = resumed
    else:
        children = np.random.SeedSequence(seed).spawn(len(SEED_CHILDREN))
        rngs = {
            name: np.random.default_rng(c) for name, c in zip(SEED_CHILDREN, children, strict=True)
        }
        if initial_case_base is None:
            cb = _step1_case_base(config, rngs["step1"])
        else:
            cb = initial_case_base.copy()
        if config.management == "lfu":
            cb.track_uses = True  # D18 (counts the initial case base carries are kept)
        cb.save(out_dir / INITIAL_CASE_BASE)  # step 2's start, for Figs. 9/11 and the eval
        initial = CaseBase.load(out_dir / INITIAL_CASE_BASE)
        initial_size = len(cb)
        first, mc = monte_carlo_start(cb, rngs["mc"], config)  # Fig. 5, the start of step 2
        mc_arrays = {
            "mc_returns": mc.returns,
            "mc_crashed": mc.crashed,
            "mc_steps": mc.steps,
            "mc_teacher_fraction": mc.teacher_fraction,
            "mc_ids": mc.ids,
            "mc_values": mc.values,
            "mc_visits": mc.visits,
            "mc_first_visit_mean": mc.first_visit_mean,
        }
        max_total = {  # D6
            "mc_best": mc.best_return,
            "mc_mean": mc.mean_return,
            "zero": 0.0,
        }[config.max_reward_start]
        counters = {
            "episode": first + config.mc_episodes,
            "learning_episodes": 0,
            "steps_done": int(mc.steps.sum()),  # D12
            "crashes": int(mc.crashed.sum()),
            "max_total_reward": float(max_total),
            "initial_size": initial_size,
            "first_episode": first,
        }
        curve = {k: [] for k in CURVE_FIELDS}
        wall_before = 0.0
        _write_checkpoint(out_dir, identity, cb, curve, counters, rngs, mc_arrays, 0.0)

    buffers = EpisodeBuffers()
    max_total = float(counters["max_total_reward"])
    # Fig. 6, episode after episode, while a whole episode fits in the budget (D13)
    while config.budget_left(counters["learning_episodes"], counters["steps_done"]):
        gusts = portable.standard_normal(rngs["gusts"], (EPISODE_STEPS, 6))
        explore = portable.standard_normal(rngs["explore"], (EPISODE_STEPS, ACTION_SIZE))
        o = learning_episode(
            cb, config, max_total, counters["episode"], gusts, explore, buffers, wind
        )
        max_total = float(o.max_total_reward)
        counters["steps_done"] += int(o.steps)
        counters["crashes"] += int(o.crashed)
        counters["max_total_reward"] = max_total
        row = {
            "episode": counters["episode"],
            "returns": float(o.total_reward),
            "crashed": bool(o.crashed),
            "steps": int(o.steps),
            "steps_done": counters["steps_done"],
            "cb_size": len(cb),
            "teacher_fraction": o.teacher_steps / o.steps,
            "updated": bool(o.updated),
            "replaced": int(o.replaced),
            "added": int(o.added),
            "deleted": int(o.deleted),
            "max_total_reward": max_total,
        }
        for k, v in row.items():
            curve[k].append(v)
        counters["episode"] += 1
        counters["learning_episodes"] += 1
        if snapshot is not None:
            snapshot(counters["learning_episodes"], cb)
        if progress is not None:
            progress(
                counters["learning_episodes"],
                row["returns"],
                counters["crashes"],
                counters["steps_done"],
                config.max_steps,
            )
        if counters["learning_episodes"] % config.checkpoint_every == 0:
            wall = wall_before + time.perf_counter() - t_start
            _write_checkpoint(out_dir, identity, cb, curve, counters, rngs, mc_arrays, wall)

    learn_wall = wall_before + time.perf_counter() - t_start
    arrays = _curve_arrays(curve)
    summary = _summarise(config, initial, cb, arrays, mc_arrays, counters, rngs["eval"], wind)
    summary["identity"] = identity
    storage.atomic_write_npz(out_dir / "curve.npz", {**arrays, **mc_arrays})
    cb.save(out_dir / "case_base.npz")
    # Times are state, not results: they stay in checkpoint.json (the pipeline ignores it), so
    # that every result file is a pure function of (config, seed, initial case base).
    storage.update_checkpoint(
        out_dir,
        {
            "wall_time_s": round(wall_before + time.perf_counter() - t_start, 3),
            "learning_wall_time_s": round(learn_wall, 3),
            "finished": True,
        },
    )
    storage.atomic_write_json(out_dir / "result.json", summary)  # the commit of a finished run
    for old in (out_dir / "checkpoint").iterdir():
        old.unlink(missing_ok=True)
    return ImprovementResult.load(out_dir)


def compute(config: dict, seed: int, out_dir: Path, inputs: dict, progress) -> None:
    """The pipeline's unit (``pisrl.experiments.pipeline.Unit``): :func:`run` from a JSON config,
    starting from the ``case_base.npz`` of the one input (a step-1 unit), or from step 1 if none."""
    initial = step1.input_case_base(inputs, "step-2")
    improvement = ImprovementConfig.from_dict(config)
    run(improvement, seed, Path(out_dir), initial_case_base=initial, progress=progress)


# ---------------------------------------------------------------------------------------------
# Summary
# ---------------------------------------------------------------------------------------------
def _summarise(config, initial, cb, curve, mc, counters, eval_rng, wind) -> dict:
    """result.json: the run's headline numbers; the evaluation flies the baseline, the initial
    and the final greedy case-base policies on the same ``eval_episodes`` fresh gust sequences
    (paired), so their differences have tight intervals."""
    E = config.eval_episodes
    gusts = portable.standard_normal(eval_rng, (E, EPISODE_STEPS, 6))
    kw = {"wind": config.mdp, "full_altitude": config.full_altitude}
    final = evaluate(cb, config.theta, "case_base", gusts, **kw)
    start = evaluate(initial, config.theta, "case_base", gusts, **kw)
    base = evaluate(None, config.theta, "teacher", gusts, **kw)
    n = len(curve["returns"])
    k = min(20, n)
    crashed = curve["crashed"]
    mc_v, mc_t = mc["mc_values"], mc["mc_first_visit_mean"]
    ok = np.isfinite(mc_t)
    clock = portable.correlation(mc_v[ok], mc_t[ok]) if ok.sum() > 2 else math.nan
    return {
        "learning_episodes": n,
        "steps_done": counters["steps_done"],
        "crashes_learning": int(crashed.sum()),
        "crashes_mc": int(mc["mc_crashed"].sum()),
        "crash_episodes": np.flatnonzero(crashed).tolist(),  # learning-episode index (0-based)
        "crash_steps_done": curve["steps_done"][crashed].tolist(),
        "updates": int(curve["updated"].sum()),
        "replaced": int(curve["replaced"].sum()),
        "added": int(curve["added"].sum()),
        "deleted": int(curve["deleted"].sum()),
        "cb_size_initial": counters["initial_size"],
        "cb_size_final": len(cb),
        "max_total_reward": counters["max_total_reward"],
        "mc_return": mean_interval(mc["mc_returns"]),
        "mc_visited_fraction": float((mc["mc_visits"] > 0).mean()) if len(mc["mc_visits"]) else 0,
        "mc_value_first_visit_corr": clock,  # do the values only count the steps left?
        "return_start": mean_interval(curve["returns"][:k]) if n else None,
        "return_end": mean_interval(curve["returns"][-k:]) if n else None,
        "start_end_window": k,
        "teacher_fraction_end": float(curve["teacher_fraction"][-k:].mean()) if n else None,
        "eval": {
            "episodes": E,
            "cb_return": mean_interval(final.returns),
            "cb_crashes": int(final.crashed.sum()),
            "cb_teacher_fraction": float(final.teacher_fraction.mean()),
            "initial_cb_return": mean_interval(start.returns),
            "initial_cb_crashes": int(start.crashed.sum()),
            "initial_cb_teacher_fraction": float(start.teacher_fraction.mean()),
            "cb_minus_initial_cb": mean_interval(final.returns - start.returns),
            "baseline_return": mean_interval(base.returns),
            "baseline_crashes": int(base.crashed.sum()),
            "cb_minus_baseline": mean_interval(final.returns - base.returns),
            "cost_ratio_cb_over_baseline": float(final.returns.mean() / base.returns.mean()),
        },
    }
