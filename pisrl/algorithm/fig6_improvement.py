"""Fig. 6 with Eq. 2 — safe policy improvement (step 2 of PI-SRL), and the learning run.

Per episode (the paper's Fig. 6, restated in ``docs/figures/fig06.md``; search for
``Fig. 6 (a)`` … ``Fig. 6 (d)`` in :func:`improvement_episode`):

* **(a)** listCasesEpisode ← ∅, totalRwEpisode ← 0.
* **(b)** at each step k, the nearest case ⟨s, a, V⟩ to s_k (Eq. 1). *Known* (distance < θ): draw
  a_k from the Gaussian of Eq. 2, mean a, standard deviation σ per action dimension, and record
  ⟨s, a_k, V⟩ — the stored state s. *Unknown*: the teacher acts, a_k = f(s_k), and the new case is
  ⟨s_k, a_k, 0⟩. Execute a_k (the simulator clips it to [−1, 1]; the clipped, executed action is
  what is recorded), totalRwEpisode += r(s_k, a_k).
* **(c)** every recorded case whose state is not in CB gets V ← the sum of the rewards from its
  step to the end of the episode, the terminal reward included.
* **(d)** if totalRwEpisode > maxTotalRwEpisode − Θ: raise maxTotalRwEpisode if exceeded; then for
  each recorded case cᵢ in order: if sᵢ is the state of a case u ∈ CB, δ = rᵢ + γ·V(sᵢ₊₁) − V(u)
  and, when δ > 0, u's action ← aᵢ and V(u) ← V(u) + α·δ; otherwise add cᵢ to CB and run the
  management routine (Fig. 4).

Eq. 2: π(s_t, a'_t) = exp(−(a'_t − a_t)² / 2σ²) / (√(2π)·σ), per action dimension.

Decisions (all of them, with their reasons: ``docs/decisions.md``):

* D4 — "sᵢ is part of a case u ∈ CB" ⇔ cᵢ came from the known branch; u is found by its identity
  (slot, id) recorded in (b), not by a distance test.
* D5 — replacement and value update only when δ > 0; neither when δ ≤ 0.
* D6 — maxTotalRwEpisode starts at the best return of the Monte Carlo episodes of Fig. 5
  (``max_reward_start="mc_best"``); the listing's literal 0 is ``"zero"``.
* D7 — a crashed episode ends at the crash; its return includes the crash penalty; it is counted
  (``crashed`` in the curve) and goes through test (d) like any other episode.
* D8 — σ is a scalar or one value per action dimension (aileron, elevator, rudder, collective).
* D9 — ``noise="per_episode"``: the exploration offset σ·z is drawn once per episode (z ~ N(0, I)
  from the first row of the episode's exploration normals) and added to the nearest case's action
  at every known step; still Eq. 2's Gaussian, held constant instead of redrawn every step
  (``"per_step"``, the literal default). The hypothesis: per-step noise averages out over
  6000 steps while the gust spread dominates test (d).
* D10 — "no rudder noise" is σ with a rudder entry of 0 (a D8 vector): the documented variant:
  in the literal runs, accepted noisy rudder actions random-walked and crashed.
* D11 — the safety ablation (``safety=False``, no teacher fallback): in every state the executed
  action is the nearest case's action plus Eq. 2's noise (the teacher acts only while CB is
  empty). Which case is recorded does not change: within θ the stored case (replacement),
  beyond θ a new case ⟨s_k, a_k, 0⟩ (addition). No D2 mark beyond θ.
* D12 — the Monte Carlo episodes of Fig. 5 are step 2's first episodes: numbered after step 1's
  last episode (the largest ``last_used`` of the initial case base, plus one), marking used cases
  (D2), and counted against the budget.
* D13 — the budget (default 6 000 000 simulator steps from the start of step 2) is spent in whole
  episodes: a learning episode starts only while a full 6000-step episode still fits.
* D14 — D4's identity can fail inside one update loop only when an earlier addition's management
  deleted u (a replacement keeps the id). Then sᵢ is no longer part of a case in CB, and the
  listing's else-branch applies: ⟨s, aᵢ, V⟩ is added (with the state copied in (b)).
* D15 — V(sᵢ₊₁) in δ is the value carried by the next recorded case of the episode (its V in
  (b) for a known case, its return from (c) for a new one), 0 after the last. V(u) is u's current
  value (earlier replacements in the same loop included).
* D16 — ``gamma_mc`` discounts the Monte Carlo returns of Fig. 5 and the returns of (c) (the
  literal value 1: the task is undiscounted); γ is the TD discount of (d), literal 1 for the
  same reason.
* D17 — without an initial case base, :func:`pisrl.experiments.step2.run` builds step 1 itself
  (:func:`pisrl.experiments.step1.step1_case_base`: step 1's defaults with this config's θ and MDP),
  from the ``"step1"`` seed child — the first child, as in :func:`pisrl.experiments.step1.run`, so a
  step-1 unit run with the same seed gives the same case base.

The journal version (options; the defaults are the conference listing above):

* D19 — ``eta`` ≥ 0 (``management="lfu"``): after each addition of (d) the management routine is
  the journal's least-frequently-used removal down to η
  (:func:`pisrl.algorithm.fig4_management.manage_lfu`, with the D18 use counts) instead of
  Fig. 4; −1 (the default) is Fig. 4 with μ, φ and D1.
* D20 — ``Theta_relative`` (in the configuration): :func:`learning_episode` passes the kernel
  Θ = ``Theta_relative`` · ``|maxTotalRwEpisode|``, the best return before the episode, so Θ moves
  with the best episode as in the journal (5 %).

The readings of the listing that the frontier search measured (options; each default is the
listing):

* D31 — ``delta_mask=False``: every known case of an accepted episode is replaced (its action
  and V ← V + α·δ), whatever the sign of δ; the listing (``True``) replaces only when δ > 0.
* D33 — ``best_decay`` β > 0: after every uncrashed episode that stays below it, maxTotalRwEpisode
  moves a fraction β of the way down to that episode's return (a bar a lucky episode set decays);
  the listing's ratchet (β = 0) only ever raises it.
* D34 — ``value_update="always"``: the value of every known case of an accepted episode learns
  from its δ, V ← V + α·δ, and the action is still replaced only when δ > 0 — the update of the
  paper's reference [22] (CACLA, van Hasselt & Wiering 2007); the listing (``"positive"``, D5)
  updates V only with the action.

The parameters of the episode (θ, σ, Θ, γ, α, μ, φ and the options above) are the fields of
:class:`~pisrl.algorithm.config.ImprovementConfig`, each documented there. The harness that runs
this episode after episode (the budget, checkpoints, the final evaluation) is
:mod:`pisrl.experiments.step2`.

Imports: the case base, the safety function, Fig. 4's routines and the parameters
(:class:`~pisrl.algorithm.config.ImprovementConfig`) of its own package, :mod:`pisrl.sim`,
:mod:`pisrl.validation`; never the harness.
"""

from __future__ import annotations

import numba
import numpy as np

from pisrl import validation
from pisrl.algorithm import fig4_management as management
from pisrl.algorithm.casebase import (
    CaseBase,
    append_case,
    check_helicopter_case_base,
    is_live,
    mark_used,
    replace_case,
    settle_index,
)
from pisrl.algorithm.config import ImprovementConfig
from pisrl.algorithm.safety import safety_step
from pisrl.sim import helicopter
from pisrl.sim.helicopter import (
    ACTION_SIZE,
    EPISODE_STEPS,
    MAX_ACTION,
    OBS_SIZE,
    STATE_SIZE,
    control_step,
    control_step_table,
    observe,
    start_episode,
    step_reward,
)


@numba.njit(cache=True)
def improvement_episode(
    data,
    theta,
    sigma,
    per_episode,
    safety,
    Theta,
    gamma,
    gamma_mc,
    alpha,
    mu,
    phi,
    hard_cap,
    max_total_reward,
    episode,
    wind,
    gusts,
    explore,
    full_altitude,
    ep_obs,
    ep_state,
    ep_mean,
    ep_action,
    ep_value,
    ep_reward,
    ep_slot,
    ep_id,
    eta=-1,
    delta_mask=True,
    value_always=False,
    best_decay=0.0,
    table=None,
):
    """One episode of Fig. 6 on the case base ``data`` (changed in place by (d)).

    Parameters: θ ``theta``, σ ``sigma`` (4,), D9 ``per_episode``, D11 ``safety``, Θ ``Theta``,
    γ ``gamma``, γ_MC ``gamma_mc``, α ``alpha``, μ ``mu``, φ ``phi``, D1 ``hard_cap``,
    maxTotalRwEpisode ``max_total_reward``, the episode number ``episode`` (D2, Fig. 4), ``wind``
    (8,), gust normals ``gusts`` (n, 6) and exploration normals ``explore`` (n, 4) (n ≤ 6000 is
    the episode length).
    ``data`` needs free capacity for n additions (:meth:`CaseBase.reserve`).

    Per-step records (n rows, filled up to the episode's length): ``ep_obs`` s_k, ``ep_state``
    the recorded case's state, ``ep_mean`` the action before noise (the case's, or the teacher's),
    ``ep_action`` the executed (clipped) a_k, ``ep_value`` the case's V, ``ep_reward`` r_k,
    ``ep_slot`` / ``ep_id`` the stored case's identity (−1: a new case). ``eta`` ≥ 0: D19's
    removal down to η replaces Fig. 4 (the case base must count uses, D18). ``delta_mask``
    (D31), ``value_always`` (D34) and ``best_decay`` (D33): the readings of the module docstring.
    ``table``: the wind's :func:`~pisrl.sim.helicopter.cached_wind_table` (the same numbers
    without the sines), or None.

    Returns ``(steps, crashed, total_reward, max_total_reward, teacher_steps, updated,
    replaced, added, deleted)``.
    """
    n = gusts.shape[0]
    settle_index(data)  # the index after the last additions (the same answers, found faster)
    state = np.zeros(STATE_SIZE)
    obs = np.zeros(OBS_SIZE)
    start_episode(state, obs)
    action = np.zeros(ACTION_SIZE)
    # Fig. 6 (a): listCasesEpisode ← ∅ (the ep_* rows), totalRwEpisode ← 0
    total = 0.0
    steps = n
    crashed = False
    teacher_steps = 0
    # Fig. 6 (b): case generation, one case per step
    for k in range(n):
        # Eq. 1: known ⇔ distance < θ; known: Eq. 2, a_k ~ N(a, σ²) per dimension (D9: one
        # offset per episode); unknown: the teacher, f(s_k). D11 without the safety function.
        z = explore[0] if per_episode else explore[k]
        acting, slot = safety_step(data, obs, theta, safety, sigma, z, action)
        for i in range(OBS_SIZE):
            ep_obs[k, i] = obs[i]
        if acting >= 0:
            for i in range(ACTION_SIZE):
                ep_mean[k, i] = data.actions[acting, i]
        else:
            teacher_steps += 1
            for i in range(ACTION_SIZE):
                ep_mean[k, i] = action[i]
        if slot >= 0:  # the new case ⟨s, a_k, V⟩ keeps the stored state s (D4: by (slot, id))
            mark_used(data, slot, episode)  # D2
            ep_slot[k] = slot
            ep_id[k] = data.ids[slot]
            ep_value[k] = data.values[slot]
            for i in range(OBS_SIZE):
                ep_state[k, i] = data.states[slot, i]  # kept for D14
        else:  # the new case ⟨s_k, a_k, 0⟩
            ep_slot[k] = -1
            ep_id[k] = -1
            ep_value[k] = 0.0
            for i in range(OBS_SIZE):
                ep_state[k, i] = obs[i]
        # execute a_k; the simulator clips it, the executed action is recorded
        for i in range(ACTION_SIZE):
            ep_action[k, i] = min(max(action[i], -MAX_ACTION), MAX_ACTION)
        if table is None:
            crashed = control_step(state, k, action, gusts[k], wind, full_altitude)
        else:
            crashed = control_step_table(state, k, action, gusts[k], table, full_altitude)
        r = step_reward(state, k + 1, crashed)
        ep_reward[k] = r
        total += r  # totalRwEpisode += r(s_k, a_k)
        observe(state, obs)
        if crashed:  # D7: the episode ends at the crash
            steps = k + 1
            break
    # Fig. 6 (c): V of the new cases ← the return from their step (terminal reward included)
    go = 0.0
    for k in range(steps - 1, -1, -1):
        go = ep_reward[k] + gamma_mc * go  # D16: γ_MC = 1 is the listing's plain sum
        if ep_slot[k] < 0:
            ep_value[k] = go
    # Fig. 6 (d): update CB only from an episode close to the best one
    updated = False
    replaced = 0
    added = 0
    deleted = 0
    if total > max_total_reward - Theta:
        updated = True
        if total > max_total_reward:
            max_total_reward = total
        for i in range(steps):
            v_next = ep_value[i + 1] if i + 1 < steps else 0.0  # D15
            u = ep_slot[i]
            if u >= 0 and is_live(data, u, ep_id[i]):  # sᵢ is part of u ∈ CB (D4)
                delta = ep_reward[i] + gamma * v_next - data.values[u]
                # D5: replace u's action and update V(u), only when δ > 0 (D31: always)
                if delta > 0.0 or not delta_mask:
                    replace_case(data, u, ep_action[i], data.values[u] + alpha * delta, episode)
                    replaced += 1
                elif value_always:  # D34: V(u) learns from every δ, the action stays
                    data.values[u] = data.values[u] + alpha * delta
            else:  # CB := CB ∪ cᵢ (D14 when u was deleted earlier in this loop)
                append_case(data, ep_state[i], ep_action[i], ep_value[i], episode)
                added += 1
                if eta >= 0:  # D19: least-frequently-used removal down to η
                    deleted += management.delete_lfu(data, eta)
                else:  # Fig. 4, D1
                    deleted += management.delete_unused(data, episode, mu, phi, hard_cap)
        # No query runs inside (d): the index is brought up to date once, for the next episode.
        settle_index(data)
    if best_decay > 0.0 and not crashed and total < max_total_reward:  # D33
        max_total_reward = max_total_reward - best_decay * (max_total_reward - total)
    return (
        steps,
        crashed,
        total,
        max_total_reward,
        teacher_steps,
        updated,
        replaced,
        added,
        deleted,
    )


class EpisodeBuffers:
    """The per-step records of :func:`improvement_episode` (one allocation per run)."""

    def __init__(self, steps: int = EPISODE_STEPS):
        self.obs = np.zeros((steps, OBS_SIZE))
        self.state = np.zeros((steps, OBS_SIZE))
        self.mean = np.zeros((steps, ACTION_SIZE))
        self.action = np.zeros((steps, ACTION_SIZE))
        self.value = np.zeros(steps)
        self.reward = np.zeros(steps)
        self.slot = np.zeros(steps, dtype=np.int64)
        self.id = np.zeros(steps, dtype=np.int64)

    def check(self, steps: int) -> None:
        """``ValueError`` unless every record has room for ``steps`` steps, of its own dtype."""
        for name, cols, dtype in (
            ("obs", OBS_SIZE, np.float64), ("state", OBS_SIZE, np.float64),
            ("mean", ACTION_SIZE, np.float64), ("action", ACTION_SIZE, np.float64),
            ("value", None, np.float64), ("reward", None, np.float64),
            ("slot", None, np.int64), ("id", None, np.int64),
        ):  # fmt: skip
            arr = getattr(self, name)
            shape = (len(arr),) if cols is None else (len(arr), cols)
            validation.array(arr, f"buffers.{name}", shape, dtype=dtype, out=True, finite=False)
            if len(arr) < steps:
                raise ValueError(
                    f"buffers.{name} holds {len(arr)} steps, the episode needs {steps}: "
                    f"EpisodeBuffers({steps})"
                )

    @classmethod
    def for_episode(cls, buffers: EpisodeBuffers | None, steps: int) -> EpisodeBuffers:
        """``buffers`` checked for an episode of ``steps`` steps (:meth:`check`; ``TypeError``
        for another object), or new ones of this class when it is None."""
        if buffers is None:
            return cls(steps)
        if not isinstance(buffers, cls):
            raise TypeError(f"buffers must be None or an {cls.__name__}, got {buffers!r}")
        buffers.check(steps)
        return buffers

    def args(self):
        return (
            self.obs,
            self.state,
            self.mean,
            self.action,
            self.value,
            self.reward,
            self.slot,
            self.id,
        )


class EpisodeOutcome:
    """What one learning episode did (see :func:`improvement_episode`)."""

    __slots__ = (
        "steps",
        "crashed",
        "total_reward",
        "max_total_reward",
        "teacher_steps",
        "updated",
        "replaced",
        "added",
        "deleted",
    )

    def __init__(self, values):
        for name, v in zip(self.__slots__, values, strict=True):
            setattr(self, name, v)


def check_episode_normals(gusts, explore) -> tuple[np.ndarray, np.ndarray]:
    """The random numbers of one learning episode, checked (:mod:`pisrl.validation`): the gust
    normals ``gusts`` (n, 6) and Eq. 2's exploration normals ``explore`` (n, 4), one row per
    step, 1 ≤ n ≤ 6000, each of magnitude at most :data:`~pisrl.sim.helicopter.MAX_NORMAL`."""
    bound = helicopter.MAX_NORMAL
    gusts = validation.array(
        gusts, "gusts", (None, 6), bound=bound, what="standard normals, one row per step"
    )
    n = gusts.shape[0]
    if not 1 <= n <= EPISODE_STEPS:
        raise ValueError(f"gusts must have 1 to {EPISODE_STEPS} rows (one per step), got {n}")
    explore = validation.array(
        explore, "explore", (n, ACTION_SIZE), bound=bound, what="Eq. 2 normals, one row per step"
    )
    return gusts, explore


def learning_episode(
    case_base: CaseBase,
    config: ImprovementConfig,
    max_total_reward: float,
    episode: int,
    gusts: np.ndarray,
    explore: np.ndarray,
    buffers: EpisodeBuffers | None = None,
    wind: np.ndarray | None = None,
) -> EpisodeOutcome:
    """Run Fig. 6 for one episode on ``case_base`` (in place); the random numbers are given:
    ``gusts`` (n, 6), ``explore`` (n, 4) standard normals (n ≤ 6000)."""
    check_helicopter_case_base(case_base, deep=False)  # once per episode: the O(1) checks
    if not isinstance(config, ImprovementConfig):
        raise TypeError(f"config must be an ImprovementConfig, got {type(config).__name__}")
    max_total_reward = validation.real(max_total_reward, "max_total_reward")
    episode = validation.integer(episode, "episode")
    gusts, explore = check_episode_normals(gusts, explore)
    n = gusts.shape[0]
    buffers = EpisodeBuffers.for_episode(buffers, n)
    if wind is None:
        wind = helicopter.as_wind(config.mdp)
    else:
        wind = validation.array(wind, "wind", (8,), what="the coefficients of as_wind")
    case_base.reserve(n + 1)
    lfu = config.management == "lfu"
    if lfu and not case_base.track_uses:
        raise ValueError("management='lfu' needs a case base that counts uses (track_uses=True)")
    Theta = theta_threshold(config, max_total_reward)
    out = improvement_episode(
        case_base.data,
        config.theta,
        config.sigma_vector,
        config.noise == "per_episode",
        config.safety,
        Theta,
        config.gamma,
        config.gamma_mc,
        config.alpha,
        config.mu,
        config.phi,
        config.hard_cap,
        float(max_total_reward),
        int(episode),
        wind,
        gusts,
        explore,
        config.full_altitude,
        *buffers.args(),
        int(config.eta) if lfu else -1,
        config.delta_mask,
        config.value_update == "always",
        config.best_decay,
        helicopter.cached_wind_table(wind),
    )
    return EpisodeOutcome(out)


def theta_threshold(config: ImprovementConfig, max_total_reward: float) -> float:
    """Θ of test (d) for an episode that starts with the best return ``max_total_reward``:
    ``config.Theta``, or D20's ``config.Theta_relative`` · ``|maxTotalRwEpisode|``."""
    if config.Theta_relative is None:
        return float(config.Theta)
    return float(config.Theta_relative) * abs(float(max_total_reward))
