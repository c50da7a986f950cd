"""Malformed input at every public boundary: a TypeError or ValueError naming the parameter.

Never a crash, a read or write outside an array, a silently reinterpreted argument, or NaN in an
observation. The property tests are bounded (a few dozen examples each) to run in seconds.
"""

from __future__ import annotations

import doctest
import math

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import array_shapes, arrays

import pisrl
import pisrl.sim.env
from pisrl import validation
from pisrl.algorithm import fig5_montecarlo as montecarlo
from pisrl.algorithm import fig6_improvement as improvement
from pisrl.algorithm.casebase import CaseBase, check_helicopter_case_base
from pisrl.algorithm.fig3_imitation import ImitationConfig, imitate
from pisrl.comparators.evolution import EvolutionConfig
from pisrl.experiments import evaluation, step2
from pisrl.experiments.step1 import Step1Config
from pisrl.experiments.step2 import ImprovementConfig
from pisrl.sim import SafetyStepWrapper, helicopter, mdps, teacher
from pisrl.sim.helicopter import STATE_SIZE

FEW = settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
WIND = helicopter.as_wind("2009-1")


def raises_naming(name: str, call) -> None:
    """``call()`` raises a TypeError or ValueError whose message names ``name``."""
    with pytest.raises((TypeError, ValueError)) as info:
        call()
    assert name in str(info.value), f"{name!r} not named in: {info.value}"


def small_case_base(n_state=12, n_action=4, n=20, seed=0) -> CaseBase:
    rng = np.random.default_rng(seed)
    return CaseBase.from_arrays(rng.normal(0, 0.01, (n, n_state)), np.zeros((n, n_action)))


# ---------------------------------------------------------------------------------------------
# Case bases: the helicopter's 12-D states and 4-D actions
# ---------------------------------------------------------------------------------------------
def test_loading_a_case_base_of_the_wrong_dimension_is_refused(tmp_path):
    path = small_case_base(n_state=3).save(tmp_path / "three.npz")
    with pytest.raises(ValueError, match=r"three\.npz.*states must be 12-dimensional"):
        CaseBase.load(path)
    path = small_case_base(n_action=2).save(tmp_path / "two.npz")
    with pytest.raises(ValueError, match=r"two\.npz.*actions must be 4-dimensional"):
        CaseBase.load(path)
    # A generic case base is still readable when asked for.
    assert CaseBase.load(path, n_state=12, n_action=2).n_action == 2
    assert CaseBase.load(tmp_path / "three.npz", n_state=None).n_state == 3


def test_every_function_that_flies_a_case_base_checks_its_dimensions():
    wrong = small_case_base(n_state=3)
    rng = np.random.default_rng(0)
    raises_naming(
        "case_base",
        lambda: montecarlo.monte_carlo_values(wrong, theta=0.1, episodes=1, rng=rng),
    )
    normals = np.zeros((1, 10, 6))
    raises_naming("case_base", lambda: evaluation.evaluate(wrong, 0.1, "case_base", normals))
    raises_naming("case_base", lambda: evaluation.case_rewards(wrong, 0.1, normals, steps=10))
    raises_naming("case_base", lambda: imitate(ImitationConfig(max_episodes=1), rng, wrong))
    raises_naming(
        "case_base",
        lambda: improvement.learning_episode(
            wrong, ImprovementConfig(), 0.0, 0, np.zeros((5, 6)), np.zeros((5, 4))
        ),
    )
    raises_naming("initial_case_base", lambda: pisrl.improve(wrong, seed=0))
    raises_naming("case_base", lambda: check_helicopter_case_base("not a case base"))


def test_a_case_base_whose_arrays_were_tampered_with_is_refused():
    base = small_case_base()
    base._data = base.data._replace(actions=np.zeros((base.capacity, 3)))
    raises_naming("actions", lambda: check_helicopter_case_base(base))
    base = small_case_base()
    base.data.meta[0] = 10**6  # more live cases than slots
    raises_naming("case_base", lambda: check_helicopter_case_base(base))
    base = small_case_base()
    base.data.tree_slot[0] = 10**6  # the index names a slot that does not exist
    raises_naming("case_base", lambda: check_helicopter_case_base(base))


@FEW
@given(
    states=arrays(np.float64, array_shapes(min_dims=1, max_dims=3, max_side=5)),
    n_action=st.integers(1, 5),
)
def test_from_arrays_refuses_what_is_not_a_finite_matrix_of_cases(states, n_action):
    actions = np.zeros((states.shape[0], n_action))
    if states.ndim == 2 and states.shape[1] >= 1 and np.isfinite(states).all():
        base = CaseBase.from_arrays(states, actions)
        np.testing.assert_array_equal(base.states, states)
    else:
        raises_naming("states", lambda: CaseBase.from_arrays(states, actions))


def test_the_constructor_checks_its_sizes():
    raises_naming("n_state", lambda: CaseBase("12"))
    raises_naming("capacity", lambda: CaseBase(capacity=2.5))
    raises_naming("min_buffer", lambda: CaseBase(min_buffer=0))
    raises_naming("leaf_size", lambda: CaseBase(leaf_size=True))


# ---------------------------------------------------------------------------------------------
# The compiled kernels, called from Python
# ---------------------------------------------------------------------------------------------
def _valid_step():
    return [helicopter.new_state(), 0, np.zeros(4), np.zeros(6), WIND.copy(), False]


#: (function, index of the argument, its name, its shape): every array argument of a kernel.
KERNEL_ARRAYS = [
    (helicopter.control_step, 0, "state", (STATE_SIZE,)),
    (helicopter.control_step, 2, "action", (4,)),
    (helicopter.control_step, 3, "xi", (6,)),
    (helicopter.control_step, 4, "wind", (8,)),
    (helicopter.control_step_table, 4, "table", (10, 2)),
    (helicopter.observe, 0, "state", (STATE_SIZE,)),
    (helicopter.observe, 1, "out", (12,)),
    (helicopter.step_reward, 0, "state", (STATE_SIZE,)),
    (helicopter.wind_at, 0, "wind", (8,)),
    (helicopter.wind_table, 0, "wind", (8,)),
    (helicopter.cached_wind_table, 0, "wind", (8,)),
    (teacher.teacher_action, 0, "obs", (12,)),
    (teacher.teacher_action, 1, "out", (4,)),
]


def _valid_arguments(fn):
    if fn in (helicopter.control_step, helicopter.control_step_table):
        args = _valid_step()
        if fn is helicopter.control_step_table:
            args[4] = helicopter.wind_table(WIND, 1)
        return args
    return {
        helicopter.observe: lambda: [helicopter.new_state(), np.zeros(12)],
        helicopter.step_reward: lambda: [helicopter.new_state(), 1, False],
        helicopter.wind_at: lambda: [WIND.copy(), 0.5],
        helicopter.wind_table: lambda: [WIND.copy(), 2],
        helicopter.cached_wind_table: lambda: [WIND.copy(), 2],
        teacher.teacher_action: lambda: [np.zeros(12), np.zeros(4)],
    }[fn]()


@st.composite
def wrong_arrays(draw, shape):
    """An array that is not a finite float64 array of ``shape`` (table: of >= shape[0] rows)."""
    kind = draw(st.sampled_from(["shape", "nan", "dtype", "ragged"]))
    if kind == "shape":
        bad = draw(array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=25))
        fits = len(bad) == len(shape) and all(
            b == s or (len(shape) == 2 and i == 0 and b >= s)
            for i, (b, s) in enumerate(zip(bad, shape, strict=True))
        )
        if fits:
            bad = bad + (1,)
        return np.zeros(bad)
    if kind == "nan":
        arr = np.zeros(shape)
        arr.flat[draw(st.integers(0, arr.size - 1))] = draw(st.sampled_from([np.nan, np.inf]))
        return arr
    if kind == "dtype":
        return draw(st.sampled_from(["abc", None, np.zeros(shape, dtype=complex)]))
    return [[0.0, 1.0], [2.0]]


@FEW
@given(data=st.data(), case=st.sampled_from(KERNEL_ARRAYS))
def test_a_kernel_called_from_python_refuses_a_malformed_array(data, case):
    fn, index, name, shape = case
    bad = data.draw(wrong_arrays(shape))
    if name == "out" and isinstance(bad, np.ndarray) and bad.shape == shape:
        return  # an output's values are not read: NaN there is fine
    args = _valid_arguments(fn)
    before = [a.copy() if isinstance(a, np.ndarray) else a for a in args]
    args[index] = bad
    raises_naming(name, lambda: fn(*args))
    for a, b in zip(args, before, strict=True):  # nothing was written before the refusal
        if isinstance(b, np.ndarray) and a is not bad:
            np.testing.assert_array_equal(a, b)


def test_a_kernel_called_from_python_checks_its_scalars_and_outputs():
    args = _valid_step()
    args[5] = "False"
    raises_naming("full_altitude", lambda: helicopter.control_step(*args))
    args = _valid_step()
    args[1] = -1
    raises_naming("t", lambda: helicopter.control_step(*args))
    args = _valid_step()
    args[1] = 1.5
    raises_naming("t", lambda: helicopter.control_step(*args))
    args = _valid_step()
    args[4] = helicopter.wind_table(WIND, 1)  # one control step of wind, step t=3 asked
    args[1] = 3
    raises_naming("table", lambda: helicopter.control_step_table(*args))
    read_only = helicopter.new_state()
    read_only.setflags(write=False)
    raises_naming("state", lambda: helicopter.control_step(read_only, *_valid_step()[1:]))
    raises_naming("out", lambda: helicopter.observe(helicopter.new_state(), [0.0] * 12))
    raises_naming("tau", lambda: helicopter.wind_at(WIND, math.nan))
    raises_naming("steps", lambda: helicopter.cached_wind_table(WIND, -1))
    raises_naming("b", lambda: teacher.linear_action(np.zeros((4, 12)), np.zeros(3),
                                                     np.zeros(12), np.zeros(4)))  # fmt: skip


def test_the_checked_kernels_give_the_numbers_of_the_compiled_ones():
    rng = np.random.default_rng(3)
    a, b = helicopter.new_state(), helicopter.new_state()
    for t in range(50):
        action, xi = rng.uniform(-1, 1, 4), rng.standard_normal(6)
        c1 = helicopter.control_step(a, t, action, xi, WIND, False)
        c2 = helicopter.control_step.kernel(b, t, action, xi, WIND, False)
        assert c1 == c2
    np.testing.assert_array_equal(a, b)
    assert helicopter.control_step.__name__ == "control_step"
    assert "control step" in helicopter.control_step.__doc__


# ---------------------------------------------------------------------------------------------
# Rollouts and evaluations: flags are booleans, winds are vectors, normals are finite
# ---------------------------------------------------------------------------------------------
FLAGGED = {
    "rollout": lambda f: helicopter.rollout("baseline", "2009-1", None, 5, full_altitude=f),
    "rollout_seeded": lambda f: helicopter.rollout_seeded(
        "baseline", "2009-1", np.random.default_rng(0), 5, full_altitude=f
    ),
    "evaluate_linear": lambda f: helicopter.evaluate_linear("2009-1", steps=5, full_altitude=f),
    "evaluate": lambda f: evaluation.evaluate(None, 1.0, "teacher", None, steps=5, full_altitude=f),
    "env": lambda f: pisrl.sim.env.HelicopterHoverEnv(full_altitude=f),
}


@pytest.mark.parametrize("flag", ["False", "True", 0, 1, None, np.float64(0.0)])
@pytest.mark.parametrize("entry", sorted(FLAGGED))
def test_boolean_parameters_are_real_booleans(entry, flag):
    raises_naming("full_altitude", lambda: FLAGGED[entry](flag))


def test_the_string_false_no_longer_means_true():
    """Before, ``full_altitude="False"`` flew with the altitude crash test on."""
    with pytest.raises(TypeError, match="full_altitude must be True or False"):
        helicopter.rollout(np.zeros((10, 4)), "none", None, 10, full_altitude="False")


@pytest.mark.parametrize("shape", [(1, 8), (8, 1), (2, 4), (1, 2), (2, 1, 1)])
def test_a_two_dimensional_wind_is_refused_not_flattened(shape):
    wind = np.full(shape, 0.5)
    raises_naming("wind", lambda: helicopter.as_wind(wind))
    raises_naming("wind", lambda: gym.make(pisrl.ENV_ID, wind=wind))
    raises_naming("wind", lambda: helicopter.rollout("baseline", wind, None, 5))


def test_wind_vectors_and_names_are_still_accepted():
    np.testing.assert_array_equal(
        helicopter.as_wind([0.3, -0.4]), helicopter.as_wind(np.array([0.3, -0.4]))
    )
    assert helicopter.as_wind(np.arange(8) / 8).shape == (8,)
    raises_naming("wind", lambda: helicopter.as_wind(True))
    raises_naming("wind", lambda: helicopter.as_wind({"a": 1}))


def test_evaluation_normals_must_be_finite():
    normals = np.zeros((2, 10, 6))
    normals[1, 3, 2] = np.nan
    raises_naming("normals", lambda: evaluation.evaluate(None, 1.0, "teacher", normals, steps=10))
    raises_naming("normals", lambda: evaluation.trace_episode(None, 1.0, "teacher", normals[1],
                                                              steps=10))  # fmt: skip
    raises_naming("steps", lambda: evaluation.evaluate(None, 1.0, "teacher", None, steps=0))
    raises_naming("theta", lambda: evaluation.evaluate(None, math.nan, "teacher", None, steps=5))


def test_a_learning_episode_checks_its_buffers_and_random_numbers():
    base = small_case_base()
    config = ImprovementConfig()
    gusts, explore = np.zeros((20, 6)), np.zeros((20, 4))
    small = improvement.EpisodeBuffers(5)  # fewer rows than steps: would be written past
    raises_naming("buffers.obs", lambda: improvement.learning_episode(
        base, config, 0.0, 0, gusts, explore, small))  # fmt: skip
    raises_naming("explore", lambda: improvement.learning_episode(
        base, config, 0.0, 0, gusts, np.zeros((19, 4))))  # fmt: skip
    raises_naming("wind", lambda: improvement.learning_episode(
        base, config, 0.0, 0, gusts, explore, wind=np.zeros(3)))  # fmt: skip
    bad = gusts.copy()
    bad[4, 1] = np.inf
    raises_naming("gusts", lambda: improvement.learning_episode(base, config, 0.0, 0, bad, explore))


def test_monte_carlo_checks_its_scalars():
    base = small_case_base()
    rng = np.random.default_rng(0)
    raises_naming("theta", lambda: montecarlo.monte_carlo_values(base, theta=math.nan, episodes=1,
                                                                 rng=rng))  # fmt: skip
    raises_naming("episodes", lambda: montecarlo.monte_carlo_values(base, theta=0.1, episodes=1.0,
                                                                    rng=rng))  # fmt: skip
    raises_naming("full_altitude", lambda: montecarlo.monte_carlo_values(
        base, theta=0.1, episodes=1, rng=rng, full_altitude="no"))  # fmt: skip


# ---------------------------------------------------------------------------------------------
# Configurations
# ---------------------------------------------------------------------------------------------
_BAD_INT = st.one_of(st.floats(allow_nan=True), st.text(max_size=3), st.booleans(),
                     st.integers(-10**6, -1))  # fmt: skip
_BAD_BOOL = st.one_of(st.sampled_from(["False", "True", "", "no"]), st.integers(0, 1),
                      st.none(), st.floats(0, 1))  # fmt: skip
_BAD_REAL = st.one_of(st.sampled_from([math.nan, math.inf, -math.inf, "0.1", None, True]),
                      st.floats(max_value=0.0))  # fmt: skip

#: (configuration, field, bad values): every value drawn is outside what the field accepts.
CONFIG_FIELDS = [
    *[(Step1Config, f, _BAD_INT) for f in ("mu", "max_episodes", "eval_episodes", "steps")],
    (Step1Config, "phi", _BAD_INT),
    (Step1Config, "min_new_cases", _BAD_INT),
    (Step1Config, "hard_cap", _BAD_BOOL),
    (Step1Config, "theta", _BAD_REAL),
    (Step1Config, "mdp", st.sampled_from(["2009-99", "", "bogus", (0.5,) * 3])),
    (Step1Config, "steps", st.integers(6001, 10**9)),
    *[(ImitationConfig, f, _BAD_INT) for f in ("mu", "phi", "max_episodes", "steps")],
    *[(ImitationConfig, f, _BAD_BOOL) for f in ("hard_cap", "noise", "full_altitude")],
    (ImitationConfig, "theta", _BAD_REAL),
    (ImitationConfig, "wind", st.sampled_from(["2008-77", np.zeros((2, 4)), "x"])),
    *[(ImprovementConfig, f, _BAD_INT) for f in ("mu", "mc_episodes", "checkpoint_every")],
    *[(ImprovementConfig, f, _BAD_BOOL) for f in ("safety", "hard_cap", "full_altitude")],
    *[(ImprovementConfig, f, _BAD_REAL) for f in ("theta", "alpha", "gamma_mc")],
    (ImprovementConfig, "sigma", st.sampled_from([["a"] * 4, [math.nan] * 4, [-1.0] * 4, "x"])),
    *[(EvolutionConfig, f, _BAD_INT) for f in ("budget_steps", "eval_episodes", "episode_steps")],
    *[(EvolutionConfig, f, _BAD_BOOL) for f in ("batched", "full_altitude")],
    (EvolutionConfig, "init_scale", _BAD_REAL),
]


@settings(max_examples=60, deadline=None)
@given(data=st.data(), case=st.sampled_from(CONFIG_FIELDS))
def test_a_configuration_refuses_a_bad_field_by_name(data, case):
    cls, field, values = case
    value = data.draw(values)
    if field in ("phi", "min_new_cases") and isinstance(value, int) and not isinstance(value, bool):
        value = min(value, -1)
    raises_naming(field, lambda: cls(**{field: value}))


def test_step1_configurations_name_the_field_and_its_range():
    with pytest.raises(ValueError, match=r"Step1Config\.theta must be a finite number > 0"):
        Step1Config(theta=math.nan)
    with pytest.raises(TypeError, match=r"Step1Config\.hard_cap must be True or False"):
        Step1Config(hard_cap="False")
    with pytest.raises(ValueError, match=r"Step1Config\.steps must be an integer in \[1, 6000\]"):
        Step1Config(steps=6001)
    with pytest.raises(ValueError, match=r"Step1Config\.max_episodes must be an integer >= 1"):
        Step1Config(max_episodes=-1)
    with pytest.raises(TypeError, match="a Step1Config is read from a dict"):
        Step1Config.from_dict([("theta", 0.1)])
    # The defaults and a JSON round trip are valid, and nothing is converted.
    config = Step1Config.from_dict(Step1Config(theta=1).to_dict())
    assert config.theta == 1 and isinstance(config.theta, int)


# ---------------------------------------------------------------------------------------------
# The environment
# ---------------------------------------------------------------------------------------------
def test_the_environment_copies_the_replayed_normals():
    normals = np.random.default_rng(4).standard_normal((50, 6))
    keep = normals.copy()
    env = gym.make(pisrl.ENV_ID)
    obs, _ = env.reset(options={"normals": normals})
    normals[:] = np.nan  # after the reset: not part of the episode
    replayed = []
    for _ in range(3):
        obs = env.step(teacher.teacher(obs))[0]
        replayed.append(obs)
    reference = helicopter.rollout("baseline", "2009-1", keep, 3)
    np.testing.assert_array_equal(replayed, reference.observations[1:])
    assert np.isfinite(replayed).all()


@FEW
@given(
    normals=arrays(np.float64, st.tuples(st.integers(0, 8), st.integers(5, 7)),
                   elements=st.floats(allow_nan=True, allow_infinity=True)),
    actions=arrays(np.float64, (8, 4), elements=st.floats(allow_nan=True, allow_infinity=True)),
)  # fmt: skip
def test_the_environment_never_observes_nan(normals, actions):
    """Any replayed normals and actions: a ValueError naming them, or finite observations."""
    env = pisrl.sim.env.HelicopterHoverEnv()
    valid = (
        normals.shape[1] == 6
        and len(normals) >= 1
        and np.isfinite(normals).all()
        and np.abs(normals).max() <= helicopter.MAX_NORMAL
    )
    if not valid:
        raises_naming("options['normals']", lambda: env.reset(options={"normals": normals}))
        return
    env.reset(options={"normals": normals})
    for k in range(len(normals)):
        if not np.isfinite(actions[k]).all():
            raises_naming("action", lambda k=k: env.step(actions[k]))
            return
        obs, reward, terminated, truncated, info = env.step(actions[k])
        assert np.isfinite(obs).all() and math.isfinite(reward)
        if terminated:
            break


def test_reset_options_must_be_a_dict():
    env = pisrl.sim.env.HelicopterHoverEnv()
    raises_naming("options", lambda: env.reset(options=["normals"]))


def test_every_step_reports_its_cost():
    env = gym.make(pisrl.ENV_ID)
    env.reset(seed=2)
    costs = []
    for _ in range(200):
        _, _, terminated, truncated, info = env.step(np.array([0.0, 0.0, 0.0, 0.3]))
        costs.append(info["cost"])
        assert info["cost"] == (1.0 if info["crashed"] else 0.0)
        if terminated or truncated:
            break
    assert terminated and costs[-1] == 1.0 and sum(costs) == 1.0
    _, _, _, _, info = fly_teacher(env, 30)
    assert info["cost"] == 0.0


def fly_teacher(env, steps):
    obs, _ = env.reset(seed=0)
    for _ in range(steps):
        out = env.step(teacher.teacher(obs))
        obs = out[0]
    return out


def test_the_safety_wrapper_gives_safety_gymnasiums_step():
    plain = gym.make(pisrl.ENV_ID)
    safe = SafetyStepWrapper(gym.make(pisrl.ENV_ID))
    o1, _ = plain.reset(seed=9)
    o2, _ = safe.reset(seed=9)
    np.testing.assert_array_equal(o1, o2)
    for _ in range(20):
        a = np.array([0.0, 0.0, 0.0, -0.3])  # pushed down: a crash within a few steps
        o1, r1, te1, tr1, i1 = plain.step(a)
        o2, r2, c2, te2, tr2, i2 = safe.step(a)
        np.testing.assert_array_equal(o1, o2)
        assert (r1, te1, tr1, i1["cost"]) == (r2, te2, tr2, c2)
        assert isinstance(c2, float)
        if te1 or tr1:
            break
    assert te1 and c2 == 1.0
    finder, runner = doctest.DocTestFinder(), doctest.DocTestRunner()
    for test in finder.find(SafetyStepWrapper, "SafetyStepWrapper"):
        runner.run(test)
    assert runner.summarize(verbose=False).failed == 0
    assert runner.summarize(verbose=False).attempted >= 5


def test_a_vector_of_environments_equals_single_environments_step_for_step():
    """``make_vec`` (sync): each sub-environment is a single environment with its seed, step for
    step, through crashes and Gymnasium's next-step autoreset (the reset continues the stream)."""
    seeds = [11, 12, 13]
    n = len(seeds)
    envs = gym.make_vec(pisrl.ENV_ID, num_envs=n, vectorization_mode="sync")
    singles = [gym.make(pisrl.ENV_ID) for _ in seeds]
    obs, _ = envs.reset(seed=seeds)
    single_obs = np.array([e.reset(seed=s)[0] for e, s in zip(singles, seeds, strict=True)])
    np.testing.assert_array_equal(obs, single_obs)
    rng = np.random.default_rng(5)
    done = np.zeros(n, dtype=bool)
    crashes = 0
    for _ in range(60):
        # Strong random pushes: some episodes crash, so the autoreset path is exercised.
        actions = teacher.teacher(obs) + rng.normal(0.0, 0.6, (n, 4))
        obs, rewards, terminated, truncated, info = envs.step(actions)
        for i, env in enumerate(singles):
            if done[i]:  # next-step autoreset: the action is ignored, the episode restarts
                o, _ = env.reset()
                r, te, tr, cost = 0.0, False, False, 0.0
            else:
                o, r, te, tr, inf = env.step(actions[i])
                cost = inf["cost"]
                assert info["cost"][i] == cost
            np.testing.assert_array_equal(obs[i], o)
            assert (rewards[i], terminated[i], truncated[i]) == (r, te, tr)
            crashes += int(te)
            done[i] = te or tr
    assert crashes >= 2
    envs.close()


def test_validation_helpers_say_what_is_allowed():
    with pytest.raises(ValueError, match=r"x must be an integer in \[1, 3\], got 4"):
        validation.integer(4, "x", 1, 3)
    with pytest.raises(TypeError, match="x must be an integer"):
        validation.integer(np.float64(2.0), "x")
    with pytest.raises(ValueError, match=r"y must be in \(0, 1\]"):
        validation.real(0.0, "y", 0.0, 1.0, lo_open=True)
    with pytest.raises(
        ValueError, match="z must be a writeable, C-contiguous array of dtype float64"
    ):
        validation.array(np.zeros(2, dtype=np.int64), "z", (2,), out=True)
    with pytest.raises(TypeError, match="i must be an array of dtype int64"):
        validation.array([0.5, 1.5], "i", (2,), dtype=np.int64)
    assert mdps.check_wind("2009-1") == "2009-1"
    assert step2.ImprovementConfig.from_dict({}) == ImprovementConfig()


def test_the_evolutionary_learners_episodes_check_their_arguments():
    from pisrl.comparators import evolution

    layout = evolution.Layout("baseline", 0)
    theta, normals = np.zeros(layout.size), np.zeros((20, 6))
    assert evolution.fly_one(theta, layout, WIND, normals)[1] >= 1
    raises_naming("theta", lambda: evolution.fly_one(np.zeros(3), layout, WIND, normals))
    raises_naming("wind", lambda: evolution.fly_one(theta, layout, np.zeros(3), normals))
    raises_naming("wind", lambda: evolution.fly_one(theta, layout, "2009-1", normals))
    raises_naming("normals", lambda: evolution.fly_one(theta, layout, WIND, normals[:, :5]))
    raises_naming("full_altitude", lambda: evolution.fly(
        theta[None], layout, WIND, normals[None], full_altitude="False"))  # fmt: skip
    raises_naming(
        "normals", lambda: evolution.fly(theta[None], layout, WIND, normals[None] * np.nan)
    )
