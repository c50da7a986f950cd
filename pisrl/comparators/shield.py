"""Beyond the paper (ours): the teacher as a safety shield around policy search (Figure 12).

PI-SRL's idea — the safe teacher acts wherever the learner is outside what it knows — is not
tied to a case base. Here it is put around the evolutionary learner of
:mod:`pisrl.comparators.evolution` (its default search, D26: separable CMA-ES with common gusts
within a generation, mirrored pairs and λ = 6, started at the teacher's weights; the same budget,
seeding, run loop and files): every candidate flies its real episode under a **shield**,
and the teacher takes over when the state leaves a safe region. This is the project's own
contribution, not the paper's.

One candidate episode (:func:`shielded_episode`)
------------------------------------------------
At every step t, before acting, the shield tests the state s_t:

* **outside** (the shield's condition holds) → the teacher acts, ``a_t = f(o_t)`` exactly
  (:func:`pisrl.sim.teacher.teacher_action`), and keeps acting (hand-back below);
* **inside** and no takeover pending → the candidate acts, ``a_t = W·x + b (+ V·tanh(U·x + c))``.

Shields (``ShieldConfig.shield``):

* ``"envelope"`` — fractions of the crash limits of ``docs/simulator.md`` §3, per state group, on
  the same quantities as the crash test: outside when any world velocity ``|v_i|`` > ``velocity``·5
  m/s, any horizontal world position ``|p_N|``, ``|p_E|`` > ``position``·20 m (``|p_D|`` too under
  ``full_altitude``), any body rate ``|ω_i|`` > ``rate``·4π rad/s (the competition's 2·3.1415·2), or
  the tilt — the rotation angle 2·acos ``|q_w|`` from level — > ``attitude``·30° (the crash limit
  ``|q_w|`` < cos 15°). The teacher itself, over five gusty episodes of MDP 1, reached 0.35
  (velocity, in its first seconds), 0.19 (position), 0.013 (rates) and 0.61 (tilt: it leans into the
  crosswind) of these limits, 0.09/0.19/0.004/0.52 at its 99th percentile: the defaults (0.3, 0.3,
  0.12, the prototype's) leave room for any teacher-like flight except its rare fastest moments.
  The tilt is the limit that binds (``docs/decisions.md`` D29): widening the rate limit changes
  no bit of a run, widening velocity and position gains nothing, and the best unshielded
  controllers lean to 0.77–0.88 of the crash tilt as they meet the wind. So the tilt is tested
  *ahead*: outside when the tilt plus ``tilt_horizon`` (0.2 s) at the current body rate ‖ω‖
  would pass ``attitude`` (1.0: the crash tilt itself). A candidate may lean as far as it
  likes as long as it is not about to pass the crash tilt, and the teacher takes over early
  enough to recover. The prototype's test, the tilt itself at 0.75 of the limit, is
  ``"envelope-narrow"``.
* ``"safety"`` — the paper's own safety function (Sec. II): outside when the distance of Eq. 1
  (raw 12 observations) to the nearest state visited by an accepted controller is ≥ θ, with the
  exact nearest neighbour of :mod:`pisrl.algorithm.casebase`. The states are seeded by
  ``seed_episodes`` flights of the teacher, added by Fig. 3's rule (a state at distance ≥ θ is
  added), and grow with every uncrashed learning episode ("accepted": the candidate and, after a
  takeover, the teacher flew it without a crash): each of its visited states at distance ≥
  ``add_radius``·θ is added, in order, until ``max_cases`` (then the set is frozen; nothing is ever
  deleted). ``add_radius`` < 1 matters: while the candidate acts every state is within θ (else the
  teacher would act), so with 1 only the teacher's recoveries could widen the known region.

**Hand-back** (``handback_steps``): None (the default) — never: after the first takeover the
teacher flies the rest of the episode. k ≥ 0 — the teacher hands back after the state has been
inside for k consecutive steps (0: the teacher acts exactly on the outside steps). Never is the
default because selection stops looking at the episode at the first takeover (below), so
handing back adds exposure to a candidate that is known to be leaving the region and no
information; ``handback_steps=50`` (5 s) is measured beside it.

**Fitness** (``fitness``), for selection only — the logged returns and crashes are always the
real ones of the shielded flight:

* ``"crash"`` (default): a takeover at step t costs what a crash at that step would cost: the
  candidate's own rewards before t plus the crash penalty −K·(6000 − (t + 1)) of a crash in
  step t. Its unshielded flight with the same gusts is identical before t and pays at least that
  much afterwards (each step costs at most K = ``helicopter.CRASH_COST`` while ``|p_D|`` ≤ 20 m, and
  a crash later costs less), so a shielded episode is never ranked above the candidate's own flight.
* ``"shielded"``: the real shielded return, the teacher's part included (the prototype's ablation:
  it rewards candidates for handing the helicopter to the teacher).

The **run's controller** is evolution's ``champion``: by default the final search mean; with
``champion="episode"`` the candidate with the highest fitness so far (so it flew its whole
episode itself, unless every candidate was taken over). It, the final mean and the teacher are
evaluated **alone, unshielded**, on the same fresh episodes at the end (as in evolution).

Randomness (SPEC 7): ``SeedSequence(seed).spawn(5)``; the first four children are evolution's
(init, mutation, gusts, evaluation), so a shielded and an unshielded run with the same seed
sample the same first generation and fly the same gusts episode for episode (common random
numbers); the fifth, ``seed_flights``, draws the gusts of the safety shield's teacher flights.
Those flights (``seed_episodes`` × 6000 steps) are the analogue of PI-SRL's step 1, made before
learning and not counted in the learning budget (they never crash; their steps are reported).

Imports: the evolution package, the case base and the safety function, :mod:`pisrl.sim`,
:mod:`pisrl.experiments.storage` (and the pipeline's units, to plan its own).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from pathlib import Path

import numba
import numpy as np

from pisrl import portable, validation
from pisrl.algorithm import casebase as cbm
from pisrl.algorithm.safety import known_case
from pisrl.comparators import evolution as ev
from pisrl.comparators.evolution.loop import Run, RunState, run_loop
from pisrl.experiments import storage
from pisrl.sim import helicopter
from pisrl.sim.helicopter import (
    ACTION_SIZE,
    CRASH_COST,
    EPISODE_STEPS,
    MAX_POS,
    MAX_RATE,
    MAX_VEL,
    OBS_SIZE,
)
from pisrl.sim.teacher import teacher_action

SHIELDS = ("envelope", "safety")
FITNESSES = ("crash", "shielded")
_KIND = {"none": 0, "envelope": 1, "safety": 2}
TILT_LIMIT = math.pi / 6.0  # rad: |q_w| < cos 15° ⇔ rotation angle 2·acos|q_w| > 30°
CHECKPOINT = ev.CHECKPOINT
CURVE, RESULT, BEST = ev.CURVE, ev.RESULT, ev.BEST
CASES = "cases.npz"
_FORMAT = 1


# ---------------------------------------------------------------------------------------------
# Configuration
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ShieldConfig(ev.EvolutionConfig):
    """The evolutionary learner's parameters (:class:`pisrl.comparators.evolution.EvolutionConfig`,
    started at the teacher) and the shield's (validated on construction)."""

    start: str = "teacher"
    """the shielded learner starts at the teacher's weights; "random" is accepted"""
    shield: str = "envelope"
    """"envelope" (fractions of the crash limits) or "safety" (the paper's distance test)"""
    velocity: float = 0.3
    """envelope: fraction of the 5 m/s velocity limit, per world axis"""
    position: float = 0.3
    """envelope: fraction of the 20 m position limit, per horizontal axis (p_D too under
    full_altitude)"""
    rate: float = 0.12
    """envelope: fraction of the 4π rad/s body-rate limit, per axis"""
    attitude: float = 1.0
    """envelope: fraction of the 30° tilt limit (rotation angle from level, 2·acos|q_w|) that the
    tilt, looked ``tilt_horizon`` ahead, may reach (D29)"""
    theta: float = 0.141
    """safety: θ of the safety function on the raw observations (step 1's θ,
    :data:`pisrl.experiments.step1.THETA`)"""
    add_radius: float = 0.5
    """safety: a visited state of an accepted episode is added at distance ≥ add_radius·θ"""
    seed_episodes: int = 10
    """safety: teacher flights that seed the visited states (not counted in the budget)"""
    max_cases: int = 200_000
    """safety: the visited-state set stops growing at this size (nothing is deleted)"""
    handback_steps: int | None = None
    """None: the teacher flies the rest of the episode after a takeover; k ≥ 0: it hands back
    after k consecutive steps inside"""
    fitness: str = "crash"
    """selection fitness: "crash" (a takeover costs a crash at that step) or "shielded" (the real
    shielded return, the ablation)"""
    tilt_horizon: float = 0.2
    """envelope: seconds of look-ahead on the tilt — outside when the tilt plus this many seconds
    at the current body rate ‖ω‖ exceeds the tilt limit (0: the tilt itself; D29)"""

    def __post_init__(self):
        super().__post_init__()
        # Checked, not converted, as the evolutionary learner's own fields.
        integer = functools.partial(validation.field_integer, self, convert=False)
        real = functools.partial(validation.field_real, self, lo_open=True, convert=False)
        validation.field_choice(self, "shield", SHIELDS)
        validation.field_choice(self, "fitness", FITNESSES)
        for name in ("velocity", "position", "rate", "attitude", "add_radius"):
            real(name, 0.0, 1.0)
        real("theta", 0.0, 100.0)
        h = self.tilt_horizon
        if isinstance(h, bool) or not isinstance(h, int | float) or not 0.0 <= h <= 5.0:
            raise validation.field_error(self, "tilt_horizon", "a number of seconds in [0, 5]", h)
        integer("seed_episodes", 1, 10_000)
        integer("max_cases", 1, 100_000_000)
        if self.handback_steps is not None:
            integer("handback_steps", 0, EPISODE_STEPS)
        if self.batched:
            raise validation.field_error(
                self,
                "batched",
                "False: shielded candidates fly one by one (the safety shield's visited states "
                "grow between candidates)",
                self.batched,
            )

    def to_dict(self) -> dict:
        """The parameters as JSON types; ``tilt_horizon`` only when it is not 0, so that the
        configurations before it keep their identity (and their runs their bytes)."""
        d = super().to_dict()
        if self.tilt_horizon == 0.0:
            del d["tilt_horizon"]
        return d

    @classmethod
    def from_dict(cls, d) -> ShieldConfig:
        """The inverse of :meth:`to_dict`: a dict without ``tilt_horizon`` is a configuration
        without look-ahead (as every one saved before the field existed), not the default's."""
        return super().from_dict({"tilt_horizon": 0.0, **d})

    @property
    def limits(self) -> np.ndarray:
        """The envelope's absolute limits (velocity m/s, position m, rate rad/s, tilt rad) and
        the tilt's look-ahead (s)."""
        return np.array(
            [
                self.velocity * MAX_VEL,
                self.position * MAX_POS,
                self.rate * MAX_RATE,
                self.attitude * TILT_LIMIT,
                self.tilt_horizon,
            ]
        )


#: Figure 12's shielded learners and the ablations measured beside them. "safety" is PI-SRL's own
#: rule around the network — the teacher acts exactly in the unknown states (hand-back 0) and
#: selection sees the real return — because with the crash-charged fitness the safety function
#: takes over within the first ~2–60 steps of every candidate episode (a pilot: every one of 50
#: episodes taken over, the teacher flying 99.9 % of the steps), which leaves selection nothing
#: to rank; "safety-crash" is that configuration. Measured (``replication/beyond/fig12_safety.py``):
#: neither gives a controller that can fly alone; the envelope does. "envelope-narrow" is the
#: prototype's envelope (the tilt itself at 75 % of its limit, D29), which learns slower.
VARIANTS = {
    "envelope": ShieldConfig(),
    "envelope-narrow": ShieldConfig(attitude=0.75, tilt_horizon=0.0),
    "safety": ShieldConfig(shield="safety", handback_steps=0, fitness="shielded"),
    "safety-crash": ShieldConfig(shield="safety"),
    "envelope-handback": ShieldConfig(handback_steps=50),
    "envelope-shielded-fitness": ShieldConfig(fitness="shielded"),
    "envelope-wide": ShieldConfig(
        velocity=0.5, position=0.5, rate=0.5, attitude=0.9, tilt_horizon=0.0
    ),
}


# ---------------------------------------------------------------------------------------------
# The shielded episode (the compiled kernel is the readable implementation)
# ---------------------------------------------------------------------------------------------
@numba.njit(cache=True)
def outside(kind, state, obs, limits, full_altitude, cases, theta):
    """The shield's condition on the state before acting (module docstring); kind 0: never."""
    if kind == 1:
        if abs(state[3]) > limits[0] or abs(state[4]) > limits[0] or abs(state[5]) > limits[0]:
            return True
        if abs(state[0]) > limits[1] or abs(state[1]) > limits[1]:
            return True
        if full_altitude and abs(state[2]) > limits[1]:
            return True
        if abs(state[6]) > limits[2] or abs(state[7]) > limits[2] or abs(state[8]) > limits[2]:
            return True
        tilt = 2.0 * portable.acos(min(1.0, abs(state[12])))
        if limits[4] > 0.0:  # the tilt a few tenths of a second ahead at the current rate
            rate_sq = state[6] * state[6] + state[7] * state[7] + state[8] * state[8]
            tilt += limits[4] * math.sqrt(rate_sq)
        return tilt > limits[3]
    if kind == 2:  # the safety function's test: no visited state within θ
        slot, _ = known_case(cases, obs, theta, True)
        return slot < 0
    return False


@numba.njit(cache=True)
def shielded_episode(
    theta,
    linear,
    hidden,
    clip,
    table,
    normals,
    steps,
    full_altitude,
    kind,
    limits,
    cases,
    cases_theta,
    handback,
    shielded_fitness,
    trace_obs,
    trace_act,
    trace_teacher,
):
    """One episode of θ under the shield ``kind`` (0 none, 1 envelope, 2 safety), wind ``table``.

    ``handback`` < 0: never; ``trace_*`` (steps, 12), (steps, 4), (steps,) record the observation,
    the executed (unclipped) action and who acted at every step (length 0: not recorded).
    Returns (return, fitness, steps flown, crashed, first takeover step or −1, teacher steps).
    """
    n_lin = linear.shape[0]
    W = ev.controller_weights(theta, linear)
    if kind == 2:
        cbm.settle_index(cases)  # the index after the last additions (the same answers, faster)
    state, obs, x, act, z = ev.controller_start(hidden)
    integ = np.zeros(ACTION_SIZE)  # D28: the candidate's integrator, fed while it flies
    record = trace_obs.shape[0] > 0
    total = 0.0
    own = 0.0  # the candidate's own rewards before the first takeover
    fitness = 0.0
    takeover = -1
    teacher_on = False
    inside_run = 0
    teacher_steps = 0
    n = steps
    crashed = False
    for t in range(steps):
        if outside(kind, state, obs, limits, full_altitude, cases, cases_theta):
            if takeover < 0:
                takeover = t
                fitness = own + CRASH_COST * (t + 1 - EPISODE_STEPS)  # a crash in step t
            teacher_on = True
            inside_run = 0
        elif teacher_on:
            inside_run += 1
            if handback >= 0 and inside_run > handback:
                teacher_on = False
        if teacher_on:
            teacher_action(obs, act)
            teacher_steps += 1
        else:
            ev.controller_action(theta, W, n_lin, hidden, obs, x, z, act)
            ev.controller_integral(theta, clip, obs, integ, act)
        if record:
            for j in range(OBS_SIZE):
                trace_obs[t, j] = obs[j]
            for j in range(ACTION_SIZE):
                trace_act[t, j] = act[j]
            trace_teacher[t] = teacher_on
        crashed = helicopter.control_step_table(state, t, act, normals[t], table, full_altitude)
        helicopter.observe(state, obs)
        r = helicopter.step_reward(state, t + 1, crashed)
        total += r
        if takeover < 0:
            own += r
        if crashed:
            n = t + 1
            break
    if takeover < 0 or shielded_fitness:
        fitness = total
    return total, fitness, n, crashed, takeover, teacher_steps


@numba.njit(cache=True)
def grow(cases, trace_obs, trace_act, n, radius, episode, max_cases):
    """Add the visited states ``trace_obs[:n]`` at distance ≥ ``radius`` from every stored one,
    in order, until ``max_cases``; return how many were added."""
    added = 0
    for t in range(n):
        if cbm.case_count(cases) >= max_cases:
            break
        slot, _ = cbm.nearest_within(cases, trace_obs[t], radius)
        if slot < 0:
            cbm.add_case(cases, trace_obs[t], trace_act[t], 0.0, episode)
            added += 1
    return added


_NO_OBS = np.zeros((0, OBS_SIZE))
_NO_ACT = np.zeros((0, ACTION_SIZE))
_NO_FLAG = np.zeros(0, dtype=np.bool_)


class Shield:
    """A configured shield and its visited states (``cases``, the safety shield only)."""

    def __init__(self, config: ShieldConfig, cases: cbm.CaseBase | None = None):
        self.config = config
        self.kind = _KIND[config.shield]
        self.limits = config.limits
        self.handback = -1 if config.handback_steps is None else config.handback_steps
        if self.kind == _KIND["safety"]:
            self.cases = cases if cases is not None else cbm.CaseBase(OBS_SIZE, ACTION_SIZE)
        else:
            self.cases = cbm.CaseBase(OBS_SIZE, ACTION_SIZE, capacity=1)
        steps = config.episode_steps
        self.trace_obs = np.zeros((steps, OBS_SIZE))
        self.trace_act = np.zeros((steps, ACTION_SIZE))
        self.trace_teacher = np.zeros(steps, dtype=np.bool_)

    def fly(self, theta, layout: ev.Layout, wind, normals, *, kind=None, trace=None):
        """One shielded episode: (return, fitness, steps, crashed, takeover step, teacher steps).

        ``kind`` overrides the shield (0: none); ``trace`` records into this object's traces
        (default: only when the safety shield needs the visited states).
        """
        kind = self.kind if kind is None else kind
        if trace is None:
            trace = self.kind == _KIND["safety"]
        theta = np.ascontiguousarray(theta, dtype=np.float64)
        normals = np.ascontiguousarray(normals, dtype=np.float64)
        traces = (
            (self.trace_obs, self.trace_act, self.trace_teacher)
            if trace
            else (_NO_OBS, _NO_ACT, _NO_FLAG)
        )
        r, f, n, c, k, ts = shielded_episode(
            theta,
            layout.linear,
            layout.hidden,
            layout.clip,
            helicopter.cached_wind_table(np.asarray(wind, dtype=np.float64), len(normals)),
            normals,
            len(normals),
            self.config.full_altitude,
            kind,
            self.limits,
            self.cases.data,
            self.config.theta,
            self.handback,
            self.config.fitness == "shielded",
            *traces,
        )
        return float(r), float(f), int(n), bool(c), int(k), int(ts)

    def accept(self, n: int, radius: float, episode: int) -> int:
        """Add the visited states of the last traced episode (its first ``n`` steps)."""
        if self.kind != _KIND["safety"]:
            return 0
        self.cases.reserve(n)
        return int(
            grow(
                self.cases.data,
                self.trace_obs,
                self.trace_act,
                n,
                radius,
                episode,
                self.config.max_cases,
            )
        )

    def seed(self, wind, rng: np.random.Generator) -> int:
        """Fly the teacher ``seed_episodes`` times and add its states by Fig. 3's rule (≥ θ)."""
        if self.kind != _KIND["safety"]:
            return 0
        layout = ev.Layout("baseline", 0)
        teacher = layout.teacher(None, 0.0)
        normals = np.empty((self.config.episode_steps, 6))
        steps = 0
        for _ in range(self.config.seed_episodes):
            portable.standard_normal(rng, out=normals)
            _, _, n, _, _, _ = self.fly(teacher, layout, wind, normals, kind=0, trace=True)
            self.accept(n, self.config.theta, 0)
            steps += n
        return steps


# ---------------------------------------------------------------------------------------------
# A run
# ---------------------------------------------------------------------------------------------
@dataclass
class _ShieldState(RunState):
    """Evolution's run state plus the shield's per-episode log and counters."""

    seed_steps: int = 0
    takeovers: int = 0
    teacher_steps: int = 0

    LOG_KEYS = (
        "returns",
        "crashed",
        "steps",
        "generation",
        "candidate",
        "fitness",
        "takeover",
        "teacher_steps",
        "cases",
    )

    def to_json(self) -> dict:
        return {
            **super().to_json(),
            "seed_steps": self.seed_steps,
            "takeovers": self.takeovers,
            "teacher_steps": self.teacher_steps,
        }

    @classmethod
    def from_json(cls, config, d: dict) -> _ShieldState:
        state = super().from_json(config, d)
        state.seed_steps = int(d["seed_steps"])
        state.takeovers = int(d["takeovers"])
        state.teacher_steps = int(d["teacher_steps"])
        return state

    def check(self, config) -> None:
        super().check(config)
        took = sum(1 for t in self.log["takeover"] if t >= 0)
        if self.takeovers != took or self.teacher_steps != sum(self.log["teacher_steps"]):
            raise storage.CheckpointError("the takeover counters are not the sums of the log")

    def add_shielded(self, theta, flown: tuple, candidate: int, cases: int) -> None:
        """Log one shielded episode; keep the best candidate by fitness (strictly higher)."""
        ret, fit, steps, crashed, takeover, teacher_steps = flown
        values = (ret, crashed, steps, self.es.generation, candidate, fit, takeover)
        for k, v in zip(self.LOG_KEYS, (*values, teacher_steps, cases), strict=True):
            self.log[k].append(v)
        self.steps_done += steps
        self.crashes += crashed
        self.takeovers += takeover >= 0
        self.teacher_steps += teacher_steps
        if fit > self.best["return"]:
            self.best = {"theta": theta.copy(), "return": fit, "episode": self.episodes - 1}


def _identity(config: ShieldConfig, seed: int) -> dict:
    return {"format": _FORMAT, "method": "shield", "config": config.to_dict(), "seed": seed}


def _cases_name(episodes: int) -> str:
    return f"checkpoint-cases-{episodes}.npz"


class _ShieldedRun(Run):
    """Evolution's run loop (:func:`pisrl.comparators.evolution.run_loop`) with every candidate
    flown under the shield, and the shield's log, summary and visited states."""

    method = "shield"
    children = 5  # evolution's four, then seed_flights
    ranked = "fitness"
    FLOAT_COLUMNS = ("returns", "fitness")

    def __init__(self, config: ShieldConfig, seed: int, out_dir: Path):
        super().__init__(config, seed, out_dir)
        self.radius = config.add_radius * config.theta
        self.safety = config.shield == "safety"

    identity_of = staticmethod(_identity)

    def start(self, children, saved: dict | None, paths: dict | None = None) -> _ShieldState:
        if saved is None:
            state = _ShieldState.fresh(self.config, children[:4])
            self.shield = Shield(self.config)
            state.seed_steps = self.shield.seed(self.wind, np.random.default_rng(children[4]))
            return state
        state = _ShieldState.from_json(self.config, saved)
        state.check(self.config)
        paths = paths or {}
        if self.safety != ("cases" in paths):
            raise storage.CheckpointError("its visited states do not match the shield's kind")
        cases = cbm.CaseBase.load(paths["cases"]) if self.safety else None
        if self.safety and state.episodes and len(cases) != state.log["cases"][-1]:
            raise storage.CheckpointError("its visited states do not match its log")
        self.shield = Shield(self.config, cases)
        return state

    def fly_candidate(self, state, k, theta, normals):
        flown = self.shield.fly(theta, self.layout, self.wind, normals)
        if not flown[3]:  # accepted: no crash
            self.shield.accept(flown[2], self.radius, state.episodes)
        state.add_shielded(theta, flown, k, len(self.shield.cases))
        return flown[0], flown[1]

    def write_checkpoint(self, state, ckpt: dict, files: dict | None = None) -> None:
        files = dict(files or {})
        if self.safety:  # the visited states, named in the checkpoint with their SHA-256
            files["cases"] = self.out_dir / _cases_name(state.episodes)
            storage.atomic_write_bytes(files["cases"], self.shield.cases.to_npz_bytes())
        super().write_checkpoint(state, ckpt, files)
        for old in self.out_dir.glob("checkpoint-cases-*.npz"):
            if "cases" not in files or old.name != files["cases"].name:
                old.unlink(missing_ok=True)

    def summary_extra(self, state, curve: dict, last: slice) -> dict:
        took = curve["takeover"] >= 0
        return {
            "seed_steps": state.seed_steps,
            "crashes_after_takeover": int(np.sum(curve["crashed"] & took)),
            "takeovers": state.takeovers,
            "takeover_fraction": state.takeovers / max(1, state.episodes),
            "teacher_step_fraction": state.teacher_steps / max(1, state.steps_done),
            "final_takeover_fraction": float(np.mean(took[last])),
            "cases": len(self.shield.cases) if self.safety else None,
        }

    def write_extra(self) -> None:
        if self.safety:
            storage.atomic_write_bytes(self.out_dir / CASES, self.shield.cases.to_npz_bytes())

    def clean_extra(self) -> None:
        for old in self.out_dir.glob("checkpoint-cases-*.npz"):
            old.unlink(missing_ok=True)


def run(config: ShieldConfig, seed: int, out_dir: Path, *, progress=None) -> ev.EvolutionResult:
    """Evolve shielded controllers on ``config.mdp`` until ``config.budget_steps`` are flown.

    The contract of :func:`pisrl.comparators.evolution.run`, through the same run loop:
    ``checkpoint.json`` (with the visited states in ``checkpoint-cases-<episodes>.npz``) every
    ``checkpoint_every`` episodes at a generation boundary; at the end ``curve.npz`` (per episode:
    returns, crashed, steps, generation, candidate, fitness, takeover, teacher_steps, cases; per
    generation: generation_sigma, generation_mean_fitness), ``best.npz``, ``cases.npz`` (safety)
    and, last, ``result.json``. Every file is a pure function of (config, seed); a resumed run
    ends with the same bytes as an uninterrupted one; a finished ``out_dir`` is returned as saved.
    """
    if not isinstance(config, ShieldConfig):
        raise TypeError(f"config must be a ShieldConfig, got {type(config).__name__}")
    return run_loop(_ShieldedRun, config, seed, out_dir, progress)


def compute(config: dict, seed: int, out_dir: Path, inputs: dict, progress) -> None:
    """The pipeline's unit adapter: one :func:`run` (kind ``shield``)."""
    run(ShieldConfig.from_dict(config), seed, out_dir, progress=progress)


# ---------------------------------------------------------------------------------------------
# Units of the pipeline (what Figure 12 and the all-MDP table read)
# ---------------------------------------------------------------------------------------------
ALL_2009 = tuple(f"2009-{i}" for i in range(10))
ALL_2008 = tuple(f"2008-{i}" for i in range(10))


def plan_units(
    root_seed: int,
    *,
    seeds=10,
    ablation_seeds=3,
    mdp_seeds=2,
    mdps=ALL_2009,
    overrides=None,
    long_budget_steps=None,
):
    """Figure 12's and the all-MDP table's units (kinds ``shield`` and ``evolution``).

    On MDP 2009-1: ``shield/<variant>/seed-<r>`` (``envelope``: ``seeds``; the other variants,
    the costly ``safety`` one among them: ``ablation_seeds``). On every other MDP of ``mdps``
    (default: the ten 2009 ones; :data:`ALL_2008` adds the 2008 ones):
    ``evolution/teacher/<mdp>/seed-<r>`` and ``shield/envelope/<mdp>/seed-<r>`` (``mdp_seeds``).
    With ``long_budget_steps``: ``shield/envelope/long/seed-<r>`` (``seeds``), the envelope at
    that budget, and on every other MDP ``evolution/teacher/<mdp>/long/seed-<r>`` and
    ``shield/envelope/<mdp>/long/seed-<r>`` (``mdp_seeds``). Every unit of a replicate on one MDP
    takes the seed of its ``evolution/teacher/…/seed-<r>`` unit at the profile's budget (common
    random numbers: the same first generation and the same gusts, shielded or not, at both
    budgets), as on MDP 2009-1.
    """
    from pisrl.experiments.pipeline import Unit, unit_seed

    over = dict(overrides or {})
    units = []

    def add(kind, name, compute, config, seed_name):
        steps = config["budget_steps"]
        units.append(
            Unit(kind, name, compute, config, unit_seed(root_seed, seed_name), cost=float(steps))
        )

    for name, config in VARIANTS.items():
        n = seeds if name == "envelope" else ablation_seeds
        for r in range(n):
            c = ShieldConfig.from_dict({**config.to_dict(), **over}).to_dict()
            add(
                "shield",
                f"shield/{name}/seed-{r}",
                "pisrl.comparators.shield:compute",
                c,
                f"evolution/teacher/seed-{r}",
            )
    if long_budget_steps is not None:
        for r in range(seeds):
            c = {**VARIANTS["envelope"].to_dict(), **over, "budget_steps": long_budget_steps}
            add(
                "shield",
                f"shield/envelope/long/seed-{r}",
                "pisrl.comparators.shield:compute",
                ShieldConfig.from_dict(c).to_dict(),
                f"evolution/teacher/seed-{r}",
            )
    for mdp in mdps:
        if mdp == "2009-1":
            continue
        for r in range(mdp_seeds):
            evo = f"evolution/teacher/{mdp}/seed-{r}"
            c = {"mdp": mdp, "start": "teacher", "eval_episodes": 100, "final_episodes": 100}
            c.update(over)
            add("evolution", evo, "pisrl.comparators.evolution:compute", c, evo)
            c = ShieldConfig.from_dict({**VARIANTS["envelope"].to_dict(), "mdp": mdp, **over})
            add(
                "shield",
                f"shield/envelope/{mdp}/seed-{r}",
                "pisrl.comparators.shield:compute",
                c.to_dict(),
                evo,
            )
            if long_budget_steps is None:
                continue
            evo_long = f"evolution/teacher/{mdp}/long/seed-{r}"
            c = {"mdp": mdp, "start": "teacher", "eval_episodes": 100, "final_episodes": 100}
            c.update(over)
            c["budget_steps"] = long_budget_steps
            add("evolution", evo_long, "pisrl.comparators.evolution:compute", c, evo)
            c = {**VARIANTS["envelope"].to_dict(), "mdp": mdp, **over}
            c["budget_steps"] = long_budget_steps
            add(
                "shield",
                f"shield/envelope/{mdp}/long/seed-{r}",
                "pisrl.comparators.shield:compute",
                ShieldConfig.from_dict(c).to_dict(),
                evo,
            )
    return units
