"""The simulator (docs/simulator.md §1–§6), its teacher and its rollout API."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from pisrl.sim import helicopter, mdps
from pisrl.sim.helicopter import CRASH_COST, EPISODE_STEPS, OBS_BOUNDS
from pisrl.sim.teacher import TEACHER_B, TEACHER_W, teacher, teacher_action

RTOL = 1e-9  # the golden episodes' tolerance (relative)
ATOL = 1e-12  # for the observations that are exactly 0 in the golden episodes
PAPER_BASELINE = -78035.93

TRAINING_MDPS = [n for n in mdps.mdp_names() if n != "none"]
seeds = st.integers(0, 2**32 - 1)
training_mdps = st.sampled_from(TRAINING_MDPS)
any_wind = st.one_of(
    st.sampled_from(mdps.mdp_names()),
    st.lists(st.floats(0, 1), min_size=8, max_size=8).map(tuple),
    st.lists(st.floats(-1, 1), min_size=2, max_size=2).map(tuple),
)


def _plans(steps: int, bound: float):
    return arrays(np.float64, (steps, 4), elements=st.floats(-bound, bound))


def _state_after(wind, seed: int, steps: int) -> tuple[np.ndarray, int]:
    """The simulator state after ``steps`` noisy baseline steps (a realistic in-flight state)."""
    rng = np.random.default_rng(seed)
    coeffs = helicopter.as_wind(wind)
    state = helicopter.new_state()
    obs, action = np.zeros(12), np.zeros(4)
    for t in range(steps):
        helicopter.observe(state, obs)
        teacher_action(obs, action)
        helicopter.control_step(state, t, action, rng.standard_normal(6), coeffs, False)
    return state, steps


# ---------------------------------------------------------------------------------------------
# The golden episodes (checked against the competition's Java simulator)
# ---------------------------------------------------------------------------------------------
def test_the_noise_free_golden_episode_is_reproduced(golden_noisefree):
    g = golden_noisefree
    assert helicopter.as_wind(g["wind_params_2009"]) == pytest.approx(helicopter.as_wind("2009-1"))
    r = helicopter.rollout("baseline", g["wind_params_2009"])
    assert (r.steps, r.crashed) == (g["steps"], g["crashed"])
    np.testing.assert_allclose(r.total_reward, g["total_reward"], rtol=RTOL)
    for step, reward in g["reward_at_step"].items():
        np.testing.assert_allclose(r.rewards[int(step) - 1], reward, rtol=RTOL)
    for step, obs in g["observation_after_step"].items():
        np.testing.assert_allclose(r.observations[int(step)], obs, rtol=RTOL, atol=ATOL)


def test_the_noisy_golden_episode_is_reproduced(golden_normals):
    g = golden_normals
    r = helicopter.rollout("baseline", g["wind_params_2009"], g["normals"])
    assert (r.steps, r.crashed) == (EPISODE_STEPS, False)
    np.testing.assert_allclose(r.rewards, g["rewards"], rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(
        r.observations[g["steps_checked"]], g["observations"], rtol=RTOL, atol=ATOL
    )
    np.testing.assert_allclose(r.total_reward, g["total_reward"], rtol=RTOL)


def test_the_wind_clock_is_truncated_down_to_the_hundredth_of_a_second():
    t = np.repeat(np.arange(EPISODE_STEPS), 10)
    j = np.tile(np.arange(10), EPISODE_STEPS)
    tau = np.array([helicopter.substep_time(int(a), int(b)) for a, b in zip(t, j, strict=True)])
    exact = t * 0.1 + j * 0.01
    np.testing.assert_allclose(tau * 100, np.round(tau * 100), atol=1e-9)  # on the 0.01 s grid
    assert np.all(tau <= exact + 1e-12)
    # floating-point rounding puts some sub-steps a whole tick early; the golden episodes need it
    late = np.isclose(exact - tau, 0.01)
    assert 0 < late.sum() < len(tau)


# ---------------------------------------------------------------------------------------------
# Properties of the dynamics
# ---------------------------------------------------------------------------------------------
@given(seed=seeds, wind=any_wind, steps=st.integers(1, 400))
def test_the_same_seed_gives_the_same_episode(seed, wind, steps):
    a = helicopter.rollout_seeded("baseline", wind, np.random.default_rng(seed), steps)
    b = helicopter.rollout_seeded("baseline", wind, np.random.default_rng(seed), steps)
    assert (a.steps, a.crashed) == (b.steps, b.crashed)
    for x, y in zip(a[:3], b[:3], strict=True):
        np.testing.assert_array_equal(x, y)


@given(
    seed=seeds,
    wind=training_mdps,
    prefix=st.integers(0, 300),
    action=arrays(np.float64, 4, elements=st.floats(-10, 10)),
    xi=arrays(np.float64, 6, elements=st.floats(-4, 4)),
)
def test_an_action_and_its_clip_give_the_same_next_state(seed, wind, prefix, action, xi):
    state, t = _state_after(wind, seed, prefix)
    coeffs = helicopter.as_wind(wind)
    raw, clipped = state.copy(), state.copy()
    c1 = helicopter.control_step(raw, t, action, xi, coeffs, False)
    c2 = helicopter.control_step(clipped, t, np.clip(action, -1, 1), xi, coeffs, False)
    assert c1 == c2
    np.testing.assert_array_equal(raw, clipped)


@given(seed=seeds, wind=any_wind, plan=_plans(300, 1.0))
def test_the_quaternion_stays_unit(seed, wind, plan):
    """Without renormalisation, even after a crash (the test flies on past it)."""
    rng = np.random.default_rng(seed)
    coeffs = helicopter.as_wind(wind)
    state = helicopter.new_state()
    for t, action in enumerate(plan):
        helicopter.control_step(state, t, action, rng.standard_normal(6), coeffs, False)
        assert abs(math.sqrt(np.dot(state[9:13], state[9:13])) - 1.0) < 1e-9


def test_the_quaternion_stays_unit_over_a_full_episode():
    state, _ = _state_after("2009-1", 3, EPISODE_STEPS)
    assert abs(np.linalg.norm(state[9:13]) - 1.0) < 1e-9


@given(seed=seeds, wind=any_wind, plan=_plans(200, 3.0))
def test_observations_stay_inside_their_bounds(seed, wind, plan):
    r = helicopter.rollout(plan, wind, np.random.default_rng(seed).standard_normal((200, 6)), 200)
    assert np.all(np.abs(r.observations) <= OBS_BOUNDS)
    # beyond a crash the state leaves the bounds; the observation is clipped to them
    state, obs = helicopter.new_state(), np.zeros(12)
    for t, action in enumerate(plan):
        helicopter.control_step(state, t, action, np.zeros(6), helicopter.as_wind(wind), False)
        helicopter.observe(state, obs)
        assert np.all(np.abs(obs) <= OBS_BOUNDS)
    assert np.all(np.abs(r.actions) <= 1.0)


@given(
    wind=any_wind,
    action=arrays(np.float64, 4, elements=st.floats(-2, 2)),
    axis=st.integers(0, 3),
    sign=st.sampled_from([-1.0, 1.0]),
    full_altitude=st.booleans(),
)
def test_a_crash_pays_the_worst_cost_for_every_remaining_step(
    wind, action, axis, sign, full_altitude
):
    action[axis] = sign  # a full deflection held open-loop
    plan = np.tile(action, (EPISODE_STEPS, 1))
    r = helicopter.rollout(plan, wind, full_altitude=full_altitude)
    if r.crashed:
        assert r.rewards[-1] == -CRASH_COST * (EPISODE_STEPS - r.steps)
        assert np.all(r.rewards[:-1] > -CRASH_COST)
    else:
        assert r.rewards[-1] == 0.0


def test_full_collective_crashes_on_the_second_step():
    r = helicopter.rollout(np.tile([0.0, 0.0, 0.0, 1.0], (10, 1)), "2009-1", steps=10)
    assert (r.steps, r.crashed) == (2, True)
    assert r.rewards[-1] == -CRASH_COST * 5998
    assert CRASH_COST == pytest.approx(1748.7801, abs=1e-4)


def test_the_full_altitude_crash_test_is_an_option():
    """Too little collective: the helicopter sinks (below 5 m/s) past 20 m in about 6.4 s."""
    plan = np.tile([0.0, 0.0, 0.0, 0.18], (120, 1))
    competition = helicopter.rollout(plan, None, steps=120)
    full = helicopter.rollout(plan, None, steps=120, full_altitude=True)
    assert not competition.crashed and full.crashed
    np.testing.assert_array_equal(full.observations, competition.observations[: full.steps + 1])


@given(seed=seeds, wind=training_mdps)
def test_the_last_step_of_a_full_episode_pays_zero(seed, wind):
    r = helicopter.rollout_seeded("baseline", wind, np.random.default_rng(seed))
    assert (r.steps, r.crashed) == (EPISODE_STEPS, False)
    assert r.rewards[-1] == 0.0
    assert np.all(r.rewards[:-1] < 0.0)


@given(wind=any_wind, seed=seeds, t=st.integers(0, EPISODE_STEPS - 1))
def test_the_wind_table_gives_the_numbers_of_control_step(wind, seed, t):
    coeffs = helicopter.as_wind(wind)
    state, _ = _state_after(wind, seed, 20)
    xi = np.random.default_rng(seed).standard_normal(6)
    a, b = state.copy(), state.copy()
    table = helicopter.wind_table(coeffs, t + 1)
    c1 = helicopter.control_step(a, t, TEACHER_B, xi, coeffs, False)
    c2 = helicopter.control_step_table(b, t, TEACHER_B, xi, table, False)
    assert c1 == c2
    np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="wind table is shorter"):
        helicopter.control_step_table(b, t + 1, TEACHER_B, xi, table, False)


# ---------------------------------------------------------------------------------------------
# The baseline controller (the teacher) on the competition's MDPs
# ---------------------------------------------------------------------------------------------
@settings(max_examples=30)
@given(seed=seeds, wind=training_mdps)
def test_the_baseline_never_crashes_on_a_training_mdp(seed, wind):
    r = helicopter.rollout_seeded("baseline", wind, np.random.default_rng(seed))
    assert not r.crashed and r.steps == EPISODE_STEPS


def test_the_baseline_never_crashes_on_the_twenty_training_mdps():
    """Twenty seeded full episodes on each training MDP, and the noise-free episode."""
    children = np.random.SeedSequence(11).spawn(len(TRAINING_MDPS))
    for name, child in zip(TRAINING_MDPS, children, strict=True):
        normals = np.random.default_rng(child).standard_normal((20, EPISODE_STEPS, 6))
        for res in (helicopter.evaluate_linear(name, normals), helicopter.evaluate_linear(name)):
            assert not res.crashed.any(), name
            assert np.all(res.steps == EPISODE_STEPS)


def _peak_east_wind(wind: mdps.Wind) -> float:
    c = wind.coefficients
    return abs(c[4]) + c[7] if wind.year == 2009 else abs(c[7])


@settings(max_examples=30)
@given(seed=seeds, year=st.sampled_from([2008, 2009]))
def test_the_baseline_survives_sampled_mdps_without_a_gale_from_the_east(seed, year):
    """The competition's sampler can draw a slow east wind of up to 10 m/s, which crashes the
    baseline (replication/beyond/beyond_mdps.py reports how often); below 8 m/s it never crashed."""
    rng = np.random.default_rng(seed)
    wind = mdps.sample_mdp(rng, year)
    if _peak_east_wind(wind) < 8.0:
        res = helicopter.evaluate_linear(wind, rng.standard_normal((1, EPISODE_STEPS, 6)))
        assert not res.crashed.any(), wind


def test_the_baseline_crashes_in_a_steady_ten_metre_east_wind():
    """A 2009 corner (east maxStr 0, hz 0, phase 0.75, center 1): wind_E = −5·sin(1.5π) + 5."""
    wind = mdps.Wind(2009, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.75, 1.0))
    assert helicopter.wind_at(wind.coefficients, 0.0) == pytest.approx((0.0, 10.0))
    r = helicopter.rollout("baseline", wind)
    assert r.crashed and r.steps < 100


def test_the_paper_first_number():
    """The baseline over 100 seeded episodes on 2009 MDP 1: within 1 % of −78 035.93, no crash."""
    rng = np.random.default_rng(np.random.SeedSequence(20110411).spawn(1)[0])
    res = helicopter.evaluate_linear("2009-1", rng.standard_normal((100, EPISODE_STEPS, 6)))
    assert not res.crashed.any()
    mean = res.returns.mean()
    se = res.returns.std(ddof=1) / 10
    assert abs(mean - PAPER_BASELINE) < 0.01 * abs(PAPER_BASELINE), (mean, se)
    assert se < 200


def test_the_teacher_is_the_competition_formula():
    o = np.random.default_rng(0).uniform(-1, 1, (50, 12)) * OBS_BOUNDS
    expected = np.column_stack(
        [
            -0.0196 * o[:, 4] - 0.0367 * o[:, 1] - 0.7475 * o[:, 9] + 0.02,
            -0.0185 * o[:, 3] - 0.0322 * o[:, 0] + 0.7904 * o[:, 10],
            -0.1969 * o[:, 11],
            0.0513 * o[:, 5] + 0.1348 * o[:, 2] + 0.23,
        ]
    )
    np.testing.assert_allclose(teacher(o), expected, rtol=1e-14, atol=1e-15)
    assert np.all(TEACHER_W[:, 6:9] == 0.0)  # no angular-rate terms


@given(obs=arrays(np.float64, 12, elements=st.floats(-20, 20)))
def test_the_teacher_function_is_the_teacher_kernel(obs):
    out = np.zeros(4)
    teacher_action(obs, out)
    np.testing.assert_array_equal(teacher(obs), out)
    np.testing.assert_array_equal(teacher(np.stack([obs, obs]))[1], out)


def test_teacher_rejects_a_wrong_observation():
    with pytest.raises(ValueError, match="obs must have 12 values"):
        teacher(np.zeros(11))


# ---------------------------------------------------------------------------------------------
# The rollout API
# ---------------------------------------------------------------------------------------------
def test_the_three_kinds_of_policy_fly_the_same_episode():
    normals = np.random.default_rng(5).standard_normal((300, 6))
    closed = helicopter.rollout("baseline", "2009-1", normals, 300)
    called = helicopter.rollout(teacher, "2009-1", normals, 300)
    planned = helicopter.rollout(closed.actions, "2009-1", normals, 300)
    for r in (called, planned):
        for x, y in zip(r[:3], closed[:3], strict=True):
            np.testing.assert_array_equal(x, y)
    assert closed.observations.shape == (301, 12) and closed.actions.shape == (300, 4)


@settings(max_examples=10)
@given(seed=seeds, wind=training_mdps, scale=st.floats(0.0, 3.0), steps=st.integers(1, 2000))
def test_the_batched_evaluation_is_the_episode_by_episode_rollout(seed, wind, scale, steps):
    """Per-episode controllers (some crash) and normals: the same returns, exactly."""
    rng = np.random.default_rng(seed)
    episodes = 4
    weights = TEACHER_W * (1 + scale * rng.standard_normal((episodes, 4, 12)))
    bias = TEACHER_B + scale * rng.standard_normal((episodes, 4)) * 0.1
    normals = rng.standard_normal((episodes, steps, 6))
    res = helicopter.evaluate_linear(wind, normals, weights=weights, bias=bias, steps=steps)
    for e in range(episodes):

        def policy(obs, e=e):
            return _linear(weights[e], bias[e], obs)

        r = helicopter.rollout(policy, wind, normals[e], steps)
        assert res.returns[e] == r.total_reward
        assert (res.steps[e], res.crashed[e]) == (r.steps, r.crashed)


def _linear(W, b, obs):
    out = np.zeros(4)
    helicopter.linear_action(np.ascontiguousarray(W), np.ascontiguousarray(b), obs, out)
    return out


def test_the_batched_baseline_is_the_rollout_baseline():
    normals = np.random.default_rng(9).standard_normal((3, EPISODE_STEPS, 6))
    res = helicopter.evaluate_linear("2009-1", normals)
    for e in range(3):
        r = helicopter.rollout("baseline", "2009-1", normals[e])
        assert res.returns[e] == r.total_reward
    assert helicopter.evaluate_linear("2009-1").returns[0] == (
        helicopter.rollout("baseline", "2009-1").total_reward
    )


# ---------------------------------------------------------------------------------------------
# Bad input: a clear error naming the argument and its allowed values
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        ({"normals": np.zeros((5, 6)), "steps": 10}, ValueError, r"normals must be .*\(10, 6\)"),
        ({"normals": np.zeros((10, 5)), "steps": 10}, ValueError, r"normals must be .*\(10, 6\)"),
        (
            {"normals": np.zeros(60), "steps": 10},
            ValueError,
            r"normals must be .*got shape \(60,\)",
        ),
        ({"normals": np.full((10, 6), np.nan), "steps": 10}, ValueError, "normals must be finite"),
        ({"wind": (0.5,) * 7 + (1.5,)}, ValueError, r"wind parameter 7 .* must be in \[0, 1\]"),
        ({"wind": (0.5,) * 7 + (-0.1,)}, ValueError, r"wind parameter 7 .* must be in \[0, 1\]"),
        ({"wind": (0.5, np.nan)}, ValueError, r"wind parameter 1 .* must be in \[-1, 1\]"),
        ({"wind": (-1.5, 0.0)}, ValueError, r"wind parameter 0 of a 2008 wind .* \[-1, 1\]"),
        ({"wind": (0.1, 0.2, 0.3)}, ValueError, r"wind must be None, an MDP name .*got 3 values"),
        ({"wind": "2010-1"}, ValueError, r"unknown MDP name '2010-1'; known names: 'none'"),
        ({"wind": "hover"}, ValueError, "unknown MDP name 'hover'"),
        ({"wind": "2009-10"}, ValueError, r"MDP index must be in \[0, 9\], got 10"),
        ({"policy": "teacher"}, ValueError, r"policy must be 'baseline', an open-loop"),
        ({"policy": np.zeros((10, 3)), "steps": 10}, ValueError, r"open-loop plan.*\(10, 4\)"),
        ({"policy": np.zeros((5, 4)), "steps": 10}, ValueError, r"open-loop plan.*\(10, 4\)"),
        ({"policy": np.full((10, 4), np.inf), "steps": 10}, ValueError, "plan, must be finite"),
        ({"policy": lambda o: np.zeros(3)}, ValueError, r"policy\(obs\) must have shape \(4,\)"),
        ({"policy": lambda o: [np.nan] * 4}, ValueError, r"policy\(obs\) must be finite"),
        ({"steps": 0}, ValueError, r"steps must be in \[1, 6000\], got 0"),
        ({"steps": 6001}, ValueError, r"steps must be in \[1, 6000\], got 6001"),
        ({"steps": 10.0}, TypeError, r"steps must be an integer in \[1, 6000\]"),
    ],
)
def test_rollout_rejects_bad_input_naming_the_argument(kwargs, error, message):
    args = {"policy": "baseline", "wind": "2009-1", "normals": None, "steps": 50} | kwargs
    with pytest.raises(error, match=message):
        helicopter.rollout(**args)


@pytest.mark.parametrize(
    ("action", "message"),
    [
        (np.zeros(3), r"action must have shape \(4,\) \(aileron, elevator, rudder, collective"),
        (np.zeros((1, 4)), r"action must have shape \(4,\)"),
        ([0.0, 0.0, np.nan, 0.0], r"action must be finite: .* clipped to \[-1, 1\]"),
        ([0.0, -np.inf, 0.0, 0.0], r"action must be finite"),
        ({"aileron": 0.1}, r"action must be four real numbers"),
    ],
)
def test_check_action_names_the_allowed_values(action, message):
    with pytest.raises(ValueError, match=message):
        helicopter.check_action(action)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"normals": np.zeros((2, 10, 5))}, r"normals must be .*\(episodes, 10, 6\)"),
        ({"normals": np.zeros((10, 6))}, r"normals must be .*\(episodes, 10, 6\)"),
        ({"normals": np.full((2, 10, 6), np.nan)}, "normals must be finite"),
        ({"weights": np.zeros((4, 11))}, r"weights must have shape \(4, 12\) or"),
        ({"bias": np.zeros(3)}, r"bias \(4,\) or \(episodes, 4\)"),
        ({"weights": np.zeros((3, 4, 12)), "episodes": 2}, "inconsistent numbers of episodes"),
        ({"episodes": 0}, "episodes must be at least 1"),
        ({"wind": "2008-11"}, r"MDP index must be in \[0, 9\]"),
    ],
)
def test_evaluate_linear_rejects_bad_input_naming_the_argument(kwargs, message):
    args = {"wind": "2009-1", "steps": 10} | kwargs
    with pytest.raises(ValueError, match=message):
        helicopter.evaluate_linear(args.pop("wind"), **args)


def test_rollout_seeded_wants_a_generator():
    with pytest.raises(TypeError, match="rng must be a numpy.random.Generator"):
        helicopter.rollout_seeded("baseline", "2009-1", 42)
