"""The safety function of PI-SRL, compiled once for every kernel that acts with a case base.

In a state s the nearest case ⟨s_c, a_c, V⟩ (Eq. 1) is looked up; if its distance is below θ the
state is *known* and a_c acts (in step 2 with Eq. 2's Gaussian noise, a_c + σ·z); otherwise the
state is *unknown* and the teacher acts, f(s). Fig. 3 (step 1), its evaluation policies, Fig. 5,
Fig. 6 (b) and the safety shield of the comparator all take this one step:

================================================ ==============================================
:func:`known_case(data, obs, theta, safety)`     ``(acting, slot)``: the case that acts and the
                                                 case within θ (−1: none)
:func:`safety_step(data, obs, theta, safety,     the action of the step into ``action``;
sigma, z, action)`                               returns ``(acting, slot)``
:func:`clip_action(action)`                      the action as the simulator executes it
================================================ ==============================================

``safety=False`` is the ablation of Fig. 6 (D11) and step 1's "pure" policy: the nearest case
acts wherever it is (the teacher only while the case base is empty), and ``slot`` still needs a
distance below θ. The teacher is :func:`pisrl.sim.teacher.teacher_action`, unclipped (the
simulator clips every action it executes); a kernel that records the executed action clips it
with :func:`clip_action`.

Imports: numpy, numba, the case base's retrieval and the simulator (its action bound, the
teacher).
"""

from __future__ import annotations

import numba
import numpy as np

from pisrl.algorithm.casebase import nearest, nearest_within
from pisrl.sim.helicopter import MAX_ACTION
from pisrl.sim.teacher import teacher_action

#: ``sigma`` and ``z`` of :func:`safety_step` for a step without exploration noise.
NO_NOISE = np.zeros(0)


@numba.njit(cache=True, inline="always")
def known_case(data, obs, theta, safety):
    """``(acting, slot)``: the case whose action is executed in ``obs`` and the case the state
    belongs to (its nearest case if nearer than θ); −1 for none.

    With the safety function both are the nearest case within θ (one query bounded by θ).
    ``safety=False``: ``acting`` is the nearest case at any distance, ``slot`` the same case
    only if it is nearer than θ.
    """
    if safety:
        slot, _ = nearest_within(data, obs, theta)
        return slot, slot
    acting, dist = nearest(data, obs)
    return acting, acting if dist < theta else -1


@numba.njit(cache=True, inline="always")
def safety_step(data, obs, theta, safety, sigma, z, action):
    """One step of the safety function: ``action`` ← the acting case's action plus ``sigma·z``
    per dimension (Eq. 2; no noise when ``sigma`` is empty, :data:`NO_NOISE`), or the teacher's
    f(obs) (unclipped) when no case acts. Returns :func:`known_case`'s ``(acting, slot)``."""
    acting, slot = known_case(data, obs, theta, safety)
    if acting >= 0:
        if sigma.shape[0] > 0:
            for i in range(action.shape[0]):
                action[i] = data.actions[acting, i] + sigma[i] * z[i]
        else:
            for i in range(action.shape[0]):
                action[i] = data.actions[acting, i]
    else:
        teacher_action(obs, action)
    return acting, slot


@numba.njit(cache=True, inline="always")
def clip_action(action):
    """Clip ``action`` in place to [−1, 1], as the simulator executes it."""
    for i in range(action.shape[0]):
        action[i] = min(max(action[i], -MAX_ACTION), MAX_ACTION)
