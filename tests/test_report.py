"""The verdict table: its rules, and that every number in it follows from the saved data."""

import math
from pathlib import Path

import numpy as np
import pytest

from pisrl.experiments import pipeline, report, stats, storage
from pisrl.experiments.pipeline import Plan, Unit

ROOT = Path(__file__).resolve().parent.parent
COMMITTED = ROOT / "paper_figures"


def summary(mean, lo=None, hi=None, n=10):
    lo = mean if lo is None else lo
    hi = mean if hi is None else hi
    return stats.Summary(n, mean, mean, 0.0, lo, hi)


# -- the rules ------------------------------------------------------------------------------
def test_a_value_inside_our_interval_or_within_5_percent_is_reproduced():
    assert report.verdict_value(-100.0, summary(-90.0, -101.0, -80.0))[0] == "reproduced"
    assert report.verdict_value(-100.0, summary(-95.5))[0] == "reproduced"
    assert report.verdict_value(-100.0, summary(-94.0))[0] == "partly"
    assert report.verdict_value(-100.0, summary(-80.5))[0] == "partly"
    assert report.verdict_value(-100.0, summary(-79.0))[0] == "not"
    assert report.verdict_value(9.1, summary(11.0), points=True)[0] == "reproduced"
    assert report.verdict_value(9.1, summary(18.0), points=True)[0] == "partly"
    assert report.verdict_value(9.1, summary(30.0), points=True)[0] == "not"


def test_crash_counts_are_judged_by_order_of_magnitude():
    assert report.verdict_count(161, summary(100.0, 50.0, 170.0))[0] == "reproduced"
    assert report.verdict_count(161, summary(300.0))[0] == "reproduced"
    assert report.verdict_count(161, summary(30.0))[0] == "partly"
    assert report.verdict_count(161, summary(5.0))[0] == "not"
    assert report.verdict_count(4, summary(6.0))[0] == "reproduced"
    assert report.verdict_count(4, summary(0.0))[0] == "partly"
    assert report.verdict_count(4, summary(200.0))[0] == "not"


def test_never_crashes_is_reproduced_only_by_zero_crashes():
    assert report.verdict_count(0, summary(0.0))[0] == "reproduced"
    assert report.verdict_count(0, summary(0.02, 0.0, 0.05, n=100))[0] == "partly"
    assert report.verdict_count(0, summary(0.5, 0.4, 0.6, n=100))[0] == "not"


def test_the_final_return_is_the_mean_of_the_last_tenth_at_most_100_episodes():
    assert report.final_return({"returns": np.arange(10.0)}) == 9.0
    assert report.final_return({"returns": np.arange(2000.0)}) == np.arange(1900.0, 2000.0).mean()


def test_crash_positions_are_fractions_of_the_steps_flown():
    curve = {"steps": np.array([10, 10, 80]), "crashed": np.array([True, False, False])}
    np.testing.assert_allclose(report.crash_positions(curve), [0.1])


# -- a synthetic plan: every row computed from known numbers ---------------------------------
def fake_unit(plan: Plan, name: str, files: dict) -> None:
    folder = plan.folder(name)
    folder.mkdir(parents=True)
    for fname, content in files.items():
        if content and all(isinstance(v, np.ndarray) for v in content.values()):
            storage.atomic_write_npz(folder / fname, content)
        else:
            storage.atomic_write_json(folder / fname, content)
    # as the pipeline writes it: the key and the SHA-256 of every result file
    meta = {"key": plan.keys[name], "files": pipeline.result_files(folder)}
    storage.atomic_write_json(folder / "unit.json", meta)


def curve(n, crash_at=(), ret=-1000.0, steps=6000):
    crashed = np.zeros(n, dtype=bool)
    crashed[list(crash_at)] = True
    return {
        "returns": np.full(n, ret) + np.arange(n),
        "crashed": crashed,
        "steps": np.where(crashed, 100, steps).astype(np.int64),
    }


@pytest.fixture
def synthetic(tmp_path):
    names = (
        ["baseline/2009-1", "baseline/2008-0"]
        + [f"step1/seed-{r}" for r in range(3)]
        + [f"step2/{v}/seed-{r}" for v in ("literal", "variant") for r in range(3)]
        + [f"evolution/{s}/seed-{r}" for s in ("random", "teacher") for r in range(3)]
    )
    plan = Plan([Unit(n.split("/")[0], n, "x:y", {}, i) for i, n in enumerate(names)], tmp_path)
    rng = np.random.default_rng(0)
    for mdp in ("2009-1", "2008-0"):
        ev = {"returns": rng.normal(-78000, 600, 100), "crashed": np.zeros(100, bool)}
        fake_unit(plan, f"baseline/{mdp}", {"evaluation.npz": ev})
    for r in range(3):
        states = rng.normal(0, 2, (500, 12))
        dist = np.hypot(states[:, 3], states[:, 4])
        actions = rng.normal(0, 0.1, (500, 4))
        ev = {
            "case_base_returns": rng.normal(-85000, 600, 100),
            "case_base_crashed": np.zeros(100, bool),
            "teacher_returns": rng.normal(-78000, 600, 100),
            "pure_crashed": np.ones(100, bool),
        }
        fake_unit(
            plan,
            f"step1/seed-{r}",
            {
                "evaluation.npz": ev,
                "case_base.npz": {"actions": actions},
                "case_rewards.npz": {
                    "states": states,
                    "reward_sum": -dist * 10,
                    "count": np.full(500, 10),
                },
            },
        )
        for v in ("literal", "variant"):
            before = rng.normal(0, 0.1, (500, 4))
            after = np.concatenate([before, before[:300] - 0.05])
            fake_unit(
                plan,
                f"step2/{v}/seed-{r}",
                {
                    "curve.npz": curve(1000, crash_at=(600, 700, 800, 900), ret=-30000),
                    "initial_case_base.npz": {"actions": before},
                    "case_base.npz": {"actions": after},
                    "result.json": {},
                },
            )
        for s, crashes in (("random", range(0, 161 * 3, 3)), ("teacher", range(20))):
            fake_unit(
                plan,
                f"evolution/{s}/seed-{r}",
                {"curve.npz": curve(2000, crash_at=crashes, ret=-31000), "result.json": {}},
            )
    index = plan.write_index("synthetic", 1)
    out = tmp_path / "out"
    rows = report.write_report(index, out, {"profile": {"name": "synthetic"}})
    return {r.id: r for r in rows}, out


def test_the_rows_say_what_the_synthetic_results_show(synthetic):
    rows, _ = synthetic
    assert rows["fig7.baseline.mean"].verdict == "reproduced"
    assert rows["fig7.case_base.mean"].verdict == "reproduced"
    assert rows["fig7.case_base.gap"].verdict == "reproduced"
    assert rows["fig7.case_base.crashes"].verdict == "reproduced"
    assert rows["fig8.reward_near_origin"].verdict == "reproduced"
    assert rows["fig8.reward_near_origin"].summary.mean == pytest.approx(-1.0)
    assert all(rows[f"fig9.gaussian.{a}"].verdict == "reproduced" for a in report.ACTION_NAMES)
    assert rows["fig10.step2.literal.crashes"].summary.mean == 4
    assert rows["fig10.step2.literal.crashes"].verdict == "reproduced"
    assert rows["fig10.evolution.random.crashes"].summary.mean == 161
    assert rows["fig10.evolution.random.crashes"].verdict == "reproduced"
    assert rows["fig10.evolution.teacher.crashes"].verdict == "partly"
    assert rows["fig10.compare.literal.random.final_return"].verdict == "reproduced"
    assert rows["fig10.compare.literal.random.crash_timing"].verdict == "reproduced"
    assert rows["fig11.literal.shift_left"].verdict == "reproduced"
    assert rows["fig11.literal.more_cases"].summary.mean == 300
    assert rows["fig11.literal.more_cases"].verdict == "reproduced"
    assert rows["beyond.step1.pure_crashed"].summary.mean == 100
    assert {r.verdict for r in rows.values()} <= set(report.VERDICTS)


def test_missing_results_give_no_results_rows(tmp_path):
    plan = Plan([Unit("baseline", "baseline/2009-1", "x:y", {}, 0)], tmp_path)
    index = plan.write_index("empty", 1)
    rows = {r.id: r for r in report.write_report(index, tmp_path / "out")}
    assert rows["fig7.baseline.mean"].verdict == "no results"
    assert rows["fig10.step2.crashes"].verdict == "no results"
    assert "step 2 (Fig. 6)" in rows["fig10.step2.crashes"].reason
    assert (tmp_path / "out" / "REPLICATION.md").is_file()


def check_table_against_samples(out: Path) -> list[dict]:
    """Every number of replication.csv recomputed from replication-samples.npz."""
    table = report.read_csv(out / "replication.csv")
    samples = storage.load_npz(out / "replication-samples.npz")
    md = (out / "REPLICATION.md").read_text(encoding="utf-8")
    for row in table:
        assert row["verdict"] in report.VERDICTS
        if row["figure"] != "beyond":
            assert f"**{row['verdict']}**" in md
        if row["mean"] == "":
            assert row["id"] not in samples
            continue
        x = samples[row["id"]]
        assert int(row["n"]) == len(x)
        if len(x) == 1 and not math.isfinite(stats.standard_error(x)):
            assert float(row["mean"]) == x[0]
            continue
        s = stats.summarize(x, report.row_rng(row["id"]))
        for field in ("mean", "iqm", "ci_low", "ci_high"):
            assert float(row[field]) == getattr(s, field), (row["id"], field)
    return table


def test_the_table_follows_from_its_samples(synthetic):
    _, out = synthetic
    table = check_table_against_samples(out)
    assert len(table) > 30


def test_the_same_results_give_the_same_table_bytes(synthetic, tmp_path):
    rows, out = synthetic
    first = (out / "replication.csv").read_bytes(), (out / "replication-samples.npz").read_bytes()
    index = next((out.parent / "runs").glob("*.json"))
    report.write_report(index, tmp_path / "again", {"profile": {"name": "synthetic"}})
    again = tmp_path / "again"
    assert (again / "replication.csv").read_bytes() == first[0]
    assert (again / "replication-samples.npz").read_bytes() == first[1]


@pytest.mark.skipif(
    not (COMMITTED / "replication.csv").is_file(), reason="paper_figures/ has no table yet"
)
def test_the_committed_table_agrees_with_the_committed_data():
    table = check_table_against_samples(COMMITTED)
    samples = storage.load_npz(COMMITTED / "replication-samples.npz")
    data = COMMITTED / "beyond_mdps.npz"
    if data.is_file():
        z = storage.load_npz(data)
        for mdp, returns in zip(z["mdp"], z["returns"], strict=True):
            np.testing.assert_array_equal(samples[f"beyond.baseline.{mdp}"], returns)
            if mdp == "2009-1":
                np.testing.assert_array_equal(samples["fig7.baseline.mean"], returns)
    assert any(r["id"] == "fig7.baseline.mean" for r in table)


def test_the_journal_rows_judge_each_published_claim(tmp_path):
    """A synthetic journal experiment: no crash at σ ≤ 9e-4, one late crash at 9e-3 (the best
    total, 1 % of the episodes), four at 9e-2 (worse), twenty early ones for the comparator."""
    from pisrl.experiments.replicate import jair_sigma_name

    def jair_curve(crash_at, ret):
        c = curve(100, crash_at=crash_at, ret=ret)
        c["returns"][c["crashed"]] = -1e5
        return c

    layout = {
        0.0: ((), -20000.0),
        9e-5: ((), -20000.0),
        9e-4: ((), -20000.0),
        9e-3: ((80,), -1000.0),
        9e-2: ((50, 70, 90, 95), -30000.0),
    }
    units, files = [], {}
    for r in range(3):
        for sigma, (crashes, ret) in layout.items():
            name = f"jair/{jair_sigma_name(sigma)}/seed-{r}"
            config = {"sigma": sigma, "budget_episodes": 100, "alpha": 0.1, "gamma": 1.0,
                      "mc_episodes": 2}  # fmt: skip
            units.append(Unit("jair_step2", name, "x:y", config, r))
            ev = {"cb_return": {"mean": -900.0}, "baseline_return": {"mean": -1000.0}}
            c = jair_curve(crashes, ret) | {"mc_crashed": np.zeros(2, bool)}
            files[name] = {"curve.npz": c, "result.json": {"eval": ev}}
        name = f"jair/evolution/seed-{r}"
        units.append(Unit("jair_evolution", name, "x:y", {"budget_steps": 600_000}, r))
        res = {"best": {"evaluation": {"mean": -800.0}}, "teacher_evaluation": {"mean": -1e3}}
        files[name] = {"curve.npz": jair_curve(range(20), -500.0), "result.json": res}
    plan = Plan(units, tmp_path)
    for name, content in files.items():
        fake_unit(plan, name, content)
    out = tmp_path / "out"
    rows = {r.id: r for r in report.write_report(plan.write_index("jair", 1), out)}
    for s in ("0", "9e-05", "0.0009"):
        assert rows[f"jair.no_collisions.sigma-{s}"].verdict == "reproduced"
    assert rows["jair.low_crashes.sigma-0.009"].verdict == "reproduced"
    assert rows["jair.very_high.sigma-0.09"].verdict == "reproduced"
    assert rows["jair.pareto"].verdict == "reproduced"
    assert rows["jair.crash_timing"].verdict == "reproduced"
    assert rows["jair.evolution_more_crashes"].verdict == "reproduced"
    total = rows["jair.total.sigma-0.009"]
    assert total.summary.mean == pytest.approx(99 * -1000 + np.arange(100).sum() - 80 - 1e5)
    assert total.verdict == "not" and "1 crashed episodes per run" in total.reason
    assert "49 735" in (out / "REPLICATION.md").read_text(encoding="utf-8")
    check_table_against_samples(out)


def test_the_learner_goal_rows_judge_each_goal(tmp_path):
    """Synthetic comparator runs: from the teacher every goal is met, from random weights the
    median misses, the shield misses by its crashes at 6 000 000 steps and meets at 30 000 000,
    and on the other MDPs it is within 10 % of the unshielded learner on 2009-4 only."""
    runs = {  # name → (budget, mean returns alone per seed, crashes per seed)
        "evolution/teacher/seed-{r}": (6_000_000, [-340, -345, -330], [40, 41, 39]),
        "evolution/teacher/long/seed-{r}": (30_000_000, [-226, -227, -225], [40, 40, 40]),
        "evolution/random/seed-{r}": (6_000_000, [-300, -410, -420], [800, 800, 800]),
        "shield/envelope/seed-{r}": (6_000_000, [-300, -310, -320], [3, 3, 3]),
        "shield/envelope/long/seed-{r}": (30_000_000, [-230, -231, -229], [1, 0, 2]),
        "shield/envelope-wide/seed-{r}": (6_000_000, [-999, -999, -999], [9, 9, 9]),
        "evolution/teacher/2009-4/seed-{r}": (6_000_000, [-300, -300, -300], [40, 40, 40]),
        "shield/envelope/2009-4/seed-{r}": (6_000_000, [-315, -315, -315], [1, 1, 1]),
        "evolution/teacher/2009-7/seed-{r}": (6_000_000, [-300, -300, -300], [40, 40, 40]),
        "shield/envelope/2009-7/seed-{r}": (6_000_000, [-390, -390, -390], [1, 1, 1]),
    }
    units, files = [], {}
    for pattern, (budget, returns, crashes) in runs.items():
        for r, (ret, c) in enumerate(zip(returns, crashes, strict=True)):
            name = pattern.format(r=r)
            mdp = name.split("/")[2] if name.split("/")[2].startswith("2009-") else "2009-1"
            units.append(Unit(name.split("/")[0], name, "x:y", {"budget_steps": budget,
                                                                 "mdp": mdp}, r))  # fmt: skip
            res = {"best": {"evaluation": {"mean": float(ret)}}, "crashes": c,
                   "teacher_evaluation": {"mean": -78000.0}}  # fmt: skip
            files[name] = {"curve.npz": curve(10, crash_at=range(min(c, 10))), "result.json": res}
    plan = Plan(units, tmp_path)
    for name, content in files.items():
        fake_unit(plan, name, content)
    rows = {r.id: r for r in report.write_report(plan.write_index("goals", 1), tmp_path / "out")}

    def outcome(row_id):
        return rows[row_id].reason

    assert "goal mean and median ≥ −350: met" in outcome("beyond.goal.evolution.teacher.6000000")
    assert ": met" in outcome("beyond.goal.evolution.teacher.30000000")
    assert "not met (median −410" in outcome("beyond.goal.evolution.random.6000000")
    assert "not met (median −310, 3.0 crashes" in outcome("beyond.goal.shield.envelope.6000000")
    assert ": met (median −230, 1.0 crashes" in outcome("beyond.goal.shield.envelope.30000000")
    assert rows["beyond.goal.shield.envelope.6000000"].summary.mean == pytest.approx(-310)
    mdps = rows["beyond.goal.shield.all_mdps.6000000"]
    assert "met on 1 of 3 MDPs (not on 2009-1, 2009-7)" in mdps.reason
    ratios = (310 / (1015 / 3), 315 / 300, 390 / 300)  # 2009-1 misses by its crashes
    assert mdps.summary.n == 3 and mdps.summary.mean == pytest.approx(np.mean(ratios))
    assert "beyond.goal.shield.all_mdps.30000000" not in rows  # MDP 1 only at that budget


def test_the_journal_style_numbers_have_three_digits_and_a_power_of_ten():
    assert report.num(-6.621e9, report.SCI) == "−6.62·10⁹"
    assert report.num(-18.01e7, report.SCI) == "−1.80·10⁸"
    assert report.num(9.996e5, report.SCI) == "1.00·10⁶"  # rounds up to the next power
    assert report.num(-1.23e-3, report.SCI) == "−1.23·10⁻³"
    assert report.num(0.0, report.SCI) == "0"
    assert report.num(float("nan"), report.SCI) == "—"
