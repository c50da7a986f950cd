"""The RL-Competition generalized helicopter hovering simulator (``docs/simulator.md``).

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
2009 8-vector or a competition MDP name (:mod:`pisrl.sim.mdps`). The wind of an MDP is the same in
every episode, so the episode kernels read it from :func:`wind_table` (its sub-step values,
computed once per MDP and kept by :func:`cached_wind_table`); :func:`control_step` computes it in
place. Both give the same numbers, bit for bit.

Compiled kernels for other modules' own loops (numba ``njit``; stable signatures). Called from
Python they first check their arguments (sizes, dtypes, finiteness: a ``ValueError`` or
``TypeError`` naming the argument instead of a read or write out of bounds); called from compiled
code they run unchecked, at full speed (:func:`pisrl.validation.compiled_with_checks`):

* :func:`control_step` ``(state, t, action, xi, wind, full_altitude) -> crashed`` (§3);
* :func:`control_step_table` ``(state, t, action, xi, table, full_altitude) -> crashed``;
* :func:`start_episode` ``(state, obs)``, the start state of every episode (§2);
* :func:`observe` ``(state, out)`` and :func:`step_reward` ``(state, t_after, crashed)`` (§4);
* :func:`wind_at` ``(wind, tau) -> (north, east)``, :func:`substep_time` ``(t, j) -> tau``.
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict
from collections.abc import Callable
from typing import NamedTuple

import numba
import numpy as np

from pisrl import portable, validation
from pisrl.sim import mdps
from pisrl.sim.teacher import TEACHER_B, TEACHER_W, linear_action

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
MIN_QW = 0.9659258262890683  # cos 15° = (√6 + √2)/4, the nearest double: crash when |q_w| < it
MAX_ACTION = 1.0
WIND_MAX = 5.0  # m/s

#: Crash penalty per remaining step: 3·MAX_POS² + 3·MAX_RATE² + 3·MAX_VEL² + (1 − cos²15°).
CRASH_COST = (
    3 * MAX_POS * MAX_POS + 3 * MAX_RATE * MAX_RATE + 3 * MAX_VEL * MAX_VEL
    + (1.0 - MIN_QW * MIN_QW)
)  # fmt: skip

#: The largest magnitude accepted in gust normals. Standard normals never come near it (a
#: generator's largest draws are below 10); far larger values overflow the dynamics to NaN.
MAX_NORMAL = 1e6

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
    """The start of every episode (§2): at rest at the origin, level, facing north, no gusts
    (the state :func:`start_episode` writes)."""
    state = np.zeros(STATE_SIZE)
    start_episode(state, np.zeros(OBS_SIZE))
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
    """q ⊗ (v, 0) ⊗ q*: a body vector expressed in the world frame (R v).

    The first product is :func:`_qmul` with the pure vector (v, 0), its zero terms dropped: they
    are ±0, so the numbers are those of the full product (up to the sign of an exact zero).
    """
    tx = qw * vx + qy * vz - qz * vy
    ty = qw * vy - qx * vz + qz * vx
    tz = qw * vz + qx * vy - qy * vx
    tw = -qx * vx - qy * vy - qz * vz
    rx, ry, rz, _ = _qmul(tx, ty, tz, tw, -qx, -qy, -qz, qw)
    return rx, ry, rz


@numba.njit(cache=True, inline="always")
def _to_body(vx, vy, vz, qx, qy, qz, qw):
    """q* ⊗ (v, 0) ⊗ q: a world vector expressed in the body frame (Rᵀ v)."""
    return _rotate(vx, vy, vz, -qx, -qy, -qz, qw)


@numba.njit(cache=True, inline="always")
def _to_body_horizontal(vx, vy, qx, qy, qz, qw):
    """The body x and y components of Rᵀ (v_x, v_y, 0), as :func:`_to_body` computes them."""
    cx, cy, cz = -qx, -qy, -qz  # q*
    tx = qw * vx - cz * vy
    ty = qw * vy + cz * vx
    tz = cx * vy - cy * vx
    tw = -cx * vx - cy * vy
    rx, ry, _, _ = _qmul(tx, ty, tz, tw, -cx, -cy, -cz, qw)
    return rx, ry


# ---------------------------------------------------------------------------------------------
# §3 One control step
# ---------------------------------------------------------------------------------------------
@numba.njit(cache=True, inline="always")
def _clip(x, bound):
    return min(max(x, -bound), bound)


@numba.njit(cache=True, inline="always")
def substep_time(t, j):
    """Time of sub-step ``j`` of control step ``t``, truncated down to the 0.01 s tick (§3.3.1)."""
    return math.floor((t * CONTROL_DT + j * DT) * 100.0) / 100.0


@numba.njit(cache=True, inline="always")
def wind_at(wind, tau):
    """World wind (north, east) in m/s at time ``tau`` (s): A·sin(Ω·τ + φ) + C per axis (§5)."""
    return (
        wind[0] * portable.sin(wind[1] * tau + wind[2]) + wind[3],
        wind[4] * portable.sin(wind[5] * tau + wind[6]) + wind[7],
    )


@numba.njit(cache=True)
def wind_table(wind, steps):
    """The wind at every sub-step of ``steps`` control steps, ``(steps·10, 2)`` (north, east).

    Row ``10·t + j`` is :func:`wind_at` at sub-step ``j`` of control step ``t``: the very numbers
    :func:`control_step` computes, evaluated once per MDP instead of once per episode.
    """
    table = np.empty((steps * SUBSTEPS, 2))
    for t in range(steps):
        for j in range(SUBSTEPS):
            wind_n, wind_e = wind_at(wind, substep_time(t, j))
            table[t * SUBSTEPS + j, 0] = wind_n
            table[t * SUBSTEPS + j, 1] = wind_e
    return table


_NO_TABLE = np.zeros((0, 2))
_NO_WIND = np.zeros(8)


@numba.njit(cache=True)
def control_step(state, t, action, xi, wind, full_altitude):
    """Advance ``state`` (in place) by one 0.1 s control step; return whether it crashed.

    ``t`` is the number of control steps already taken, ``action`` the agent's 4 actions
    (clipped here to [−1, 1]), ``xi`` six standard normals for the gusts, ``wind`` the eight
    coefficients of :func:`as_wind`, ``full_altitude`` adds ``|p_D| > 20`` to the crash test.
    """
    return _advance(state, t, action, xi, wind, _NO_TABLE, full_altitude)


@numba.njit(cache=True)
def control_step_table(state, t, action, xi, table, full_altitude):
    """:func:`control_step` with the wind read from ``table = wind_table(wind, n)``, t < n.

    Bitwise the same numbers as :func:`control_step`, without its twenty sine evaluations.
    """
    return _advance(state, t, action, xi, _NO_WIND, table, full_altitude)


@numba.njit(cache=True)
def _advance(state, t, action, xi, wind, table, full_altitude):
    """§3 for :func:`control_step` (``table`` empty) and :func:`control_step_table`."""
    tabled = table.shape[0] > 0
    if tabled and (t + 1) * SUBSTEPS > table.shape[0]:
        raise ValueError("the wind table is shorter than the episode")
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
        if tabled:
            wind_n = table[t * SUBSTEPS + j, 0]
            wind_e = table[t * SUBSTEPS + j, 1]
        else:
            wind_n, wind_e = wind_at(wind, substep_time(t, j))
        # 3.2 position
        npx = px + DT * vx
        npy = py + DT * vy
        npz = pz + DT * vz
        # 3.3 body velocity and body wind
        bx, by, bz = _to_body(vx, vy, vz, qx, qy, qz, qw)
        wbx, wby = _to_body_horizontal(wind_n, wind_e, qx, qy, qz, qw)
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
            sin_half, dw = portable.sincos(angle / 2.0)
            s = sin_half / angle
            dx, dy, dz = rx * s, ry * s, rz * s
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
def start_episode(state, obs):
    """The start of every episode (§2), written in place: ``state`` (13,) at rest at the origin,
    level, facing north, no gusts; ``obs`` (12,) its observation. Every episode loop starts here."""
    for i in range(state.shape[0]):
        state[i] = 0.0
    state[12] = 1.0
    observe(state, obs)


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
# Checked entry points: the kernels above, called from Python, validate their arguments first
# (pisrl.validation): a wrong size is a ValueError naming the argument, never a read or write out
# of bounds. Compiled callers get the kernels unchanged.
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


control_step = validation.compiled_with_checks(control_step, _check_control_step)
control_step_table = validation.compiled_with_checks(control_step_table, _check_control_step_table)
observe = validation.compiled_with_checks(observe, _check_observe)
step_reward = validation.compiled_with_checks(step_reward, _check_step_reward)
wind_at = validation.compiled_with_checks(wind_at, _check_wind_at)
wind_table = validation.compiled_with_checks(wind_table, _check_wind_table)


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
            actions[t, i] = _clip(raw[i], MAX_ACTION)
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
            actions[t, i] = _clip(plan[t, i], MAX_ACTION)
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
