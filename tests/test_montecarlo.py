"""Fig. 5: first-visit Monte Carlo values of the cases under the case base's own policy."""

from __future__ import annotations

import numpy as np
import pytest

from pisrl import portable
from pisrl.algorithm import fig3_imitation as imitation
from pisrl.algorithm import fig5_montecarlo as montecarlo
from pisrl.algorithm.casebase import CaseBase
from pisrl.experiments import evaluation
from pisrl.sim.helicopter import EPISODE_STEPS, rollout
from pisrl.sim.teacher import teacher

THETA = 0.5


@pytest.fixture(scope="module")
def step1_case_base() -> CaseBase:
    config = imitation.ImitationConfig(theta=THETA, mu=10**6, phi=10**6, max_episodes=3)
    return imitation.imitate(config, np.random.default_rng(7)).case_base


def reference_episode(cb: CaseBase, gusts):
    """The case-base policy in plain Python: per step the id of the nearest case within θ (−1 if
    the teacher acted), and the rewards."""
    acted = []

    def policy(obs):
        nb = cb.nearest_within(obs, THETA)
        acted.append(nb.id)
        if nb.id < 0:
            return teacher(obs)
        return cb.data.actions[nb.slot].copy()

    r = rollout(policy, "2009-1", gusts)
    return np.array(acted[: r.steps]), r.rewards


def reference_values(cb: CaseBase, all_gusts, gamma_mc=1.0):
    """Fig. 5 written out: append the return after each case's first occurrence, then average."""
    returns: dict[int, list[float]] = {}
    for gusts in all_gusts:
        acted, rewards = reference_episode(cb, gusts)
        go = np.zeros(len(rewards))
        acc = 0.0
        for k in range(len(rewards) - 1, -1, -1):
            acc = rewards[k] + gamma_mc * acc
            go[k] = acc
        seen = set()
        for k, cid in enumerate(acted):
            if cid >= 0 and cid not in seen:
                seen.add(cid)
                returns.setdefault(int(cid), []).append(go[k])
    return {cid: float(np.mean(v)) for cid, v in returns.items()}, {
        cid: len(v) for cid, v in returns.items()
    }


@pytest.mark.parametrize("gamma_mc", [1.0, 0.97])
def test_values_are_the_mean_return_after_the_first_visit(step1_case_base, gamma_mc):
    cb = step1_case_base.copy()
    rng = np.random.default_rng(3)
    mc = montecarlo.monte_carlo_values(cb, theta=THETA, episodes=3, rng=rng, gamma_mc=gamma_mc)
    gusts = portable.standard_normal(np.random.default_rng(3), (3, EPISODE_STEPS, 6))
    want, visits = reference_values(step1_case_base, gusts, gamma_mc)
    got = dict(zip(mc.ids.tolist(), mc.values.tolist(), strict=True))
    assert {c for c, n in zip(mc.ids, mc.visits, strict=True) if n > 0} == set(want)
    for cid, v in want.items():
        assert got[cid] == pytest.approx(v, rel=1e-12, abs=1e-9)
        assert mc.visits[np.searchsorted(mc.ids, cid)] == visits[cid]
    np.testing.assert_array_equal(cb.values, mc.values)  # written into the case base


def test_unvisited_cases_get_value_zero_and_are_reported(step1_case_base):
    cb = step1_case_base.copy()
    far = cb.add(np.full(12, 15.0), np.zeros(4), value=-123.0)  # a state never reached
    mc = montecarlo.monte_carlo_values(cb, theta=THETA, episodes=1, rng=np.random.default_rng(0))
    i = np.searchsorted(mc.ids, far)
    assert mc.visits[i] == 0 and mc.values[i] == 0.0 and np.isnan(mc.first_visit_mean[i])
    assert cb.values[i] == 0.0


def test_monte_carlo_adds_nothing_and_changes_no_action(step1_case_base):
    cb = step1_case_base.copy()
    montecarlo.monte_carlo_values(cb, theta=THETA, episodes=2, rng=np.random.default_rng(1))
    assert len(cb) == len(step1_case_base)
    np.testing.assert_array_equal(cb.ids, step1_case_base.ids)
    np.testing.assert_array_equal(cb.states, step1_case_base.states)
    np.testing.assert_array_equal(cb.actions, step1_case_base.actions)


def test_visited_cases_are_marked_used_in_their_episode(step1_case_base):
    """D2 and D12: Monte Carlo episodes are numbered from ``first_episode`` and mark used cases."""
    cb = step1_case_base.copy()
    mc = montecarlo.monte_carlo_values(
        cb, theta=THETA, episodes=2, rng=np.random.default_rng(2), first_episode=40
    )
    visited = mc.visits > 0
    assert np.all(np.isin(cb.last_used[visited], [40, 41]))
    np.testing.assert_array_equal(cb.last_used[~visited], step1_case_base.last_used[~visited])


def test_the_policy_is_the_same_as_step_one_s_case_base_policy(step1_case_base):
    """Two implementations of the greedy case-base policy give the same numbers."""
    cb = step1_case_base.copy()
    gusts = portable.standard_normal(np.random.default_rng(5), (3, EPISODE_STEPS, 6))
    mc = montecarlo.monte_carlo_values(cb, theta=THETA, episodes=3, rng=np.random.default_rng(5))
    ev = evaluation.evaluate(step1_case_base, THETA, "case_base", gusts)
    np.testing.assert_allclose(mc.returns, ev.returns, rtol=1e-12)
    np.testing.assert_array_equal(mc.steps, ev.steps)
    np.testing.assert_allclose(mc.teacher_fraction, ev.teacher_fraction, rtol=1e-12)


def test_bad_arguments_are_refused(step1_case_base):
    with pytest.raises(ValueError, match="gamma_mc"):
        montecarlo.monte_carlo_values(
            step1_case_base.copy(),
            theta=THETA,
            episodes=1,
            rng=np.random.default_rng(0),
            gamma_mc=0.0,
        )
    with pytest.raises(ValueError, match="episodes"):
        montecarlo.monte_carlo_values(
            step1_case_base.copy(), theta=THETA, episodes=0, rng=np.random.default_rng(0)
        )
    with pytest.raises(TypeError, match="Generator"):
        montecarlo.monte_carlo_values(step1_case_base.copy(), theta=THETA, episodes=1, rng=3)
