"""The frontier search: its seeds, its deterministic choices, and a saved choice that runs."""

from __future__ import annotations

import hashlib
import json
import random

import numpy as np
import pytest

from pisrl.algorithm import fig3_imitation as imitation
from pisrl.experiments import replicate, search, step2
from pisrl.experiments.step2 import ImprovementConfig

ROOT = replicate.ROOT_SEED


def fake_result(name: str, *, crashes: int | None = None, ratio: float | None = None) -> dict:
    """A step-2 result.json with a cost ratio and crashes that are a function of the name."""
    h = int.from_bytes(hashlib.sha256(name.encode()).digest()[:8], "little")
    r = 0.3 + (h % 1000) / 1000 if ratio is None else ratio
    c = (h >> 20) % 7 if crashes is None else crashes
    return {"eval": {"cost_ratio_cb_over_baseline": r}, "crashes_learning": c, "crashes_mc": 0}


def run_search(results_for=fake_result, design=search.DESIGN) -> tuple[search.SearchState, dict]:
    """The whole search on fake results: each stage's units get results, then the next stage."""
    results: dict[str, dict] = {}
    while True:
        state = search.search_state(ROOT, design=design, results=results)
        new = [u.name for u in state.units if u.name not in results]
        if not new:
            return state, results
        for n in new:
            results[n] = results_for(n)


def test_the_search_seeds_are_disjoint_from_every_reported_seed():
    state, _ = run_search()
    search_seeds = {u.seed for u in state.units}
    assert len(search_seeds) == len(search._replicates(search.DESIGN))
    assert all(u.name.startswith("search/") for u in state.units)
    chosen = list(search.choices(state).values())
    for name in ("paper", "quick", "smoke"):
        p = replicate.PROFILES[name]
        reported = replicate.plan_units(p, ROOT) + search.best_units(
            ROOT, seeds=p.seeds, overrides=p.step2, chosen=chosen
        )
        assert {u.seed for u in reported}.isdisjoint(search_seeds), name
        assert not any(u.name.startswith("search/") for u in reported)


def test_candidates_are_distinct_fixed_and_start_with_the_anchors():
    a, b = search.candidates(30), search.candidates(30)
    assert a == b
    ids = [search.config_id(search.point_config(p)) for p in a]
    assert len(set(ids)) == 30
    assert search.point_config(a[0]) == ImprovementConfig()
    assert search.point_config(a[1]) == step2.variant("variant")
    # half of the rest is in the earlier probe's region
    probe = [p for p in a[2:] if p["noise"] == "per_episode" and p["theta"] != "0.141"]
    assert len(probe) >= 14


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


def test_successive_halving_keeps_the_best_of_the_saved_results_whatever_their_order():
    first = search.search_state(ROOT, results={})
    assert [s for s in first.stage_points] == ["s0"] and len(first.units) == 30
    results = {u.name: fake_result(u.name) for u in first.units}
    # the best cost ratio crashes too much: it must not be kept
    worst = first.units[5].name
    results[worst] = fake_result(worst, crashes=9, ratio=0.01)
    shuffled = list(results.items())
    random.Random(3).shuffle(shuffled)
    a = search.search_state(ROOT, results=results)
    b = search.search_state(ROOT, results=dict(shuffled))
    assert [u.name for u in a.units] == [u.name for u in b.units]
    kept = a.stage_points["s1"]
    assert len(kept) == 10 and worst.split("/")[2] not in kept
    outcome = {n.split("/")[2]: search.run_outcome(r) for n, r in results.items()}
    safe = sorted(
        (o["ratio"], cid) for cid, o in outcome.items() if o["crashes"] <= search.CRASH_LIMIT
    )
    assert kept == [cid for _, cid in safe[:10]]
    s1 = [u for u in a.units if u.name.startswith("search/s1/")]
    assert len(s1) == 20 and {u.config["budget_steps"] for u in s1} == {6_000_000}
    # stage s1 runs on fresh search replicates
    assert {u.seed for u in s1}.isdisjoint({u.seed for u in first.units})


def test_the_whole_search_chooses_one_configuration_per_budget_and_records_the_same_bytes(
    tmp_path,
):
    state, results = run_search()
    assert state.complete
    chosen = search.choices(state)
    assert sorted(chosen) == [6_000_000, 30_000_000]
    for budget, c in chosen.items():
        cfg = ImprovementConfig.from_dict(c["config"])
        assert cfg.budget_steps == budget
        assert c["config_id"] in state.stage_points[search.DESIGN.choices[budget]]
    # the 6 000 000-step choice pools both 6 000 000-step stages (4 runs)
    assert chosen[6_000_000]["search_runs"] == 4
    a = search.write_record(state, ROOT, tmp_path / "a")
    again, _ = run_search()
    search.write_record(again, ROOT, tmp_path / "b")
    for f in ("search.json", "evaluated.csv", "chosen.json"):
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes()
    assert len(a["runs"]) == search.design_cost()["runs"] == len(results)
    assert len((tmp_path / "a" / "evaluated.csv").read_text().splitlines()) == len(results) + 1
    assert [c["budget_steps"] for c in search.read_chosen(tmp_path / "a" / "chosen.json")] == [
        6_000_000,
        30_000_000,
    ]


def test_the_ablation_puts_back_one_ingredient_at_a_time():
    best = search.point_config(
        {"noise": "per_episode", "theta": "0.1", "bound": "lfu eta=49735", "Theta": "rel=0.05"}
    )
    abl = search.ablations(best)
    assert sorted(abl) == ["default-Theta", "default-bound", "default-noise", "default-theta"]
    default = ImprovementConfig()
    for name, cfg in abl.items():
        ingredient = name.removeprefix("default-")
        for field, fields in search.INGREDIENT_FIELDS.items():
            for f in fields:
                want = getattr(default if field == ingredient else best, f)
                assert getattr(cfg, f) == want, (name, f)


def test_the_paper_profile_reruns_each_choice_on_fresh_seeds_and_ablates_the_6m_one():
    state, _ = run_search()
    chosen = list(search.choices(state).values())
    units = search.best_units(ROOT, seeds=3, overrides={"eval_episodes": 100}, chosen=chosen)
    names = [u.name for u in units]
    assert "pisrl_best/6M/best/seed-2" in names and "pisrl_best/30M/best/seed-0" in names
    assert not any(n.startswith("pisrl_best/30M/default-") for n in names)
    n_abl = len(search.ablations(ImprovementConfig.from_dict(chosen[0]["config"])))
    assert len(units) == 3 * (1 + n_abl) + 3
    for u in units:
        assert u.seed == replicate.unit_seed(ROOT, f"step2/seed-{u.name.split('-')[-1]}")
        assert not u.inputs and u.config["eval_episodes"] == 100
    toy = search.best_units(
        ROOT, seeds=1, overrides={"mc_episodes": 2}, chosen=chosen, budget_scale=0.006
    )
    assert {u.config["budget_steps"] for u in toy} == {36_000, 180_000}


@pytest.fixture(scope="module")
def small_start():
    config = imitation.ImitationConfig(theta=0.5, mu=10**6, phi=10**6, max_episodes=3)
    return imitation.imitate(config, np.random.default_rng(11)).case_base


def test_a_saved_best_configuration_loads_and_runs_on_a_tiny_budget(small_start, tmp_path):
    state, _ = run_search()
    entry = search.best_entry(
        search.choices(state)[6_000_000],
        [{"seed": 7, "ratio": 0.5, "crashes": 1}, {"seed": 8, "ratio": 0.7, "crashes": 2}],
    )
    text = json.dumps({"best": [entry]})
    loaded = json.loads(text)["best"][0]
    assert loaded["seeds"] == [7, 8]
    assert loaded["greedy_cost_ratio_mean"] == pytest.approx(0.6)
    assert loaded["crashes_mean"] == pytest.approx(1.5)
    config = ImprovementConfig.from_dict(loaded["config"])
    assert config.budget_steps == loaded["budget_steps"] == 6_000_000
    tiny = config.replace(
        theta=0.5, mc_episodes=1, budget_steps=3 * 6000, eval_episodes=1, checkpoint_every=1
    )
    result = step2.run(tiny, 5, tmp_path / "run", initial_case_base=small_start)
    assert result.summary["steps_done"] <= tiny.budget_steps
    assert result.summary["identity"]["config"] == tiny.to_dict()
    assert np.isfinite(result.summary["eval"]["cost_ratio_cb_over_baseline"])


def test_the_search_profile_lists_its_first_stage_and_the_whole_search_estimate(tmp_path, capsys):
    cache = tmp_path / "cache"
    assert replicate.main(["--profile", "search", "--list", "--cache", str(cache)]) == 0
    out, err = capsys.readouterr()
    lines = out.splitlines()
    assert len(lines) == search.DESIGN.stages[0].keep
    assert all(ln.startswith("to do") and " search/s0/" in ln for ln in lines)
    cost = search.design_cost()
    assert f"the whole search: {cost['runs']} runs" in err
    assert f"{cost['steps']:.3g} simulator steps" in err
    assert 3e8 <= cost["steps"] <= 5e8


def test_the_search_record_of_an_empty_cache_chooses_nothing(tmp_path, capsys):
    cache, out = tmp_path / "cache", tmp_path / "record"
    args = ["--profile", "search", "--only-draw", "--cache", str(cache), "--out", str(out)]
    assert replicate.main(args) == 0
    rec = json.loads((out / "search.json").read_text())
    assert rec["runs"] == [] and rec["chosen"] == {} and not rec["complete"]
    assert rec["stages"]["s0"]["ranking"] is None
    assert search.read_chosen(out / search.CHOSEN_FILE) == []
    assert len(rec["seeds"]) == len(search._replicates(search.DESIGN))


def test_the_record_is_read_from_the_repository_the_command_runs_from(tmp_path, monkeypatch):
    # an installed package (the nox sessions install it) finds the record of the checkout it
    # runs from, not beside its own files
    (tmp_path / "replication" / "search").mkdir(parents=True)
    monkeypatch.chdir(tmp_path)
    assert search.record_dir() == tmp_path / "replication" / "search"
    assert search.read_chosen() == []  # a record folder without choices
    monkeypatch.chdir(tmp_path / "replication")  # elsewhere: the source tree's record
    assert search.record_dir() == search.storage.REPO_ROOT / search.RECORD_DIR
