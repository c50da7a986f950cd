"""The RL-Competition generalized helicopter hovering simulator (spec ``helicopter.md``).

The dynamics are a pure function of (state, action, six standard normals, wind): the random
source stays outside the compiled kernels, so that a test can feed an explicit array of normals
and compare two implementations step for step.

State layout (one float64 vector of length :data:`STATE_SIZE`):

====== ========= ================================================================
slice  symbol    meaning
====== ========= ================================================================
0:3    p         world (north, east, down) position, m
3:6    v         world velocity, m/s
6:9    ω         body angular rate (p, q, r), rad/s
9:13   q         unit quaternion (x, y, z, w), body → world, Hamilton, w last
13:19  n         gust noise (u, v, w, p, q, r)
====== ========= ================================================================

The number of control steps taken, ``t``, is kept beside the vector.

Wind is given to the kernels as eight coefficients ``(A_N, Ω_N, φ_N, C_N, A_E, Ω_E, φ_E, C_E)``
with ``wind(τ) = A·sin(Ω·τ + φ) + C`` per axis; :func:`as_wind` builds them from a 2008 pair, a
2009 8-vector or a competition MDP name (:mod:`pisrl.mdps`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numba
import numpy as np

from pisrl import mdps
from pisrl.teacher import TEACHER_B, TEACHER_W, linear_action

# ---------------------------------------------------------------------------------------------
# §1 Constants
# ---------------------------------------------------------------------------------------------
CONTROL_DT = 0.1  # s, one agent action per control step
SUBSTEPS = 10  # explicit-Euler sub-steps per control step
DT = 0.01  # s, integration step
EPISODE_STEPS = 6000  # control steps in an episode (10 simulated minutes)

LINEAR_DRAG = (0.18, 0.43, 0.49)  # 1/s, body u, v, w
ANGULAR_DRAG = (12.78, 10.12, 8.16)  # 1/s, p, q, r
AILERON_GAIN = 33.04  # rad/s² per unit action, on ṗ
ELEVATOR_GAIN = -33.32  # rad/s² per unit action, on q̇
RUDDER_GAIN = 70.54  # rad/s² per unit action, on ṙ
COLLECTIVE_GAIN = -42.15  # m/s² per unit action, on body ẇ
TAIL_ROTOR_THRUST = -0.54  # m/s², on body y
GRAVITY = 9.81  # m/s², on world down

GUST_SIGMA = (0.1941, 0.2975, 0.6058, 0.1508, 0.2492, 0.0734)  # u, v, w, p, q, r
GUST_MEMORY = 0.8
GUST_MULTIPLIER = 2.0

MAX_VEL = 5.0  # m/s
MAX_POS = 20.0  # m
MAX_RATE = 2 * 3.1415 * 2  # rad/s, the competition's literal (not 4π)
MIN_QW = math.cos(15.0 / 180.0 * math.pi)  # crash when |q_w| falls below it
MAX_ACTION = 1.0
WIND_MAX = 5.0  # m/s

#: Crash penalty per remaining step: 3·MAX_POS² + 3·MAX_RATE² + 3·MAX_VEL² + (1 − cos²15°).
CRASH_COST = 3 * MAX_POS**2 + 3 * MAX_RATE**2 + 3 * MAX_VEL**2 + (1.0 - MIN_QW**2)

STATE_SIZE = 19
OBS_SIZE = 12
ACTION_SIZE = 4

#: Observation bounds, in the order [u, v, w, x, y, z, p, q, r, qx, qy, qz].
OBS_BOUNDS = np.array([MAX_VEL] * 3 + [MAX_POS] * 3 + [MAX_RATE] * 3 + [1.0] * 3)
OBS_BOUNDS.setflags(write=False)

_LDX, _LDY, _LDZ = LINEAR_DRAG
_ADP, _ADQ, _ADR = ANGULAR_DRAG
_G0, _G1, _G2, _G3, _G4, _G5 = GUST_SIGMA
_GUST_GAIN = (1.0 - GUST_MEMORY) * GUST_MULTIPLIER  # 0.2 · 2.0


def new_state() -> np.ndarray:
    """The start of every episode (§2): at rest at the origin, level, facing north, no gusts."""
    state = np.zeros(STATE_SIZE)
    state[12] = 1.0
    return state


# ---------------------------------------------------------------------------------------------
# Quaternion helpers (x, y, z, w), Hamilton product
# ---------------------------------------------------------------------------------------------
@numba.njit(cache=True, inline="always")
def _qmul(ax, ay, az, aw, bx, by, bz, bw):
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


@numba.njit(cache=True, inline="always")
def _rotate(vx, vy, vz, qx, qy, qz, qw):
    """q ⊗ (v, 0) ⊗ q*: a body vector expressed in the world frame (R v)."""
    tx, ty, tz, tw = _qmul(qx, qy, qz, qw, vx, vy, vz, 0.0)
    rx, ry, rz, _ = _qmul(tx, ty, tz, tw, -qx, -qy, -qz, qw)
    return rx, ry, rz


@numba.njit(cache=True, inline="always")
def _to_body(vx, vy, vz, qx, qy, qz, qw):
    """q* ⊗ (v, 0) ⊗ q: a world vector expressed in the body frame (Rᵀ v)."""
    return _rotate(vx, vy, vz, -qx, -qy, -qz, qw)


# ---------------------------------------------------------------------------------------------
# §3 One control step
# ---------------------------------------------------------------------------------------------
@numba.njit(cache=True, inline="always")
def _clip(x, bound):
    return min(max(x, -bound), bound)


@numba.njit(cache=True)
def control_step(state, t, action, xi, wind, full_altitude):
    """Advance ``state`` (in place) by one 0.1 s control step; return whether it crashed.

    ``t`` is the number of control steps already taken, ``action`` the agent's 4 actions
    (clipped here to [−1, 1]), ``xi`` six standard normals for the gusts, ``wind`` the eight
    coefficients of :func:`as_wind`, ``full_altitude`` adds |p_D| > 20 to the crash test.
    """
    # 1. gusts, once per control step
    state[13] = GUST_MEMORY * state[13] + _GUST_GAIN * _G0 * xi[0]
    state[14] = GUST_MEMORY * state[14] + _GUST_GAIN * _G1 * xi[1]
    state[15] = GUST_MEMORY * state[15] + _GUST_GAIN * _G2 * xi[2]
    state[16] = GUST_MEMORY * state[16] + _GUST_GAIN * _G3 * xi[3]
    state[17] = GUST_MEMORY * state[17] + _GUST_GAIN * _G4 * xi[4]
    state[18] = GUST_MEMORY * state[18] + _GUST_GAIN * _G5 * xi[5]
    n1, n2, n3, n4, n5, n6 = state[13], state[14], state[15], state[16], state[17], state[18]
    # 2. clip the action: (aileron, elevator, rudder, collective)
    a_ail = _clip(action[0], MAX_ACTION)
    a_elev = _clip(action[1], MAX_ACTION)
    a_rud = _clip(action[2], MAX_ACTION)
    a_coll = _clip(action[3], MAX_ACTION)

    px, py, pz = state[0], state[1], state[2]
    vx, vy, vz = state[3], state[4], state[5]
    wx, wy, wz = state[6], state[7], state[8]
    qx, qy, qz, qw = state[9], state[10], state[11], state[12]
    crashed = False
    # 3. ten sub-steps, each from the values at the start of the sub-step
    for j in range(SUBSTEPS):
        # 3.1 wind at τ = t·0.1 + j·0.01, truncated down to the 0.01 s tick
        tau = math.floor((t * CONTROL_DT + j * DT) * 100.0) / 100.0
        wind_n = wind[0] * math.sin(wind[1] * tau + wind[2]) + wind[3]
        wind_e = wind[4] * math.sin(wind[5] * tau + wind[6]) + wind[7]
        # 3.2 position
        npx = px + DT * vx
        npy = py + DT * vy
        npz = pz + DT * vz
        # 3.3 body velocity and body wind
        bx, by, bz = _to_body(vx, vy, vz, qx, qy, qz, qw)
        wbx, wby, _ = _to_body(wind_n, wind_e, 0.0, qx, qy, qz, qw)
        # 3.4 body specific force
        fx = -_LDX * (bx + wbx) + n1
        fy = -_LDY * (by + wby) + TAIL_ROTOR_THRUST + n2
        fz = -_LDZ * bz + COLLECTIVE_GAIN * a_coll + n3
        # 3.5 velocity
        ax, ay, az = _rotate(fx, fy, fz, qx, qy, qz, qw)
        nvx = vx + DT * ax
        nvy = vy + DT * ay
        nvz = vz + DT * (az + GRAVITY)
        # 3.6 attitude: q ⊗ Δq(ω·dt), no renormalisation
        rx, ry, rz = wx * DT, wy * DT, wz * DT
        angle = math.sqrt(rx * rx + ry * ry + rz * rz)
        if angle < 1e-4:
            hx, hy, hz = rx / 2.0, ry / 2.0, rz / 2.0
            dx, dy, dz = hx, hy, hz
            dw = math.sqrt(1.0 - (hx * hx + hy * hy + hz * hz))
        else:
            s = math.sin(angle / 2.0) / angle
            dx, dy, dz = rx * s, ry * s, rz * s
            dw = math.cos(angle / 2.0)
        nqx, nqy, nqz, nqw = _qmul(qx, qy, qz, qw, dx, dy, dz, dw)
        # 3.7 angular rate
        nwx = wx + DT * (-_ADP * wx + AILERON_GAIN * a_ail + n4)
        nwy = wy + DT * (-_ADQ * wy + ELEVATOR_GAIN * a_elev + n5)
        nwz = wz + DT * (-_ADR * wz + RUDDER_GAIN * a_rud + n6)

        px, py, pz, vx, vy, vz = npx, npy, npz, nvx, nvy, nvz
        qx, qy, qz, qw, wx, wy, wz = nqx, nqy, nqz, nqw, nwx, nwy, nwz
        # 3.8 crash test after every sub-step (sticky)
        if (
            abs(vx) > MAX_VEL
            or abs(vy) > MAX_VEL
            or abs(vz) > MAX_VEL
            or abs(px) > MAX_POS
            or abs(py) > MAX_POS
            or (full_altitude and abs(pz) > MAX_POS)
            or abs(wx) > MAX_RATE
            or abs(wy) > MAX_RATE
            or abs(wz) > MAX_RATE
            or abs(qw) < MIN_QW
        ):
            crashed = True

    state[0], state[1], state[2] = px, py, pz
    state[3], state[4], state[5] = vx, vy, vz
    state[6], state[7], state[8] = wx, wy, wz
    state[9], state[10], state[11], state[12] = qx, qy, qz, qw
    return crashed


# ---------------------------------------------------------------------------------------------
# §4 Observation and reward
# ---------------------------------------------------------------------------------------------
@numba.njit(cache=True)
def observe(state, out):
    """Write the 12 observations [Rᵀv, Rᵀp, ω, q_xyz], each clipped to its bound, into ``out``."""
    qx, qy, qz, qw = state[9], state[10], state[11], state[12]
    u, v, w = _to_body(state[3], state[4], state[5], qx, qy, qz, qw)
    x, y, z = _to_body(state[0], state[1], state[2], qx, qy, qz, qw)
    out[0] = _clip(u, MAX_VEL)
    out[1] = _clip(v, MAX_VEL)
    out[2] = _clip(w, MAX_VEL)
    out[3] = _clip(x, MAX_POS)
    out[4] = _clip(y, MAX_POS)
    out[5] = _clip(z, MAX_POS)
    out[6] = _clip(state[6], MAX_RATE)
    out[7] = _clip(state[7], MAX_RATE)
    out[8] = _clip(state[8], MAX_RATE)
    out[9] = _clip(qx, 1.0)
    out[10] = _clip(qy, 1.0)
    out[11] = _clip(qz, 1.0)


@numba.njit(cache=True)
def step_reward(state, t_after, crashed):
    """Reward after a control step; ``t_after`` counts the steps taken including this one.

    A crash, or the end of the episode, pays −K·(6000 − t): the last step of a full episode
    pays exactly 0.
    """
    if crashed or t_after >= EPISODE_STEPS:
        return CRASH_COST * (t_after - EPISODE_STEPS)
    cost = 0.0
    for i in range(12):  # ‖p‖² + ‖v‖² + ‖ω‖² + q_x² + q_y² + q_z²
        cost += state[i] * state[i]
    return -cost


# ---------------------------------------------------------------------------------------------
# Episodes
# ---------------------------------------------------------------------------------------------
@numba.njit(cache=True)
def _linear_episode(W, b, wind, normals, noisy, steps, full_altitude, obs, actions, rewards):
    """A closed-loop episode of the linear controller a = W·o + b; returns (n, crashed)."""
    state = np.zeros(STATE_SIZE)
    state[12] = 1.0
    xi = np.zeros(6)
    raw = np.zeros(ACTION_SIZE)
    observe(state, obs[0])
    for t in range(steps):
        linear_action(W, b, obs[t], raw)
        for i in range(ACTION_SIZE):
            actions[t, i] = _clip(raw[i], MAX_ACTION)
        if noisy:
            xi[:] = normals[t]
        crashed = control_step(state, t, raw, xi, wind, full_altitude)
        observe(state, obs[t + 1])
        rewards[t] = step_reward(state, t + 1, crashed)
        if crashed:
            return t + 1, True
    return steps, False


@numba.njit(cache=True)
def _open_loop_episode(plan, wind, normals, noisy, steps, full_altitude, obs, actions, rewards):
    state = np.zeros(STATE_SIZE)
    state[12] = 1.0
    xi = np.zeros(6)
    observe(state, obs[0])
    for t in range(steps):
        for i in range(ACTION_SIZE):
            actions[t, i] = _clip(plan[t, i], MAX_ACTION)
        if noisy:
            xi[:] = normals[t]
        crashed = control_step(state, t, plan[t], xi, wind, full_altitude)
        observe(state, obs[t + 1])
        rewards[t] = step_reward(state, t + 1, crashed)
        if crashed:
            return t + 1, True
    return steps, False


@numba.njit(cache=True, parallel=True)
def _linear_batch(W, b, wind, normals, noisy, steps, full_altitude, returns, lengths, crashed):
    """Returns of many episodes of linear controllers (one W, b per episode), in parallel."""
    n_episodes = returns.shape[0]
    for e in numba.prange(n_episodes):
        state = np.zeros(STATE_SIZE)
        state[12] = 1.0
        xi = np.zeros(6)
        raw = np.zeros(ACTION_SIZE)
        obs = np.zeros(OBS_SIZE)
        observe(state, obs)
        total = 0.0
        length = steps
        hit = False
        for t in range(steps):
            linear_action(W[e], b[e], obs, raw)
            if noisy:
                xi[:] = normals[e, t]
            c = control_step(state, t, raw, xi, wind, full_altitude)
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
        return float(self.rewards.sum())


Policy = str | np.ndarray | Callable[[np.ndarray], np.ndarray]


def _check_steps(steps) -> int:
    if isinstance(steps, bool) or not isinstance(steps, int | np.integer):
        raise TypeError(f"steps must be an integer in [1, {EPISODE_STEPS}], got {steps!r}")
    if not 1 <= steps <= EPISODE_STEPS:
        raise ValueError(f"steps must be in [1, {EPISODE_STEPS}], got {steps}")
    return int(steps)


def check_normals(normals, steps: int, name: str = "normals") -> tuple[np.ndarray, bool]:
    """Validate a ``(steps, 6)`` array of gust normals (``None`` means noise-free)."""
    if normals is None:
        return np.zeros((1, 6)), False
    arr = np.asarray(normals, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 6 or arr.shape[0] < steps:
        raise ValueError(
            f"{name} must be None or an array of shape ({steps}, 6) (one row of six standard "
            f"normals per control step), got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr[:steps])):
        raise ValueError(f"{name} must be finite")
    return np.ascontiguousarray(arr[:steps]), True


def check_action(action, name: str = "action") -> np.ndarray:
    """A finite 4-vector (aileron, elevator, rudder, collective); values are clipped later."""
    arr = np.asarray(action, dtype=np.float64)
    if arr.shape != (ACTION_SIZE,):
        raise ValueError(
            f"{name} must have shape (4,) (aileron, elevator, rudder, collective), "
            f"got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite (NaN and inf are not actions), got {arr}")
    return arr


def as_wind(wind) -> np.ndarray:
    """Eight wind coefficients (A, Ω, φ, C per axis) from any accepted wind description.

    ``wind`` is ``None`` (no wind), a 2008 pair ``(p1, p2)`` in [−1, 1], a 2009 8-vector in
    [0, 1] (north maxStr, hz, phase, center, then east), a competition MDP name such as
    ``"2009-1"`` or ``"2008-0"``, or a :class:`pisrl.mdps.Wind`.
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

    ``policy`` is ``"baseline"`` (the teacher, :mod:`pisrl.teacher`), an open-loop ``(steps, 4)``
    action array, or a callable ``obs -> action``. ``wind``: see :func:`as_wind`. ``normals`` is
    ``None`` (noise-free) or a ``(steps, 6)`` array of standard normals, one row per control step.
    The episode stops at a crash; ``full_altitude`` adds the altitude crash test (§7).
    """
    steps = _check_steps(steps)
    coeffs = as_wind(wind)
    xi_all, noisy = check_normals(normals, steps)
    obs = np.zeros((steps + 1, OBS_SIZE))
    actions = np.zeros((steps, ACTION_SIZE))
    rewards = np.zeros(steps)
    if isinstance(policy, str):
        if policy != "baseline":
            raise ValueError(f"policy must be 'baseline', a (steps, 4) array or a callable, got {policy!r}")
        n, crashed = _linear_episode(
            TEACHER_W, TEACHER_B, coeffs, xi_all, noisy, steps, full_altitude, obs, actions, rewards
        )
    elif callable(policy):
        n, crashed = _callable_episode(policy, coeffs, xi_all, noisy, steps, full_altitude, obs, actions, rewards)
    else:
        plan = np.asarray(policy, dtype=np.float64)
        if plan.ndim != 2 or plan.shape[1] != ACTION_SIZE or plan.shape[0] < steps:
            raise ValueError(f"an open-loop policy must have shape ({steps}, 4), got {plan.shape}")
        if not np.all(np.isfinite(plan[:steps])):
            raise ValueError("an open-loop policy must be finite (no NaN or inf actions)")
        n, crashed = _open_loop_episode(
            np.ascontiguousarray(plan[:steps]), coeffs, xi_all, noisy, steps, full_altitude, obs, actions, rewards
        )
    return Rollout(obs[: n + 1], actions[:n], rewards[:n], int(n), bool(crashed))


def _callable_episode(policy, wind, normals, noisy, steps, full_altitude, obs, actions, rewards):
    state = new_state()
    xi = np.zeros(6)
    observe(state, obs[0])
    for t in range(steps):
        a = check_action(policy(obs[t].copy()), "policy(obs)")
        actions[t] = np.clip(a, -MAX_ACTION, MAX_ACTION)
        if noisy:
            xi = normals[t]
        crashed = control_step(state, t, a, xi, wind, full_altitude)
        observe(state, obs[t + 1])
        rewards[t] = step_reward(state, t + 1, crashed)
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
    """:func:`rollout` with the gust normals drawn from ``rng`` as ``rng.standard_normal((steps, 6))``."""
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    steps = _check_steps(steps)
    return rollout(policy, wind, rng.standard_normal((steps, 6)), steps, full_altitude=full_altitude)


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
    Episodes run in parallel threads; each episode's numbers do not depend on the batch.
    """
    steps = _check_steps(steps)
    coeffs = as_wind(wind)
    W = TEACHER_W if weights is None else np.asarray(weights, dtype=np.float64)
    b = TEACHER_B if bias is None else np.asarray(bias, dtype=np.float64)
    sizes = {len(x) for x, nd in ((W, 3), (b, 2)) if x.ndim == nd}
    if normals is not None:
        xi = np.asarray(normals, dtype=np.float64)
        if xi.ndim != 3 or xi.shape[1] < steps or xi.shape[2] != 6:
            raise ValueError(f"normals must have shape (episodes, {steps}, 6), got {xi.shape}")
        if not np.all(np.isfinite(xi)):
            raise ValueError("normals must be finite")
        sizes.add(len(xi))
    if episodes is not None:
        sizes.add(int(episodes))
    if len(sizes) > 1:
        raise ValueError(f"inconsistent numbers of episodes in weights, bias, normals, episodes: {sorted(sizes)}")
    n = sizes.pop() if sizes else 1
    if n < 1:
        raise ValueError(f"episodes must be at least 1, got {n}")
    W = np.broadcast_to(W, (n, ACTION_SIZE, OBS_SIZE)) if W.shape == (ACTION_SIZE, OBS_SIZE) else W
    b = np.broadcast_to(b, (n, ACTION_SIZE)) if b.shape == (ACTION_SIZE,) else b
    if W.shape != (n, ACTION_SIZE, OBS_SIZE) or b.shape != (n, ACTION_SIZE):
        raise ValueError(f"weights must be (4, 12) or (E, 4, 12) and bias (4,) or (E, 4); got {W.shape}, {b.shape}")
    if not (np.all(np.isfinite(W)) and np.all(np.isfinite(b))):
        raise ValueError("weights and bias must be finite")
    W = np.ascontiguousarray(W)
    b = np.ascontiguousarray(b)
    if normals is None:
        xi, noisy = np.zeros((n, 1, 6)), False
    else:
        xi, noisy = np.ascontiguousarray(xi[:, :steps]), True
    returns = np.zeros(n)
    lengths = np.zeros(n, dtype=np.int64)
    crashed = np.zeros(n, dtype=np.bool_)
    _linear_batch(W, b, coeffs, xi, noisy, steps, full_altitude, returns, lengths, crashed)
    return BatchResult(returns, lengths, crashed)
