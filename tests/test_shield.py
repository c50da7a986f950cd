"""The shielded learner (beyond the paper): its safety and selection properties."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from interrupt import Stop, stop_at

from pisrl.comparators import evolution as ev
from pisrl.comparators import shield as sh
from pisrl.sim import helicopter
from pisrl.sim.teacher import teacher

WIND = helicopter.as_wind("2009-1")
LAYOUT = ev.Layout("baseline", 0)
TEACHER = LAYOUT.teacher(None, 0.0)
STEPS = 400

TINY = {
    "budget_steps": 4_000,
    "episode_steps": 200,
    "eval_episodes": 2,
    "final_episodes": 3,
    "checkpoint_every": 5,
    "seed_episodes": 2,
}


def _shield(**kw) -> sh.Shield:
    config = sh.ShieldConfig(**{"episode_steps": STEPS, "seed_episodes": 2, **kw})
    shield = sh.Shield(config)
    shield.seed(WIND, np.random.default_rng(0))
    return shield


def _candidate(seed: int, scale: float) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    theta = TEACHER + scale * rng.standard_normal(LAYOUT.size)
    return theta, rng.standard_normal((STEPS, 6))


SHIELDS = st.sampled_from(
    [
        {"shield": "envelope", "velocity": 0.2, "position": 0.2, "rate": 0.05, "attitude": 0.6},
        {"shield": "envelope", "handback_steps": 0, "velocity": 0.15, "rate": 0.04},
        {"shield": "envelope", "handback_steps": 7, "attitude": 0.5},
        {"shield": "envelope", "attitude": 0.6, "tilt_horizon": 0.5},
        {"shield": "safety", "theta": 0.3},
        {"shield": "safety", "theta": 0.6, "handback_steps": 0},
    ]
)


@given(kw=SHIELDS, seed=st.integers(0, 10_000), scale=st.sampled_from([0.05, 0.2, 0.5]))
def test_the_teacher_acts_wherever_the_shield_condition_holds(kw, seed, scale):
    """Replaying the executed actions step by step, at every step where the shield's condition
    holds the executed action is exactly the teacher's f(o_t)."""
    shield = _shield(**kw)
    theta, normals = _candidate(seed, scale)
    ret, _, n, crashed, takeover, teacher_steps = shield.fly(
        theta, LAYOUT, WIND, normals, trace=True
    )
    state = helicopter.new_state()
    obs = np.zeros(12)
    helicopter.observe(state, obs)
    total, outside_steps = 0.0, 0
    for t in range(n):
        assert np.array_equal(shield.trace_obs[t], obs)
        out = sh.outside(
            shield.kind, state, obs, shield.limits, False, shield.cases.data, shield.config.theta
        )
        if out:
            outside_steps += 1
            assert shield.trace_teacher[t]
            assert np.array_equal(shield.trace_act[t], teacher(obs))
        if shield.trace_teacher[t]:
            assert np.array_equal(shield.trace_act[t], teacher(obs))
        hit = helicopter.control_step(state, t, shield.trace_act[t], normals[t], WIND, False)
        helicopter.observe(state, obs)
        total += helicopter.step_reward(state, t + 1, hit)
    assert total == ret and hit == crashed
    assert int(shield.trace_teacher[:n].sum()) == teacher_steps >= outside_steps
    assert (takeover >= 0) == (outside_steps > 0)


@given(kw=SHIELDS, seed=st.integers(0, 10_000), scale=st.sampled_from([0.05, 0.2, 0.5, 1.0]))
def test_selection_never_ranks_a_shielded_episode_above_the_candidates_own_flight(kw, seed, scale):
    """Fitness "crash": a takeover costs a crash at that step, so the fitness is at most the
    return of the same candidate flying alone with the same gusts (equal without a takeover)."""
    shield = _shield(**kw)
    theta, normals = _candidate(seed, scale)
    _, fitness, _, _, takeover, _ = shield.fly(theta, LAYOUT, WIND, normals)
    alone, _, _ = ev.fly_one(theta, LAYOUT, WIND, normals)
    assert fitness <= alone
    if takeover < 0:
        assert fitness == alone


def test_without_a_takeover_the_shielded_kernel_flies_exactly_like_evolution():
    shield = _shield(shield="envelope")
    for seed in range(5):
        theta, normals = _candidate(seed, 0.02)
        ret, fitness, n, crashed, takeover, teacher_steps = shield.fly(
            theta, LAYOUT, WIND, normals, kind=0
        )
        assert (ret, n, crashed) == ev.fly_one(theta, LAYOUT, WIND, normals)
        assert fitness == ret and takeover == -1 and teacher_steps == 0


def test_the_shielded_fitness_ablation_counts_the_teachers_part():
    shield = _shield(shield="envelope", velocity=0.1, fitness="shielded")
    theta, normals = _candidate(3, 0.5)
    ret, fitness, *_ = shield.fly(theta, LAYOUT, WIND, normals)
    assert fitness == ret


def test_the_safety_shields_visited_states_grow_by_figure_3s_rule():
    shield = _shield(shield="safety", theta=0.3)
    n0 = len(shield.cases)
    assert n0 > 0
    theta, normals = _candidate(1, 0.05)
    _, _, n, _, _, _ = shield.fly(theta, LAYOUT, WIND, normals)
    added = shield.accept(n, 0.15, 1)
    assert len(shield.cases) == n0 + added
    for s in shield.trace_obs[:n]:  # every visited state is now within the radius
        assert shield.cases.nearest(s).distance < 0.15


def _files(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


@pytest.mark.parametrize("shield", ["envelope", "safety"])
def test_same_seed_same_run_and_resumed_equals_uninterrupted(shield, tmp_path):
    config = sh.ShieldConfig(shield=shield, **TINY)
    a = sh.run(config, 11, tmp_path / "a")
    sh.run(config, 11, tmp_path / "b")
    assert _files(tmp_path / "a") == _files(tmp_path / "b")
    assert a.steps_done >= config.budget_steps

    with pytest.raises(Stop):
        sh.run(config, 11, tmp_path / "c", progress=stop_at(13))
    assert (tmp_path / "c" / sh.CHECKPOINT).exists()
    sh.run(config, 11, tmp_path / "c")
    assert _files(tmp_path / "c") == _files(tmp_path / "a")
    assert sh.run(config, 11, tmp_path / "a").summary == a.summary  # a finished run is read back


def test_a_different_seed_gives_a_different_run(tmp_path):
    config = sh.ShieldConfig(**TINY)
    a = sh.run(config, 1, tmp_path / "a")
    b = sh.run(config, 2, tmp_path / "b")
    assert a.summary["crash_episodes"] != b.summary or a.final_return != b.final_return


def test_the_curve_logs_the_real_returns_and_the_selection_fitness(tmp_path):
    config = sh.ShieldConfig(velocity=0.1, **TINY)
    result = sh.run(config, 5, tmp_path)
    curve = dict(np.load(tmp_path / sh.CURVE, allow_pickle=False))
    took = curve["takeover"] >= 0
    assert took.any()
    assert np.all(curve["fitness"] <= curve["returns"] + 1e-9 * np.abs(curve["returns"]))
    assert np.array_equal(curve["fitness"][~took], curve["returns"][~took])
    assert result.crashes == int(curve["crashed"].sum())
    assert result.summary["takeovers"] == int(took.sum())


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("shield", "box", "shield must be one of"),
        ("fitness", "return", "fitness must be one of"),
        ("velocity", 0.0, "velocity must be in"),
        ("attitude", 1.5, "attitude must be in"),
        ("rate", float("nan"), "rate must be in"),
        ("theta", -1.0, "theta must be in"),
        ("add_radius", 2.0, "add_radius must be in"),
        ("seed_episodes", 0, "seed_episodes must be in"),
        ("max_cases", 1.5, "max_cases must be an integer"),
        ("handback_steps", -1, "handback_steps must be in"),
        ("tilt_horizon", -0.1, "tilt_horizon must be a number of seconds in"),
        ("tilt_horizon", float("nan"), "tilt_horizon must be a number of seconds in"),
        ("batched", True, "batched must be False"),
        ("start", "scratch", "start must be one of"),
    ],
)
def test_bad_configuration_values_are_rejected_clearly(field, value, message):
    with pytest.raises(ValueError, match=message):
        sh.ShieldConfig(**{field: value})


def test_the_configuration_round_trips_and_rejects_unknown_names():
    config = sh.VARIANTS["safety"]
    assert sh.ShieldConfig.from_dict(config.to_dict()) == config
    with pytest.raises(ValueError, match="unknown"):
        sh.ShieldConfig.from_dict({**config.to_dict(), "shield_size": 3})


def test_a_run_refuses_a_folder_of_another_configuration(tmp_path):
    sh.run(sh.ShieldConfig(**TINY), 1, tmp_path)
    with pytest.raises(ValueError, match="different config"):
        sh.run(sh.ShieldConfig(**{**TINY, "velocity": 0.2}), 1, tmp_path)


def test_the_tilt_look_ahead_takes_over_earlier_when_the_tilt_is_growing_fast():
    """A state 1° under the tilt limit: inside for the tilt alone; outside when the body rate
    would carry it over the limit within the look-ahead, inside when it would not."""
    config = sh.ShieldConfig(attitude=0.5, tilt_horizon=0.5)  # a 15° limit, 0.5 s ahead
    state = helicopter.new_state()
    angle = math.radians(14.0)  # a roll of 14°: 2·acos|q_w| = 14°
    state[9], state[12] = math.sin(angle / 2), math.cos(angle / 2)
    obs = np.zeros(12)
    no_cases = sh.Shield(config).cases.data

    def out(cfg, rate):
        state[6] = rate
        return sh.outside(1, state, obs, cfg.limits, False, no_cases, cfg.theta)

    assert not out(config, 0.0)
    assert not out(config, math.radians(1.9))  # 0.95° in 0.5 s: still under 15°
    assert out(config, math.radians(2.1))  # 1.05°: over
    assert not out(sh.ShieldConfig(attitude=0.5), math.radians(2.1))  # no look-ahead


def test_a_configuration_without_look_ahead_keeps_its_identity():
    """tilt_horizon = 0 is left out of the configuration dict (the runs before it keep their
    keys and bytes); any other value is in it and round-trips."""
    plain = sh.ShieldConfig(tilt_horizon=0.0)
    assert "tilt_horizon" not in plain.to_dict()
    assert sh.ShieldConfig.from_dict(plain.to_dict()) == plain
    assert sh.ShieldConfig().to_dict()["tilt_horizon"] == 0.2  # the default looks ahead (D29)
    ahead = sh.ShieldConfig(tilt_horizon=0.3)
    assert sh.ShieldConfig.from_dict(ahead.to_dict()) == ahead
