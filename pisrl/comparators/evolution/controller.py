"""The evolutionary learner's neuro-controller (Fig. 10's candidates): θ ↔ (W, b, U, c, V, K).

The controller of :mod:`pisrl.comparators.evolution`, ``a = W·x + b + V·tanh(U·x + c) + K∘I``
with ``x = o / OBS_BOUNDS``: :class:`Layout` says where each part lies in θ (which weights of W a
structure evolves, the hidden layer, D28's integral gains); the compiled kernels compute an
action (:func:`controller_action`, :func:`controller_integral`) and fly whole episodes, one
(:func:`fly_one`) or a generation in parallel (:func:`fly`). The shielded learner
(:mod:`pisrl.comparators.shield`) flies the same controller inside its own episode kernel.

Imports: numpy, numba, :mod:`pisrl.portable`, :mod:`pisrl.validation` and :mod:`pisrl.sim`.
"""

from __future__ import annotations

import numba
import numpy as np

from pisrl import portable, validation
from pisrl.sim import helicopter
from pisrl.sim.helicopter import ACTION_SIZE, EPISODE_STEPS, OBS_BOUNDS, OBS_SIZE, STATE_SIZE
from pisrl.sim.teacher import TEACHER_B, TEACHER_W

#: The network structures: all 48 weights of W, the teacher's 9, or those and the rate damping.
STRUCTURES = ("full", "baseline", "rates")
#: Flat indices (row-major in the 4 × 12 W) of the weights the teacher uses.
BASELINE_ENTRIES = tuple(int(i) for i in np.flatnonzero(TEACHER_W.ravel()))
#: The teacher's weights plus each action's own body-rate damping: roll rate p → action 0 (the
#: action of v, y and q_x), pitch rate q → action 1 (u, x, q_y), yaw rate r → action 2 (q_z).
RATE_ENTRIES = tuple(sorted(BASELINE_ENTRIES + (0 * 12 + 6, 1 * 12 + 7, 2 * 12 + 8)))


class Layout:
    """Where each part of the controller lies in θ (array contract of the compiled kernel)."""

    @staticmethod
    def entries(structure: str):
        """The flat indices of W that a structure evolves."""
        return {"full": range(48), "baseline": BASELINE_ENTRIES, "rates": RATE_ENTRIES}[structure]

    def __init__(self, structure: str, hidden: int, integral: float | None = None):
        entries = self.entries(structure)
        #: flat indices into the row-major 4 × 12 W of θ's first ``n_lin`` values
        self.linear = np.array(entries, dtype=np.int64)
        self.hidden = int(hidden)
        self.n_lin = len(self.linear)
        #: the integrator's clip (D28), 0.0 for none; its 4 gains are θ's last values
        self.clip = 0.0 if integral is None else float(integral)
        self.size = (
            self.n_lin
            + ACTION_SIZE
            + self.hidden * (OBS_SIZE + 1 + ACTION_SIZE)
            + (ACTION_SIZE if self.clip > 0 else 0)
        )

    def split(self, theta: np.ndarray) -> dict[str, np.ndarray]:
        """The controller's arrays W (4, 12), b (4,), U (h, 12), c (h,), V (4, h) and the
        integral gains K (4,) (empty without integral action) from θ (n,)."""
        theta = np.asarray(theta, dtype=np.float64)
        if theta.shape != (self.size,):
            raise ValueError(f"theta must have shape ({self.size},), got {theta.shape}")
        W = np.zeros(ACTION_SIZE * OBS_SIZE)
        W[self.linear] = theta[: self.n_lin]
        i = self.n_lin
        b = theta[i : i + ACTION_SIZE]
        i += ACTION_SIZE
        h = self.hidden
        U = theta[i : i + h * OBS_SIZE].reshape(h, OBS_SIZE)
        i += h * OBS_SIZE
        c = theta[i : i + h]
        i += h
        V = theta[i : i + ACTION_SIZE * h].reshape(ACTION_SIZE, h)
        i += ACTION_SIZE * h
        K = theta[i:]
        return {"W": W.reshape(ACTION_SIZE, OBS_SIZE), "b": b, "U": U, "c": c, "V": V, "K": K}

    def teacher(self, rng: np.random.Generator, init_scale: float) -> np.ndarray:
        """θ of the teacher in normalised inputs, with V = 0 (U from ``rng`` when h > 0)."""
        theta = np.zeros(self.size)
        theta[: self.n_lin] = (TEACHER_W * OBS_BOUNDS[None, :]).ravel()[self.linear]
        theta[self.n_lin : self.n_lin + ACTION_SIZE] = TEACHER_B
        if self.hidden:
            i = self.n_lin + ACTION_SIZE
            theta[i : i + self.hidden * OBS_SIZE] = init_scale * portable.standard_normal(
                rng, self.hidden * OBS_SIZE
            )
        return theta


@numba.njit(cache=True)
def controller_weights(theta, linear):
    """The flat row-major W (48,) of θ's first ``len(linear)`` values (zeros elsewhere)."""
    W = np.zeros(ACTION_SIZE * OBS_SIZE)
    for k in range(linear.shape[0]):
        W[linear[k]] = theta[k]
    return W


@numba.njit(cache=True)
def controller_action(theta, W, n_lin, hidden, obs, x, z, act):
    """``act ← W·x + b + V·tanh(U·x + c)`` with ``x = obs / OBS_BOUNDS`` (unclipped).

    ``W`` from :func:`controller_weights`; ``x`` (12,) and ``z`` (≥ max(hidden, 1),) are scratch.
    """
    i_b = n_lin
    i_u = i_b + ACTION_SIZE
    i_c = i_u + hidden * OBS_SIZE
    i_v = i_c + hidden
    for j in range(OBS_SIZE):
        x[j] = obs[j] * (1.0 / OBS_BOUNDS[j])
    for u in range(hidden):
        acc = theta[i_c + u]
        for j in range(OBS_SIZE):
            acc += theta[i_u + u * OBS_SIZE + j] * x[j]
        z[u] = portable.tanh(acc)
    for a in range(ACTION_SIZE):
        acc = theta[i_b + a]
        for j in range(OBS_SIZE):
            acc += W[a * OBS_SIZE + j] * x[j]
        for u in range(hidden):
            acc += theta[i_v + a * hidden + u] * z[u]
        act[a] = acc


#: The observation each action integrates (D28): lateral position y → aileron, longitudinal x →
#: elevator, heading qz → rudder, altitude z → collective (the teacher's own position terms).
INTEGRATED_OBS = np.array([4, 3, 11, 5], dtype=np.int64)
#: The control step (s) that scales the integrator's increments.
INTEGRAL_DT = 0.1


@numba.njit(cache=True, inline="always")
def controller_integral(theta, clip, obs, integ, act):
    """D28: ``integ`` += the normalised errors · Δt, clipped to ±clip; ``act`` += K∘integ with
    K = θ's last four values. Nothing when ``clip`` is 0 (the proportional controller)."""
    if clip > 0.0:
        k0 = theta.shape[0] - ACTION_SIZE
        for a in range(ACTION_SIZE):
            j = INTEGRATED_OBS[a]
            v = integ[a] + obs[j] * (INTEGRAL_DT / OBS_BOUNDS[j])
            integ[a] = min(max(v, -clip), clip)
            act[a] += theta[k0 + a] * integ[a]


@numba.njit(cache=True, inline="always")
def controller_start(hidden):
    """The start of a controller's episode: the simulator's state and observation at the start
    (:func:`pisrl.sim.helicopter.start_episode`) and the controller's work arrays (the scaled
    observation, the action, the hidden layer)."""
    state = np.zeros(STATE_SIZE)
    obs = np.zeros(OBS_SIZE)
    helicopter.start_episode(state, obs)
    return state, obs, np.zeros(OBS_SIZE), np.zeros(ACTION_SIZE), np.zeros(max(hidden, 1))


@numba.njit(cache=True)
def _episode(theta, linear, hidden, clip, table, normals, steps, full_altitude):
    """One episode of the controller θ (Eq. above) in the wind of ``table``
    (:func:`pisrl.sim.helicopter.cached_wind_table`); returns (return, steps flown, crashed)."""
    n_lin = linear.shape[0]
    W = controller_weights(theta, linear)
    state, obs, x, act, z = controller_start(hidden)
    integ = np.zeros(ACTION_SIZE)
    total = 0.0
    for t in range(steps):
        controller_action(theta, W, n_lin, hidden, obs, x, z, act)
        controller_integral(theta, clip, obs, integ, act)
        crashed = helicopter.control_step_table(state, t, act, normals[t], table, full_altitude)
        helicopter.observe(state, obs)
        total += helicopter.step_reward(state, t + 1, crashed)
        if crashed:
            return total, t + 1, True
    return total, steps, False


@numba.njit(cache=True, parallel=True)
def _episodes(
    thetas, linear, hidden, clip, table, normals, steps, full_altitude, returns, lengths, hit
):
    """:func:`_episode` for every row of ``thetas`` (E, n) with ``normals[e]``, in parallel."""
    for e in numba.prange(thetas.shape[0]):
        r, n, c = _episode(thetas[e], linear, hidden, clip, table, normals[e], steps, full_altitude)
        returns[e] = r
        lengths[e] = n
        hit[e] = c


def _check_wind(wind) -> np.ndarray:
    """The eight wind coefficients the kernels read (``helicopter.as_wind(mdp)``)."""
    return validation.array(wind, "wind", (8,), what="the coefficients of helicopter.as_wind")


def fly(
    thetas: np.ndarray,
    layout: Layout,
    wind: np.ndarray,
    normals: np.ndarray,
    *,
    full_altitude: bool = False,
) -> helicopter.BatchResult:
    """Fly controller e of ``thetas`` (E, n) once with ``normals[e]`` (E, steps, 6), in parallel.

    Each episode's numbers depend only on its own θ and normals, never on the batch.
    """
    thetas = validation.array(thetas, "thetas", (None, layout.size), what="one θ per episode")
    normals = validation.array(
        normals, "normals", (len(thetas), None, 6), bound=helicopter.MAX_NORMAL,
        what="one (steps, 6) array of standard normals per θ",
    )  # fmt: skip
    steps = normals.shape[1]
    if not 1 <= steps <= EPISODE_STEPS:
        raise ValueError(f"normals must hold 1 to {EPISODE_STEPS} steps, got {steps}")
    table = helicopter.cached_wind_table(_check_wind(wind), steps)
    full_altitude = validation.boolean(full_altitude, "full_altitude")
    n = len(thetas)
    out = helicopter.BatchResult(np.zeros(n), np.zeros(n, np.int64), np.zeros(n, np.bool_))
    _episodes(
        thetas, layout.linear, layout.hidden, layout.clip, table, normals, steps, full_altitude,
        *out,
    )  # fmt: skip
    return out


def fly_one(theta, layout: Layout, wind, normals, *, full_altitude: bool = False):
    """One episode of θ with ``normals`` (steps, 6), serially: (return, steps, crashed)."""
    theta = validation.array(theta, "theta", (layout.size,))
    normals = validation.array(
        normals, "normals", (None, 6), bound=helicopter.MAX_NORMAL, what="one row per step"
    )
    if not 1 <= len(normals) <= EPISODE_STEPS:
        raise ValueError(f"normals must hold 1 to {EPISODE_STEPS} steps, got {len(normals)}")
    table = helicopter.cached_wind_table(_check_wind(wind), len(normals))
    full_altitude = validation.boolean(full_altitude, "full_altitude")
    r, n, c = _episode(
        theta, layout.linear, layout.hidden, layout.clip, table, normals, len(normals),
        full_altitude,
    )  # fmt: skip
    return float(r), int(n), bool(c)
