"""The evolutionary comparator of Fig. 10 (pisrl.comparators.evolution): its invariants and its
contract."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pisrl import portable
from pisrl.comparators import evolution as ev
from pisrl.comparators.evolution import EvolutionConfig
from pisrl.sim import helicopter

WIND = helicopter.as_wind("2009-1")

#: From random weights: crashed episodes are short, so 40 000 steps give many generations.
#: Both in the conference configuration (fresh gusts, the luckiest episode kept as the best),
#: which the invariants below are written for; the default's options are tested at the end.
RANDOM = ev.configuration(
    "conference", "random", budget_steps=40_000, eval_episodes=4, checkpoint_every=40
)
#: From the teacher, with 300-step episodes: 200 episodes, about 16 generations of λ = 12.
TEACHER = ev.configuration(
    "conference",
    "teacher",
    structure="baseline",
    budget_steps=60_000,
    episode_steps=300,
    sigma0=0.2,
    eval_episodes=4,
    checkpoint_every=50,
)
#: The default's options and the other searches on TEACHER's short episodes.
COMMON = EvolutionConfig.from_dict({**TEACHER.to_dict(), "gusts": "common", "champion": "mean"})
FULL_CMA = EvolutionConfig.from_dict({**COMMON.to_dict(), "search": "cma", "steps": "relative"})
WINNER = ev.configuration(
    "winner",
    "teacher",
    budget_steps=60_000,
    episode_steps=300,
    eval_episodes=4,
    checkpoint_every=50,
)


def _files(out: Path) -> dict[str, bytes]:
    """Every file a finished run leaves (no checkpoint, no wall time)."""
    assert sorted(p.name for p in out.iterdir()) == sorted((ev.CURVE, ev.BEST, ev.RESULT))
    return {name: (out / name).read_bytes() for name in (ev.CURVE, ev.BEST, ev.RESULT)}


@pytest.fixture(scope="module")
def random_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("random")
    return ev.run(RANDOM, 3, out)


@pytest.fixture(scope="module")
def teacher_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("teacher")
    return ev.run(TEACHER, 5, out)


# ---------------------------------------------------------------------------------------------
# Configuration
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("mdp", "2009-10", "EvolutionConfig.mdp: MDP index must be in"),
        ("start", "scratch", "start must be one of"),
        ("structure", "dense", "structure must be None or one of"),
        ("hidden", -1, r"hidden must be in \[0, 64\]"),
        ("hidden", 1.5, "hidden must be an integer"),
        ("population", 1, r"population must be in \[2, 10000\]"),
        ("population", True, "population must be an integer"),
        ("sigma0", 0.0, r"sigma0 must be in \(0.0, 10.0\]"),
        ("sigma0", math.nan, "sigma0 must be in"),
        ("init_scale", -0.1, "init_scale must be in"),
        ("budget_steps", 0, "budget_steps must be in"),
        ("episode_steps", 6001, r"episode_steps must be in \[1, 6000\]"),
        ("final_episodes", 0, "final_episodes must be in"),
        ("eval_episodes", 0, "eval_episodes must be in"),
        ("checkpoint_every", 0, "checkpoint_every must be in"),
        ("batched", "yes", "batched must be True or False"),
        ("full_altitude", 1, "full_altitude must be True or False"),
        ("gusts", "shared", "gusts must be one of"),
        ("champion", "best", "champion must be one of"),
        ("search", "ga", "search must be one of"),
        ("steps", "log", "steps must be one of"),
        ("step_floor", 0.0, "step_floor must be in"),
        ("ga_elite", 0, "ga_elite must be in"),
        ("ga_blend", 1.5, "ga_blend must be in"),
        ("mirrored", 1, "mirrored must be None, True or False"),
    ],
)
def test_bad_configuration_values_are_rejected_naming_the_parameter(field, value, message):
    with pytest.raises(ValueError, match=message):
        EvolutionConfig(**{field: value})


def test_the_configuration_round_trips_through_json():
    config = EvolutionConfig(start="teacher", hidden=3, population=20, sigma0=0.05)
    text = json.dumps(config.to_dict())
    assert EvolutionConfig.from_dict(json.loads(text)) == config
    with pytest.raises(ValueError, match="unknown EvolutionConfig parameters"):
        EvolutionConfig.from_dict({"lambda": 12})


def test_the_network_is_the_teachers_unless_asked_and_full_from_random_in_the_conference():
    assert EvolutionConfig(start="teacher").network == "baseline"
    assert EvolutionConfig(start="random").network == "baseline"
    assert ev.configuration("conference", "random").network == "full"
    assert ev.configuration("conference", "teacher").network == "baseline"
    assert EvolutionConfig(start="teacher", structure="full").network == "full"


def test_without_a_population_lambda_is_cma_es_default_for_the_number_of_parameters():
    p = EvolutionConfig(integral=None)  # D26's proportional controller
    assert EvolutionConfig(structure="baseline", integral=None).n_params == 9 + 4
    assert EvolutionConfig(structure="baseline", integral=None).lam == 11  # 4 + ⌊3 ln 13⌋
    assert EvolutionConfig(structure="baseline").n_params == 9 + 4 + 4  # D28: four gains
    assert EvolutionConfig(structure="baseline").lam == 12  # 4 + ⌊3 ln 17⌋
    assert EvolutionConfig(structure="full", integral=None).n_params == 48 + 4
    assert EvolutionConfig(structure="full", integral=None).lam == 15  # 4 + ⌊3 ln 52⌋
    assert EvolutionConfig(start="teacher").lam == 6  # the default's population from the teacher
    assert EvolutionConfig(start="random").lam == 12
    assert p.lam == 11
    assert ev.configuration("conference", "teacher").lam == 11
    assert ev.configuration("conference", "random").lam == 15
    assert EvolutionConfig(start="teacher").is_mirrored
    assert not EvolutionConfig(start="random").is_mirrored
    assert not ev.configuration("conference", "teacher").is_mirrored
    assert EvolutionConfig(structure="full", hidden=2, integral=None).n_params == 52 + 2 * (
        12 + 1 + 4
    )


# ---------------------------------------------------------------------------------------------
# The controller
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize(("structure", "hidden"), [("baseline", 0), ("full", 0), ("full", 3)])
def test_the_teacher_start_flies_exactly_like_the_teacher(structure, hidden):
    layout = ev.Layout(structure, hidden)
    theta = layout.teacher(np.random.default_rng(0), 0.5)
    normals = np.random.default_rng(1).standard_normal((3, 6000, 6))
    ours = ev.fly(np.repeat(theta[None], 3, 0), layout, WIND, normals)
    teacher = helicopter.evaluate_linear("2009-1", normals)
    np.testing.assert_allclose(ours.returns, teacher.returns, rtol=1e-9)
    assert not ours.crashed.any()
    split = layout.split(theta)
    np.testing.assert_allclose(split["W"] / helicopter.OBS_BOUNDS, helicopter.TEACHER_W)


def test_a_batch_flies_each_candidate_as_if_alone():
    layout = ev.Layout("full", 2)
    thetas = 0.1 * np.random.default_rng(2).standard_normal((5, layout.size))
    thetas[:, 48 + 3] += 0.23  # collective trim, so that some survive a while
    normals = np.random.default_rng(3).standard_normal((5, 400, 6))
    batch = ev.fly(thetas, layout, WIND, normals)
    for k in range(5):
        assert ev.fly_one(thetas[k], layout, WIND, normals[k]) == (
            batch.returns[k],
            batch.steps[k],
            batch.crashed[k],
        )


# ---------------------------------------------------------------------------------------------
# The search: separable CMA-ES
# ---------------------------------------------------------------------------------------------
def test_sep_cma_es_minimises_a_badly_scaled_quadratic():
    scales = np.array([1.0, 10.0, 100.0, 1000.0])
    es = ev.SepCMA(np.ones(4), 0.5, 8)
    rng = np.random.default_rng(0)
    for _ in range(300):
        z, x = es.ask(rng)
        es.tell(z, -np.sum((scales * x) ** 2, axis=1))
    assert np.all(np.abs(es.mean * scales) < 1e-6)
    assert np.argmax(es.C) == 0 and np.argmin(es.C) == 3  # adapted to the scales


# ---------------------------------------------------------------------------------------------
# A run: invariants
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("which", ["random_run", "teacher_run"])
def test_the_population_size_is_constant(which, request):
    result = request.getfixturevalue(which)
    curve = result.curve()
    lam = result.summary["population"]
    sizes = np.bincount(curve["generation"])
    assert np.all(sizes[:-1] == lam) and 1 <= sizes[-1] <= lam
    for g in range(len(sizes) - 1):
        np.testing.assert_array_equal(curve["candidate"][curve["generation"] == g], np.arange(lam))
    assert len(curve["generation_sigma"]) == result.generations


@pytest.mark.parametrize("which", ["random_run", "teacher_run"])
def test_every_episode_counts_against_the_step_budget(which, request):
    result = request.getfixturevalue(which)
    config = EvolutionConfig.from_dict(result.summary["config"])
    curve = result.curve()
    assert curve["steps"].sum() == result.steps_done >= config.budget_steps
    assert result.steps_done - curve["steps"][-1] < config.budget_steps
    assert result.crashes == curve["crashed"].sum() == len(result.crash_episodes)
    assert np.all(curve["steps"][curve["crashed"]] <= config.episode_steps)
    assert np.all(curve["steps"][~curve["crashed"]] == config.episode_steps)
    assert sum(result.summary["crashes_by_budget_decile"]) == result.crashes


@pytest.mark.parametrize("which", ["random_run", "teacher_run"])
def test_the_best_candidate_is_never_lost(which, request):
    """The kept best is the highest return ever logged, and it flies that return again."""
    result = request.getfixturevalue(which)
    config = EvolutionConfig.from_dict(result.summary["config"])
    curve = result.curve()
    best = result.summary["best"]
    assert best["return"] == curve["returns"].max()
    assert best["episode"] == int(np.argmax(curve["returns"]))
    gusts = np.random.default_rng(np.random.SeedSequence(result.summary["seed"]).spawn(4)[2])
    for _ in range(best["episode"]):
        portable.standard_normal(gusts, (config.episode_steps, 6))
    normals = portable.standard_normal(gusts, (config.episode_steps, 6))
    theta = ev.load_best(result.out_dir)["theta"]
    layout = ev.Layout(config.network, config.hidden, config.integral)
    assert ev.fly_one(theta, layout, WIND, normals)[0] == best["return"]


def test_random_weights_crash_and_the_teacher_start_learns(random_run, teacher_run):
    first = random_run.curve()["crashed"][: random_run.summary["population"]]
    assert first.mean() > 0.5  # random controllers fall out of the sky
    normals = portable.standard_normal(np.random.default_rng(0), (20, TEACHER.episode_steps, 6))
    teacher = helicopter.evaluate_linear("2009-1", normals, steps=TEACHER.episode_steps)
    returns = teacher_run.curve()["returns"]
    two_generations = 2 * teacher_run.summary["population"]
    # learned: the last two generations fly better than the teacher, and than the first two
    assert np.median(returns[-two_generations:]) > np.median(teacher.returns)
    assert np.median(returns[-two_generations:]) > np.median(returns[:two_generations])


# ---------------------------------------------------------------------------------------------
# A run: the learner contract (determinism, batching, resuming)
# ---------------------------------------------------------------------------------------------
def test_the_same_seed_gives_the_same_bytes_and_another_seed_does_not(random_run, tmp_path):
    again = ev.run(RANDOM, 3, tmp_path / "again")
    assert _files(again.out_dir) == _files(random_run.out_dir)
    other = ev.run(RANDOM, 4, tmp_path / "other")
    assert _files(other.out_dir)[ev.CURVE] != _files(random_run.out_dir)[ev.CURVE]


@pytest.mark.parametrize("config", [RANDOM, TEACHER], ids=["random", "teacher"])
def test_batched_and_one_by_one_give_the_same_run(config, tmp_path):
    a = ev.run(EvolutionConfig.from_dict({**config.to_dict(), "batched": True}), 7, tmp_path / "a")
    b = ev.run(EvolutionConfig.from_dict({**config.to_dict(), "batched": False}), 7, tmp_path / "b")
    fa, fb = _files(a.out_dir), _files(b.out_dir)
    assert fa[ev.CURVE] == fb[ev.CURVE] and fa[ev.BEST] == fb[ev.BEST]
    sa, sb = json.loads(fa[ev.RESULT]), json.loads(fb[ev.RESULT])
    assert sa.pop("config")["batched"] and not sb.pop("config")["batched"]
    assert sa == sb


class _Kill(Exception):
    pass


@pytest.mark.parametrize(
    ("config", "kill_at"),
    [(RANDOM, 130), (TEACHER, 77), (COMMON, 77), (FULL_CMA, 77), (WINNER, 77)],
    ids=["random", "teacher", "common", "cma", "winner"],
)
def test_a_killed_and_resumed_run_ends_with_the_bytes_of_an_uninterrupted_one(
    config, kill_at, tmp_path
):
    whole = ev.run(config, 11, tmp_path / "whole")

    def kill(episode, *_):
        if episode == kill_at:
            raise _Kill

    out = tmp_path / "resumed"
    with pytest.raises(_Kill):
        ev.run(config, 11, out, progress=kill)
    assert (out / ev.CHECKPOINT).exists() and not (out / ev.RESULT).exists()
    seen = []
    resumed = ev.run(config, 11, out, progress=lambda e, *_: seen.append(e))
    assert seen[0] > 1  # it resumed from the checkpoint, not from the start
    assert seen[0] <= kill_at
    assert _files(resumed.out_dir) == _files(whole.out_dir)


def test_a_finished_run_is_returned_without_recomputing(teacher_run):
    calls = []
    again = ev.run(TEACHER, 5, teacher_run.out_dir, progress=lambda *a: calls.append(a))
    assert calls == []
    assert again.summary == teacher_run.summary and again.wall_time_s is None
    assert teacher_run.wall_time_s > 0


def test_a_folder_holding_another_run_is_refused(teacher_run):
    with pytest.raises(ValueError, match="different seed"):
        ev.run(TEACHER, 6, teacher_run.out_dir)
    with pytest.raises(ValueError, match="different config"):
        ev.run(RANDOM, 5, teacher_run.out_dir)


def test_progress_is_reported_after_every_episode(tmp_path):
    seen = []
    result = ev.run(TEACHER, 1, tmp_path, progress=lambda *a: seen.append(a))
    episodes, last, crashes, steps_done, budget = zip(*seen, strict=True)
    assert list(episodes) == list(range(1, result.episodes + 1))
    np.testing.assert_array_equal(last, result.curve()["returns"])
    assert crashes[-1] == result.crashes and steps_done[-1] == result.steps_done
    assert set(budget) == {TEACHER.budget_steps}


@settings(max_examples=20, deadline=None)
@given(st.lists(st.integers(1, 999), max_size=50))
def test_crash_deciles_count_every_crash_once(ends):
    deciles = ev.crash_deciles(np.sort(np.array(ends, dtype=np.int64)), 1000)
    assert len(deciles) == 10 and sum(deciles) == len(ends)
    assert deciles[0] == sum(e <= 100 for e in ends)


# ---------------------------------------------------------------------------------------------
# The default's options (common gusts, the final mean as the best controller), full CMA-ES and
# the 2009 winner's design
# ---------------------------------------------------------------------------------------------
def test_the_named_configurations_differ_where_documented():
    default, conference = (
        ev.configuration("default", "teacher"),
        ev.configuration("conference", "teacher"),
    )
    assert default == EvolutionConfig(start="teacher")
    assert (default.gusts, conference.gusts) == ("common", "fresh")
    assert (default.champion, conference.champion) == ("mean", "episode")
    assert ev.configuration("winner", "random").search == "tiny-ga"
    with pytest.raises(ValueError, match="configuration must be one of"):
        ev.configuration("fig10", "teacher")


def test_with_common_gusts_every_candidate_of_a_generation_flies_the_same_gusts(tmp_path):
    result = ev.run(COMMON, 5, tmp_path)
    curve = result.curve()
    lam = result.summary["population"]
    gusts = np.random.default_rng(np.random.SeedSequence(5).spawn(4)[2])
    normals = portable.standard_normal(gusts, (COMMON.episode_steps, 6))  # generation 0's one draw
    es = ev.make_search(COMMON, ev.initial_mean(COMMON, np.random.default_rng(0)))
    _, thetas = es.ask(np.random.default_rng(np.random.SeedSequence(5).spawn(4)[1]))
    layout = ev.Layout(COMMON.network, COMMON.hidden, COMMON.integral)
    flown = [ev.fly_one(t, layout, WIND, normals)[0] for t in thetas]
    np.testing.assert_array_equal(curve["returns"][:lam], flown)
    # the second generation flies the generator's next draw, not the first one again
    assert not np.array_equal(portable.standard_normal(gusts, (COMMON.episode_steps, 6)), normals)


def test_the_mean_champion_is_the_final_mean_and_is_evaluated_as_such(tmp_path):
    result = ev.run(COMMON, 5, tmp_path)
    best = ev.load_best(result.out_dir)
    np.testing.assert_array_equal(best["theta"], best["mean_theta"])
    s = result.summary
    assert s["best"]["controller"] == "mean" and s["best"]["return"] is None
    assert s["best"]["evaluation"] == s["mean_evaluation"]


def _quadratic(x):
    """A rotated, badly scaled quadratic: separable steps cannot follow its valley."""
    a = np.array([[1.0, 0.99], [0.99, 1.0]])
    return -np.einsum("ki,ij,kj->k", x, a, x)


def test_full_cma_es_learns_the_correlation_of_a_rotated_valley():
    es = ev.FullCMA(np.ones(2) * 3.0, 0.5, 8)
    rng = np.random.default_rng(0)
    for _ in range(200):
        z, x = es.ask(rng)
        es.tell(z, _quadratic(x))
    assert np.all(np.abs(es.mean) < 1e-4)
    corr = es.C[0, 1] / math.sqrt(es.C[0, 0] * es.C[1, 1])
    assert corr < -0.9  # the long axis of the valley is (1, −1)


def test_the_tiny_ga_keeps_its_elite_and_changes_the_rest_only_a_little():
    mean = np.linspace(-1.0, 1.0, 6)
    ga = ev.TinyGA(mean, 0.01, 8, elite=2, blend=0.1)
    rng = np.random.default_rng(0)
    z, pop = ga.ask(rng)
    np.testing.assert_array_equal(pop[0], mean)  # the baseline itself is in the seed population
    assert np.all(np.abs(pop[1:] - mean) < 0.1)
    fitness = -np.sum(pop**2, axis=1)
    ga.tell(z, fitness, pop)
    np.testing.assert_array_equal(ga.mean, pop[np.argmax(fitness)])
    _, nxt = ga.ask(rng)
    order = np.argsort(-fitness, kind="stable")
    np.testing.assert_array_equal(nxt[:2], pop[order[:2]])  # the elite, unchanged
    assert np.all(np.min(np.abs(nxt[2:, None, :] - pop[None, :, :]).max(axis=2), axis=1) < 0.3)


@pytest.mark.parametrize("config", [COMMON, FULL_CMA, WINNER], ids=["common", "cma", "winner"])
def test_every_search_learns_from_the_teacher(config, tmp_path):
    result = ev.run(config, 6, tmp_path)
    curve = result.curve()
    lam = result.summary["population"]
    assert np.median(curve["returns"][-2 * lam :]) > np.median(curve["returns"][:lam])


def test_mirrored_sampling_pairs_each_step_with_its_negative():
    es = ev.SepCMA(np.zeros(3), 0.5, 7, mirrored=True)
    z, x = es.ask(np.random.default_rng(1))
    np.testing.assert_array_equal(z[3:6], -z[:3])  # the odd one out is drawn on its own
    np.testing.assert_allclose(x[:3] + x[3:6], 0.0)


def test_integral_action_adds_the_clipped_running_sum_of_each_actions_own_error():
    """D28: per step, I ← clip(I + o_j·Δt / bound_j, ±clip) for the integrated observation j of
    each action, and the action gains K∘I (K = θ's last four values)."""
    rng = np.random.default_rng(3)
    theta = np.concatenate([rng.standard_normal(13), [0.5, -2.0, 1.5, 3.0]])
    integ = np.zeros(4)
    expect = np.zeros(4)
    for _ in range(40):
        obs = 10.0 * rng.standard_normal(12)
        act = np.zeros(4)
        ev.controller_integral(theta, 0.3, obs, integ, act)
        for a, j in enumerate(ev.INTEGRATED_OBS):
            expect[a] = min(max(expect[a] + obs[j] * 0.1 / ev.OBS_BOUNDS[j], -0.3), 0.3)
        np.testing.assert_allclose(integ, expect, rtol=0, atol=1e-15)
        np.testing.assert_allclose(act, theta[-4:] * expect, rtol=0, atol=1e-15)
    assert np.abs(integ).max() == 0.3  # the clip was reached
    before = integ.copy()
    act = np.zeros(4)
    ev.controller_integral(theta, 0.0, 10.0 * np.ones(12), integ, act)  # clip 0: no integral
    assert np.array_equal(integ, before) and not act.any()


def test_the_teacher_start_with_integral_action_flies_exactly_like_the_teacher():
    """K = 0 at the teacher's start: the same episode, to the bit, as the proportional teacher."""
    normals = np.random.default_rng(4).standard_normal((600, 6))
    wind = helicopter.as_wind("2009-1")
    with_k = ev.Layout("baseline", 0, 1.0)
    without = ev.Layout("baseline", 0, None)
    assert with_k.size == without.size + 4
    a = ev.fly_one(with_k.teacher(None, 0.0), with_k, wind, normals)
    b = ev.fly_one(without.teacher(None, 0.0), without, wind, normals)
    assert a == b
    k = with_k.teacher(None, 0.0)
    k[-4:] = [0.0, 0.0, 0.0, 0.05]  # a collective gain on the altitude error changes the flight
    assert ev.fly_one(k, with_k, wind, normals) != b


def test_the_proportional_configurations_keep_their_controller():
    """D26's default, the conference design and the winner's fly no integral action."""
    for name in ("proportional", "conference", "winner"):
        for start in ev.STARTS:
            c = ev.configuration(name, start)
            assert c.integral is None
            assert c.n_params == len(ev.Layout.entries(c.network)) + 4
    assert ev.configuration("proportional", "teacher").initial_sigma == 0.02
    assert EvolutionConfig(start="teacher").initial_sigma == 0.05
    with pytest.raises(ValueError, match="integral"):
        EvolutionConfig(integral=0.0)
