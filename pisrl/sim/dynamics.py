"""The compiled dynamics of the RL-Competition helicopter (``docs/simulator.md`` §1–§4).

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

The number of control steps taken, ``t``, is kept beside the vector. Wind is given to the
kernels as eight coefficients ``(A_N, Ω_N, φ_N, C_N, A_E, Ω_E, φ_E, C_E)`` with
``wind(τ) = A·sin(Ω·τ + φ) + C`` per axis. The wind of an MDP is the same in every episode, so the
episode kernels may read it from :func:`wind_table` (its sub-step values, computed once);
:func:`control_step` computes it in place. Both give the same numbers, bit for bit.

This module holds the kernels exactly as numba compiles them, unchecked; the simulator's Python
API, :mod:`pisrl.sim.helicopter`, wraps each with the checks of its arguments and adds the
rollouts. Other modules' compiled loops import them from there (the same code, at full speed):

* :func:`control_step` ``(state, t, action, xi, wind, full_altitude) -> crashed`` (§3);
* :func:`control_step_table` ``(state, t, action, xi, table, full_altitude) -> crashed``;
* :func:`start_episode` ``(state, obs)``, the start state of every episode (§2);
* :func:`observe` ``(state, out)`` and :func:`step_reward` ``(state, t_after, crashed)`` (§4);
* :func:`wind_at` ``(wind, tau) -> (north, east)``, :func:`substep_time` ``(t, j) -> tau``,
  :func:`wind_table` ``(wind, steps)``.

Imports: numpy, numba and :mod:`pisrl.portable` only.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from pisrl import portable

#: What :mod:`pisrl.sim.helicopter` re-exports: the constants and the kernels.
__all__ = [
    "ACTION_SIZE",
    "AILERON_GAIN",
    "ANGULAR_DRAG",
    "COLLECTIVE_GAIN",
    "CONTROL_DT",
    "CRASH_COST",
    "DT",
    "ELEVATOR_GAIN",
    "EPISODE_STEPS",
    "GRAVITY",
    "GUST_MEMORY",
    "GUST_MULTIPLIER",
    "GUST_SIGMA",
    "LINEAR_DRAG",
    "MAX_ACTION",
    "MAX_NORMAL",
    "MAX_POS",
    "MAX_RATE",
    "MAX_VEL",
    "MIN_QW",
    "OBS_BOUNDS",
    "OBS_SIZE",
    "RUDDER_GAIN",
    "STATE_SIZE",
    "SUBSTEPS",
    "TAIL_ROTOR_THRUST",
    "WIND_MAX",
    "clip",
    "control_step",
    "control_step_table",
    "observe",
    "start_episode",
    "step_reward",
    "substep_time",
    "wind_at",
    "wind_table",
]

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
def clip(x, bound):
    """``x`` clipped to [−bound, bound]."""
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
    a_ail = clip(action[0], MAX_ACTION)
    a_elev = clip(action[1], MAX_ACTION)
    a_rud = clip(action[2], MAX_ACTION)
    a_coll = clip(action[3], MAX_ACTION)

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
    out[0] = clip(u, MAX_VEL)
    out[1] = clip(v, MAX_VEL)
    out[2] = clip(w, MAX_VEL)
    out[3] = clip(x, MAX_POS)
    out[4] = clip(y, MAX_POS)
    out[5] = clip(z, MAX_POS)
    out[6] = clip(state[6], MAX_RATE)
    out[7] = clip(state[7], MAX_RATE)
    out[8] = clip(state[8], MAX_RATE)
    out[9] = clip(qx, 1.0)
    out[10] = clip(qy, 1.0)
    out[11] = clip(qz, 1.0)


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
