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
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pisrl import portable
from pisrl.algorithm import fig5_montecarlo as montecarlo
from pisrl.algorithm.casebase import CaseBase, check_helicopter_case_base
from pisrl.algorithm.fig3_imitation import check_management
from pisrl.algorithm.fig6_improvement import EpisodeBuffers, learning_episode
from pisrl.experiments import step1, storage
from pisrl.experiments.evaluation import evaluate
from pisrl.experiments.stats import mean_interval
from pisrl.sim import helicopter, mdps
from pisrl.sim.helicopter import ACTION_SIZE, EPISODE_STEPS

RESULT_FORMAT = "pisrl.improvement"
RESULT_VERSION = 1
SEED_CHILDREN = ("step1", "mc", "gusts", "explore", "eval")
ACTION_NAMES = ("aileron", "elevator", "rudder", "collective")
NOISE_MODES = ("per_step", "per_episode")
MAX_REWARD_STARTS = ("mc_best", "mc_mean", "zero")
VALUE_UPDATES = ("positive", "always")


# ---------------------------------------------------------------------------------------------
# Configuration
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ImprovementConfig:
    """Every parameter of step 2 (Fig. 5 and Fig. 6).

    θ, σ, Θ, γ, α, μ, φ and ``mc_episodes`` are the output of
    ``replication/procedures/step2_parameters.py`` (seed 20240; σ and Θ rounded to three
    significant digits), which prints the evidence for each; each field's line below says what it
    is and why it has its default.
    """

    theta: float = step1.THETA
    """θ, the safety threshold on Eq. 1 distances: step 1's (the same known region)."""
    sigma: float | tuple[float, float, float, float] = (0.0119, 0.0171, 0.00125, 0.0125)
    """σ of Eq. 2 per action (D8): each action's sd in the step-1 case base (Fig. 9), κ = 1."""
    Theta: float = 1825.0
    """Θ: update when the return > best − Θ (Fig. 6 (d)): the sd of the MC returns (gusts)."""
    gamma: float = 1.0
    """γ, the TD discount of Fig. 6 (d): 1, the task is undiscounted (D16)."""
    alpha: float = 0.1
    """α, the TD step size of Fig. 6 (d): 1/mc_episodes, a TD update weighs like one MC return."""
    mu: int = 81_000
    """μ, the case base's maximum size (Fig. 4, D1): twice step 1's size, room to add cases."""
    phi: int = 29
    """φ, delete cases unused for more than φ episodes (Fig. 4): 90 % of used cases survive."""
    hard_cap: bool = True
    """D1: Fig. 4 also deletes least recently used cases down to μ (the listing alone does not)."""
    mc_episodes: int = 10
    """Episodes of Fig. 5 (the MC values); they count against the budget (D12)."""
    gamma_mc: float = 1.0
    """γ_MC, discount of the MC returns (Fig. 5) and of (c): 1, undiscounted, literal (D16)."""
    budget_steps: int = 6_000_000
    """Simulator steps of step 2 (MC episodes included, D12, D13): the competition's budget."""
    budget_episodes: int | None = None
    """D23: learning episodes of Fig. 6 after the MC episodes (the journal: 5 000), whatever
    their lengths; ``budget_steps`` is then unused (and must stay at its default). None: the
    step budget."""
    noise: str = "per_step"
    """Eq. 2 noise redrawn every step ("per_step", literal) or once per episode (D9)."""
    safety: bool = True
    """The teacher acts in unknown states (the safety function); False is the ablation (D11)."""
    max_reward_start: str = "mc_best"
    """Start of maxTotalRwEpisode: the best MC return (D6), their mean ("mc_mean") or the
    listing's 0 ("zero")."""
    mdp: str | tuple[float, ...] = "2009-1"
    """The environment: a :mod:`pisrl.sim.mdps` name (a training MDP, ``"sampled-2009-<seed>"``)
    or a parameter vector; the paper's MDP by default."""
    full_altitude: bool = False
    """Add ``|p_D| > 20`` m to the crash test: off, as the competition."""
    checkpoint_every: int = 50
    """Learning episodes between checkpoints (about 10 s of work at full speed)."""
    eval_episodes: int = 100
    """Fresh seeded episodes of the final greedy case-base policy: the paper's count for Fig. 7."""
    management: str = "fig4"
    """``"fig4"`` (Fig. 4 with μ, φ and D1) or ``"lfu"`` (D19, the journal's removal down to η)."""
    eta: int | None = None
    """η of ``management="lfu"`` (the journal's Eq. 6, published 49 735); None with "fig4"."""
    Theta_relative: float | None = None
    """D20: Θ as a fraction of ``|maxTotalRwEpisode|`` (the journal: 0.05); None: ``Theta``."""
    delta_mask: bool = True
    """D31: replace a known case only when δ > 0 (the listing); False: every known case of an
    accepted episode."""
    value_update: str = "positive"
    """D34: V of a known case learns only with its action, when δ > 0 ("positive", the listing)
    or from every δ of an accepted episode ("always", CACLA, the paper's reference [22])."""
    unvisited_value: str = "zero"
    """D32: V of a case no Monte Carlo episode visited: 0 ("zero", as before) or the lowest V of
    the visited cases ("lowest")."""
    best_decay: float = 0.0
    """D33: after every uncrashed episode below it, maxTotalRwEpisode moves this fraction of the
    way down to the episode's return; 0: the listing's ratchet (it only rises)."""

    def __post_init__(self):
        def bad(name, allowed, value):
            raise ValueError(f"ImprovementConfig.{name} must be {allowed}, got {value!r}")

        def real(name, lo, hi, *, lo_open=False, hi_open=False):
            v = getattr(self, name)
            ok = isinstance(v, int | float | np.integer | np.floating) and not isinstance(v, bool)
            if ok:
                v = float(v)
                ok = math.isfinite(v) and (v > lo if lo_open else v >= lo)
                ok = ok and (v < hi if hi_open else v <= hi)
            if not ok:
                lb, rb = "(" if lo_open else "[", ")" if hi_open else "]"
                bad(name, f"a finite number in {lb}{lo:g}, {hi:g}{rb}", v)
            object.__setattr__(self, name, v)

        def integer(name, lo, hi=None):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < lo:
                bad(name, f"an integer >= {lo}" + (f" and <= {hi}" if hi else ""), v)
            if hi is not None and v > hi:
                bad(name, f"an integer >= {lo} and <= {hi}", v)
            object.__setattr__(self, name, int(v))

        real("theta", 0.0, math.inf, lo_open=True, hi_open=True)
        sigma = self.sigma
        if isinstance(sigma, list | tuple | np.ndarray):
            try:
                arr = np.asarray(sigma, dtype=np.float64) if len(sigma) == 4 else None
            except (TypeError, ValueError):  # strings, nested lists
                arr = None
            if arr is None or arr.shape != (4,) or not np.all(np.isfinite(arr)) or arr.min() < 0:
                bad(
                    "sigma",
                    "a number >= 0 or 4 numbers >= 0 (aileron, elevator, rudder, collective)",
                    sigma,
                )
            object.__setattr__(self, "sigma", tuple(float(x) for x in arr))
        else:
            real("sigma", 0.0, math.inf, hi_open=True)
        real("Theta", 0.0, math.inf, hi_open=True)
        real("gamma", 0.0, 1.0)
        real("alpha", 0.0, 1.0, lo_open=True)
        integer("mu", 1)
        integer("phi", 0)
        integer("mc_episodes", 1)
        real("gamma_mc", 0.0, 1.0, lo_open=True)
        integer("budget_steps", 1)
        if self.noise not in NOISE_MODES:
            bad("noise", f"one of {NOISE_MODES}", self.noise)
        if not isinstance(self.safety, bool | np.bool_):
            bad("safety", "True or False", self.safety)
        object.__setattr__(self, "safety", bool(self.safety))
        if self.max_reward_start not in MAX_REWARD_STARTS:
            bad("max_reward_start", f"one of {MAX_REWARD_STARTS}", self.max_reward_start)
        try:
            object.__setattr__(self, "mdp", mdps.check_mdp(self.mdp))
        except (ValueError, TypeError) as err:
            bad("mdp", f"an MDP name or a parameter vector ({err})", self.mdp)
        if not isinstance(self.hard_cap, bool | np.bool_):
            bad("hard_cap", "True or False", self.hard_cap)
        object.__setattr__(self, "hard_cap", bool(self.hard_cap))
        if not isinstance(self.full_altitude, bool | np.bool_):
            bad("full_altitude", "True or False", self.full_altitude)
        object.__setattr__(self, "full_altitude", bool(self.full_altitude))
        integer("checkpoint_every", 1)
        integer("eval_episodes", 1)
        check_management("ImprovementConfig", self.management, self.eta)
        if self.eta is not None:
            object.__setattr__(self, "eta", int(self.eta))
        if self.Theta_relative is not None:
            real("Theta_relative", 0.0, 1.0)
        if not isinstance(self.delta_mask, bool | np.bool_):
            bad("delta_mask", "True or False", self.delta_mask)
        object.__setattr__(self, "delta_mask", bool(self.delta_mask))
        if self.value_update not in VALUE_UPDATES:
            bad("value_update", f"one of {VALUE_UPDATES}", self.value_update)
        if self.unvisited_value not in montecarlo.UNVISITED:
            bad("unvisited_value", f"one of {montecarlo.UNVISITED}", self.unvisited_value)
        real("best_decay", 0.0, 1.0, hi_open=True)
        if self.budget_episodes is not None:
            integer("budget_episodes", 1, 10**7)
            if self.budget_steps != _BUDGET_STEPS_DEFAULT:
                bad(
                    "budget_steps",
                    f"its default {_BUDGET_STEPS_DEFAULT} when budget_episodes is set (the two "
                    "budgets exclude each other, D23)",
                    self.budget_steps,
                )
        if self.budget_steps < (self.mc_episodes + 1) * EPISODE_STEPS:
            bad(
                "budget_steps",
                f"at least (mc_episodes + 1)·6000 = "
                f"{(self.mc_episodes + 1) * EPISODE_STEPS} (MC episodes count, D12)",
                self.budget_steps,
            )

    @property
    def max_steps(self) -> int:
        """The most simulator steps step 2 can fly: ``budget_steps``, or with
        ``budget_episodes`` the MC and learning episodes all flown to their end."""
        if self.budget_episodes is None:
            return self.budget_steps
        return (self.mc_episodes + self.budget_episodes) * EPISODE_STEPS

    def budget_left(self, learning_episodes: int, steps_done: int) -> bool:
        """Whether another learning episode is flown: the episode budget not reached, or a whole
        episode still fits in the step budget (D13)."""
        if self.budget_episodes is not None:
            return learning_episodes < self.budget_episodes
        return steps_done + EPISODE_STEPS <= self.budget_steps

    @property
    def sigma_vector(self) -> np.ndarray:
        """σ per action dimension (aileron, elevator, rudder, collective), D8."""
        return np.broadcast_to(np.asarray(self.sigma, dtype=np.float64), (ACTION_SIZE,)).copy()

    def replace(self, **changes) -> ImprovementConfig:
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """JSON types only (σ as a number or a list of 4). The journal options (``management``,
        ``eta``, ``Theta_relative``, ``budget_episodes``) appear only when they are not at their
        defaults, so that a default run's identity and files keep their bytes."""
        out = dataclasses.asdict(self)
        for name in ("sigma", "mdp"):
            if isinstance(out[name], tuple):
                out[name] = list(out[name])
        for name, default in _OPTION_DEFAULTS.items():
            if out[name] == default:
                del out[name]
        return out

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ImprovementConfig:
        if not isinstance(d, dict):
            raise TypeError(f"an ImprovementConfig is read from a dict, got {type(d).__name__}")
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ValueError(
                f"unknown ImprovementConfig parameters {unknown}; known: {sorted(names)}"
            )
        return cls(**d)


#: Fields added with the journal options: left out of :meth:`ImprovementConfig.to_dict` at these
#: values (the conference version).
_OPTION_DEFAULTS = {
    "management": "fig4",
    "eta": None,
    "Theta_relative": None,
    "budget_episodes": None,
    "delta_mask": True,
    "value_update": "positive",
    "unvisited_value": "zero",
    "best_decay": 0.0,
}
_BUDGET_STEPS_DEFAULT = 6_000_000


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
        first = int(cb.last_used.max()) + 1 if len(cb) else 0  # D12
        # Fig. 5: the Monte Carlo values, the start of step 2
        mc = montecarlo.monte_carlo_values(
            cb,
            theta=config.theta,
            episodes=config.mc_episodes,
            rng=rngs["mc"],
            wind=config.mdp,
            gamma_mc=config.gamma_mc,
            first_episode=first,
            full_altitude=config.full_altitude,
            unvisited=config.unvisited_value,
        )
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
    if len(inputs) > 1:
        raise ValueError(f"a step-2 unit reads at most one step-1 unit, got {sorted(inputs)}")
    initial = None
    for folder in inputs.values():
        initial = CaseBase.load(Path(folder) / "case_base.npz")
    run(
        ImprovementConfig.from_dict(config),
        seed,
        Path(out_dir),
        initial_case_base=initial,
        progress=progress,
    )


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
