"""The speed goals as ratios to a baseline simulator step, measured in one run.

A baseline simulator step is one step of ``helicopter.rollout("baseline", ...)`` (the teacher
flying a noisy 6000-step episode). Each benchmark below times its own work and, interleaved with
it, baseline episodes, so that a loaded machine slows both alike; the ratio is in
``extra_info["ratio_to_baseline_step"]`` (and printed with ``-s``). Goals:

* one Fig. 6 learning step ≤ 8 baseline steps, at a 40 000–50 000-case base (θ = 0.141 and
  θ = 0.3), σ = 9·10⁻³ per step, updates and Fig. 4 on (μ below the size the base reaches, so
  the hard cap deletes; Θ wide enough that many episodes update), over whole episodes (index
  upkeep and management included); and at θ = 0.3 also in the journal's configuration (D19
  least-frequently-used management down to η = 49 735, D20 Θ = 5 % of the best return), where
  few episodes pass test (d) and the base stays below η, so the step is mostly retrieval;
* one step of the step-1 case-base policy (evaluation) ≤ 3 baseline steps at 50 000 cases
  (with the kd-tree, and with the θ-cell lists of a long evaluation);
* an evolutionary run of 30 000 000 steps ≤ 60 s on one core (projected from a shorter run).

Beside them, no goal: one query (the safety test) of the kd-tree and of the θ-cell lists at
10 000, 40 000 and 80 000 cases, and one change (an insertion or a deletion) of the case base.

    nox -s bench -- tests/bench/test_bench_ratios.py -s
"""

from __future__ import annotations

import time

import numba
import numpy as np
import pytest

from pisrl.algorithm import casebase as cbm
from pisrl.algorithm import casebase_cells as cells
from pisrl.algorithm import fig5_montecarlo as montecarlo
from pisrl.algorithm.casebase import CaseBase
from pisrl.algorithm.fig6_improvement import EpisodeBuffers, learning_episode
from pisrl.comparators import evolution as ev
from pisrl.experiments import evaluation
from pisrl.experiments.step1 import step1_case_base
from pisrl.experiments.step2 import ImprovementConfig
from pisrl.sim import helicopter
from pisrl.sim.helicopter import EPISODE_STEPS
from pisrl.sim.teacher import teacher

pytestmark = pytest.mark.bench

MDP = "2009-1"


class Baseline:
    """Times baseline episodes beside the work measured (the denominator of every ratio)."""

    def __init__(self):
        self.normals = np.random.default_rng(0).standard_normal((EPISODE_STEPS, 6))
        helicopter.rollout("baseline", MDP, self.normals)  # compiled, wind table cached
        self.seconds = 0.0
        self.steps = 0

    def episode(self) -> None:
        t = time.perf_counter()
        helicopter.rollout("baseline", MDP, self.normals)
        self.seconds += time.perf_counter() - t
        self.steps += EPISODE_STEPS

    @property
    def per_step(self) -> float:
        return self.seconds / self.steps


def _report(benchmark, name: str, per_step: float, baseline: Baseline, **extra) -> float:
    ratio = per_step / baseline.per_step
    benchmark.extra_info.update(
        us_per_step=round(per_step * 1e6, 3),
        baseline_us_per_step=round(baseline.per_step * 1e6, 3),
        ratio_to_baseline_step=round(ratio, 2),
        **extra,
    )
    print(
        f"\n{name}: {per_step * 1e6:.2f} µs per step, baseline {baseline.per_step * 1e6:.2f} µs"
        f" -> ratio {ratio:.2f} {extra}"
    )
    return ratio


def _grown(cb: CaseBase, size: int, seed: int) -> CaseBase:
    """``cb`` with cases added up to ``size``: states the baseline visits (fresh seeded
    episodes) with the teacher's executed action, as Fig. 3 would add them."""
    rng = np.random.default_rng(seed)
    extra = []
    while sum(len(x) for x in extra) < size - len(cb):
        extra.append(helicopter.rollout_seeded("baseline", MDP, rng).observations[:-1])
    states = np.concatenate(extra)[: size - len(cb)]
    actions = np.clip(teacher(states), -1.0, 1.0)
    out = cb.copy()
    out.reserve(len(states))
    first = int(cb.last_used.max()) if len(cb) else 0
    for s, a in zip(states, actions, strict=True):
        out.add(s, a, 0.0, first)
    return out


@pytest.fixture(scope="module")
def step2_starts() -> dict[float, tuple[CaseBase, float]]:
    """Step-2 starting case bases with their Fig. 5 values and the best Monte Carlo return (the
    start of maxTotalRwEpisode, D6): step 1 at θ = 0.141 (≈ 41 000 cases) and at θ = 0.3 grown
    to 45 000 cases."""
    out = {}
    for theta in (0.141, 0.3):
        cb = step1_case_base(np.random.default_rng(0), theta=theta)
        if len(cb) < 40_000:
            cb = _grown(cb, 45_000, 1)
        mc = montecarlo.monte_carlo_values(
            cb,
            theta=theta,
            episodes=10,
            rng=np.random.default_rng(1),
            first_episode=int(cb.last_used.max()) + 1,
        )
        out[theta] = (cb, mc.best_return)
    return out


@pytest.mark.parametrize("theta,journal", [(0.141, False), (0.3, False), (0.3, True)])
def test_a_learning_step(benchmark, step2_starts, theta, journal):
    """Fig. 6 over whole episodes: the ratio of a learning step to a baseline step (goal ≤ 4).
    ``journal``: the journal's configuration at θ = 0.3 (D19 least-frequently-used removal down
    to η = 49 735, D20 Θ = 5 % of the best return)."""
    start, best = step2_starts[theta]
    assert 40_000 <= len(start) <= 50_000
    if journal:
        config = ImprovementConfig(
            theta=theta, sigma=9e-3, management="lfu", eta=49_735, Theta_relative=0.05
        )
    else:
        # Θ widened from 1825 so that test (d) passes in most episodes at both θ (at θ = 0.3 the
        # noisy episodes return ≈ 7000 less than the best Monte Carlo episode): the costly case,
        # with additions, replacements, Fig. 4 deletions and an index rebuild in most episodes.
        config = ImprovementConfig(theta=theta, sigma=9e-3, Theta=10_000.0, mu=len(start) + 2_000)
    baseline = Baseline()
    cb = start.copy()
    if journal:
        cb.track_uses = True  # D18, as step 2 switches it on for the journal's management
    rng = np.random.default_rng(3)
    buffers = EpisodeBuffers()
    run = {"episode": int(cb.last_used.max()) + 1, "best": best, "seconds": 0.0, "steps": 0}
    counts = {"updated": 0, "added": 0, "deleted": 0, "episodes": 0}

    def episode():
        gusts = rng.standard_normal((EPISODE_STEPS, 6))
        explore = rng.standard_normal((EPISODE_STEPS, 4))
        t = time.perf_counter()
        out = learning_episode(cb, config, run["best"], run["episode"], gusts, explore, buffers)
        run["seconds"] += time.perf_counter() - t
        run["steps"] += int(out.steps)
        run["episode"] += 1
        run["best"] = float(out.max_total_reward)
        counts["updated"] += int(out.updated)
        counts["added"] += int(out.added)
        counts["deleted"] += int(out.deleted)
        counts["episodes"] += 1
        baseline.episode()

    episode()  # compile
    run["seconds"] = run["steps"] = 0
    for k in counts:
        counts[k] = 0
    benchmark.pedantic(episode, rounds=20, iterations=1)
    assert counts["updated"] > 0  # updates did run
    if not journal:  # (the journal's η is above the base's size: LFU deletes once it is reached)
        assert counts["deleted"] > 0  # Fig. 4 did run
    _report(
        benchmark,
        f"learning step θ={theta}" + (" (journal: LFU, η = 49 735, Θ 5 %)" if journal else ""),
        run["seconds"] / run["steps"],
        baseline,
        case_base_size=len(cb),
        **counts,
    )


@pytest.mark.parametrize("kind", ["tree", "cells"])
def test_a_case_base_policy_step(benchmark, step2_starts, kind):
    """Step 1's case-base policy at 50 000 cases (evaluation): the ratio (goal ≤ 3), with the
    kd-tree or, as in a long evaluation, the θ-cell lists built beforehand (their build is
    reported apart)."""
    cb = _grown(step2_starts[0.141][0], 50_000, 2)
    normals = evaluation.episode_normals(99, 1)
    extra = {}
    if kind == "cells":
        t = time.perf_counter()
        cb.fast_data(0.141)
        extra["build_ms"] = round((time.perf_counter() - t) * 1e3, 1)
    baseline = Baseline()
    run = {"seconds": 0.0, "steps": 0}

    def episode():
        t = time.perf_counter()
        res = evaluation.evaluate(cb, 0.141, "case_base", normals)
        run["seconds"] += time.perf_counter() - t
        run["steps"] += int(res.steps[0])
        baseline.episode()
        return res

    res = episode()
    run["seconds"] = run["steps"] = 0
    benchmark.pedantic(episode, rounds=20, iterations=1)
    _report(
        benchmark,
        f"case-base policy step (50 000 cases, {kind})",
        run["seconds"] / run["steps"],
        baseline,
        case_base_size=len(cb),
        teacher_fraction=float(res.teacher_fraction[0]),
        **extra,
    )


def test_an_evolutionary_run(benchmark, tmp_path_factory):
    """A teacher-started evolutionary run of 3 000 000 steps on one core, projected to
    30 000 000 (goal ≤ 60 s); the ratio of its step to a baseline step (60 s / 3·10⁷ steps is
    2 µs a step)."""
    base = ev.FIG10_CONFIGS["teacher"]
    config = type(base)(**{**base.__dict__, "budget_steps": 3_000_000, "eval_episodes": 1})
    baseline = Baseline()
    run = {}

    def whole_run():
        t = time.perf_counter()
        result = ev.run(config, 0, tmp_path_factory.mktemp("evolution"))
        run["seconds"] = time.perf_counter() - t
        run["steps"] = int(result.steps_done) + EPISODE_STEPS * config.eval_episodes
        for _ in range(20):
            baseline.episode()

    benchmark.pedantic(whole_run, rounds=1, iterations=1)
    per_step = run["seconds"] / run["steps"]
    _report(
        benchmark,
        "evolutionary run",
        per_step,
        baseline,
        projected_30M_steps_s=round(per_step * 30_000_000, 1),
    )


# --------------------------------------------------------------------------------------------
# The index: queries of the tree and of the θ-cell lists, insertions and deletions
# --------------------------------------------------------------------------------------------
@numba.njit
def _queries(data, states, theta):
    acc = 0
    for k in range(states.shape[0]):
        slot, _ = cbm.nearest_within(data, states[k], theta)
        acc += slot
    return acc


@numba.njit
def _changes(data, states, actions):
    """One deletion (the oldest case) and one addition (a visited state) per row."""
    for k in range(states.shape[0]):
        cbm.delete_slot(data, cbm.least_recently_used(data))
        cbm.add_case(data, states[k], actions[k], 0.0, 10**6 + k)


@pytest.fixture(scope="module")
def sized_case_bases(step2_starts) -> dict[int, CaseBase]:
    """Step-1 case bases (θ = 0.141) of 10 000, 40 000 and 80 000 cases: the first cases of step
    1's, that one, and it grown with states the baseline visits."""
    start = step2_starts[0.141][0]
    n = len(start)
    return {
        10_000: CaseBase.from_arrays(start.states[:10_000], start.actions[:10_000]),
        40_000: CaseBase.from_arrays(start.states[: min(n, 40_000)], start.actions[:40_000]),
        80_000: _grown(start, 80_000, 4),
    }


@pytest.mark.parametrize("size", [10_000, 40_000, 80_000])
@pytest.mark.parametrize("kind", ["tree", "cells"])
def test_a_query(benchmark, sized_case_bases, size, kind):
    """One safety test (nearest case within θ = 0.141) on the states the case-base policy
    visits (two episodes), by the kd-tree or by the θ-cell lists (their build reported apart)."""
    cb = sized_case_bases[size].copy()
    theta = 0.141
    normals = evaluation.episode_normals(5, 2)
    states = np.concatenate(
        [evaluation.trace_episode(cb, theta, "case_base", normals[e]).observations for e in (0, 1)]
    )
    extra = {"case_base_size": len(cb)}
    if kind == "cells":
        t = time.perf_counter()
        data = cb.fast_data(theta)
        extra["build_ms"] = round((time.perf_counter() - t) * 1e3, 1)
        extra["megabytes"] = round(cells.nbytes(cb._cells) / 1e6, 1)
        extra["entries_per_case"] = round(cb._cells["cell_meta"][cells.C_ENTRIES] / len(cb), 1)
    else:
        data = cb.data
    baseline = Baseline()
    run = {"seconds": 0.0, "queries": 0}

    def queries():
        t = time.perf_counter()
        _queries(data, states, theta)
        run["seconds"] += time.perf_counter() - t
        run["queries"] += len(states)
        baseline.episode()

    queries()
    run["seconds"] = run["queries"] = 0
    benchmark.pedantic(queries, rounds=10, iterations=1)
    _report(benchmark, f"query ({kind}, {len(cb)} cases)", run["seconds"] / run["queries"],
            baseline, **extra)  # fmt: skip


def test_an_insertion_and_a_deletion(benchmark, sized_case_bases):
    """One deletion (least recently used) and one addition (with the rebuild check) at
    40 000 cases: the cost of a change of the case base, per change."""
    cb = sized_case_bases[40_000].copy()
    rng = np.random.default_rng(6)
    states = np.concatenate(
        [helicopter.rollout_seeded("baseline", MDP, rng).observations[:-1] for _ in range(2)]
    )
    actions = np.clip(teacher(states), -1.0, 1.0)
    cb.reserve(len(states))
    baseline = Baseline()
    run = {"seconds": 0.0, "changes": 0, "row": 0}
    per_round = 1000

    def changes():
        lo = run["row"]
        t = time.perf_counter()
        _changes(cb.data, states[lo : lo + per_round], actions[lo : lo + per_round])
        run["seconds"] += time.perf_counter() - t
        run["changes"] += 2 * per_round
        run["row"] += per_round
        baseline.episode()

    changes()
    run["seconds"] = run["changes"] = 0
    benchmark.pedantic(changes, rounds=10, iterations=1)
    _report(benchmark, "a change (an insertion or a deletion, 40 000 cases)",
            run["seconds"] / run["changes"], baseline, case_base_size=len(cb))  # fmt: skip
