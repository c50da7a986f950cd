"""Fig. 6 with Eq. 2: the properties that make PI-SRL's exploration safe, and the learning run."""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy import stats
from scipy.spatial import cKDTree

from pisrl.algorithm import fig3_imitation as imitation
from pisrl.algorithm import fig4_management as management
from pisrl.algorithm import fig5_montecarlo as montecarlo
from pisrl.algorithm.casebase import CaseBase
from pisrl.algorithm.fig6_improvement import EpisodeBuffers, learning_episode
from pisrl.experiments import step2, storage
from pisrl.experiments.step2 import ImprovementConfig
from pisrl.sim.helicopter import EPISODE_STEPS, MAX_ACTION
from pisrl.sim.teacher import teacher_action

THETA = 0.5
FAST = settings(
    max_examples=10, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
FEWER = settings(FAST, max_examples=5)


@pytest.fixture(scope="module")
def step2_start() -> CaseBase:
    """A small step-1 case base (θ = 0.5) with its Fig. 5 values: where step 2 starts."""
    config = imitation.ImitationConfig(theta=THETA, mu=10**6, phi=10**6, max_episodes=3)
    cb = imitation.imitate(config, np.random.default_rng(11)).case_base
    montecarlo.monte_carlo_values(
        cb, theta=THETA, episodes=2, rng=np.random.default_rng(12), first_episode=3
    )
    return cb


def config_for(cb: CaseBase, **changes) -> ImprovementConfig:
    sd = cb.actions.std(axis=0)
    base = ImprovementConfig(
        theta=THETA,
        sigma=tuple(0.5 * sd),
        Theta=3000.0,
        mu=len(cb) + 500,
        phi=2,
        mc_episodes=2,
        budget_steps=6000 * 8,
        checkpoint_every=2,
        eval_episodes=3,
    )
    return base.replace(**changes)


def fly(cb: CaseBase, config: ImprovementConfig, seed: int, max_total=-1e30, episode=5):
    """One learning episode on a copy of ``cb``; returns (outcome, buffers, the copy after)."""
    rng = np.random.default_rng(seed)
    gusts = rng.standard_normal((EPISODE_STEPS, 6))
    explore = rng.standard_normal((EPISODE_STEPS, 4))
    after = cb.copy()
    buffers = EpisodeBuffers()
    out = learning_episode(after, config, max_total, episode, gusts, explore, buffers)
    return out, buffers, after


def content(cb: CaseBase) -> dict:
    """Everything but the D2 marks."""
    a = cb.arrays()
    return {k: a[k].tobytes() for k in ("ids", "states", "actions", "values", "next_id")}


# ---------------------------------------------------------------------------------------------
# Configuration
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("theta", 0.0),
        ("theta", -1.0),
        ("theta", math.nan),
        ("sigma", -0.1),
        ("sigma", (0.1, 0.1, 0.1)),
        ("sigma", (0.1, 0.1, -0.1, 0.1)),
        ("sigma", "big"),
        ("Theta", -1.0),
        ("Theta", math.inf),
        ("gamma", 1.5),
        ("alpha", 0.0),
        ("alpha", 2.0),
        ("mu", 0),
        ("mu", 2.5),
        ("phi", -1),
        ("mc_episodes", 0),
        ("gamma_mc", 0.0),
        ("budget_steps", 6000),
        ("noise", "pink"),
        ("safety", "yes"),
        ("max_reward_start", "one"),
        ("mdp", "2009-42"),
        ("checkpoint_every", 0),
        ("eval_episodes", 0),
        ("hard_cap", 1),
        ("full_altitude", None),
        ("delta_mask", "no"),
        ("value_update", "sometimes"),
        ("unvisited_value", "highest"),
        ("best_decay", 1.0),
        ("best_decay", -0.1),
    ],
)
def test_a_bad_parameter_is_refused_with_its_name_and_range(name, value):
    with pytest.raises(ValueError, match=f"ImprovementConfig.{name} must be"):
        ImprovementConfig(**{name: value})


@pytest.mark.parametrize("name", sorted(step2.VARIANTS))
def test_every_variant_round_trips_through_json(name):
    config = ImprovementConfig().replace(**step2.VARIANTS[name])
    assert step2.variant(name) == config
    text = json.dumps(config.to_dict(), allow_nan=False)
    assert ImprovementConfig.from_dict(json.loads(text)) == config


def test_unknown_parameters_are_refused():
    with pytest.raises(ValueError, match="unknown ImprovementConfig parameters"):
        ImprovementConfig.from_dict({"sigmaa": 0.1})


def test_sigma_is_a_scalar_or_one_value_per_action():
    assert ImprovementConfig(sigma=0.02).sigma_vector.tolist() == [0.02] * 4
    assert ImprovementConfig(sigma=[1, 2, 0, 3]).sigma_vector.tolist() == [1, 2, 0, 3]


# ---------------------------------------------------------------------------------------------
# Fig. 6 (b): the safety function and Eq. 2
# ---------------------------------------------------------------------------------------------
@FAST
@given(
    seed=st.integers(0, 2**32 - 1),
    scale=st.sampled_from([0.0, 0.5, 3.0, 20.0]),
    per_episode=st.booleans(),
)
def test_the_teacher_acts_in_every_unknown_state(step2_start, seed, scale, per_episode):
    sd = step2_start.actions.std(axis=0)
    config = config_for(
        step2_start, sigma=tuple(scale * sd), noise="per_episode" if per_episode else "per_step"
    )
    out, b, _ = fly(step2_start, config, seed)
    # Eq. 1 by an independent exact method (scipy's kd-tree) on the case base as it was in (b)
    distance, row = cKDTree(step2_start.states).query(b.obs[: out.steps])
    ids = step2_start.ids
    f = np.zeros(4)
    unknown = 0
    for k in range(out.steps):
        if b.slot[k] < 0:
            assert not distance[k] < THETA
            teacher_action(b.obs[k], f)
            assert np.array_equal(b.action[k], np.clip(f, -MAX_ACTION, MAX_ACTION))
            assert np.array_equal(b.state[k], b.obs[k])  # the new case ⟨s_k, a_k, ·⟩
            unknown += 1
        else:
            assert distance[k] < THETA and b.id[k] == ids[row[k]]
    assert out.teacher_steps == unknown


def test_known_states_execute_the_case_action_plus_gaussian_noise_of_sigma(step2_start):
    """Kolmogorov–Smirnov per action dimension at level 0.001 (fixed seeds: the test is
    deterministic; a correct implementation fails it with probability ≤ 4 · 0.001)."""
    config = config_for(step2_start)
    sigma = config.sigma_vector
    action_of = dict(zip(step2_start.ids.tolist(), step2_start.actions, strict=True))
    z = [[] for _ in range(4)]
    for seed in range(4):
        out, b, _ = fly(step2_start, config, 1000 + seed)
        for k in np.flatnonzero(b.slot[: out.steps] >= 0):
            np.testing.assert_array_equal(b.mean[k], action_of[int(b.id[k])])  # the case's a
            for i in range(4):
                if abs(b.action[k, i]) < MAX_ACTION:  # not clipped by the simulator
                    z[i].append((b.action[k, i] - b.mean[k, i]) / sigma[i])
    for i in range(4):
        assert len(z[i]) > 1000
        assert stats.kstest(z[i], "norm").pvalue > 0.001, f"action dimension {i}"


def test_per_episode_noise_is_one_gaussian_offset_held_over_the_episode(step2_start):
    """D9: the same offset σ·z at every known step of an episode (z from the episode's row 0)."""
    config = config_for(step2_start, noise="per_episode")
    rng = np.random.default_rng(5)
    gusts, explore = rng.standard_normal((EPISODE_STEPS, 6)), rng.standard_normal((6000, 4))
    b = EpisodeBuffers()
    out = learning_episode(step2_start.copy(), config, -1e30, 5, gusts, explore, b)
    known = np.flatnonzero(b.slot[: out.steps] >= 0)
    assert len(known) > 100
    offset = (b.action[known] - b.mean[known])[np.all(np.abs(b.action[known]) < 1, axis=1)]
    np.testing.assert_allclose(
        offset, np.broadcast_to(config.sigma_vector * explore[0], offset.shape), rtol=0, atol=1e-15
    )


def test_without_the_safety_function_the_noisy_case_action_is_executed_everywhere(step2_start):
    """D11, the ablation: the teacher never acts; unknown states still make new cases."""
    config = config_for(step2_start, safety=False, sigma=0.0)
    out, b, _ = fly(step2_start, config, 3)
    assert out.teacher_steps == 0
    for k in range(0, out.steps, 7):
        nearest = step2_start.nearest(b.obs[k])
        np.testing.assert_array_equal(b.mean[k], step2_start.data.actions[nearest.slot])
        assert (b.slot[k] >= 0) == (nearest.distance < THETA)


# ---------------------------------------------------------------------------------------------
# Fig. 6 (c), (d): the update
# ---------------------------------------------------------------------------------------------
def reference_update(cb_before, config, b, steps, total, max_total, episode):
    """Fig. 6 (b) marks, (c) and (d) written out with the Python case-base API (by ids), with
    the readings D31 (no δ mask) and D34 (CACLA's value update)."""
    cb = cb_before.copy()
    for k in range(steps):
        if b.id[k] >= 0:
            cb.mark_used(int(b.id[k]), episode)  # D2
    value = b.value[:steps].copy()
    go = 0.0
    for k in range(steps - 1, -1, -1):  # (c)
        go = b.reward[k] + config.gamma_mc * go
        if b.id[k] < 0:
            assert value[k] == go
    if not total > max_total - config.Theta:
        return cb, False
    rule = management.Management(config.mu, config.phi, config.hard_cap)
    for i in range(steps):  # (d)
        v_next = value[i + 1] if i + 1 < steps else 0.0
        cid = int(b.id[i])
        if cid >= 0 and cid in cb:
            v_u = cb.data.values[cb.slot_of(cid)]
            delta = b.reward[i] + config.gamma * v_next - v_u
            if delta > 0 or not config.delta_mask:
                cb.replace(cid, b.action[i], v_u + config.alpha * delta, episode)
            elif config.value_update == "always":
                cb.data.values[cb.slot_of(cid)] = v_u + config.alpha * delta
        else:
            cb.add(b.state[i], b.action[i], value[i], episode)
            management.manage_case_base(cb, episode, rule)
    return cb, True


@FEWER
@given(
    seed=st.integers(0, 2**32 - 1),
    mu=st.sampled_from([20, 300, 10**6]),
    alpha=st.sampled_from([0.1, 1.0]),
    gamma=st.sampled_from([1.0, 0.9]),
)
def test_the_update_is_fig6_d_case_replaced_only_when_delta_positive(
    step2_start, seed, mu, alpha, gamma
):
    """The kernel's update equals Fig. 6 (d) written out in Python: replacement and value update
    only when δ > 0 (D5), additions with Fig. 4 (D1), deleted cases re-added (D14)."""
    config = config_for(step2_start, mu=mu, alpha=alpha, gamma=gamma, gamma_mc=gamma)
    out, b, after = fly(step2_start, config, seed, max_total=1e30)  # no update: find the return
    out, b, after = fly(step2_start, config, seed, max_total=out.total_reward + 1.0)
    assert out.updated
    want, _ = reference_update(
        step2_start, config, b, out.steps, out.total_reward, out.total_reward + 1.0, 5
    )
    assert after == want
    # every replaced case gained value: V ← V + αδ with δ > 0
    before = dict(zip(step2_start.ids.tolist(), step2_start.values, strict=True))
    for cid, a, v in zip(after.ids.tolist(), after.actions, after.values, strict=True):
        if cid in before and not np.array_equal(
            a, step2_start.data.actions[step2_start.slot_of(cid)]
        ):
            assert v > before[cid]


@FAST
@given(
    seed=st.integers(0, 2**32 - 1),
    Theta=st.sampled_from([0.0, 1.0, 3000.0, 1e6]),
    gap=st.sampled_from([0.0, 1e-6, 10.0, 1e5]),
)
def test_no_update_when_the_return_is_at_or_below_the_best_minus_Theta(
    step2_start, seed, Theta, gap
):
    config = config_for(step2_start, Theta=Theta)
    probe, _, _ = fly(step2_start, config, seed, max_total=1e300)
    best = probe.total_reward + Theta + gap
    assume(probe.total_reward <= best - Theta)
    out, _, after = fly(step2_start, config, seed, max_total=best)
    assert not out.updated and out.max_total_reward == best
    assert out.replaced == out.added == out.deleted == 0
    assert content(after) == content(step2_start)


def test_an_episode_near_the_best_updates_and_raises_the_best(step2_start):
    config = config_for(step2_start, Theta=100.0)
    probe, _, _ = fly(step2_start, config, 9, max_total=1e300)
    out, _, _ = fly(step2_start, config, 9, max_total=probe.total_reward + 50.0)
    assert out.updated and out.max_total_reward == probe.total_reward + 50.0
    out, _, _ = fly(step2_start, config, 9, max_total=probe.total_reward - 50.0)
    assert out.updated and out.max_total_reward == probe.total_reward


@FEWER
@given(
    seed=st.integers(0, 2**32 - 1),
    extra=st.sampled_from([0, 5, 50]),
    phi=st.sampled_from([0, 1, 100]),
)
def test_the_case_base_never_exceeds_mu(step2_start, seed, extra, phi):
    config = config_for(step2_start, mu=len(step2_start) + extra, phi=phi, Theta=1e9)
    cb = step2_start.copy()
    rng = np.random.default_rng(seed)
    for episode in range(5, 9):
        gusts, explore = rng.standard_normal((6000, 6)), rng.standard_normal((6000, 4))
        out = learning_episode(cb, config, 0.0, episode, gusts, explore)
        assert out.updated
        assert len(cb) <= config.mu


# ---------------------------------------------------------------------------------------------
# The learning run
# ---------------------------------------------------------------------------------------------
def result_bytes(folder):
    out = {
        name: (folder / name).read_bytes() for name in ("curve.npz", "case_base.npz", "result.json")
    }
    return out


class Interrupt(Exception):
    pass


def test_same_seed_same_run_byte_for_byte(step2_start, tmp_path):
    config = config_for(step2_start)
    a = step2.run(config, 4, tmp_path / "a", initial_case_base=step2_start)
    b = step2.run(config, 4, tmp_path / "b", initial_case_base=step2_start)
    assert result_bytes(tmp_path / "a") == result_bytes(tmp_path / "b")
    assert a.summary == b.summary and a.case_base == b.case_base
    c = step2.run(config, 5, tmp_path / "c", initial_case_base=step2_start)
    assert not np.array_equal(a.curve["returns"], c.curve["returns"])
    assert a.summary["learning_episodes"] == 6 and len(a.curve["returns"]) == 6


@pytest.mark.parametrize("stop_after", [1, 2, 3, 5])
def test_interrupted_and_resumed_equals_uninterrupted(step2_start, tmp_path, stop_after):
    config = config_for(step2_start)
    step2.run(config, 6, tmp_path / "whole", initial_case_base=step2_start)

    def stop(episode, *_):
        if episode == stop_after:
            raise Interrupt

    with pytest.raises(Interrupt):
        step2.run(config, 6, tmp_path / "cut", initial_case_base=step2_start, progress=stop)
    assert not (tmp_path / "cut" / "result.json").exists()
    seen = []
    step2.run(
        config,
        6,
        tmp_path / "cut",
        initial_case_base=step2_start,
        progress=lambda *a: seen.append(a),
    )
    assert result_bytes(tmp_path / "cut") == result_bytes(tmp_path / "whole")
    first_resumed = 2 * ((stop_after - 1) // 2) + 1  # after the last checkpoint written
    assert seen[0][0] == first_resumed and seen[-1][0] == 6
    assert seen[-1][3] == 6000 * 8 and seen[-1][4] == 6000 * 8  # steps_done, budget


def test_a_finished_run_is_returned_as_saved_and_another_config_is_refused(step2_start, tmp_path):
    config = config_for(step2_start)
    first = step2.run(config, 1, tmp_path, initial_case_base=step2_start)
    again = step2.run(
        config,
        1,
        tmp_path,
        initial_case_base=step2_start,
        progress=lambda *a: pytest.fail("recomputed"),
    )
    assert again.summary == first.summary and again.wall_time_s is not None
    with pytest.raises(ValueError, match="belongs to another run"):
        step2.run(config.replace(alpha=0.5), 1, tmp_path, initial_case_base=step2_start)
    with pytest.raises(ValueError, match="seed differs"):
        step2.run(config, 2, tmp_path, initial_case_base=step2_start)


def test_the_curve_and_summary_hold_the_headline_numbers(step2_start, tmp_path):
    config = config_for(step2_start)
    res = step2.run(config, 2, tmp_path, initial_case_base=step2_start)
    c, s = res.curve, res.summary
    assert set(step2.CURVE_FIELDS) <= set(c)
    assert c["crashed"].dtype == np.bool_ and c["updated"].dtype == np.bool_
    assert np.all(np.diff(c["steps_done"]) == c["steps"][1:])
    assert c["steps_done"][0] == 2 * 6000 + c["steps"][0]  # D12: the MC episodes count
    first = int(step2_start.last_used.max()) + 1  # D12: after step 1 (and the fixture's MC)
    assert np.all(np.diff(c["episode"]) == 1) and c["episode"][0] == first + 2
    assert s["crashes_learning"] == int(c["crashed"].sum())
    assert s["eval"]["episodes"] == 3 and "cb_minus_baseline" in s["eval"]
    assert "wall_time_s" not in s and "code_version" not in s
    assert np.all(np.maximum.accumulate(c["max_total_reward"]) == c["max_total_reward"])


def test_literal_max_reward_start_zero_never_updates(step2_start, tmp_path):
    """D6: with the listing's maxTotalRwEpisode = 0, returns near −8·10⁴ never pass (d)."""
    res = step2.run(
        config_for(step2_start, max_reward_start="zero"), 3, tmp_path, initial_case_base=step2_start
    )
    assert not res.curve["updated"].any() and res.case_base.digest() != ""


def test_crashed_episodes_end_at_the_crash_and_are_counted(step2_start, tmp_path):
    """D7, with the ablation and a large σ so that the helicopter does crash."""
    config = config_for(
        step2_start,
        safety=False,
        sigma=0.3,
        budget_steps=3 * 6000,
        mc_episodes=2,
        checkpoint_every=1000,
    )
    res = step2.run(config, 3, tmp_path, initial_case_base=step2_start)
    c = res.curve
    assert c["crashed"].any()
    assert np.all(c["steps"][c["crashed"]] < EPISODE_STEPS)
    assert np.all(c["returns"][c["crashed"]] < -1e5)  # the crash penalty
    assert res.summary["crashes_learning"] == int(c["crashed"].sum())


def test_compute_unit_reads_the_step1_case_base(step2_start, tmp_path):
    step2_start.save(tmp_path / "step1" / "case_base.npz")
    config = config_for(step2_start)
    step2.compute(config.to_dict(), 4, tmp_path / "u", {"step1/seed-0": tmp_path / "step1"}, None)
    direct = step2.run(
        config,
        4,
        tmp_path / "d",
        initial_case_base=CaseBase.load(tmp_path / "step1" / "case_base.npz"),
    )
    assert result_bytes(tmp_path / "u")["curve.npz"] == result_bytes(tmp_path / "d")["curve.npz"]
    assert direct.summary["learning_episodes"] == 6


_KILLED_RUN = """
import sys
import numpy as np
from pisrl.algorithm.casebase import CaseBase
from pisrl.experiments import step2
cb = CaseBase.load(sys.argv[1])
config = step2.ImprovementConfig.from_dict(__import__("json").loads(sys.argv[2]))
step2.run(config, 8, sys.argv[3], initial_case_base=cb,
                progress=lambda e, *a: print(e, flush=True))
"""


@pytest.mark.slow
def test_a_killed_process_resumes_to_the_same_bytes(step2_start, tmp_path):
    """SIGKILL at an arbitrary moment (mid-episode or mid-write), then resume."""
    step2_start.save(tmp_path / "cb.npz")
    config = config_for(step2_start, budget_steps=6000 * 22, checkpoint_every=3)
    step2.run(config, 8, tmp_path / "whole", initial_case_base=step2_start)
    args = [
        sys.executable,
        "-c",
        _KILLED_RUN,
        str(tmp_path / "cb.npz"),
        json.dumps(config.to_dict()),
        str(tmp_path / "cut"),
    ]
    for delay_episodes in (4, 11):
        with subprocess.Popen(args, stdout=subprocess.PIPE, text=True) as proc:
            for line in proc.stdout:
                if int(line) >= delay_episodes:
                    time.sleep(0.005)
                    os.kill(proc.pid, signal.SIGKILL)
                    break
            proc.wait()
        assert proc.returncode == -signal.SIGKILL
    subprocess.run(args, check=True, capture_output=True)
    assert result_bytes(tmp_path / "cut") == result_bytes(tmp_path / "whole")


# -- a checkpoint is checked before it is resumed ----------------------------------------------
@pytest.fixture(scope="module")
def step2_cut(step2_start, tmp_path_factory):
    """A clean run, and the same run stopped after its checkpoint at learning episode 2."""
    config = config_for(step2_start, budget_steps=6000 * 6, checkpoint_every=2)
    base = tmp_path_factory.mktemp("step2-cut")
    step2.run(config, 3, base / "whole", initial_case_base=step2_start)

    def stop(episode, *_):
        if episode == 3:
            raise Interrupt

    with pytest.raises(Interrupt):
        step2.run(config, 3, base / "cut", initial_case_base=step2_start, progress=stop)
    return config, base


def _resign_counter(path):
    saved = json.loads(path.read_text())
    saved.pop("digest")
    saved["counters"]["crashes"] += 1
    saved["digest"] = storage._canonical_digest(saved)
    path.write_text(json.dumps(saved))


@pytest.mark.parametrize(
    ("damage", "why"),
    [
        (lambda d: (d / "initial_case_base.npz").write_bytes(b"PK\x03"), "initial file"),
        (lambda d: _resign_counter(d / "checkpoint.json"), "counter crashes"),
    ],
    ids=["truncated-initial-case-base", "edited-counter"],
)
def test_an_unsound_checkpoint_is_discarded_before_the_learning_run(
    step2_start, step2_cut, tmp_path, damage, why
):
    config, base = step2_cut
    out = tmp_path / "run"
    shutil.copytree(base / "cut", out)
    damage(out)
    seen = []
    with pytest.warns(storage.CheckpointWarning, match=why):
        step2.run(config, 3, out, initial_case_base=step2_start, progress=lambda *a: seen.append(a))
    assert seen[0][0] == 1  # started over: nothing was learned from the damaged state
    assert result_bytes(out) == result_bytes(base / "whole")
    assert (out / "initial_case_base.npz").read_bytes() == (
        base / "whole" / "initial_case_base.npz"
    ).read_bytes()


# ---------------------------------------------------------------------------------------------
# The readings of the listing the frontier search measured (D31–D34)
# ---------------------------------------------------------------------------------------------
def _known_steps(buffers: EpisodeBuffers, steps: int) -> np.ndarray:
    return np.flatnonzero(buffers.slot[:steps] >= 0)


def test_the_readings_default_to_the_listing_and_leave_its_dict_unchanged():
    config = ImprovementConfig()
    assert (config.delta_mask, config.value_update, config.unvisited_value) == (
        True, "positive", "zero",
    )  # fmt: skip
    assert config.best_decay == 0.0
    assert not {"delta_mask", "value_update", "unvisited_value", "best_decay"} & set(
        config.to_dict()
    )
    for name in ("no_delta_mask", "cacla", "lowest_unvisited", "decaying_best"):
        changed = step2.variant(name).to_dict()
        assert ImprovementConfig.from_dict(changed) == step2.variant(name)


@pytest.mark.parametrize("reading", [{"delta_mask": False}, {"value_update": "always"}])
@pytest.mark.parametrize("seed", [3, 4])
def test_the_readings_of_the_update_are_fig6_d_written_out(step2_start, reading, seed):
    """D31 replaces every known case of an accepted episode; D34 (CACLA) updates every known
    value and replaces an action only when δ > 0 — both equal (d) written out in Python. (The
    values are raised and discounted so that many δ are negative and the readings differ from
    the listing.)"""
    start = step2_start.copy()
    start.data.values[start.slots] += 2e5
    plain = config_for(start, mu=len(start) + 10_000, gamma=0.9)
    config = plain.replace(**reading)
    probe, _, _ = fly(start, config, seed, max_total=1e30)
    best = probe.total_reward + 1.0
    out, b, after = fly(start, config, seed, max_total=best)
    assert out.updated
    want, _ = reference_update(start, config, b, out.steps, out.total_reward, best, 5)
    assert after == want
    listing, _ = reference_update(start, plain, b, out.steps, out.total_reward, best, 5)
    assert not np.array_equal(after.values, listing.values)  # the reading changed the values


def test_a_decaying_best_return_moves_down_towards_an_uncrashed_episode(step2_start):
    beta = 0.25
    config = config_for(step2_start, best_decay=beta, Theta=10.0)
    best = -1.0  # far above any return: the episode is not accepted and does not crash
    out, _, _ = fly(step2_start, config, seed=5, max_total=best)
    assert not out.crashed and not out.updated
    assert out.max_total_reward == best - beta * (best - out.total_reward)
    ratchet, _, _ = fly(step2_start, config.replace(best_decay=0.0), seed=5, max_total=best)
    assert ratchet.max_total_reward == best


def test_lowest_unvisited_gives_never_visited_cases_the_lowest_visited_value(step2_start):
    cb = step2_start.copy()
    mc = montecarlo.monte_carlo_values(
        cb, theta=THETA, episodes=1, rng=np.random.default_rng(6), unvisited="lowest"
    )
    assert (mc.visits == 0).any() and (mc.visits > 0).any()
    np.testing.assert_array_equal(mc.values[mc.visits == 0], mc.values[mc.visits > 0].min())
    with pytest.raises(ValueError, match="unvisited must be one of"):
        montecarlo.monte_carlo_values(
            cb, theta=THETA, episodes=1, rng=np.random.default_rng(6), unvisited="max"
        )
