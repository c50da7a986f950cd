"""The frontier search: its space holds every published value, its seeds are its own, its study
resumes and runs with several workers, and its record chooses one configuration per budget."""

from __future__ import annotations

import json
import math

import numpy as np
import optuna
import pytest

from pisrl.algorithm import fig3_imitation as imitation
from pisrl.experiments import replicate, search, step2, storage
from pisrl.experiments.search import space, study
from pisrl.experiments.step2 import ImprovementConfig

ROOT = replicate.ROOT_SEED


def random_points(n: int, seed: int = 0) -> list[optuna.trial.FrozenTrial]:
    """``n`` points of the space asked by Optuna's random sampler, as finished trials."""
    s = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=seed))
    for _ in range(n):
        t = s.ask()
        space.suggest(t)
        s.tell(t, 1.0)
    return s.trials


def test_the_space_contains_every_published_value_and_the_anchors_are_them():
    lo, hi = space.RANGES["theta"]
    assert lo <= 0.141 <= hi and lo <= 0.3 <= hi  # ours and the journal's θ
    for sigma in (9e-5, 9e-4, 9e-3, 9e-2):  # the journal's risk levels (σ = 0: shape "none")
        assert space.RANGES["sigma"][0] <= sigma <= space.RANGES["sigma"][1]
    assert "none" in space.CHOICES["sigma_shape"]
    assert space.RANGES["eta"][0] <= 49_735 <= space.RANGES["eta"][1]
    assert space.RANGES["Theta_relative"][0] <= 0.05 <= space.RANGES["Theta_relative"][1]
    assert space.RANGES["Theta"][0] <= 1825 <= space.RANGES["Theta"][1]
    for reading, listing in space.READINGS.items():  # each reading: the listing's value first
        assert space.CHOICES[reading][0] == listing
    anchors = {k: space.config_of(p) for k, p in space.ANCHORS.items()}
    assert anchors["defaults"] == ImprovementConfig()
    assert anchors["variant"] == step2.variant("variant")
    journal = anchors["journal"]
    assert (journal.theta, journal.sigma, journal.Theta_relative, journal.eta) == (
        0.3, 9e-3, 0.05, 49_735,
    )  # fmt: skip
    assert journal.management == "lfu" and journal.noise == "per_step"


def test_a_point_is_the_configuration_its_parameters_give_back():
    for t in random_points(60, seed=3):
        config = space.config_of(t.params)
        assert isinstance(config, ImprovementConfig)
        assert ImprovementConfig.from_dict(config.to_dict()) == config
        departs = space.readings_of(t.params)
        assert departs["delta_mask"] == (not config.delta_mask)
        assert departs["best_return"] == (config.best_decay > 0)
        # a conditional parameter is asked only when its parent needs it
        assert ("Theta" in t.params) == (t.params["Theta_kind"] == "absolute")
        assert ("eta" in t.params) == (t.params["bound"] == "lfu") == (config.eta is not None)
    ids = {space.config_id(space.config_of(t.params)) for t in random_points(60, seed=3)}
    assert len(ids) == 60


def test_a_toy_design_narrows_theta_and_the_monte_carlo_episodes():
    toy = study.DESIGNS["search-smoke"]
    for p in space.anchors(toy).values():
        config = study.trial_config(p, toy)
        assert toy.theta[0] <= config.theta <= toy.theta[1]
        assert config.budget_steps >= (config.mc_episodes + 1) * 6000


def test_the_search_seeds_are_disjoint_from_every_reported_seed():
    search_seeds = {replicate.unit_seed(ROOT, search.seed_name(k)) for k in range(5)}
    search_seeds.add(replicate.unit_seed(ROOT, "search/rung-episodes"))
    chosen = [
        {"budget_steps": 6_000_000, "config": search.record.full_dict(ImprovementConfig())},
        {"budget_steps": 30_000_000, "config": search.record.full_dict(step2.variant("cacla"))},
    ]
    for name in ("paper", "quick", "smoke"):
        p = replicate.PROFILES[name]
        reported = replicate.plan_units(p, ROOT) + search.best_units(
            ROOT, seeds=p.seeds, overrides=p.step2, chosen=chosen
        )
        assert {u.seed for u in reported}.isdisjoint(search_seeds), name
        assert not any(u.name.startswith("search") for u in reported)


def test_the_score_puts_safe_configurations_first_by_cost_then_the_others_by_crashes():
    pooled = {
        "a": {"ratio": 0.5, "crashes": 4.0},
        "b": {"ratio": 0.3, "crashes": 4.5},
        "c": {"ratio": 0.9, "crashes": 0.0},
        "d": {"ratio": 0.2, "crashes": 9.0},
        "e": {"ratio": 0.5, "crashes": 1.0},
        "f": {"ratio": float("nan"), "crashes": 0.0},
    }
    assert search.rank(pooled) == ["a", "e", "c", "f", "b", "d"]
    assert search.rank(pooled, crash_limit=0.5) == ["c", "f", "e", "a", "b", "d"]


def fake_study(n: int, tmp_path) -> list[optuna.trial.FrozenTrial]:
    """A finished study of ``n`` random points: complete ones (cost and crashes a function of
    the number, every seventh unsafe) and pruned ones, as the worker leaves them."""
    out = []
    for t in random_points(n, seed=5):
        cid = space.config_id(study.trial_config(t.params))
        crashes = 9.0 if t.number % 7 == 3 else float(t.number % 3)
        complete = t.number % 3 != 2
        state = optuna.trial.TrialState.COMPLETE if complete else optuna.trial.TrialState.PRUNED
        out.append(
            optuna.trial.create_trial(
                params=t.params, distributions=t.distributions,
                value=0.3 + (t.number * 37 % 50) / 100 if complete else None,
                state=state,
                intermediate_values={1: 1.0, 2: 0.9} if not complete else {1: 1.0, 2: 0.8, 3: 0.7},
                user_attrs={"config_id": cid, "crashes": crashes, "steps_done": 1000},
            )
        )  # fmt: skip
    return out


def test_the_validation_takes_the_best_safe_complete_trials_on_fresh_search_seeds(tmp_path):
    trials = fake_study(search.DESIGN.trials, tmp_path)
    state = search.search_state(ROOT, tmp_path / "cache", trials=trials)
    assert state.study_complete and not state.complete
    kept = state.stage_points["v6"]
    assert len(kept) == search.DESIGN.validate
    complete = [t for t in trials if t.value is not None and t.user_attrs["crashes"] <= 4]
    best = sorted(complete, key=lambda t: (t.value, t.user_attrs["config_id"]))
    assert kept == [t.user_attrs["config_id"] for t in best[: search.DESIGN.validate]]
    v6 = state.units
    assert {u.config["budget_steps"] for u in v6} == {6_000_000}
    assert {u.seed for u in v6} == {replicate.unit_seed(ROOT, search.seed_name(k)) for k in (1, 2)}
    assert all(u.name.startswith("search/v6/") and not u.inputs for u in v6)
    incomplete = search.search_state(ROOT, tmp_path / "cache", trials=trials[:10])
    assert not incomplete.study_complete and incomplete.units == []


def test_a_stopped_search_fails_its_running_trials_and_asks_for_their_points_again(tmp_path):
    toy = study.DESIGNS["search-smoke"]
    s = study.load_study(tmp_path, toy)
    running = s.ask()
    space.suggest(running, toy)
    assert study.recover(s) == [running.number]
    trials = s.get_trials()
    assert trials[running.number].state == optuna.trial.TrialState.FAIL
    waiting = [t for t in trials if t.state == optuna.trial.TrialState.WAITING]
    assert len(waiting) == 1 and waiting[0].user_attrs["retry_of"] == running.number
    again = s.ask()  # the retry is asked first, with the same point
    space.suggest(again, toy)
    assert again.params == running.params


def test_the_search_profile_lists_the_whole_search_estimate(tmp_path, capsys):
    cache = tmp_path / "cache"
    assert replicate.main(["--profile", "search", "--list", "--cache", str(cache)]) == 0
    _, err = capsys.readouterr()
    cost = search.design_cost()
    assert f"the search: {search.DESIGN.trials} trials (0 done)" in err
    assert f"{cost['steps']:.3g} simulator steps by design" in err
    assert 6e8 <= cost["steps"] <= 2e9


@pytest.fixture(scope="module")
def toy_search(tmp_path_factory):
    """The whole search at toy size through the command line, two workers on one study."""
    tmp = tmp_path_factory.mktemp("search")
    args = ["--profile", "search-smoke", "--jobs", "2", "--cache", str(tmp / "cache")]
    assert replicate.main([*args, "--out", str(tmp / "a")]) == 0
    assert replicate.main([*args, "--out", str(tmp / "b")]) == 0  # nothing left to compute
    return tmp


def test_the_toy_search_records_its_trials_its_importances_and_a_choice_per_budget(toy_search):
    rec = json.loads((toy_search / "a" / "search.json").read_text())
    toy = study.DESIGNS["search-smoke"]
    counts = rec["study"]["counts"]
    assert counts["complete"] + counts["pruned"] >= toy.trials and counts["running"] == 0
    assert rec["complete"] and sorted(rec["chosen"]) == sorted(
        str(b) for b in (toy.budget_steps, toy.long_budget_steps)
    )
    rows = (toy_search / "a" / "trials.csv").read_text().splitlines()
    assert len(rows) == sum(counts.values()) + 1
    assert rows[0].split(",")[:6] == ["number", "state", "anchor", "retry_of", "config_id", "cost"]
    anchors = [r.split(",")[2] for r in rows[1:]]
    assert anchors[: len(space.ANCHORS)] == list(space.ANCHORS)  # the anchors come first
    ids = [r.split(",")[4] for r in rows[1:]]
    assert len(set(ids)) == len(ids)  # the two workers' samplers propose different points
    imp = (toy_search / "a" / "importances.csv").read_text().splitlines()
    assert imp[0].startswith("parameter,") and len(imp) > 5
    chosen = search.read_chosen(toy_search / "a" / search.CHOSEN_FILE)
    for c in chosen:
        config = ImprovementConfig.from_dict(c["config"])
        assert config.budget_steps == c["budget_steps"] and c["stage"] in ("v6", "v30")
        assert math.isfinite(c["search_ratio_mean"])
    # run again on the same cache: the same choice, the same record of the validation
    assert (toy_search / "a" / "chosen.json").read_bytes() == (
        toy_search / "b" / "chosen.json"
    ).read_bytes()


def test_the_ablation_puts_back_one_ingredient_at_a_time():
    best = ImprovementConfig(
        noise="per_episode", theta=0.1, management="lfu", eta=49_735, Theta_relative=0.05,
        delta_mask=False, best_decay=0.01,
    )  # fmt: skip
    abl = search.ablations(best)
    assert sorted(abl) == [
        "default-Theta", "default-best_decay", "default-bound", "default-delta_mask",
        "default-noise", "default-theta",
    ]  # fmt: skip
    default = ImprovementConfig()
    for name, cfg in abl.items():
        ingredient = name.removeprefix("default-")
        for field, fields in search.INGREDIENT_FIELDS.items():
            for f in fields:
                want = getattr(default if field == ingredient else best, f)
                assert getattr(cfg, f) == want, (name, f)


def test_the_paper_profile_reruns_each_choice_on_fresh_seeds_and_ablates_the_6m_one():
    chosen = [
        {"budget_steps": 6_000_000, "config": search.record.full_dict(step2.variant("variant"))},
        {"budget_steps": 30_000_000, "config": search.record.full_dict(ImprovementConfig())},
    ]
    units = search.best_units(ROOT, seeds=3, overrides={"eval_episodes": 100}, chosen=chosen)
    names = [u.name for u in units]
    assert "pisrl_best/6M/best/seed-2" in names and "pisrl_best/30M/best/seed-0" in names
    assert not any(n.startswith("pisrl_best/30M/default-") for n in names)
    n_abl = len(search.ablations(step2.variant("variant")))
    assert n_abl == 2 and len(units) == 3 * (1 + n_abl) + 3
    for u in units:
        assert u.seed == replicate.unit_seed(ROOT, f"step2/seed-{u.name.split('-')[-1]}")
        assert not u.inputs and u.config["eval_episodes"] == 100
    toy = search.best_units(
        ROOT, seeds=1, overrides={"mc_episodes": 2}, chosen=chosen, budget_scale=0.006
    )
    assert {u.config["budget_steps"] for u in toy} == {36_000, 180_000}
    # the ablation on the first ablation seeds only, the choice on every seed
    few = search.best_units(
        ROOT, seeds=3, overrides={"eval_episodes": 100}, chosen=chosen, ablation_seeds=1
    )
    abl_seeds = {n.name.rsplit("/", 1)[1] for n in few if "/default-" in n.name}
    assert abl_seeds == {"seed-0"} and len(few) == 3 + n_abl + 3


@pytest.fixture(scope="module")
def small_start():
    config = imitation.ImitationConfig(theta=0.5, mu=10**6, phi=10**6, max_episodes=3)
    return imitation.imitate(config, np.random.default_rng(11)).case_base


def test_a_saved_best_configuration_loads_and_runs_on_a_tiny_budget(small_start, tmp_path):
    choice = {"budget_steps": 6_000_000, "config": search.record.full_dict(step2.variant("cacla"))}
    entry = search.best_entry(
        choice, [{"seed": 7, "ratio": 0.5, "crashes": 1}, {"seed": 8, "ratio": 0.7, "crashes": 2}]
    )
    loaded = json.loads(json.dumps({"best": [entry]}))["best"][0]
    assert loaded["seeds"] == [7, 8]
    assert loaded["greedy_cost_ratio_mean"] == pytest.approx(0.6)
    assert loaded["crashes_mean"] == pytest.approx(1.5)
    config = ImprovementConfig.from_dict(loaded["config"])
    assert config.value_update == "always" and config.budget_steps == 6_000_000
    tiny = config.replace(
        theta=0.5, mc_episodes=1, budget_steps=3 * 6000, eval_episodes=1, checkpoint_every=1
    )
    result = step2.run(tiny, 5, tmp_path / "run", initial_case_base=small_start)
    assert result.summary["steps_done"] <= tiny.budget_steps
    assert np.isfinite(result.summary["eval"]["cost_ratio_cb_over_baseline"])


def test_the_record_is_read_from_the_repository_the_command_runs_from(tmp_path, monkeypatch):
    # an installed package (the nox sessions install it) finds the record of the checkout it
    # runs from, not beside its own files
    (tmp_path / "replication" / "search").mkdir(parents=True)
    monkeypatch.chdir(tmp_path)
    assert search.record_dir() == tmp_path / "replication" / "search"
    assert search.read_chosen() == []  # a record folder without choices
    monkeypatch.chdir(tmp_path / "replication")  # elsewhere: the source tree's record
    assert search.record_dir() == storage.REPO_ROOT / search.RECORD_DIR


def test_the_frontier_rows_count_the_seeds_within_the_goal_and_the_greedy_crashes(tmp_path):
    """The re-runs' rows: the goal is judged on the mean (here missed, one seed's greedy case
    base crashed), with the seeds within it and the greedy evaluation's crashes beside it."""
    from types import SimpleNamespace

    from pisrl import storage
    from pisrl.experiments.report import beyond

    units = []
    for r, (ratio, crashes, greedy) in enumerate([(0.3, 0, 0), (0.35, 1, 0), (2.9, 4, 3)]):
        d = tmp_path / f"seed-{r}"
        d.mkdir()
        result = {
            "eval": {"cost_ratio_cb_over_baseline": ratio, "cb_crashes": greedy, "episodes": 100},
            "crashes_learning": crashes,
            "crashes_mc": 0,
        }
        storage.atomic_write_json(d / "result.json", result)
        units.append(SimpleNamespace(name=f"pisrl_best/6M/best/seed-{r}", dir=d))
    ctx = SimpleNamespace(of_kind=lambda kind: units if kind == "step2" else [])
    rows = {row.id: row for row in beyond.rows_frontier(ctx)}
    cost = rows["beyond.frontier.6M.best.greedy_over_teacher"]
    assert "not met" in cost.reason and "2 of 3 seeds within the cost goal" in cost.reason
    assert "1 whose greedy case base crashed" in cost.reason
    assert "of 100" in rows["beyond.frontier.6M.best.greedy_crashes"].quantity
