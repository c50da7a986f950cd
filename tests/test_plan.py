"""The plans of the profiles hold a unit of every learner (none silently missing)."""

import pytest

from pisrl.experiments import replicate


@pytest.mark.parametrize("profile", sorted(set(replicate.PROFILES) - {"search"}))
def test_every_learner_has_units_in_every_profile(profile):
    units = replicate.plan_units(replicate.PROFILES[profile], replicate.ROOT_SEED)
    kinds = {u.kind for u in units}
    assert {"baseline", "step1", "step2", "evolution", "shield"} <= kinds
    # the re-runs of the search's choices build their own step 1 (D17), like the search's runs
    step2 = [u for u in units if u.kind == "step2" and not u.name.startswith("pisrl_best/")]
    assert all(u.inputs and u.inputs[0].startswith("step1/") for u in step2)


def test_the_search_profile_plans_its_first_stage_only_without_results():
    units = replicate.plan_units(replicate.PROFILES["search"], replicate.ROOT_SEED)
    assert units and all(u.name.startswith("search/s0/") and u.kind == "step2" for u in units)


@pytest.mark.parametrize(
    ("profile", "runs", "episodes"), [("paper", 10, 5000), ("quick", 3, 5000), ("smoke", 2, 3)]
)
def test_the_journal_experiment_is_planned_at_its_size(profile, runs, episodes):
    units = replicate.plan_units(replicate.PROFILES[profile], replicate.ROOT_SEED)
    jair = [u for u in units if u.name.startswith("jair/")]
    assert {u.kind for u in jair} == {"jair_step1", "jair_step2", "jair_evolution"}
    assert not [u for u in units if u.kind.startswith("jair") and not u.name.startswith("jair/")]
    step2 = [u for u in jair if u.kind == "jair_step2"]
    assert sorted({u.config["sigma"] for u in step2}) == [0.0, 9e-5, 9e-4, 9e-3, 9e-2]
    assert len(step2) == 5 * runs
    for u in step2:
        c = u.config
        assert (c["theta"], c["eta"], c["management"], c["Theta_relative"]) == (
            0.3,
            49_735,
            "lfu",
            0.05,
        )
        assert c["budget_episodes"] == episodes and c["noise"] == "per_step"
        assert u.inputs == (f"jair/step1/{u.name.rsplit('/', 1)[1]}",)
    s1 = [u for u in jair if u.kind == "jair_step1"]
    assert len(s1) == runs and all(u.config["theta"] == 0.3 for u in s1)
    evo = [u for u in jair if u.kind == "jair_evolution"]
    assert len(evo) == runs and all(u.config["budget_steps"] == episodes * 6000 for u in evo)
    # every risk level of run r flies the same gusts; runs differ
    seeds = {u.name.rsplit("/", 1)[1]: set() for u in step2}
    for u in step2:
        seeds[u.name.rsplit("/", 1)[1]].add(u.seed)
    assert all(len(s) == 1 for s in seeds.values()) and len(set.union(*seeds.values())) == runs


def test_figures_21_and_22_read_only_the_journal_units():
    units = replicate.plan_units(replicate.PROFILES["smoke"], replicate.ROOT_SEED)
    for fid, prefixes in (("21", ("jair/",)), ("22", ("jair/", "risk_sensitive/"))):
        wanted = {u.name for u in units if replicate.FIGURES[fid].needs(u.name)}
        assert wanted and all(n.startswith(prefixes) for n in wanted)
        assert {p for n in wanted for p in prefixes if n.startswith(p)} == set(prefixes)
    for fid, fig in replicate.FIGURES.items():
        if fid not in ("21", "22"):
            assert not any(fig.needs(u.name) for u in units if u.name.startswith("jair/"))
