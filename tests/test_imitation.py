"""Fig. 3 and the case-base policy: the teacher acts in every unknown state, a case in every
known one; imitation is deterministic and stops by D3."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pisrl.algorithm import fig3_imitation as imitation
from pisrl.algorithm.casebase import CaseBase
from pisrl.algorithm.fig3_imitation import (
    POLICY_CASE_BASE,
    POLICY_PURE,
    ImitationConfig,
    imitate,
    policy_action,
)
from pisrl.experiments import evaluation, step1
from pisrl.experiments.evaluation import evaluate, trace_episode
from pisrl.sim import helicopter
from pisrl.sim.teacher import TEACHER_B, TEACHER_W, teacher

STEPS = 400  # short episodes keep the tests fast


def clipped_teacher(s):
    return np.clip(teacher(s), -1.0, 1.0)


def brute_force_distance(base: CaseBase, s) -> tuple[int, float]:
    if len(base) == 0:
        return -1, math.inf
    d = np.sqrt(((base.states - s) ** 2).sum(axis=1))
    k = int(np.argmin(d))
    return int(base.ids[k]), float(d[k])


# --------------------------------------------------------------------------------------------
# The safety function, state by state
# --------------------------------------------------------------------------------------------
obs_values = st.floats(-1.0, 1.0, allow_nan=False, allow_subnormal=False)


@st.composite
def case_bases_and_states(draw):
    n = draw(st.integers(1, 60))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    scale = draw(st.sampled_from([0.05, 0.3, 2.0]))
    states = rng.normal(scale=scale, size=(n, 12))
    actions = rng.uniform(-1, 1, size=(n, 4))
    base = CaseBase.from_arrays(states, actions, leaf_size=draw(st.sampled_from([1, 4, 12])))
    if draw(st.booleans()):  # a state near a stored case, or anywhere
        k = draw(st.integers(0, n - 1))
        s = states[k] + rng.normal(scale=draw(st.sampled_from([1e-3, 0.05, 0.5])), size=12)
    else:
        s = np.array(draw(st.lists(obs_values, min_size=12, max_size=12)))
    theta = draw(st.floats(1e-3, 3.0))
    return base, s, theta


@settings(
    max_examples=max(100, settings.default.max_examples),
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
@given(case_bases_and_states())
def test_the_teacher_acts_in_every_unknown_state_and_the_nearest_case_in_every_known_one(example):
    base, s, theta = example
    a = np.zeros(4)
    raw = np.zeros(4)
    slot = policy_action(base.data, theta, POLICY_CASE_BASE, TEACHER_W, TEACHER_B, s, raw, a)
    cid, dist = brute_force_distance(base, s)
    if base.nearest(s).distance >= theta:  # farther than θ from every case: unknown
        assert slot == -1
        np.testing.assert_array_equal(a, clipped_teacher(s))
    else:  # nearer than θ: known, the nearest case acts
        assert base.data.ids[slot] == base.nearest(s).id
        np.testing.assert_array_equal(a, base.data.actions[slot])
    assert dist == pytest.approx(base.nearest(s).distance, rel=1e-12)
    # The pure case-base policy always takes the nearest case's action.
    slot = policy_action(base.data, theta, POLICY_PURE, TEACHER_W, TEACHER_B, s, raw, a)
    assert base.data.ids[slot] == base.nearest(s).id
    np.testing.assert_array_equal(a, base.data.actions[slot])


def test_the_rule_holds_on_every_step_of_a_flown_episode():
    rng = np.random.default_rng(4)
    theta = 0.3
    learned = imitate(
        ImitationConfig(theta=theta, mu=10_000, phi=10, max_episodes=3, steps=STEPS),
        rng,
    ).case_base
    tr = trace_episode(learned, theta, "case_base", rng.standard_normal((STEPS, 6)), steps=STEPS)
    assert len(tr.observations) == STEPS and not tr.crashed
    teacher_steps = 0
    for s, a, slot in zip(tr.observations, tr.actions, tr.case, strict=True):
        hit = learned.nearest(s)
        if hit.distance >= theta:
            assert slot == -1
            np.testing.assert_array_equal(a, clipped_teacher(s))
            teacher_steps += 1
        else:
            assert slot == hit.slot
            np.testing.assert_array_equal(a, learned.data.actions[hit.slot])
    assert 0 < teacher_steps < STEPS  # both branches were exercised


# --------------------------------------------------------------------------------------------
# Fig. 3
# --------------------------------------------------------------------------------------------
def test_every_case_holds_the_teachers_executed_action_in_its_state():
    res = imitate(
        ImitationConfig(theta=0.2, mu=10_000, phi=10, max_episodes=2, steps=STEPS),
        np.random.default_rng(0),
    )
    cb = res.case_base
    assert len(cb) == res.history.added.sum() > 0
    np.testing.assert_array_equal(cb.actions, clipped_teacher(cb.states))
    assert np.all(cb.values == 0.0)


def test_a_tiny_theta_imitates_the_teacher_exactly():
    """θ → 0: every state is unknown, so the teacher acts at every step and every step adds."""
    normals = np.random.default_rng(1).standard_normal((STEPS, 6))
    res = imitation.imitation_episode(
        CaseBase(capacity=STEPS).data, 1e-12, TEACHER_W, TEACHER_B,
        helicopter.as_wind("2009-1"), normals, True, STEPS, 0, 10**6, 10, True, False,
    )  # fmt: skip
    added, total, crashed, steps = res
    want = helicopter.rollout("baseline", "2009-1", normals, steps=STEPS)
    assert (added, steps, crashed) == (STEPS, STEPS, False)
    assert total == want.total_reward


def test_a_huge_theta_stores_one_case_and_replays_it():
    """θ → ∞: the first state is the only unknown one; its case then acts at every step."""
    normals = np.random.default_rng(2).standard_normal((STEPS, 6))
    cb = CaseBase(capacity=STEPS)
    added, total, crashed, steps = imitation.imitation_episode(
        cb.data, 1e9, TEACHER_W, TEACHER_B, helicopter.as_wind("2009-1"),
        normals, True, STEPS, 0, 10**6, 10, True, False,
    )  # fmt: skip
    assert added == 1 and len(cb) == 1
    plan = np.tile(clipped_teacher(np.zeros(12)), (STEPS, 1))
    want = helicopter.rollout(plan, "2009-1", normals, steps=steps)
    assert total == want.total_reward and crashed == want.crashed


def test_d3_stops_after_an_episode_that_adds_too_few_cases():
    base = dict(mu=10_000, phi=10, steps=STEPS)
    rng = np.random.default_rng(3)
    res = imitate(ImitationConfig(theta=1e9, max_episodes=10, **base), rng)
    assert res.stopped_by == "min_new_cases" and res.episodes == 2  # episode 1 added nothing
    assert res.history.added.tolist() == [1, 0]
    res = imitate(ImitationConfig(theta=0.05, max_episodes=3, min_new_cases=1, **base), rng)
    assert res.stopped_by == "max_episodes" and res.episodes == 3
    res = imitate(ImitationConfig(theta=0.05, max_episodes=3, min_new_cases=10**6, **base), rng)
    assert res.stopped_by == "min_new_cases" and res.episodes == 1


def test_management_keeps_the_imitated_case_base_within_mu():
    res = imitate(
        ImitationConfig(theta=0.05, mu=150, phi=0, max_episodes=3, steps=STEPS),
        np.random.default_rng(5),
    )
    assert res.history.added.sum() > 150
    assert np.all(res.history.size <= 150) and len(res.case_base) == 150


def test_same_seed_same_case_base_bytes_included(tmp_path):
    config = ImitationConfig(theta=0.15, mu=300, phi=1, max_episodes=3, steps=STEPS)
    a = imitate(config, np.random.default_rng(11))
    b = imitate(config, np.random.default_rng(11))
    assert a.case_base == b.case_base
    assert a.case_base.save(tmp_path / "a.npz").read_bytes() == (
        b.case_base.save(tmp_path / "b.npz").read_bytes()
    )
    for x, y in zip(a.history, b.history, strict=True):
        np.testing.assert_array_equal(x, y)
    c = imitate(config, np.random.default_rng(12))
    assert c.case_base != a.case_base


# --------------------------------------------------------------------------------------------
# Evaluations
# --------------------------------------------------------------------------------------------
def test_the_teacher_policy_is_the_simulators_baseline():
    normals = evaluation.episode_normals(7, 3, steps=STEPS)
    ev = evaluate(None, 0.3, "teacher", normals, steps=STEPS)
    want = helicopter.evaluate_linear("2009-1", normals, steps=STEPS)
    np.testing.assert_array_equal(ev.returns, want.returns)
    assert np.all(ev.teacher_fraction == 1.0) and not ev.crashed.any()


def _two_episode_case_base(theta: float, seed: int):
    """The case base of two short imitation episodes (μ = 10 000, φ = 10) from ``seed``."""
    config = ImitationConfig(theta=theta, mu=10_000, phi=10, max_episodes=2, steps=STEPS)
    return imitate(config, np.random.default_rng(seed)).case_base


def test_every_evaluation_reports_the_teacher_fraction():
    theta = 0.3
    cb = _two_episode_case_base(theta, 8)
    normals = evaluation.episode_normals(9, 2, steps=STEPS)
    fallback = evaluate(cb, theta, "case_base", normals, steps=STEPS)
    pure = evaluate(cb, theta, "pure", normals, steps=STEPS)
    for e in range(2):
        tr = trace_episode(cb, theta, "case_base", normals[e], steps=STEPS)
        assert fallback.teacher_fraction[e] == np.mean(tr.case < 0)
        assert fallback.returns[e] == tr.total_reward
    assert np.all(pure.teacher_fraction == 0.0)
    assert np.all((fallback.teacher_fraction > 0) & (fallback.teacher_fraction < 1))
    assert len(cb) == len(_two_episode_case_base(theta, 8))  # evaluating never changed it


def test_case_rewards_are_the_rewards_of_the_steps_each_case_acted_on():
    theta = 0.3
    cb = _two_episode_case_base(theta, 10)
    normals = evaluation.episode_normals(1, 2, steps=STEPS)
    rewards, ev = evaluation.case_rewards(cb, theta, normals, steps=STEPS)
    steps_by_cases = np.round((1 - ev.teacher_fraction) * ev.steps).sum()
    assert rewards.count.sum() == steps_by_cases
    assert np.all(rewards.reward_sum <= 0)
    mean = rewards.mean_reward
    assert np.all(np.isnan(mean) == (rewards.count == 0))


def test_configurations_are_checked():
    with pytest.raises(ValueError, match="theta"):
        ImitationConfig(theta=0.0, mu=10, phi=1, max_episodes=1)
    with pytest.raises(ValueError, match="policy"):
        evaluate(None, 0.3, "oracle", None)
    with pytest.raises(TypeError, match="Generator"):
        imitate(ImitationConfig(theta=0.3, mu=10, phi=1, max_episodes=1), 42)


# --------------------------------------------------------------------------------------------
# Step 1 as the replication runs it
# --------------------------------------------------------------------------------------------
def test_the_theta_rule_takes_the_largest_safe_and_close_candidate():
    thetas = [0.1, 0.2, 0.4, 0.8]
    means = [-100.0, -104.0, -106.0, -101.0]
    crashes = [0, 0, 0, 3]
    assert step1.select_theta(thetas, means, crashes, -100.0, 0.05) == 0.2
    assert step1.select_theta(thetas, means, crashes, -100.0, 0.10) == 0.4
    assert step1.select_theta(thetas, means, [1, 1, 1, 1], -100.0, 0.5) is None


def test_a_step1_run_writes_its_files_once_and_reads_back(tmp_path):
    config = step1.Step1Config(theta=0.3, max_episodes=2, eval_episodes=2, steps=200)
    out = step1.run(config, 5, tmp_path / "run")
    assert out["summary"]["case_base_size"] > 0
    again = step1.run(config, 5, tmp_path / "run")
    assert again == out
    saved = step1.load_run(tmp_path / "run")
    cb = saved["case_base"]
    assert cb.digest() == out["summary"]["case_base_digest"]
    np.testing.assert_array_equal(saved["case_rewards"]["ids"], cb.ids)
    ev = saved["evaluation"]
    assert ev["teacher_returns"].shape == (2,) and np.all(ev["pure_teacher_fraction"] == 0)
    with pytest.raises(ValueError, match="another run"):
        step1.run(config, 6, tmp_path / "run")
    twin = step1.run(config, 5, tmp_path / "twin")
    for name in ("case_base.npz", "imitation.npz", "evaluation.npz", "case_rewards.npz",
                 "result.json"):  # fmt: skip
        assert (tmp_path / "run" / name).read_bytes() == (tmp_path / "twin" / name).read_bytes()
    assert twin == out
