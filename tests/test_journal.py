"""The journal version's procedures and options: Eq. 5, Eq. 6, D18 use counts, D19 LFU removal,
D20 relative Θ, and the defaults unchanged."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from interrupt import Stop, stop_at

from pisrl.algorithm import fig3_imitation as imitation
from pisrl.algorithm import fig5_montecarlo as montecarlo
from pisrl.algorithm.casebase import CaseBase
from pisrl.algorithm.fig4_management import manage_lfu_case_base
from pisrl.algorithm.fig6_improvement import EpisodeBuffers, learning_episode, theta_threshold
from pisrl.experiments import journal, procedures, step1, step2
from pisrl.experiments.step2 import ImprovementConfig
from pisrl.sim.helicopter import EPISODE_STEPS


# ---------------------------------------------------------------------------------------------
# Eq. 5 and Eq. 6
# ---------------------------------------------------------------------------------------------
def test_eq5_is_the_mean_distance_between_consecutive_states():
    # Steps of length 5 (3-4-5 triangle), 0 and 13 (5-12-13), in 12-D with zeros elsewhere.
    states = np.zeros((4, 12))
    states[1, :2] = (3.0, 4.0)
    states[2, :2] = (3.0, 4.0)
    states[3, :2] = (3.0 + 5.0, 4.0 + 12.0)
    assert procedures.theta_eq5(states) == pytest.approx(18.0 / 3.0)  # over n − 1 = 3 steps
    assert procedures.theta_eq5(states[::-1]) == pytest.approx(6.0)  # direction does not matter


def test_eq5_refuses_a_trajectory_of_fewer_than_two_states():
    with pytest.raises(ValueError, match="n >= 2"):
        procedures.theta_eq5(np.zeros((1, 12)))


def test_eq6_counts_the_reference_and_the_theta_balls_of_the_widest_execution():
    ref = np.zeros((4, 2))
    a = np.zeros((4, 2))
    a[:, 0] = (0.0, 0.35, 0.71, 0.29)  # distances to the reference, step by step
    b = np.zeros((4, 2))
    b[:, 1] = (0.65, 0.1, -0.1, 0.95)  # distances 0.65, 0.1, 0.1, 0.95
    # max_j: 0.65, 0.35, 0.71, 0.95 → ⌊·/0.3⌋ = 2, 1, 2, 3; η = 4 + 8
    assert procedures.eta_eq6(ref, [a, b], 0.3) == 12
    assert procedures.eta_eq6(ref, np.stack([a, b]), 0.3) == 12
    assert procedures.eta_eq6(ref, [a], 0.3) == 4 + 0 + 1 + 2 + 0
    assert procedures.eta_eq6(ref, [ref, ref], 0.3) == 4  # no spread: the reference's n states
    assert procedures.eta_eq6(ref, [a, b], 0.1) == 4 + 6 + 3 + 7 + 9


def test_eq6_a_short_execution_counts_only_where_it_reached():
    ref = np.zeros((5, 1))
    short = np.full((2, 1), 1.0)  # reached steps 1 and 2 only, 1.0 away
    assert procedures.eta_eq6(ref, [short], 0.3) == 5 + 3 + 3


def test_eq6_refuses_bad_arguments_by_name():
    ref = np.zeros((3, 2))
    with pytest.raises(ValueError, match="theta"):
        procedures.eta_eq6(ref, [ref], 0.0)
    with pytest.raises(ValueError, match="theta"):
        procedures.eta_eq6(ref, [ref], math.nan)
    with pytest.raises(ValueError, match="m >= 1"):
        procedures.eta_eq6(ref, [], 0.3)
    with pytest.raises(ValueError, match="others\\[0\\]"):
        procedures.eta_eq6(ref, [np.zeros((3, 3))], 0.3)


def test_the_procedures_on_the_simulator_are_seeded_and_consistent():
    a = procedures.baseline_parameters(3, others=2, steps=300)
    b = procedures.baseline_parameters(3, others=2, steps=300)
    assert a["theta"] == b["theta"] and a["eta"] == b["eta"]
    traj = procedures.baseline_trajectories(3, 3, steps=300)
    assert traj.shape == (3, 300, 12)
    assert a["theta"] == procedures.theta_eq5(traj[0])
    assert a["eta"] == procedures.eta_eq6(traj[0], traj[1:], a["theta"]) >= a["n"] == 300
    assert a["eta_published_theta"] == procedures.eta_eq6(traj[0], traj[1:], 0.3)
    # different gusts give different executions: Eq. 6 counts more than n states
    assert a["eta"] > 300


def test_the_parameters_unit_and_its_verdict_rows(tmp_path):
    from types import SimpleNamespace

    from pisrl.experiments import replicate, report

    config = {"mdp": "2009-1", "executions": 4, "steps": 300, "ms": [1, 2, 50]}
    replicate.compute_jair_parameters(config, 3, tmp_path, {}, None)
    res = json.loads((tmp_path / "result.json").read_text())
    traj = procedures.baseline_trajectories(3, 4, steps=300)
    assert res["theta_eq5_executions"] == [procedures.theta_eq5(t) for t in traj]
    assert res["theta_eq5"] == res["theta_eq5_executions"][0]
    # the m beyond the executions is dropped, the largest m (3) always kept
    assert sorted(res["eta_eq6"], key=int) == ["1", "2", "3"]
    assert res["eta_eq6"]["3"] == procedures.eta_eq6(traj[0], traj[1:], res["theta_eq5"])
    assert res["eta_eq6_published_theta"]["1"] == procedures.eta_eq6(traj[0], traj[1:2], 0.3)

    def rows(eta_ours, eta_pub):
        res.update(eta_eq6=eta_ours, eta_eq6_published_theta=eta_pub)
        (tmp_path / "result.json").write_text(json.dumps(res))
        unit = SimpleNamespace(kind="jair_parameters", complete=True, dir=tmp_path)
        ctx = SimpleNamespace(of_kind=lambda k: [unit] if k == "jair_parameters" else [])
        return {r.id: r for r in report.rows_jair_parameters(ctx)}

    r = rows({"1": 40_000, "5": 49_000}, {"1": 14_000, "5": 18_000})
    assert r["jair.theta_eq5"].verdict == "not"  # about 0.1 against 0.3
    assert r["jair.eta_eq6"].verdict == "partly" and "m = 5" in r["jair.eta_eq6"].reason
    assert r["jair.eta_eq6"].summary.mean == 18_000  # at θ = 0.3, the largest m
    assert rows({"1": 40_000}, {"1": 50_000})["jair.eta_eq6"].verdict == "reproduced"
    assert rows({"1": 40_000}, {"1": 14_000})["jair.eta_eq6"].verdict == "not"
    empty = SimpleNamespace(of_kind=lambda k: [])
    assert {r.verdict for r in report.rows_jair_parameters(empty)} == {"no results"}


# ---------------------------------------------------------------------------------------------
# D18: the use counter
# ---------------------------------------------------------------------------------------------
def test_uses_count_distinct_episodes_of_use_creation_first():
    cb = CaseBase(2, 1, track_uses=True)
    cid = cb.add([0.0, 0.0], [0.0], episode=3)
    assert cb.uses.tolist() == [1]
    cb.mark_used(cid, 3)  # the same episode again: no new use
    assert cb.uses.tolist() == [1]
    cb.mark_used(cid, 4)
    cb.replace(cid, [0.5], 1.0, 4)
    assert cb.uses.tolist() == [2]
    cb.replace(cid, [0.5], 1.0, 6)
    assert cb.uses.tolist() == [3]


def test_the_counter_is_off_by_default_and_then_not_saved(tmp_path):
    plain = CaseBase(2, 1)
    plain.add([1.0, 2.0], [0.1], episode=0)
    assert not plain.track_uses and "uses" not in plain.arrays()
    with pytest.raises(ValueError, match="track_uses"):
        _ = plain.uses
    counted = plain.copy()
    counted.track_uses = True  # present cases start at 0 uses
    assert counted.uses.tolist() == [0] and counted != plain
    counted.mark_used(0, 1)
    counted.reserve(5000)  # growing keeps the counts
    assert counted.uses.tolist() == [1]
    counted.save(tmp_path / "c.npz")
    back = CaseBase.load(tmp_path / "c.npz", n_state=None, n_action=None)
    assert back.track_uses and back == counted and back.uses.tolist() == [1]
    plain.save(tmp_path / "p.npz")
    loaded = CaseBase.load(tmp_path / "p.npz", n_state=None, n_action=None)
    assert not loaded.track_uses and loaded == plain
    counted.track_uses = False  # the same file as a case base that never counted
    plain.mark_used(0, 1)
    assert counted.to_npz_bytes() == plain.to_npz_bytes()


def test_a_damaged_use_counter_is_refused(tmp_path):
    cb = CaseBase.from_arrays(np.zeros((2, 2)), np.zeros((2, 1)), uses=[1, 2])
    arrays = dict(np.load(_save(cb, tmp_path)))
    arrays["uses"] = np.array([1, -1])
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(ValueError, match="uses"):
        CaseBase.load(tmp_path / "bad.npz", n_state=None, n_action=None)


def _save(cb, tmp_path):
    return cb.save(tmp_path / "cb.npz")


# ---------------------------------------------------------------------------------------------
# D19: least-frequently-used removal down to η
# ---------------------------------------------------------------------------------------------
@settings(max_examples=max(200, settings.default.max_examples), deadline=None)
@given(
    first=st.lists(st.integers(0, 4), max_size=30),
    dropped=st.sets(st.integers(0, 29)),
    later=st.lists(st.integers(0, 4), max_size=20),
    eta=st.integers(1, 55),
)
def test_lfu_bounds_the_size_and_removes_the_least_used_then_oldest(first, dropped, later, eta):
    cb = CaseBase(2, 1, capacity=4, track_uses=True)
    counts = {}
    for group in (first, later):  # deletions in between: ids with gaps, reused slots
        for k, uses in enumerate(group):
            cid = cb.add([float(len(counts)), float(k)], [0.0], episode=0)
            cb.data.uses[cb.slot_of(cid)] = uses
            counts[cid] = uses
        for cid in sorted(dropped & set(counts)):
            if group is first:
                cb.delete(cid)
                del counts[cid]
    before = set(counts)
    deleted = manage_lfu_case_base(cb, eta)
    survivors = set(cb.ids.tolist())
    assert len(cb) == min(len(before), eta) and deleted == len(before) - len(cb)
    order = sorted(before, key=lambda cid: (counts[cid], cid))  # least used, then oldest, first
    assert survivors == set(order[len(before) - len(cb) :])
    gone = before - survivors
    if gone and survivors:
        assert max((counts[c], c) for c in gone) < min((counts[c], c) for c in survivors)
    assert cb.uses.tolist() == [counts[c] for c in sorted(survivors)]
    for c in survivors:  # the index still finds every survivor
        assert cb.nearest(cb.states[cb.ids.tolist().index(c)]).id == c


def test_lfu_needs_the_counter_and_a_positive_eta():
    cb = CaseBase(2, 1)
    cb.add([0.0, 0.0], [0.0])
    with pytest.raises(ValueError, match="track_uses"):
        manage_lfu_case_base(cb, 1)
    cb.track_uses = True
    with pytest.raises(ValueError, match="eta"):
        manage_lfu_case_base(cb, 0)


def test_step1_with_lfu_is_bounded_by_eta_after_every_episode():
    eta = 120
    config = imitation.ImitationConfig(
        theta=0.05, max_episodes=4, steps=400, management="lfu", eta=eta
    )
    res = imitation.imitate(config, np.random.default_rng(5))
    assert res.case_base.track_uses
    assert np.all(res.history.size <= eta) and res.history.added.sum() > eta  # it did remove
    # Before the bound bites, the LFU run is the Fig. 4 run (μ never reached): same case base.
    fig4 = imitation.imitate(
        imitation.ImitationConfig(theta=0.05, max_episodes=1, steps=400, mu=10**6),
        np.random.default_rng(5),
    ).case_base
    lfu1 = imitation.imitate(
        imitation.ImitationConfig(
            theta=0.05, max_episodes=1, steps=400, management="lfu", eta=10**6
        ),
        np.random.default_rng(5),
    ).case_base
    lfu1.track_uses = False
    assert lfu1 == fig4


@pytest.fixture(scope="module")
def start() -> CaseBase:
    config = imitation.ImitationConfig(theta=0.5, mu=10**6, phi=10**6, max_episodes=3)
    cb = imitation.imitate(config, np.random.default_rng(11)).case_base
    montecarlo.monte_carlo_values(
        cb, theta=0.5, episodes=2, rng=np.random.default_rng(12), first_episode=3
    )
    return cb


def small_config(cb: CaseBase, **changes) -> ImprovementConfig:
    fields = {
        "theta": 0.5,
        "sigma": tuple(0.5 * cb.actions.std(axis=0)),
        "Theta": 3000.0,
        "mc_episodes": 2,
        "budget_steps": 6000 * 6,
        "checkpoint_every": 2,
        "eval_episodes": 2,
    }
    return ImprovementConfig(**{**fields, **changes})


def fly(cb, config, seed, max_total, episode=5):
    rng = np.random.default_rng(seed)
    gusts = rng.standard_normal((EPISODE_STEPS, 6))
    explore = rng.standard_normal((EPISODE_STEPS, 4))
    after = cb.copy()
    out = learning_episode(after, config, max_total, episode, gusts, explore, EpisodeBuffers())
    return out, after


@settings(
    max_examples=5, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(seed=st.integers(0, 2**32 - 1), room=st.sampled_from([0, 3, 40]))
def test_step2_with_lfu_never_exceeds_eta(start, seed, room):
    cb = start.copy()
    cb.track_uses = True
    eta = len(cb) + room
    config = small_config(cb, management="lfu", eta=eta, Theta=1e9)
    rng = np.random.default_rng(seed)
    for episode in range(5, 8):
        gusts, explore = rng.standard_normal((6000, 6)), rng.standard_normal((6000, 4))
        out = learning_episode(cb, config, 0.0, episode, gusts, explore)
        assert out.updated and len(cb) <= eta
        assert out.deleted == max(0, len(cb) + out.deleted - eta)


def test_step2_with_lfu_refuses_a_case_base_without_counts(start):
    with pytest.raises(ValueError, match="track_uses"):
        fly(start, small_config(start, management="lfu", eta=10), 1, 0.0)


def test_step2_run_with_lfu_saves_the_counts_and_resumes_to_the_same_bytes(start, tmp_path):
    config = small_config(start, management="lfu", eta=len(start) + 20, Theta=1e9)
    whole = step2.run(config, 3, tmp_path / "whole", initial_case_base=start)
    assert whole.case_base.track_uses and len(whole.case_base) <= config.eta
    assert whole.summary["deleted"] > 0

    with pytest.raises(Stop):
        step2.run(config, 3, tmp_path / "cut", initial_case_base=start, progress=stop_at(3))
    step2.run(config, 3, tmp_path / "cut", initial_case_base=start)
    for name in ("curve.npz", "case_base.npz", "result.json"):
        assert (tmp_path / "cut" / name).read_bytes() == (tmp_path / "whole" / name).read_bytes()


# ---------------------------------------------------------------------------------------------
# D20: Θ relative to the best episode
# ---------------------------------------------------------------------------------------------
def test_relative_Theta_is_five_percent_of_the_best_and_moves_with_it():
    config = ImprovementConfig(Theta_relative=0.05)
    assert theta_threshold(config, -13_940.1) == pytest.approx(697.005)  # the journal's example
    assert theta_threshold(config, -20_000.0) == pytest.approx(1000.0)
    assert theta_threshold(ImprovementConfig(), -13_940.1) == 1825.0  # absolute Θ by default


@pytest.mark.parametrize("inside", [True, False])
def test_relative_Theta_decides_test_d(start, inside):
    config = small_config(start, Theta_relative=0.05, Theta=0.0)
    probe, _ = fly(start, config, 9, max_total=1e300)
    total = probe.total_reward  # < 0; the episode updates iff total > 1.05·best (best < 0)
    best = total / 1.05 * (1.0 + 1e-6 if inside else 1.0 - 1e-6)
    out, _ = fly(start, config, 9, max_total=best)
    assert out.total_reward == total and out.updated == inside
    # the absolute Θ = 0 of the same config would never let this episode (below the best) update
    out, _ = fly(start, config.replace(Theta_relative=None), 9, max_total=best)
    assert not out.updated


# ---------------------------------------------------------------------------------------------
# Configurations: validation, round trip, the defaults unchanged
# ---------------------------------------------------------------------------------------------
OLD_STEP2_FIELDS = {
    "theta", "sigma", "Theta", "gamma", "alpha", "mu", "phi", "hard_cap", "mc_episodes",
    "gamma_mc", "budget_steps", "noise", "safety", "max_reward_start", "mdp", "full_altitude",
    "checkpoint_every", "eval_episodes",
}  # fmt: skip


def test_default_dictionaries_are_what_they_were():
    assert set(ImprovementConfig().to_dict()) == OLD_STEP2_FIELDS
    assert "management" not in step1.Step1Config().to_dict()
    assert "eta" not in step1.Step1Config().to_dict()


@pytest.mark.parametrize(
    "changes",
    [
        {"management": "lfu", "eta": 49_735},
        {"Theta_relative": 0.05},
        {"management": "lfu", "eta": 7, "Theta_relative": 0.0},
    ],
)
def test_journal_options_round_trip_through_json(changes):
    config = ImprovementConfig(**changes)
    back = ImprovementConfig.from_dict(json.loads(json.dumps(config.to_dict())))
    assert back == config and back.to_dict() == config.to_dict()
    for k, v in changes.items():
        assert config.to_dict()[k] == v
    if "eta" in changes:
        s1 = step1.Step1Config(management="lfu", eta=changes["eta"])
        assert step1.Step1Config.from_dict(json.loads(json.dumps(s1.to_dict()))) == s1
        assert s1.imitation().management == "lfu" and s1.imitation().eta == changes["eta"]


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"management": "lru"}, "management"),
        ({"management": "lfu"}, "eta"),
        ({"management": "lfu", "eta": 0}, "eta"),
        ({"management": "lfu", "eta": 2.5}, "eta"),
        ({"eta": 100}, "eta"),
        ({"Theta_relative": -0.01}, "Theta_relative"),
        ({"Theta_relative": 1.5}, "Theta_relative"),
        ({"Theta_relative": math.nan}, "Theta_relative"),
        ({"Theta_relative": "5%"}, "Theta_relative"),
    ],
)
def test_bad_journal_options_are_refused_by_name(changes, field):
    with pytest.raises(ValueError, match=f"ImprovementConfig.{field}"):
        ImprovementConfig(**changes)
    if field != "Theta_relative":
        with pytest.raises(ValueError, match=f"Step1Config.{field}"):
            step1.Step1Config(**changes)
        with pytest.raises(ValueError, match=f"ImitationConfig.{field}"):
            imitation.ImitationConfig(**changes)


def test_a_numpy_eta_becomes_a_json_integer():
    for config in (
        ImprovementConfig(management="lfu", eta=np.int64(9)),
        step1.Step1Config(management="lfu", eta=np.int64(9)),
    ):
        assert json.loads(json.dumps(config.to_dict()))["eta"] == 9


def test_the_journal_configurations_hold_the_published_values():
    s1 = procedures.journal_step1()
    assert (s1.theta, s1.management, s1.eta) == (0.3, "lfu", 49_735)
    c = procedures.journal_step2(9e-3)
    assert (c.theta, c.sigma, c.eta, c.Theta_relative) == (0.3, 9e-3, 49_735, 0.05)
    assert c.management == "lfu" and c.noise == "per_step"
    assert c.budget_episodes == 5000 and c.max_steps == (5000 + c.mc_episodes) * EPISODE_STEPS
    assert "budget_episodes" not in ImprovementConfig().to_dict()
    assert c.to_dict()["budget_episodes"] == 5000


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"budget_episodes": 0}, "budget_episodes"),
        ({"budget_episodes": 2.5}, "budget_episodes"),
        ({"budget_episodes": True}, "budget_episodes"),
        ({"budget_episodes": 10, "budget_steps": 120_000}, "budget_steps"),
    ],
)
def test_a_bad_episode_budget_is_refused_by_name(changes, field):
    with pytest.raises(ValueError, match=f"ImprovementConfig.{field}"):
        ImprovementConfig(**changes)


def test_an_episode_budget_flies_that_many_learning_episodes_whatever_their_length(start, tmp_path):
    # σ = 0.3 on every action crashes learning episodes early: the count holds all the same.
    config = small_config(start, budget_steps=6_000_000, budget_episodes=3, sigma=0.3)
    res = step2.run(config, 5, tmp_path / "run", initial_case_base=start)
    assert res.summary["learning_episodes"] == len(res.curve["returns"]) == 3
    assert res.summary["crashes_learning"] > 0
    assert res.summary["steps_done"] < config.max_steps == 5 * EPISODE_STEPS
    assert res.summary["identity"]["config"]["budget_episodes"] == 3


def test_the_pareto_front_keeps_exactly_the_undominated_points():
    from pisrl.experiments import journal

    points = {"a": (0.0, -10.0), "b": (3.0, -5.0), "c": (3.0, -7.0), "d": (5.0, -5.0)}
    assert journal.pareto_front(points) == ["a", "b"]  # c: b is as safe and better; d: b too


def test_the_crashes_a_published_total_can_hold():
    from pisrl.experiments import journal

    # 100 episodes of −1 000 uncrashed; a crash costs −1e6: −1.1e6 holds one crash (rounded)
    k = journal.implied_crashes(-1.1e6, 100, -1_000.0, -1e6)
    assert k == pytest.approx(1.0e6 / 999_000)
    assert journal.implied_crashes(-5e4, 100, -1_000.0, -1e6) == 0.0  # better than uncrashed
    assert journal.implied_crashes(-5e4, 100, -1_000.0, -500.0) is None


def test_the_risk_table_gives_the_risk_sensitive_learner_its_own_rows():
    """Fig. 22's table: a risk-sensitive row names its ξ (not a σ), has no published total and no
    greedy evaluation; PI-SRL's rows keep their σ."""

    def run(crashes, total):
        return {
            "crashes": crashes, "cumulative": total, "cumulative_uncrashed": total / 2,
            "greedy_over_teacher": math.nan, "episodes": 5, "mc_crashes": 0,
            "run_episodes": 5, "run_cumulative": total,
        }  # fmt: skip

    runs = {
        ("pisrl", 9e-3): [dict(run(k, -10.0 - k), greedy_over_teacher=0.9) for k in (1, 2)],
        ("risk_sensitive", 0.4): [run(5, -50.0), run(4, -40.0)],
    }
    rows = {r["method"]: r for r in journal.risk_table(runs)}
    risk, pisrl = rows["risk_sensitive"], rows["pisrl"]
    assert (risk["xi"], risk["sigma"], risk["published_cumulative_reward"]) == ("0.4", "", "")
    assert math.isnan(risk["final_greedy_over_teacher_mean"])
    assert risk["crashes_mean"] == 4.5 and risk["cumulative_reward_mean"] == -45.0
    assert (pisrl["sigma"], pisrl["xi"]) == ("0.009", "")
    assert pisrl["published_cumulative_reward"] == journal.PUBLISHED_TOTAL[9e-3]
    assert journal.method_label("risk_sensitive", 0.4) == "risk-sensitive ξ = 0.4"
