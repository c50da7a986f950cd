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
from pisrl.experiments import step1, step2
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
