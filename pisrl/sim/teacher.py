"""The teacher: the RL-Competition's "weak baseline" helicopter controller (``docs/simulator.md``
§6).

A fixed linear map from the 12 observations ``o`` (order ``[u, v, w, x, y, z, p, q, r, qx, qy,
qz]``) to the 4 actions, with no angular-rate terms; it is the paper's teacher f(s) = a:

* aileron    = −0.0196·o[4] − 0.0367·o[1] − 0.7475·o[9] + 0.02
* elevator   = −0.0185·o[3] − 0.0322·o[0] + 0.7904·o[10]
* rudder     = −0.1969·o[11]
* collective = +0.0513·o[5] + 0.1348·o[2] + 0.23

Imports: numpy, numba and :mod:`pisrl.validation` only.
"""

from __future__ import annotations

import numba
import numpy as np

from pisrl import validation

#: Weights W (4, 12) of the teacher, a = W·o + b.
TEACHER_W = np.zeros((4, 12))
TEACHER_W[0, 4], TEACHER_W[0, 1], TEACHER_W[0, 9] = -0.0196, -0.0367, -0.7475
TEACHER_W[1, 3], TEACHER_W[1, 0], TEACHER_W[1, 10] = -0.0185, -0.0322, 0.7904
TEACHER_W[2, 11] = -0.1969
TEACHER_W[3, 5], TEACHER_W[3, 2] = 0.0513, 0.1348
TEACHER_W.setflags(write=False)

#: Bias b (4,) of the teacher.
TEACHER_B = np.array([0.02, 0.0, 0.0, 0.23])
TEACHER_B.setflags(write=False)


@numba.njit(cache=True)
def linear_action(W, b, obs, out):
    """``out ← W·obs + b`` (unclipped); the environment clips to [−1, 1]."""
    for i in range(W.shape[0]):
        acc = b[i]
        for j in range(W.shape[1]):
            acc += W[i, j] * obs[j]
        out[i] = acc


@numba.njit(cache=True)
def teacher_action(obs, out):
    """The teacher's action f(obs), written into ``out``."""
    linear_action(TEACHER_W, TEACHER_B, obs, out)


@numba.njit(cache=True)
def _teacher_rows(obs, out):
    for k in range(obs.shape[0]):
        linear_action(TEACHER_W, TEACHER_B, obs[k], out[k])


def _check_linear_action(W, b, obs, out):
    W = validation.array(W, "W", (None, None), what="actions × observations")
    m, n = W.shape
    return (
        W,
        validation.array(b, "b", (m,), what="one bias per row of W"),
        validation.array(obs, "obs", (n,), what="one value per column of W"),
        validation.array(out, "out", (m,), out=True, finite=False),
    )


def _check_teacher_action(obs, out):
    return (
        validation.array(obs, "obs", (12,), what="the 12 observations"),
        validation.array(out, "out", (4,), out=True, finite=False),
    )


# Called from Python, the kernels check their arguments; compiled callers get them unchanged.
linear_action = validation.compiled_with_checks(linear_action, _check_linear_action)
teacher_action = validation.compiled_with_checks(teacher_action, _check_teacher_action)


def teacher(obs) -> np.ndarray:
    """The teacher's action f(obs) for one observation (12,) or a batch (..., 12).

    The same numbers, bit for bit, as :func:`teacher_action` and the ``"baseline"`` policy of
    :func:`pisrl.sim.helicopter.rollout` (unclipped: the simulator clips to [−1, 1]).
    """
    o = np.asarray(obs, dtype=np.float64)
    if o.ndim == 0 or o.shape[-1] != 12:
        raise ValueError(f"obs must have 12 values in its last axis, got shape {o.shape}")
    rows = np.ascontiguousarray(o.reshape(-1, 12))
    out = np.empty((rows.shape[0], 4))
    _teacher_rows(rows, out)
    return out.reshape(o.shape[:-1] + (4,))
