"""Where the time of one Fig. 6 learning step goes (a profile, not a test).

Measures, in one process run, a step-2 learning step (``learning_episode`` of
:mod:`pisrl.algorithm.fig6_improvement`, as :mod:`pisrl.experiments.step2` calls it episode after
episode) on the step-1 case base at θ = 0.141 (≈ 41 000 cases) with the configuration of
``tests/bench/test_bench_ratios.py::test_a_learning_step[0.141-False]`` (σ = 9·10⁻³, Θ = 10 000,
μ = start size + 2000: updates, additions, Fig. 4 deletions in most episodes), split into

1. the bare simulator step: ``control_step_table`` + ``step_reward`` + ``observe`` replaying the
   episode's executed actions on its gusts (the same trajectory: the returns are checked equal);
2. the safety test: ``nearest_within`` at θ on the states the episode visited, in order, on a copy
   of the case base as it was before the episode (the same answers: checked); beside it the
   known and the unknown steps' queries, each subset queried apart in episode order;
3. the rest of the per-step loop: the episode with test (d) forced to fail (a huge
   maxTotalRwEpisode, the same trajectory) minus (1) and (2); of it, the teacher on the unknown
   steps and the Python wrapper's checks are timed apart;
4. the end-of-episode upkeep: the full episode minus the no-update one; of it, Fig. 6 (d)'s
   replacements/additions and Fig. 4 (``delete_unused``) by a replica of the (d) loop run with and
   without Fig. 4 (checked to leave the case base the full episode leaves), and ``settle_index``
   (the tree's rebuild when stale) timed apart — all per episode divided by its steps;
5. Fig. 5's Monte Carlo phase, which runs once per learning run (not per episode): its cost per
   Monte Carlo step and spread over the run's learning steps.

Beside them: the per-episode work of ``step2.run`` outside ``learning_episode`` (its portable
normals; a checkpoint every 50 episodes) and the benchmark's denominator, a teacher
("baseline") rollout step. Every part is µs per learning step and a multiple of the bare
simulator step (1) of the same run; the measurements of each episode are interleaved so that a
loaded machine slows them alike. The case bases are the benchmark's fixture ``step2_starts``
(imported; it also builds the θ = 0.3 one), its ``Baseline`` and ``_queries`` are reused.

Run (single-threaded, a minute or two)::

    cd /work/wt-refactor && NUMBA_NUM_THREADS=1 PYTHONPATH=$PWD \\
        python tests/bench/profile_learning_step.py [episodes]
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numba
import numpy as np

from pisrl import portable
from pisrl.algorithm import casebase_index as index
from pisrl.algorithm import fig4_management as management
from pisrl.algorithm import fig5_montecarlo as montecarlo
from pisrl.algorithm.casebase import (
    append_case,
    check_helicopter_case_base,
    is_live,
    replace_case,
    settle_index,
)
from pisrl.algorithm.fig6_improvement import (
    EpisodeBuffers,
    check_episode_normals,
    learning_episode,
    theta_threshold,
)
from pisrl.experiments.step2 import ImprovementConfig
from pisrl.sim import helicopter
from pisrl.sim.helicopter import (
    ACTION_SIZE,
    EPISODE_STEPS,
    OBS_SIZE,
    STATE_SIZE,
    control_step_table,
    observe,
    start_episode,
    step_reward,
)
from pisrl.sim.teacher import teacher_action
from tests.bench.test_bench_ratios import Baseline, _queries, step2_starts

THETA = 0.141


def _fixture(fixture):
    """The value of a pytest fixture without pytest (the function under the decorator)."""
    unwrap = getattr(fixture, "_get_wrapped_function", None)
    return (unwrap() if unwrap is not None else getattr(fixture, "__wrapped__", fixture))()


@numba.njit
def _simulate(actions, gusts, steps, table, full_altitude):
    """The bare simulator over ``steps`` steps of given actions; returns the return."""
    state = np.zeros(STATE_SIZE)
    obs = np.zeros(OBS_SIZE)
    start_episode(state, obs)
    total = 0.0
    for k in range(steps):
        crashed = control_step_table(state, k, actions[k], gusts[k], table, full_altitude)
        total += step_reward(state, k + 1, crashed)
        observe(state, obs)
        if crashed:
            break
    return total


@numba.njit
def _teacher(obs, slots, steps):
    """The teacher's action in every unknown state of the episode (slot −1)."""
    action = np.zeros(ACTION_SIZE)
    acc = 0.0
    for k in range(steps):
        if slots[k] < 0:
            teacher_action(obs[k], action)
            acc += action[0]
    return acc


@numba.njit
def _update(data, steps, state, action, value, reward, slot, cid, gamma, alpha, episode, mu, phi,
            hard_cap, manage):  # fmt: skip
    """Fig. 6 (d) after a passed test, as ``improvement_episode`` runs it with the defaults
    (δ-mask, positive-δ value update, Fig. 4), without the final ``settle_index``; ``manage``
    False skips Fig. 4. Returns (replaced, added, deleted)."""
    replaced = 0
    added = 0
    deleted = 0
    for i in range(steps):
        v_next = value[i + 1] if i + 1 < steps else 0.0
        u = slot[i]
        if u >= 0 and is_live(data, u, cid[i]):
            delta = reward[i] + gamma * v_next - data.values[u]
            if delta > 0.0:
                replace_case(data, u, action[i], data.values[u] + alpha * delta, episode)
                replaced += 1
        else:
            append_case(data, state[i], action[i], value[i], episode)
            added += 1
            if manage:
                deleted += management.delete_unused(data, episode, mu, phi, hard_cap)
    return replaced, added, deleted


def _wrapper_checks(cb, config, best, gusts, explore, buffers):
    """The Python work ``learning_episode`` does around its kernel (checks, reserve, Θ, σ, wind)."""
    check_helicopter_case_base(cb, deep=False)
    gusts, explore = check_episode_normals(gusts, explore)
    EpisodeBuffers.for_episode(buffers, gusts.shape[0])
    wind = helicopter.as_wind(config.mdp)
    cb.reserve(gusts.shape[0] + 1)
    theta_threshold(config, best)
    config.sigma_vector  # noqa: B018
    helicopter.cached_wind_table(wind)


def main(episodes: int = 30) -> None:
    t_setup = time.perf_counter()
    start, best_mc = _fixture(step2_starts)[THETA]
    setup_s = time.perf_counter() - t_setup
    config = ImprovementConfig(theta=THETA, sigma=9e-3, Theta=10_000.0, mu=len(start) + 2_000)
    table = helicopter.cached_wind_table(helicopter.as_wind(config.mdp))
    baseline = Baseline()
    cb = start.copy()
    rng = np.random.default_rng(3)
    normals_rng = np.random.default_rng(4)
    buf, buf2 = EpisodeBuffers(), EpisodeBuffers()
    run = {"episode": int(cb.last_used.max()) + 1, "best": best_mc}
    keys = ("full", "noupd", "sim", "query", "q_known", "q_unknown", "teacher", "wrapper",
            "d_mgmt", "d_nomgmt", "settle", "normals", "baseline")  # fmt: skip
    T = dict.fromkeys(keys, 0.0)
    C = {"steps": 0, "updated": 0, "replaced": 0, "added": 0, "deleted": 0, "teacher": 0,
         "rebuilds_full": 0, "rebuilds_settle": 0}  # fmt: skip

    def one(record: bool) -> None:
        ep = run["episode"]
        gusts = rng.standard_normal((EPISODE_STEPS, 6))
        explore = rng.standard_normal((EPISODE_STEPS, 4))
        pre, pre_q = cb.copy(), cb.copy()
        t = {}
        # the learning step as the benchmark measures it: the whole learning_episode
        r0 = int(cb.data.tree_meta[index.T_REBUILDS])
        t0 = time.perf_counter()
        out = learning_episode(cb, config, run["best"], ep, gusts, explore, buf)
        t["full"] = time.perf_counter() - t0
        rebuilds_full = int(cb.data.tree_meta[index.T_REBUILDS]) - r0
        n = int(out.steps)
        # the same episode with test (d) failing: the per-step loop only
        t0 = time.perf_counter()
        out2 = learning_episode(pre, config, 1e18, ep, gusts, explore, buf2)
        t["noupd"] = time.perf_counter() - t0
        assert out2.steps == n and out2.total_reward == out.total_reward and not out2.updated
        assert np.array_equal(buf.slot[:n], buf2.slot[:n])
        # (1) the bare simulator on the executed actions
        t0 = time.perf_counter()
        total = _simulate(buf.action, gusts, n, table, config.full_altitude)
        t["sim"] = time.perf_counter() - t0
        assert total == out.total_reward, (total, out.total_reward)
        # (2) the safety test on the visited states, on the case base before the episode
        t0 = time.perf_counter()
        acc = _queries(pre_q.data, buf.obs[:n], THETA)
        t["query"] = time.perf_counter() - t0
        assert acc == int(buf.slot[:n].sum())
        known = buf.slot[:n] >= 0  # the same queries split by their answer, each subset in order
        for key, rows in (("q_known", buf.obs[:n][known]), ("q_unknown", buf.obs[:n][~known])):
            t0 = time.perf_counter()
            _queries(pre_q.data, rows, THETA)
            t[key] = time.perf_counter() - t0
        # (3) of the rest: the teacher on the unknown steps, the wrapper's Python checks
        t0 = time.perf_counter()
        _teacher(buf.obs, buf.slot, n)
        t["teacher"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        _wrapper_checks(pre_q, config, run["best"], gusts, explore, buf2)
        t["wrapper"] = time.perf_counter() - t0
        # (4) Fig. 6 (d) with and without Fig. 4, then the settle, from the no-update end state
        upd = (buf.state, buf.action, buf.value, buf.reward, buf.slot, buf.id)
        par = (config.gamma, config.alpha, ep, config.mu, config.phi, config.hard_cap)
        t["d_mgmt"] = t["d_nomgmt"] = t["settle"] = 0.0
        rebuilds_settle = 0
        if out.updated:
            a, b = pre.copy(), pre.copy()
            t0 = time.perf_counter()
            counts = _update(a.data, n, *upd, *par, True)
            t["d_mgmt"] = time.perf_counter() - t0
            r0 = int(a.data.tree_meta[index.T_REBUILDS])
            t0 = time.perf_counter()
            settle_index(a.data)
            t["settle"] = time.perf_counter() - t0
            rebuilds_settle = int(a.data.tree_meta[index.T_REBUILDS]) - r0
            assert counts == (out.replaced, out.added, out.deleted) and a == cb
            t0 = time.perf_counter()
            _update(b.data, n, *upd, *par, False)
            t["d_nomgmt"] = time.perf_counter() - t0
        # step2.run's own per-episode draw of the normals (portable, not in learning_episode)
        t0 = time.perf_counter()
        portable.standard_normal(normals_rng, (EPISODE_STEPS, 6))
        portable.standard_normal(normals_rng, (EPISODE_STEPS, ACTION_SIZE))
        t["normals"] = time.perf_counter() - t0
        b0 = baseline.seconds
        baseline.episode()
        t["baseline"] = baseline.seconds - b0
        run["episode"] += 1
        run["best"] = float(out.max_total_reward)
        if record:
            for k in keys:
                T[k] += t[k]
            C["steps"] += n
            C["updated"] += int(out.updated)
            C["replaced"] += int(out.replaced)
            C["added"] += int(out.added)
            C["deleted"] += int(out.deleted)
            C["teacher"] += int(out.teacher_steps)
            C["rebuilds_full"] += rebuilds_full
            C["rebuilds_settle"] += rebuilds_settle

    one(False)  # compile and warm up every kernel
    for _ in range(episodes):
        one(True)

    # (5) Fig. 5, once per learning run; a checkpoint (case base saved) every 50 episodes
    mc_cb = cb.copy()
    t0 = time.perf_counter()
    mc = montecarlo.monte_carlo_values(
        mc_cb, theta=THETA, episodes=config.mc_episodes, rng=np.random.default_rng(1),
        first_episode=run["episode"],
    )  # fmt: skip
    mc_s = time.perf_counter() - t0
    mc_steps = int(mc.steps.sum())
    with tempfile.TemporaryDirectory() as tmp:
        cb.save(Path(tmp) / "warm.npz")
        t0 = time.perf_counter()
        cb.save(Path(tmp) / "case_base.npz")
        save_s = time.perf_counter() - t0

    steps = C["steps"]
    us = {k: T[k] / steps * 1e6 for k in keys}
    sim = us["sim"]
    learning_steps = config.budget_steps - mc_steps
    rest = us["noupd"] - us["sim"] - us["query"]
    upkeep = us["full"] - us["noupd"]
    rows = [
        ("learning step (learning_episode, whole)", us["full"]),
        ("(1) bare simulator step", sim),
        ("(2) nearest_within, visited states", us["query"]),
        ("    of it: known steps (subset in order)", us["q_known"]),
        ("    of it: unknown steps (subset in order)", us["q_unknown"]),
        ("(3) rest of the per-step loop", rest),
        ("    of it: teacher on unknown steps", us["teacher"]),
        ("    of it: Python wrapper checks", us["wrapper"]),
        ("    of it: noise, records, marks (residual)", rest - us["teacher"] - us["wrapper"]),
        ("(4) end-of-episode upkeep", upkeep),
        ("    Fig. 6 (d) replace/add (replica)", us["d_nomgmt"]),
        ("    Fig. 4 delete_unused (replica diff)", us["d_mgmt"] - us["d_nomgmt"]),
        ("    settle_index (rebuilds)", us["settle"]),
        ("(5) Fig. 5 MC, once per run, spread", mc_s / learning_steps * 1e6),
        ("    (per MC step)", mc_s / mc_steps * 1e6),
        ("outside: step2.run normals", us["normals"]),
        ("outside: checkpoint save / 50 episodes", save_s / (50 * EPISODE_STEPS) * 1e6),
        ("baseline rollout step (bench denominator)", us["baseline"]),
    ]
    print(f"setup (fixture step2_starts, both θ): {setup_s:.1f} s")
    print(
        f"case base {len(start)} -> {len(cb)} cases, {episodes} episodes, {steps} steps, "
        f"updated {C['updated']}, replaced {C['replaced']}, added {C['added']}, "
        f"deleted {C['deleted']}, teacher steps {C['teacher'] / steps:.1%}, tree rebuilds "
        f"{C['rebuilds_full']} (full runs) / {C['rebuilds_settle']} (replica settles)"
    )
    nk = C["steps"] - C["teacher"]
    print(
        f"per query: known {T['q_known'] / nk * 1e6:.2f} µs, unknown "
        f"{T['q_unknown'] / C['teacher'] * 1e6:.2f} µs"
    )
    print(f"{'part':46s} {'µs/step':>9s} {'× sim':>7s}")
    for name, v in rows:
        print(f"{name:46s} {v:9.3f} {v / sim:7.2f}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 30)
