"""The safety function's step, shared by every kernel that acts with a case base."""

from __future__ import annotations

import numpy as np
import pytest

from pisrl.algorithm.casebase import CaseBase
from pisrl.algorithm.safety import NO_NOISE, clip_action, known_case, safety_step
from pisrl.sim.teacher import teacher

THETA = 0.5


@pytest.fixture()
def base() -> CaseBase:
    states = np.zeros((2, 12))
    states[1, 0] = 2.0
    actions = np.array([[0.1, -0.2, 0.3, 0.4], [-0.5, 0.6, -0.7, 0.8]])
    return CaseBase.from_arrays(states, actions)


def _near(i: int, offset: float) -> np.ndarray:
    s = np.zeros(12)
    s[0] = 2.0 * i + offset
    return s


def test_a_known_state_takes_its_case_action_and_an_unknown_one_the_teacher(base):
    a = np.zeros(4)
    s = _near(1, 0.3)  # distance 0.3 < θ from case 1
    assert safety_step(base.data, s, THETA, True, NO_NOISE, NO_NOISE, a) == (1, 1)
    np.testing.assert_array_equal(a, base.data.actions[1])
    far = _near(1, 5.0)  # farther than θ from both; the teacher's action, unclipped
    far[9] = 3.0  # a tilt that drives the teacher's aileron beyond −1
    assert safety_step(base.data, far, THETA, True, NO_NOISE, NO_NOISE, a) == (-1, -1)
    np.testing.assert_array_equal(a, teacher(far))
    assert a.min() < -1.0
    clip_action(a)
    np.testing.assert_array_equal(a, np.clip(teacher(far), -1.0, 1.0))


def test_eq2_noise_is_added_to_the_case_action_only(base):
    a = np.zeros(4)
    sigma = np.array([0.1, 0.2, 0.0, 0.4])
    z = np.array([1.0, -1.0, 5.0, 0.5])
    assert safety_step(base.data, _near(0, 0.1), THETA, True, sigma, z, a) == (0, 0)
    np.testing.assert_array_equal(a, base.data.actions[0] + sigma * z)
    far = _near(0, -3.0)
    safety_step(base.data, far, THETA, True, sigma, z, a)
    np.testing.assert_array_equal(a, teacher(far))  # the teacher is never perturbed


def test_without_the_safety_function_the_nearest_case_acts_anywhere(base):
    a = np.zeros(4)
    far = _near(1, 5.0)
    assert known_case(base.data, far, THETA, False) == (1, -1)  # acts, but is not "known"
    assert safety_step(base.data, far, THETA, False, NO_NOISE, NO_NOISE, a) == (1, -1)
    np.testing.assert_array_equal(a, base.data.actions[1])
    empty = CaseBase()
    assert safety_step(empty.data, far, THETA, False, NO_NOISE, NO_NOISE, a) == (-1, -1)
    np.testing.assert_array_equal(a, teacher(far))
