"""The plans of the profiles hold a unit of every learner (none silently missing)."""

import pytest

from pisrl.experiments import replicate


@pytest.mark.parametrize(
    "profile", sorted(set(replicate.PROFILES) - set(replicate.SEARCH_PROFILES))
)
def test_every_learner_has_units_in_every_profile(profile):
    units = replicate.plan_units(replicate.PROFILES[profile], replicate.ROOT_SEED)
    kinds = {u.kind for u in units}
    assert {"baseline", "step1", "step2", "evolution", "shield"} <= kinds
    # the re-runs of the search's choices build their own step 1 (D17), like the search's runs,
    # and so do the same choice's runs on the generalized task's sampled MDPs
    own_step1 = ("pisrl_best/", "generalized/learn/pisrl/")
    step2 = [u for u in units if u.kind == "step2" and not u.name.startswith(own_step1)]
    assert all(u.inputs and u.inputs[0].startswith("step1/") for u in step2)


@pytest.mark.parametrize("profile", replicate.SEARCH_PROFILES)
def test_a_search_profile_plans_no_unit_its_study_runs_trials(profile):
    # the study's trials are not units (their number and order are the sampler's); only the
    # validation of the finished study is (planned by pisrl.experiments.search.search_state)
    assert replicate.plan_units(replicate.PROFILES[profile], replicate.ROOT_SEED) == []


@pytest.mark.parametrize(
    ("profile", "runs", "episodes"), [("paper", 10, 5000), ("quick", 3, 5000), ("smoke", 2, 3)]
)
def test_the_journal_experiment_is_planned_at_its_size(profile, runs, episodes):
    units = replicate.plan_units(replicate.PROFILES[profile], replicate.ROOT_SEED)
    jair = [u for u in units if u.name.startswith("jair/")]
    assert {u.kind for u in jair} == {
        "jair_parameters", "jair_step1", "jair_step2", "jair_evolution"}  # fmt: skip
    (params,) = [u for u in jair if u.kind == "jair_parameters"]
    m = replicate.PROFILES[profile].eval_episodes
    assert params.name == "jair/parameters" and params.config["executions"] == m + 1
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


class _FakePlan:
    """What :func:`replicate.estimate` reads of a plan: its units, which are done, and their
    folders (a finished unit's ``timing.json``)."""

    def __init__(self, tmp_path, units, done):
        from pisrl.experiments.pipeline import Unit

        self.units = {n: Unit(kind=k, name=n, compute="m:f", cost=c) for n, (k, c) in units.items()}
        self.done = done
        self.root = tmp_path
        for n, wall in done.items():
            self.folder(n).mkdir(parents=True)
            (self.folder(n) / "timing.json").write_text(f'{{"wall_time_s": {wall}}}')

    def subset(self, names):
        return list(names)

    def is_complete(self, name):
        return name in self.done

    def folder(self, name):
        return self.root / name.replace("/", "~")


def test_the_estimate_takes_the_rate_of_the_nearest_finished_units(tmp_path):
    units = {
        "step2/literal/seed-0": ("step2", 1e6),  # done: 10 µs a step
        "step2/literal/seed-1": ("step2", 1e6),
        "step2/variant/seed-0": ("step2", 2e6),  # no finished unit of its family: its kind's
        "pisrl_best/6M/best/seed-0": ("step2", 1e6),  # done: 40 µs a step
        "pisrl_best/30M/best/seed-0": ("step2", 5e6),  # its group's finished 6M unit
        "pisrl_best/6M/default-bound/seed-0": ("step2", 1e6),
        "shield/envelope/2009-3/seed-0": ("shield", 1e6),  # done: 2 µs a step
        "shield/envelope/2009-4/seed-0": ("shield", 3e6),  # the same family on another MDP
        "shield/safety/seed-0": ("shield", 1e6),  # nothing of its group done: the group's default
    }
    done = {"step2/literal/seed-0": 10.0, "pisrl_best/6M/best/seed-0": 40.0,
            "shield/envelope/2009-3/seed-0": 2.0}  # fmt: skip
    plan = _FakePlan(tmp_path, units, done)
    one = {n: replicate.estimate(plan, [n, *done], 1)["work_s"] for n in units if n not in done}
    assert one["step2/literal/seed-1"] == pytest.approx(10.0)
    # the kind's rate pools its finished units of no group (not pisrl_best's 40 µs a step)
    assert one["step2/variant/seed-0"] == pytest.approx(2e6 * 10e-6)
    assert one["pisrl_best/30M/best/seed-0"] == pytest.approx(5e6 * 40e-6)
    assert one["pisrl_best/6M/default-bound/seed-0"] == pytest.approx(40.0)
    assert one["shield/envelope/2009-4/seed-0"] == pytest.approx(6.0)
    assert one["shield/safety/seed-0"] == pytest.approx(
        1e6 * replicate.SECONDS_PER_STEP_BY_PREFIX["shield/safety"]
    )
    whole = replicate.estimate(plan, list(units), 2)
    assert whole["units"] == 6 and whole["work_s"] == pytest.approx(sum(one.values()))
    assert replicate.rate_family("shield/envelope/2009-3/long/seed-0") == "shield/envelope/*/long"


@pytest.mark.parametrize("profile", ["paper", "quick"])
def test_the_readme_prices_each_profile_as_the_plan_does(profile, tmp_path):
    """The README's cost table is the estimate of an empty cache on two workers (units, steps,
    work, wall), so a change of the plan or of its rates shows here until the README follows."""
    from pathlib import Path

    from pisrl.experiments import figures, pipeline

    readme = (Path(__file__).resolve().parent.parent / "README.md").read_text(encoding="utf-8")
    (line,) = [ln for ln in readme.splitlines() if ln.startswith(f"| `{profile}`")]
    _, _, units, steps, work, wall, _ = (c.strip() for c in line.split("|"))
    plan = pipeline.Plan(replicate.plan_units(replicate.PROFILES[profile], 2012), tmp_path)
    cost = replicate.estimate(plan, list(plan.units), 2)
    mantissa, exp = f"{cost['steps']:.1e}".split("e")
    assert int(units) == cost["units"] == len(plan.units)
    assert steps == f"{mantissa}·10{figures.superscript(int(exp))}"
    assert work == pipeline.format_duration(cost["work_s"])
    assert wall == pipeline.format_duration(cost["wall_s"])
