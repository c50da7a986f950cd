"""The generalized task: every learner flies an MDP drawn by the competition's sampler, named so
that a unit key and a JSON file can hold it."""

from __future__ import annotations

import json

import numpy as np
import pytest
from digests import folder_digest

from pisrl.algorithm.casebase import CaseBase
from pisrl.comparators import evolution as ev
from pisrl.comparators import risk_sensitive as rs
from pisrl.comparators import shield as sh
from pisrl.experiments import generalization, replicate, step1, step2
from pisrl.sim import helicopter, mdps

SAMPLED = "sampled-2009-77"


def test_a_sampled_name_is_the_sampler_s_mdp():
    wind = mdps.by_name(SAMPLED)
    assert wind.params == mdps.sample_mdp(np.random.default_rng(77), 2009).params
    assert wind.name == SAMPLED == mdps.sampled_name(2009, 77)
    np.testing.assert_array_equal(helicopter.as_wind(SAMPLED), wind.coefficients)
    assert mdps.by_name("sampled-2008-3").year == 2008


@pytest.mark.parametrize(
    "bad", ["sampled-2010-1", "sampled-2009-", "sampled-2009-x", "sampled-2009--1", "sampled"]
)
def test_a_bad_sampled_name_is_refused_with_the_names_that_exist(bad):
    with pytest.raises(ValueError, match="sampled-2009-<seed>"):
        mdps.by_name(bad)
    with pytest.raises(ValueError, match="EvolutionConfig.mdp"):
        ev.EvolutionConfig(mdp=bad)


def test_a_parameter_vector_is_kept_as_numbers_and_a_wind_by_its_name():
    wind = mdps.sample_mdp(np.random.default_rng(5), 2009)
    assert sh.ShieldConfig(mdp=list(wind.params)).mdp == wind.params
    assert ev.EvolutionConfig(mdp=mdps.by_name("2009-4")).mdp == "2009-4"
    with pytest.raises(ValueError, match="mdp"):
        step2.ImprovementConfig(mdp=[0.5] * 3)


SMALL_EVO = {"budget_steps": 6000, "episode_steps": 600, "eval_episodes": 2, "final_episodes": 2}
LEARNERS = {
    "step1": (
        step1.Step1Config(theta=0.3, max_episodes=2, eval_episodes=2, mdp=SAMPLED),
        lambda c, out: step1.run(c, 3, out),
    ),
    "step2": (
        step2.ImprovementConfig(
            theta=0.3, mc_episodes=1, budget_steps=6000 * 3, eval_episodes=2, mdp=SAMPLED,
            checkpoint_every=1,
        ),
        lambda c, out: step2.run(c, 3, out),
    ),
    "evolution": (ev.EvolutionConfig(mdp=SAMPLED, **SMALL_EVO), lambda c, out: ev.run(c, 3, out)),
    "shield": (sh.ShieldConfig(mdp=SAMPLED, **SMALL_EVO), lambda c, out: sh.run(c, 3, out)),
    "risk-sensitive": (
        rs.RiskConfig(mdp=SAMPLED, budget_episodes=1, mc_episodes=1, eta=4000),
        lambda c, out: rs.run(c, 3, out, initial_case_base=_start()),
    ),
}  # fmt: skip


def _start() -> CaseBase:
    return step1.step1_case_base(np.random.default_rng(1), theta=0.3, mdp=SAMPLED, max_episodes=2)


@pytest.mark.parametrize("name", list(LEARNERS))
def test_every_learner_takes_a_sampled_mdp_through_its_dict_and_gives_the_same_bytes(
    name, tmp_path
):
    config, run = LEARNERS[name]
    again = type(config).from_dict(json.loads(json.dumps(config.to_dict())))
    assert again == config and again.to_dict()["mdp"] == SAMPLED
    run(config, tmp_path / "a")
    run(again, tmp_path / "b")
    assert folder_digest(tmp_path / "a") == folder_digest(tmp_path / "b")
    other = type(config).from_dict({**config.to_dict(), "mdp": "2009-1"})
    run(other, tmp_path / "c")
    assert folder_digest(tmp_path / "c") != folder_digest(tmp_path / "a")


@pytest.fixture(scope="module")
def sources(tmp_path_factory):
    """A finished step-2 run, evolution run and shielded run on MDP 1, each tiny."""
    tmp = tmp_path_factory.mktemp("sources")
    step2.run(
        step2.ImprovementConfig(theta=0.3, mc_episodes=1, budget_steps=6000 * 3, eval_episodes=1),
        3, tmp / "step2", initial_case_base=_start(),
    )  # fmt: skip
    ev.run(ev.EvolutionConfig(**SMALL_EVO), 3, tmp / "evolution")
    sh.run(sh.ShieldConfig(**SMALL_EVO), 3, tmp / "shield")
    return tmp


def _transfer(artefact, source, out, seed=11):
    config = {"artefact": artefact, "mdps": ["sampled-2009-0", "sampled-2009-1"], "episodes": 1}
    inputs = {} if source is None else {"source": str(source)}
    generalization.compute_transfer(config, seed, out, inputs, None)
    return generalization.load_transfer(out)


def test_every_artefact_flies_the_sampled_mdps_on_the_teacher_s_episodes(sources, tmp_path):
    teacher = _transfer("teacher", None, tmp_path / "teacher")
    assert teacher["returns"].shape == (2, 1) and list(teacher["mdps"]) == [
        "sampled-2009-0", "sampled-2009-1",
    ]  # fmt: skip
    np.testing.assert_array_equal(teacher["assisted"], 1.0)
    runs = {
        "case_base": _transfer("case_base", sources / "step2", tmp_path / "cb"),
        "controller": _transfer("controller", sources / "evolution", tmp_path / "alone"),
        "shielded": _transfer("shielded", sources / "shield", tmp_path / "in"),
    }
    for name, run in runs.items():
        assert list(run["mdps"]) == list(teacher["mdps"]), name
        assert np.all((0 <= run["assisted"]) & (run["assisted"] <= 1)), name
    again = _transfer("case_base", sources / "step2", tmp_path / "cb2")
    assert again["returns"].tobytes() == runs["case_base"]["returns"].tobytes()
    rng = np.random.default_rng(0)
    same = generalization.summarize_transfer([teacher], teacher, rng)
    assert same["cost_median"] == 1.0 and same["cost_per_mdp"] == [1.0, 1.0]
    s = generalization.summarize_transfer(list(runs.values()), teacher, rng)
    assert s["runs"] == 3 and s["episodes"] == 6 and len(s["cost_per_mdp"]) == 2
    assert s["crashed_episodes"] == sum(int(r["crashed"].sum()) for r in runs.values())
    with pytest.raises(ValueError, match="artefact must be one of"):
        _transfer("nothing", None, tmp_path / "x")


def test_the_generalized_units_take_every_source_of_a_plan():
    plan = replicate.plan_units(replicate.PROFILES["smoke"], replicate.ROOT_SEED)
    units = generalization.plan_units(plan, replicate.ROOT_SEED, transfer_mdps=3,
                                      transfer_episodes=1, learn_mdps=2, learn_seeds=1)  # fmt: skip
    names = {u.name for u in units}
    assert "generalized/transfer/teacher" in names
    assert "generalized/transfer/pisrl-literal/seed-0" in names
    assert "generalized/transfer/shield/seed-0" in names
    assert "generalized/learn/evolution/sampled-2009-1/seed-0" in names
    seeds = {u.seed for u in units if u.name.startswith("generalized/transfer/")}
    assert len(seeds) == 1  # every artefact flies the same episodes
    learn = [u for u in units if u.name.startswith("generalized/learn/")]
    assert all(u.config["mdp"].startswith("sampled-2009-") for u in learn)
