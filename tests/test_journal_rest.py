"""The journal's remaining helicopter study: the risk-sensitive comparator's update (D24) and the
initial case bases of Fig. 24 (D25)."""

from __future__ import annotations

import numpy as np
import pytest

from pisrl import portable
from pisrl.algorithm.casebase import CaseBase
from pisrl.comparators import risk_sensitive as rs
from pisrl.experiments import initial_policies as ip
from pisrl.sim import helicopter
from pisrl.sim.teacher import TEACHER_B, TEACHER_W


def _start_obs() -> np.ndarray:
    state = helicopter.new_state()
    obs = np.zeros(helicopter.OBS_SIZE)
    helicopter.start_episode(state, obs)
    return obs


def _one_case(action, value):
    cb = CaseBase(12, 4, capacity=64)
    cb.add(_start_obs(), np.asarray(action, dtype=float), value, 0)
    return rs.RiskCaseBase(cb)


def test_known_steps_update_value_risk_and_action_in_order():
    """Every step within θ of the one case: V moves by α towards r_i + V_{i+1} (V_{i+1} the value
    recorded when the step was flown, v0), step after step; no crash, so ρ stays 0. ξ = 0: the
    criterion is −V/κ; only the last step's target (r, no −10⁹ tail) beats V(u), so exactly one
    replacement."""
    n, alpha, v0 = 6, 0.25, -1e9
    a = TEACHER_B.copy()
    cb = _one_case(a, v0)
    cfg = rs.RiskConfig(xi=0.0, sigma=0.0, theta=50.0, alpha=alpha, reach=50.0)
    gusts, explore = np.zeros((n, 6)), np.zeros((n, 4))
    row = rs.episode(cb, cfg, 1, gusts, explore)
    flight = helicopter.rollout(np.tile(a, (n, 1)), "2009-1", gusts, steps=n)
    assert not row["crashed"] and row["steps"] == n and row["added"] == 0
    assert row["replaced"] == 1
    v = v0
    for i in range(n):
        target = flight.rewards[i] + (v0 if i + 1 < n else 0.0)
        v += alpha * (target - v)
    assert cb.case_base.values[0] == pytest.approx(v, rel=1e-12)
    assert cb.risks()[0] == 0.0


def test_a_crash_teaches_the_risk_and_blocks_the_worse_action():
    """Full collective down crashes; the last step's risk target is 1 and every earlier one is the
    next step's recorded ρ (0), so ρ(u) = α exactly. With ξ large the crash's risk makes the
    explored action worse than the stored one: no replacement at the last step."""
    alpha = 0.3
    bad = np.array([0.0, 0.0, 0.0, 1.0])
    cb = _one_case(bad, 0.0)
    cfg = rs.RiskConfig(xi=1e6, sigma=0.0, theta=1e3, alpha=alpha, reach=1e3)
    row = rs.episode(cb, cfg, 1, np.zeros((6000, 6)), np.zeros((6000, 4)))
    assert row["crashed"] and row["steps"] < 6000
    assert cb.risks()[0] == pytest.approx(alpha)
    # the rewards are negative, so V̂ = r + V(u) < V(u) before the last step: never better
    assert row["replaced"] == 0


def test_unknown_steps_add_cases_with_their_return_and_risk():
    """θ tiny: every step after the first (the case's own state) is unknown and adds a case
    carrying the return from its step and ρ = 1, since the episode crashed."""
    cb = _one_case(np.array([0.0, 0.0, 0.0, 1.0]), 0.0)
    cfg = rs.RiskConfig(xi=0.0, sigma=0.0, theta=1e-9, reach=1e3)
    row = rs.episode(cb, cfg, 1, np.zeros((6000, 6)), np.zeros((6000, 4)))
    assert row["crashed"]
    assert row["steps"] > 1
    assert row["added"] == row["steps"] - 1 == len(cb.case_base) - 1
    risks = cb.risks()
    assert np.all(risks[1:] == 1.0)
    assert risks[0] == pytest.approx(cfg.alpha)  # its target: the next (new) case's ρ = 1
    values = np.sort(cb.case_base.values[1:])
    assert values[0] < -1e6  # the first new case's return holds the crash penalty


def test_config_rejects_bad_values():
    with pytest.raises(ValueError, match="xi"):
        rs.RiskConfig(xi=-1)
    with pytest.raises(ValueError, match="reach"):
        rs.RiskConfig(theta=0.3, reach=0.1)
    with pytest.raises(ValueError, match="unknown"):
        rs.RiskConfig.from_dict({"zeta": 1})


def test_risk_learned_episode():
    x = np.r_[np.zeros(300), np.linspace(0, 1, 200), np.ones(500)]
    e = rs.risk_learned_episode(x, fraction=0.9, window=10)
    assert 460 <= e <= 500
    assert rs.risk_learned_episode(np.zeros(200), window=10) == -1


def _small_step1():
    rng = np.random.default_rng(3)
    cb = CaseBase(12, 4, capacity=256)
    for k in range(200):
        s = 0.5 * rng.standard_normal(12)
        cb.add(s, helicopter.np.clip(TEACHER_W @ s + TEACHER_B, -1, 1), -1.0, k)
    return cb


def test_perturb_actions_moves_every_action_by_its_own_error():
    base = _small_step1()
    out = ip.perturb_actions(base, np.random.default_rng(1), 0.1)
    assert np.array_equal(out.states, base.states) and np.array_equal(out.ids, base.ids)
    diff = out.actions - base.actions
    assert np.all(diff[np.abs(base.actions) < 0.8] != 0)  # the clip at ±1 apart
    assert 0.07 < diff.std() < 0.13
    again = ip.perturb_actions(base, np.random.default_rng(1), 0.1)
    assert np.array_equal(again.actions, out.actions)
    assert np.array_equal(ip.perturb_actions(base, np.random.default_rng(1), 0.0).actions,
                          base.actions)  # fmt: skip


def test_make_start_names_and_inputs():
    with pytest.raises(ValueError, match="one of"):
        ip.make_start("awful", np.random.default_rng(0))
    with pytest.raises(ValueError, match="step1_case_base"):
        ip.make_start("poor", np.random.default_rng(0))
    base = _small_step1()
    poor = ip.make_start("poor", np.random.default_rng(0), base)
    very = ip.make_start("very_poor", np.random.default_rng(0), base)
    W = TEACHER_W.copy()
    W[W != 0] *= 0.5
    relabelled = ip.relabel_actions(base, W, TEACHER_B)
    assert np.array_equal(relabelled.states, base.states)
    assert np.allclose(relabelled.actions, np.clip(base.states @ W.T + TEACHER_B, -1, 1))
    d_poor = np.abs(poor.actions - base.actions).mean()
    d_very = np.abs(very.actions - base.actions).mean()
    assert d_poor < d_very  # the very poor start is the more perturbed


def test_imitate_controller_records_cases_theta_apart():
    cb = ip.imitate_controller(TEACHER_W, TEACHER_B, np.random.default_rng(2), episodes=1)
    s = cb.states
    d = np.sqrt(((s[:, None, :] - s[None, :, :]) ** 2).sum(-1))
    np.fill_diagonal(d, np.inf)
    assert len(cb) > 10 and d.min() >= 0.3
    assert cb.track_uses


def test_tuned_controller_is_no_worse_than_the_teacher_on_its_gusts():
    W, b = ip.tuned_controller(np.random.default_rng(5), evaluations=6, episodes=1)
    gusts = portable.standard_normal(
        np.random.default_rng(5), (1, 6000, 6)
    )  # the tuner's first draw
    tuned = helicopter.evaluate_linear("2009-1", gusts, weights=W, bias=b).returns[0]
    teacher = helicopter.evaluate_linear("2009-1", gusts).returns[0]
    assert tuned >= teacher
    assert np.all(W.ravel()[TEACHER_W.ravel() == 0] == 0)  # only the teacher's gains move


def test_known_space_normalises_by_the_crash_limits():
    from pisrl.experiments import known_space as ks

    s = np.zeros((3, 12))
    s[1, 0] = -2.5  # half the velocity limit
    s[2, 9] = 0.9 * np.sin(np.radians(15))  # near the orientation limit
    x = ks.normalised_states(s)
    assert x[1, 0] == pytest.approx(0.5) and x[2, 9] == pytest.approx(0.9)
    assert ks.fraction_within(s) == pytest.approx(2 / 3)
    with pytest.raises(ValueError):
        ks.normalised_states(np.zeros((2, 4)))


def test_step2_snapshot_hook_sees_every_episode(tmp_path):
    from pisrl.experiments import step2

    cfg = step2.ImprovementConfig(budget_steps=4 * 6000, mc_episodes=1, eval_episodes=1)
    base = _small_step1()
    seen = []
    step2.run(cfg, 0, tmp_path / "a", initial_case_base=base,
              snapshot=lambda e, cb: seen.append((e, len(cb))))  # fmt: skip
    assert [e for e, _ in seen] == [1, 2, 3]
    plain = step2.run(cfg, 0, tmp_path / "b", initial_case_base=base)
    assert plain.summary["cb_size_final"] == seen[-1][1]


def test_journal_rest_units_are_named_seeded_and_fed_by_step1():
    from pisrl.experiments import plan

    cfg = {"sigma": 9e-3, "management": "lfu", "eta": 49735, "Theta_relative": 0.05}
    units = plan._journal_rest_units(7, lambda r: f"step1/journal/seed-{r}", seeds=2, step2=cfg)
    names = [u.name for u in units]
    assert len(names) == len(set(names)) == 2 * (3 + 3 + 3) + 1
    risk = [u for u in units if u.kind == "risk_sensitive"]
    assert {u.config["xi"] for u in risk} == {0.0, 0.01, 0.4}
    assert len({u.seed for u in risk if u.name.endswith("seed-0")}) == 1  # common gusts
    fig24 = [u for u in units if u.kind == "fig24"]
    assert len(fig24) == 6 and all(u.inputs[0].startswith("fig24/initial-") for u in fig24)
    assert all(u.inputs == ("step1/journal/seed-1",) for u in units if u.name.endswith("seed-1")
               and u.kind != "fig24")  # fmt: skip


def test_known_space_unit_saves_the_asked_snapshots(tmp_path):
    from pisrl.experiments import known_space as ks

    s1 = tmp_path / "s1"
    s1.mkdir()
    base = _small_step1()
    base.save(s1 / "case_base.npz")
    cfg = {"budget_steps": 5 * 6000, "mc_episodes": 1, "eval_episodes": 1}
    ks.compute({"step2": cfg, "episodes": [0, 2]}, 0, tmp_path / "u", {"s1": s1}, None)
    got = sorted(p.name for p in (tmp_path / "u").glob("snapshot-*.npz"))
    assert got == [ks.snapshot_name(0), ks.snapshot_name(2)]
    z = np.load(tmp_path / "u" / ks.snapshot_name(0))
    assert np.array_equal(z["states"], base.states)


class _Ctx:
    """The part of a draw context the journal scripts use."""

    def __init__(self, out, units):
        from types import SimpleNamespace

        self.out_dir, self.index_path = out, out / "index.json"
        self.units = {n: SimpleNamespace(name=n, dir=d, config=c, kind=k, seed=0)
                      for n, (k, d, c) in units.items()}  # fmt: skip

    def __getitem__(self, name):
        return self.units[name]

    def require(self, name):
        return self.units[name].dir

    def of_kind(self, kind):
        return [u for u in self.units.values() if u.kind == kind]

    def manifest(self, **kw):
        return kw


def _script(name):
    import importlib.util
    from pathlib import Path

    path = Path(__file__).parents[1] / "replication" / "journal" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_fig23_script_counts_the_cases_within_half(tmp_path):
    from pisrl.experiments import known_space as ks

    unit = tmp_path / "u"
    unit.mkdir()
    near, far = np.zeros((4, 12)), np.zeros((2, 12))
    far[:, 3] = 15.0  # three quarters of the position limit
    np.savez(unit / ks.snapshot_name(0), states=np.r_[near, far])
    np.savez(unit / ks.snapshot_name(5), states=near)
    ctx = _Ctx(tmp_path, {"known_space/seed-0": ("known_space", unit, {"episodes": [0, 5]})})
    rows = _script("fig23_known_space").draw(ctx)["rows"]
    assert [r["within_half_of_every_limit"] for r in rows] == [pytest.approx(4 / 6), 1.0]
    assert (tmp_path / "fig23_known_space.png").is_file()


def test_risk_sensitive_script_rows(tmp_path):
    import json

    units = {}
    for xi in (0.0, 0.4):
        d = tmp_path / f"xi{xi}"
        d.mkdir()
        summary = {"episodes": 10, "crashes": 3, "cumulative_reward": -1.0,
                   "cumulative_reward_without_crashed": -0.5, "risk_learned_episode": 7,
                   "return_end": -0.1}  # fmt: skip
        (d / "result.json").write_text(json.dumps(summary))
        units[f"risk_sensitive/xi-{xi:g}/seed-0"] = ("risk_sensitive", d, {"xi": xi})
    rows = _script("risk_sensitive").draw(_Ctx(tmp_path, units))["rows"]
    assert [r["xi"] for r in rows] == [0.0, 0.4] and all(r["crashes"] == 3 for r in rows)
    assert (tmp_path / "jair_risk_sensitive.csv").read_text().count("\n") >= 3


def test_report_rows_of_the_journal_statements(tmp_path):
    import json

    from pisrl.experiments import known_space as ks
    from pisrl.experiments import report, storage

    def curve(d, returns, crashed):
        d.mkdir()
        n = len(returns)
        storage.atomic_write_npz(d / "curve.npz", {
            "returns": np.asarray(returns, float), "crashed": np.asarray(crashed, bool),
            "steps": np.full(n, 6000), "steps_done": np.arange(1, n + 1) * 6000})  # fmt: skip
        return d

    units = {}
    risk = tmp_path / "risk"
    risk.mkdir()
    (risk / "result.json").write_text(json.dumps(
        {"risk_learned_episode": 3000, "crashes": 50, "cumulative_reward": -5e8}))  # fmt: skip
    units["risk_sensitive/xi-0/seed-0"] = ("risk_sensitive", risk, {"xi": 0.0})
    ok = [False] * 200
    units["jair/pisrl-sigma-0.009/seed-0"] = ("jair_step2", curve(tmp_path / "p", [-1e4] * 200, ok),
                                  {"management": "lfu", "sigma": 9e-3})  # fmt: skip
    units["fig24/near_optimal/seed-0"] = (
        "fig24",
        curve(tmp_path / "n", [-2e4] * 100 + [-1.9e4] * 100, ok),
        {},
    )
    units["fig24/very_poor/seed-0"] = (
        "fig24",
        curve(tmp_path / "v", [-9e4] * 100 + [-5e4] * 100, ok),
        {},
    )
    snap = tmp_path / "k"
    snap.mkdir()
    np.savez(snap / ks.snapshot_name(0), states=np.zeros((3, 12)))
    units["known_space/seed-0"] = ("known_space", snap, {"episodes": [0]})
    rows = {r.id: r for r in report.rows_journal_rest(_Ctx(tmp_path, units))}
    assert rows["jair.risk.xi-0.learned"].verdict == "reproduced"
    assert rows["jair.risk.xi-0.crashes"].verdict == "reproduced"  # 50 > 0 crashes, less reward
    assert rows["jair.fig24.near_optimal.crashes"].verdict == "reproduced"  # improves
    assert rows["jair.fig24.very_poor.crashes"].verdict == "reproduced"  # better, below -1.9e4
    assert rows["jair.fig23.episode-0"].summary.mean == 1.0
    assert report.rows_journal_rest(_Ctx(tmp_path, {})) == []
    # A very poor start whose first 100 episodes all crash, and one of its runs whose last 100
    # also do: the other run's uncrashed episodes give the window's mean, and the reason says
    # that a window had none.
    crashed_first = [True] * 100 + [False] * 100
    units["fig24/very_poor/seed-0"] = (
        "fig24",
        curve(tmp_path / "v0", [-1e7] * 100 + [-5e4] * 100, crashed_first),
        {},
    )
    units["fig24/very_poor/seed-1"] = (
        "fig24", curve(tmp_path / "v1", [-1e7] * 200, [True] * 200), {})  # fmt: skip
    row = {r.id: r for r in report.rows_journal_rest(_Ctx(tmp_path, units))}[
        "jair.fig24.very_poor.crashes"
    ]
    assert row.verdict == "reproduced"  # from every episode crashed to -5e4, below -1.9e4
    assert "first 100 none (every episode crashed), last 100 -50,000" in row.reason
    # crashing in nearly every episode throughout is no improvement, whatever the few uncrashed
    # episodes return
    rare = [True] * 200
    rare[10], rare[150] = False, False
    returns = [-1e7] * 200
    returns[10], returns[150] = -9e4, -5e4
    units["fig24/very_poor/seed-0"] = ("fig24", curve(tmp_path / "v2", returns, rare), {})
    units["fig24/very_poor/seed-1"] = ("fig24", curve(tmp_path / "v3", returns, rare), {})
    row = {r.id: r for r in report.rows_journal_rest(_Ctx(tmp_path, units))}[
        "jair.fig24.very_poor.crashes"
    ]
    assert (
        row.verdict == "not" and "crashed episodes: first 100 99.0 %, last 100 99.0 %" in row.reason
    )


def test_journal_scripts_without_their_units_write_only_a_manifest(tmp_path):
    for name, out in (("fig23_known_space", "fig23_known_space"),
                      ("fig24_initial_policies", "fig24_initial_policies"),
                      ("risk_sensitive", "jair_risk_sensitive")):  # fmt: skip
        assert _script(name).draw(_Ctx(tmp_path, {}))["rows"] == []
        assert (tmp_path / f"{out}.manifest.json").is_file()
        assert not (tmp_path / f"{out}.png").exists()
