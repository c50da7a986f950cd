"""The RL-Competition generalized helicopter hovering simulator: its Python API and rollouts.

The compiled dynamics (state layout, constants, one control step, observation and reward) are in
:mod:`pisrl.sim.dynamics` (``docs/simulator.md``); every name of it is importable from here too.
This module adds what Python callers use:

* the kernels with their arguments checked (sizes, dtypes, finiteness: a ``ValueError`` or
  ``TypeError`` naming the argument instead of a read or write out of bounds) when Python calls
  them, unchanged at full speed when compiled code calls them
  (:func:`pisrl.validation.compiled_with_checks`): :func:`control_step`,
  :func:`control_step_table`, :func:`observe`, :func:`step_reward`, :func:`wind_at`,
  :func:`wind_table`; the other modules' compiled loops import them from here;
* :func:`as_wind`, eight wind coefficients from a 2008 pair, a 2009 8-vector or a competition
  MDP name (:mod:`pisrl.sim.mdps`), and :func:`cached_wind_table`, an MDP's sub-step wind values
  computed once;
* rollouts: :func:`rollout` (the teacher, an open-loop plan or any callable policy),
  :func:`rollout_seeded`, and :func:`evaluate_linear`, many episodes of linear controllers in
  parallel; :func:`check_normals` and :func:`check_action` validate their inputs.

Imports: numpy, numba, :mod:`pisrl.portable`, :mod:`pisrl.validation` and the simulator's own
modules (:mod:`pisrl.sim.dynamics`, :mod:`pisrl.sim.mdps`, :mod:`pisrl.sim.teacher`).
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable
from typing import NamedTuple

import numba
import numpy as np

from pisrl import portable, validation
from pisrl.sim import dynamics, mdps
from pisrl.sim.dynamics import *  # noqa: F403 - every constant and kernel, re-exported
from pisrl.sim.dynamics import (
    ACTION_SIZE,
    EPISODE_STEPS,
    MAX_ACTION,
    MAX_NORMAL,
    OBS_SIZE,
    STATE_SIZE,
    SUBSTEPS,
    clip,
    start_episode,
)
from pisrl.sim.teacher import TEACHER_B, TEACHER_W, linear_action


def new_state() -> np.ndarray:
    """The start of every episode (§2): at rest at the origin, level, facing north, no gusts
    (the state :func:`start_episode` writes)."""
    state = np.zeros(STATE_SIZE)
    start_episode(state, np.zeros(OBS_SIZE))
    return state


# ---------------------------------------------------------------------------------------------
# Checked entry points: the kernels of pisrl.sim.dynamics, called from Python, validate their
# arguments first (pisrl.validation): a wrong size is a ValueError naming the argument, never a
# read or write out of bounds. Compiled callers get the kernels unchanged.
# ---------------------------------------------------------------------------------------------
_STATE_TEXT = "the simulator state: position, velocity, body rates, quaternion, gusts"
_WIND_TEXT = "the eight wind coefficients of as_wind"
_MAX_T = 10**9  # control steps: far beyond any episode, far below int64 overflow


def _checked_state(state) -> np.ndarray:
    return validation.array(state, "state", (STATE_SIZE,), out=True, what=_STATE_TEXT)


def _checked_wind(wind) -> np.ndarray:
    return validation.array(wind, "wind", (8,), what=_WIND_TEXT)


def _step_arguments(state, t, action, xi):
    return (
        _checked_state(state),
        validation.integer(t, "t", 0, _MAX_T),
        validation.array(
            action, "action", (ACTION_SIZE,), what="aileron, elevator, rudder, collective"
        ),
        validation.array(
            xi, "xi", (6,), bound=MAX_NORMAL, what="six standard normals u, v, w, p, q, r"
        ),
    )


def _check_control_step(state, t, action, xi, wind, full_altitude):
    return (
        *_step_arguments(state, t, action, xi),
        _checked_wind(wind),
        validation.boolean(full_altitude, "full_altitude"),
    )


def _check_control_step_table(state, t, action, xi, table, full_altitude):
    args = _step_arguments(state, t, action, xi)
    table = validation.array(table, "table", (None, 2), what="wind_table(wind, n): north, east")
    if len(table) < (args[1] + 1) * SUBSTEPS:
        raise ValueError(
            f"table: the wind table is shorter than the episode: control step t={args[1]} needs "
            f"at least {(args[1] + 1) * SUBSTEPS} rows (wind_table(wind, n) with n > t), got "
            f"{len(table)}"
        )
    return (*args, table, validation.boolean(full_altitude, "full_altitude"))


def _check_observe(state, out):
    out = validation.array(out, "out", (OBS_SIZE,), out=True, finite=False)
    return _checked_state(state), out


def _check_step_reward(state, t_after, crashed):
    return (
        _checked_state(state),
        validation.integer(t_after, "t_after", 0, _MAX_T),
        validation.boolean(crashed, "crashed"),
    )


def _check_wind_at(wind, tau):
    return _checked_wind(wind), validation.real(tau, "tau")


def _check_wind_table(wind, steps):
    return _checked_wind(wind), validation.integer(steps, "steps", 0, EPISODE_STEPS)


control_step = validation.compiled_with_checks(dynamics.control_step, _check_control_step)
control_step_table = validation.compiled_with_checks(
    dynamics.control_step_table, _check_control_step_table
)
observe = validation.compiled_with_checks(dynamics.observe, _check_observe)
step_reward = validation.compiled_with_checks(dynamics.step_reward, _check_step_reward)
wind_at = validation.compiled_with_checks(dynamics.wind_at, _check_wind_at)
wind_table = validation.compiled_with_checks(dynamics.wind_table, _check_wind_table)


# ---------------------------------------------------------------------------------------------
# Episodes
# ---------------------------------------------------------------------------------------------
@numba.njit(cache=True)
def _linear_episode(W, b, table, normals, noisy, steps, full_altitude, obs, actions, rewards):
    """A closed-loop episode of the linear controller a = W·o + b; returns (n, crashed)."""
    state = np.zeros(STATE_SIZE)
    start_episode(state, obs[0])
    no_gust = np.zeros(6)
    raw = np.zeros(ACTION_SIZE)
    for t in range(steps):
        linear_action(W, b, obs[t], raw)
        for i in range(ACTION_SIZE):
            actions[t, i] = clip(raw[i], MAX_ACTION)
        xi = normals[t] if noisy else no_gust
        crashed = control_step_table(state, t, raw, xi, table, full_altitude)
        observe(state, obs[t + 1])
        rewards[t] = step_reward(state, t + 1, crashed)
        if crashed:
            return t + 1, True
    return steps, False


@numba.njit(cache=True)
def _open_loop_episode(plan, table, normals, noisy, steps, full_altitude, obs, actions, rewards):
    """An episode of the action sequence ``plan`` (steps, 4); returns (n, crashed)."""
    state = np.zeros(STATE_SIZE)
    start_episode(state, obs[0])
    no_gust = np.zeros(6)
    for t in range(steps):
        for i in range(ACTION_SIZE):
            actions[t, i] = clip(plan[t, i], MAX_ACTION)
        xi = normals[t] if noisy else no_gust
        crashed = control_step_table(state, t, plan[t], xi, table, full_altitude)
        observe(state, obs[t + 1])
        rewards[t] = step_reward(state, t + 1, crashed)
        if crashed:
            return t + 1, True
    return steps, False


@numba.njit(cache=True, parallel=True)
def _linear_batch(W, b, table, normals, noisy, steps, full_altitude, returns, lengths, crashed):
    """Returns of many episodes of linear controllers (one W, b per episode), in parallel.

    Each return is the sum of the rewards in step order, as :attr:`Rollout.total_reward`.
    """
    for e in numba.prange(returns.shape[0]):
        state = np.zeros(STATE_SIZE)
        obs = np.zeros(OBS_SIZE)
        start_episode(state, obs)
        no_gust = np.zeros(6)
        raw = np.zeros(ACTION_SIZE)
        total = 0.0
        length = steps
        hit = False
        for t in range(steps):
            linear_action(W[e], b[e], obs, raw)
            xi = normals[e, t] if noisy else no_gust
            c = control_step_table(state, t, raw, xi, table, full_altitude)
            observe(state, obs)
            total += step_reward(state, t + 1, c)
            if c:
                length = t + 1
                hit = True
                break
        returns[e] = total
        lengths[e] = length
        crashed[e] = hit


class Rollout(NamedTuple):
    """One episode: ``observations`` (n+1, 12), executed ``actions`` (n, 4), ``rewards`` (n,)."""

    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    steps: int
    crashed: bool

    @property
    def total_reward(self) -> float:
        """The return: the rewards summed in step order (as :func:`evaluate_linear` sums them)."""
        return float(np.cumsum(self.rewards)[-1]) if len(self.rewards) else 0.0


Policy = str | np.ndarray | Callable[[np.ndarray], np.ndarray]

# Wind tables of recently used MDPs, keyed by the coefficients' bytes (each ≤ 0.96 MB).
_TABLES: OrderedDict[bytes, np.ndarray] = OrderedDict()
_TABLES_KEPT = 16
_TABLES_LOCK = threading.Lock()


def cached_wind_table(coefficients: np.ndarray, steps: int = EPISODE_STEPS) -> np.ndarray:
    """:func:`wind_table` of ``coefficients`` (8,) for ``steps`` control steps, read-only, reused.

    The wind of an MDP is the same in every episode; a batch, or a series of episodes on one MDP,
    evaluates its sines once.
    """
    coefficients = np.array(_checked_wind(coefficients), dtype=np.float64)  # a private copy
    steps = validation.integer(steps, "steps", 0, EPISODE_STEPS)
    key = coefficients.tobytes()
    with _TABLES_LOCK:
        table = _TABLES.get(key)
        if table is not None and len(table) >= steps * SUBSTEPS:
            _TABLES.move_to_end(key)
            return table[: steps * SUBSTEPS]
    table = wind_table.kernel(coefficients, max(steps, 1))
    table.setflags(write=False)
    with _TABLES_LOCK:
        _TABLES[key] = table
        while len(_TABLES) > _TABLES_KEPT:
            _TABLES.popitem(last=False)
    return table[: steps * SUBSTEPS]


def _check_steps(steps) -> int:
    if isinstance(steps, bool) or not isinstance(steps, int | np.integer):
        raise TypeError(f"steps must be an integer in [1, {EPISODE_STEPS}], got {steps!r}")
    if not 1 <= steps <= EPISODE_STEPS:
        raise ValueError(f"steps must be in [1, {EPISODE_STEPS}], got {steps}")
    return int(steps)


def check_normals(normals, steps: int, name: str = "normals") -> tuple[np.ndarray, bool]:
    """Validate gust normals: ``None`` (noise-free) or an ``(n, 6)`` array with n ≥ ``steps``.

    Returns the first ``steps`` rows (C-contiguous float64) and whether the episode is noisy.
    """
    if normals is None:
        return np.zeros((1, 6)), False
    arr = validation.array(normals, name, None, finite=False)  # the type; the shape below
    if arr.ndim != 2 or arr.shape[1] != 6 or arr.shape[0] < steps:
        raise ValueError(
            f"{name} must be None (noise-free) or an array of shape ({steps}, 6): one row of six "
            f"standard normals (u, v, w, p, q, r) per control step, at least {steps} rows; "
            f"got shape {arr.shape}"
        )
    arr = validation.array(arr[:steps], name, (steps, 6), bound=MAX_NORMAL, what="standard normals")
    return arr, True


def check_action(action, name: str = "action") -> np.ndarray:
    """A finite 4-vector (aileron, elevator, rudder, collective); values are clipped later."""
    try:
        arr = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(
            f"{name} must be four real numbers (aileron, elevator, rudder, collective; each "
            f"clipped to [-1, 1]), got {action!r}"
        ) from None
    if arr.shape != (ACTION_SIZE,):
        raise ValueError(
            f"{name} must have shape (4,) (aileron, elevator, rudder, collective; each clipped "
            f"to [-1, 1]), got shape {arr.shape}"
        )
    if not np.isfinite(arr).all():
        raise ValueError(
            f"{name} must be finite: four real numbers, each clipped to [-1, 1]; "
            f"NaN and inf are not actions, got {arr}"
        )
    return arr


def as_wind(wind) -> np.ndarray:
    """Eight wind coefficients (A, Ω, φ, C per axis) from any accepted wind description.

    ``wind`` is ``None`` (no wind), a 2008 pair ``(p1, p2)`` in [−1, 1], a 2009 8-vector in
    [0, 1] (north maxStr, hz, phase, center, then east), a competition MDP name such as
    ``"2009-1"`` or ``"2008-0"``, or a :class:`pisrl.sim.mdps.Wind`.
    """
    return mdps.as_wind_object(wind).coefficients


def rollout(
    policy: Policy,
    wind,
    normals=None,
    steps: int = EPISODE_STEPS,
    *,
    full_altitude: bool = False,
) -> Rollout:
    """Fly one episode from the start state.

    ``policy`` is ``"baseline"`` (the teacher, :mod:`pisrl.sim.teacher`), an open-loop
    ``(steps, 4)`` action array, or a callable ``obs -> action``. ``wind``: see :func:`as_wind`.
    ``normals`` is ``None`` (noise-free) or a ``(steps, 6)`` array of standard normals, one row
    per control step. The episode stops at a crash; ``full_altitude`` (``True`` or ``False``,
    a ``TypeError`` otherwise) adds the altitude crash test (§7).
    """
    steps = _check_steps(steps)
    coeffs = as_wind(wind)
    xi_all, noisy = check_normals(normals, steps)
    full_altitude = validation.boolean(full_altitude, "full_altitude")
    if isinstance(policy, str):
        if policy != "baseline":
            raise ValueError(
                f"policy must be 'baseline', an open-loop (steps, 4) action array or a callable "
                f"obs -> action, got {policy!r}"
            )
        kind = "baseline"
    elif callable(policy):
        kind = "callable"
    else:
        plan = validation.array(policy, "policy", None, finite=False)
        if plan.ndim != 2 or plan.shape[1] != ACTION_SIZE or plan.shape[0] < steps:
            raise ValueError(
                f"policy, as an open-loop plan, must have shape ({steps}, 4): one action "
                f"(aileron, elevator, rudder, collective) per control step; got shape {plan.shape}"
            )
        plan = np.ascontiguousarray(plan[:steps])
        if not np.isfinite(plan).all():
            raise ValueError("policy, as an open-loop plan, must be finite (no NaN or inf actions)")
        kind = "plan"
    table = cached_wind_table(coeffs, steps)
    obs = np.empty((steps + 1, OBS_SIZE))
    actions = np.empty((steps, ACTION_SIZE))
    rewards = np.empty(steps)
    if kind == "baseline":
        args = (TEACHER_W, TEACHER_B, table, xi_all, noisy, steps, full_altitude)
        n, crashed = _linear_episode(*args, obs, actions, rewards)
    elif kind == "plan":
        args = (plan, table, xi_all, noisy, steps, full_altitude)
        n, crashed = _open_loop_episode(*args, obs, actions, rewards)
    else:
        args = (policy, table, xi_all, noisy, steps, full_altitude)
        n, crashed = _callable_episode(*args, obs, actions, rewards)
    return Rollout(obs[: n + 1], actions[:n], rewards[:n], int(n), bool(crashed))


def _callable_episode(policy, table, normals, noisy, steps, full_altitude, obs, actions, rewards):
    # The arguments are checked (rollout, check_action): the kernels are called unchecked.
    state = new_state()
    no_gust = np.zeros(6)
    observe.kernel(state, obs[0])
    for t in range(steps):
        a = np.ascontiguousarray(check_action(policy(obs[t].copy()), "policy(obs)"))
        np.clip(a, -MAX_ACTION, MAX_ACTION, out=actions[t])
        xi = normals[t] if noisy else no_gust
        crashed = control_step_table.kernel(state, t, a, xi, table, full_altitude)
        observe.kernel(state, obs[t + 1])
        rewards[t] = step_reward.kernel(state, t + 1, crashed)
        if crashed:
            return t + 1, True
    return steps, False


def rollout_seeded(
    policy: Policy,
    wind,
    rng: np.random.Generator,
    steps: int = EPISODE_STEPS,
    *,
    full_altitude: bool = False,
) -> Rollout:
    """:func:`rollout` with the gust normals ``portable.standard_normal(rng, (steps, 6))``.

    This is the stream :class:`pisrl.sim.env.HelicopterHoverEnv` draws (six normals per step:
    the same numbers), so ``rollout_seeded(p, w, np.random.default_rng(s))`` is the episode of
    ``env.reset(seed=s)`` under the same policy.
    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    steps = _check_steps(steps)
    validation.boolean(full_altitude, "full_altitude")
    normals = portable.standard_normal(rng, (steps, 6))
    return rollout(policy, wind, normals, steps, full_altitude=full_altitude)


class BatchResult(NamedTuple):
    """Per-episode ``returns`` (E,), ``steps`` (E,) and ``crashed`` (E,) of a batch."""

    returns: np.ndarray
    steps: np.ndarray
    crashed: np.ndarray


def evaluate_linear(
    wind,
    normals=None,
    *,
    weights=None,
    bias=None,
    episodes: int | None = None,
    steps: int = EPISODE_STEPS,
    full_altitude: bool = False,
) -> BatchResult:
    """Fly many episodes of linear controllers ``a = W·o + b`` (default: the baseline).

    ``normals`` is ``None`` (noise-free) or an ``(E, steps, 6)`` array (episode e uses
    ``normals[e]``); ``weights`` is ``(4, 12)`` or ``(E, 4, 12)``, ``bias`` ``(4,)`` or ``(E, 4)``.
    Episodes run in parallel threads; each episode's numbers do not depend on the batch, and
    each return equals :attr:`Rollout.total_reward` of the same episode through :func:`rollout`.
    """
    steps = _check_steps(steps)
    full_altitude = validation.boolean(full_altitude, "full_altitude")
    coeffs = as_wind(wind)
    W = TEACHER_W if weights is None else validation.array(weights, "weights", None, finite=False)
    b = TEACHER_B if bias is None else validation.array(bias, "bias", None, finite=False)
    sizes = {len(x) for x, nd in ((W, 3), (b, 2)) if x.ndim == nd}
    if normals is not None:
        xi = validation.array(normals, "normals", None, finite=False)
        if xi.ndim != 3 or xi.shape[1] < steps or xi.shape[2] != 6:
            raise ValueError(
                f"normals must be None (noise-free) or an array of shape (episodes, {steps}, 6): "
                f"one row of six standard normals per control step of each episode; "
                f"got shape {xi.shape}"
            )
        xi = validation.array(
            xi[:, :steps], "normals", (None, steps, 6), bound=MAX_NORMAL, what="standard normals"
        )
        sizes.add(len(xi))
    if episodes is not None:
        if isinstance(episodes, bool) or not isinstance(episodes, int | np.integer):
            raise TypeError(f"episodes must be a positive integer, got {episodes!r}")
        sizes.add(int(episodes))
    if len(sizes) > 1:
        raise ValueError(
            "inconsistent numbers of episodes in weights, bias, normals and episodes: "
            f"{sorted(sizes)}"
        )
    n = sizes.pop() if sizes else 1
    if n < 1:
        raise ValueError(f"episodes must be at least 1, got {n}")
    if W.shape == (ACTION_SIZE, OBS_SIZE):
        W = np.broadcast_to(W, (n, ACTION_SIZE, OBS_SIZE))
    if b.shape == (ACTION_SIZE,):
        b = np.broadcast_to(b, (n, ACTION_SIZE))
    if W.shape != (n, ACTION_SIZE, OBS_SIZE) or b.shape != (n, ACTION_SIZE):
        raise ValueError(
            "weights must have shape (4, 12) or (episodes, 4, 12) and bias (4,) or (episodes, 4); "
            f"got {W.shape} and {b.shape}"
        )
    if not (np.isfinite(W).all() and np.isfinite(b).all()):
        raise ValueError("weights and bias must be finite (no NaN or inf)")
    W = np.ascontiguousarray(W)
    b = np.ascontiguousarray(b)
    if normals is None:
        xi, noisy = np.zeros((n, 1, 6)), False
    else:
        xi, noisy = np.ascontiguousarray(xi), True
    table = cached_wind_table(coeffs, steps)
    returns = np.zeros(n)
    lengths = np.zeros(n, dtype=np.int64)
    crashed = np.zeros(n, dtype=np.bool_)
    _linear_batch(W, b, table, xi, noisy, steps, full_altitude, returns, lengths, crashed)
    return BatchResult(returns, lengths, crashed)
