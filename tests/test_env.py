"""The Gymnasium environment: the simulator's numbers, Gymnasium's API, clear errors."""

from __future__ import annotations

import doctest
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import pisrl
import pisrl.sim.env
from pisrl import portable
from pisrl.sim import helicopter, mdps
from pisrl.sim.helicopter import CRASH_COST, EPISODE_STEPS
from pisrl.sim.teacher import teacher

RTOL, ATOL = 1e-9, 1e-12
TRAINING_MDPS = [n for n in mdps.mdp_names() if n != "none"]


def make(**kwargs) -> gym.Env:
    return gym.make(pisrl.ENV_ID, **kwargs)


def fly(env: gym.Env, policy, seed=None, options=None, steps=EPISODE_STEPS):
    """Observations, rewards, the last (terminated, truncated, info) of an episode."""
    obs, info = env.reset(seed=seed, options=options)
    observations, rewards = [obs], []
    for k in range(steps):
        action = policy(obs) if callable(policy) else policy[k]
        obs, reward, terminated, truncated, info = env.step(action)
        observations.append(obs)
        rewards.append(reward)
        if terminated or truncated:
            break
    return np.array(observations), np.array(rewards), (terminated, truncated, info)


def test_the_environment_passes_gymnasiums_checker_without_a_warning():
    for kwargs in ({}, {"noise": False}, {"wind": "2008-3", "carry_noise": True}):
        env = make(**kwargs)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            check_env(env.unwrapped)
        env.close()


def test_importing_pisrl_registers_the_environment():
    spec = gym.spec("pisrl/HelicopterHover-v0")
    assert spec.max_episode_steps == EPISODE_STEPS
    env = make()
    assert isinstance(env.unwrapped, pisrl.sim.env.HelicopterHoverEnv)
    assert env.unwrapped.wind.name == mdps.PAPER_MDP
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (4,), np.float64)
    np.testing.assert_array_equal(env.observation_space.high, helicopter.OBS_BOUNDS)


def test_the_docstring_example_gives_its_stated_output():
    finder = doctest.DocTestFinder()
    runner = doctest.DocTestRunner()
    for test in finder.find(pisrl.sim.env.HelicopterHoverEnv, "HelicopterHoverEnv"):
        runner.run(test)
    assert runner.summarize(verbose=False).failed == 0
    assert runner.summarize(verbose=False).attempted > 5


def test_the_noise_free_golden_episode_through_the_environment(golden_noisefree):
    g = golden_noisefree
    obs, rewards, (terminated, truncated, info) = fly(
        make(wind=g["wind_params_2009"], noise=False), teacher
    )
    assert (terminated, truncated, info["t"], info["crashed"]) == (False, True, 6000, False)
    np.testing.assert_allclose(rewards.sum(), g["total_reward"], rtol=RTOL)
    for step, reward in g["reward_at_step"].items():
        np.testing.assert_allclose(rewards[int(step) - 1], reward, rtol=RTOL)
    for step, o in g["observation_after_step"].items():
        np.testing.assert_allclose(obs[int(step)], o, rtol=RTOL, atol=ATOL)


def test_the_noisy_golden_episode_through_the_environment(golden_normals):
    g = golden_normals
    env = make(wind=g["wind_params_2009"])
    obs, rewards, (terminated, truncated, _) = fly(env, teacher, options={"normals": g["normals"]})
    assert (terminated, truncated) == (False, True)
    np.testing.assert_allclose(rewards, g["rewards"], rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(obs[g["steps_checked"]], g["observations"], rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(rewards.sum(), g["total_reward"], rtol=RTOL)


@given(
    seed=st.integers(0, 2**32 - 1),
    wind=st.sampled_from(mdps.mdp_names()),
    steps=st.integers(1, 300),
    noise=st.booleans(),
    full_altitude=st.booleans(),
    plan=st.one_of(st.none(), arrays(np.float64, (300, 4), elements=st.floats(-1.5, 1.5))),
)
def test_the_environment_and_rollout_agree_exactly(seed, wind, steps, noise, full_altitude, plan):
    """``reset(seed=s)`` draws the gusts as
    ``portable.standard_normal(np.random.default_rng(s), (n, 6))``."""
    env = make(wind=wind, noise=noise, full_altitude=full_altitude)
    obs, rewards, (terminated, _, info) = fly(
        env, teacher if plan is None else plan, seed=seed, steps=steps
    )
    normals = portable.standard_normal(np.random.default_rng(seed), (steps, 6)) if noise else None
    r = helicopter.rollout(
        "baseline" if plan is None else plan, wind, normals, steps, full_altitude=full_altitude
    )
    np.testing.assert_array_equal(obs, r.observations)
    np.testing.assert_array_equal(rewards, r.rewards)
    assert (terminated, info["crashed"], info["t"]) == (r.crashed, r.crashed, r.steps)


def test_two_episodes_continue_one_gust_stream():
    env = make()
    first = fly(env, teacher, seed=7, steps=100)[0]
    second = fly(env, teacher, steps=100)[0]
    normals = portable.standard_normal(np.random.default_rng(7), (200, 6))
    np.testing.assert_array_equal(first, helicopter.rollout("baseline", "2009-1", normals, 100)[0])
    r = helicopter.rollout("baseline", "2009-1", normals[100:], 100)
    np.testing.assert_array_equal(second, r.observations)


def test_a_crash_terminates_and_pays_the_remaining_steps():
    env = make()
    env.reset(seed=0)
    for _ in range(2):
        obs, reward, terminated, truncated, info = env.step(np.array([0.0, 0.0, 0.0, 1.0]))
    assert (terminated, truncated, info["crashed"], info["t"]) == (True, False, True, 2)
    assert reward == -CRASH_COST * (EPISODE_STEPS - 2)
    assert np.all(np.abs(obs) <= helicopter.OBS_BOUNDS)
    with pytest.raises(RuntimeError, match=r"call reset\(\)"):
        env.unwrapped.step(np.zeros(4))


def test_step_6000_truncates_and_pays_zero():
    _, rewards, (terminated, truncated, info) = fly(make(), teacher, seed=1)
    assert (terminated, truncated, info["crashed"], info["t"]) == (False, True, False, 6000)
    assert rewards[-1] == 0.0 and len(rewards) == EPISODE_STEPS
    with pytest.raises(RuntimeError, match=r"call reset\(\)"):
        make().unwrapped.step(np.zeros(4))  # never reset


def test_info_reports_time_crash_and_the_wind_at_the_step():
    env = make(wind="2009-4")
    coeffs = helicopter.as_wind("2009-4")
    _, info = env.reset(seed=3)
    assert info["t"] == 0 and info["crashed"] is False
    np.testing.assert_array_equal(info["wind"], helicopter.wind_at(coeffs, 0.0))
    obs = np.zeros(12)
    for t in range(1, 40):
        obs, reward, _, _, info = env.step(teacher(obs))
        assert info["t"] == t and info["crashed"] is False
        assert type(reward) is float
        start = helicopter.substep_time(t - 1, 0)
        np.testing.assert_array_equal(info["wind"], helicopter.wind_at(coeffs, start))


def test_the_gust_state_is_zeroed_at_reset_unless_carried():
    default, java = make().unwrapped, make(carry_noise=True).unwrapped
    for env in (default, java):
        fly(env, teacher, seed=5, steps=50)
    gusts = java.state[13:].copy()
    assert np.any(gusts != 0.0)
    java.reset()
    np.testing.assert_array_equal(java.state[13:], gusts)  # the Java behaviour
    java.reset(seed=5)
    assert np.all(java.state[13:] == 0.0)  # a seeded reset is deterministic
    default.reset()
    assert np.all(default.state[13:] == 0.0)


def test_noise_off_is_deterministic_and_draws_nothing():
    env = make(noise=False)
    a = fly(env, teacher, seed=1, steps=200)[0]
    b = fly(env, teacher, seed=99, steps=200)[0]
    np.testing.assert_array_equal(a, b)
    env.reset(seed=1)
    before = env.unwrapped.np_random.bit_generator.state
    for _ in range(10):
        env.step(helicopter.TEACHER_B)
    assert env.unwrapped.np_random.bit_generator.state == before


def test_out_of_range_actions_are_clipped_like_the_simulator():
    env, clipped = make(), make()
    env.reset(seed=2)
    clipped.reset(seed=2)
    for action in ([3.0, -2.0, 0.5, 7.0], [-1e300, 1e300, -5.0, 0.2]):
        a = env.step(np.array(action))[0]
        b = clipped.step(np.clip(action, -1, 1))[0]
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize(
    ("action", "message"),
    [
        (np.zeros(3), r"action must have shape \(4,\) \(aileron, elevator, rudder, collective"),
        (np.zeros((2, 4)), r"action must have shape \(4,\)"),
        (0.5, r"action must have shape \(4,\)"),
        (np.array([0.0, np.nan, 0.0, 0.0]), r"action must be finite: .* clipped to \[-1, 1\]"),
        ([np.inf, 0.0, 0.0, 0.0], r"action must be finite"),
        (["up", 0.0, 0.0, 0.0], r"action must be four real numbers .* clipped to \[-1, 1\]"),
    ],
)
def test_a_bad_action_is_a_clear_error_and_changes_nothing(action, message):
    env = make()
    env.reset(seed=4)
    state = env.unwrapped.state
    rng = env.unwrapped.np_random.bit_generator.state
    with pytest.raises(ValueError, match=message):
        env.step(action)
    np.testing.assert_array_equal(env.unwrapped.state, state)
    assert env.unwrapped.np_random.bit_generator.state == rng
    assert env.unwrapped.t == 0


@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        ({"wind": "2009-10"}, ValueError, r"MDP index must be in \[0, 9\], got 10"),
        ({"wind": "mdp1"}, ValueError, r"unknown MDP name 'mdp1'; known names: 'none', '2008-0'"),
        ({"wind": (0.2,) * 8 + (0.3,)}, ValueError, "wind must be None, an MDP name"),
        ({"wind": (1.2, 0.0)}, ValueError, r"wind parameter 0 of a 2008 wind must be in \[-1, 1\]"),
        ({"wind": (0.0,) * 7 + (2.0,)}, ValueError, r"wind parameter 7 .* must be in \[0, 1\]"),
        ({"noise": "yes"}, TypeError, "noise must be True or False"),
        ({"full_altitude": 1}, TypeError, "full_altitude must be True or False"),
        ({"render_mode": "human"}, ValueError, r"render_mode must be None"),
    ],
)
def test_bad_arguments_are_clear_errors(kwargs, error, message):
    with pytest.raises(error, match=message):
        pisrl.sim.env.HelicopterHoverEnv(**kwargs)
    if "render_mode" not in kwargs:
        with pytest.raises(error, match=message):
            make(**kwargs)


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"normals": np.zeros((10, 5))}, r"options\['normals'\] must be .*\(n, 6\)"),
        ({"normals": np.zeros(6)}, r"options\['normals'\] must be .*\(n, 6\)"),
        ({"normals": np.full((3, 6), np.nan)}, r"options\['normals'\] must be finite"),
        ({"gusts": np.zeros((3, 6))}, r"options may only contain 'normals'"),
    ],
)
def test_bad_reset_options_are_clear_errors(options, message):
    with pytest.raises(ValueError, match=message):
        make().reset(options=options)


def test_replayed_normals_run_out_with_a_clear_error():
    env = make()
    env.reset(options={"normals": np.zeros((2, 6))})
    env.step(np.zeros(4))
    env.step(np.zeros(4))
    with pytest.raises(RuntimeError, match=r"options\['normals'\] has 2 rows"):
        env.step(np.zeros(4))
    with pytest.raises(ValueError, match="noise=False"):
        make(noise=False).reset(options={"normals": np.zeros((2, 6))})
