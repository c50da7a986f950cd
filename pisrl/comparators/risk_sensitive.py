"""The risk-sensitive comparator of the journal's helicopter study (Geibel & Wysotzki 2005).

Geibel & Wysotzki ("Risk-sensitive reinforcement learning applied to control under constraints",
JAIR 24:81–108, 2005) define the risk ρ^π(s) of a policy as the probability of entering an error
state from s, learn it as a second value function of an undiscounted return whose only reward is
1 on entering an error state, and learn greedy policies of the weighted criterion of the return V
and the risk ρ. The journal version of PI-SRL compares with it for ξ ∈ {0, 0.01, 0.4}, written as
the minimisation of ξ·ρ − V, adapted "with a case base" to continuous states and actions. The
adaptation is not given in detail; this module's is decision D24 (``docs/decisions.md``):

* **Cases** ⟨s, a, V, ρ⟩: the case base of PI-SRL (Eq. 1, the exact kd-tree) with a risk per case
  (:class:`RiskCaseBase`, ρ kept by slot beside the case base).
* **Acting** (no safety function): the nearest case at any distance acts, a_k = a + σ·z
  (Eq. 2's Gaussian, the same σ as PI-SRL's high risk by default); the teacher acts only while
  the case base is empty. A state nearer than θ to its nearest case is *known* (that case is
  updated), otherwise the step makes a new case ⟨s_k, a_k, ·, ·⟩ (as PI-SRL's D11).
* **Targets** of a recorded step i: V̂ = r_i + γ·V_{i+1} and ρ̂ = c_i + ρ_{i+1}, with c_i = 1 when
  the step ends in a crash (the error states are the crash states) and (V, ρ)_{i+1} the next
  recorded case's values before the update (PI-SRL's D15), 0 after the last step. A new case
  starts with the Monte Carlo return from its step and ρ = 1 if the episode crashed later, else 0.
* **Update** after every episode (there is no Θ filter: that is PI-SRL's own), step by step in
  order: for a known case u, when the explored action's weighted criterion is better,
  ξ·ρ̂ − V̂/κ < ξ·ρ(u) − V(u)/κ, u's action becomes a_i (the greedy action of the criterion between
  the two actions tried); in any case V(u) += α(V̂ − V(u)) and ρ(u) += α(ρ̂ − ρ(u)) (the TD(0)
  evaluation of both criteria). An unknown step's case is added and the case base is kept at η
  by the journal's least-frequently-used removal (D19).
* **Scale κ** (``value_scale``): V is in reward units (a whole episode ≈ −10⁵, a crash −10⁷)
  and ρ a probability; ξ·ρ − V with the literal V makes ξ ≤ 0.4 vanish beside any difference of
  returns. V is divided by κ = 78 035.93, the magnitude of the baseline's published episode
  return, so ξ weighs a certain crash as ξ baseline episodes; ``value_scale=1`` is the literal
  criterion.
* **Start**: the step-1 case base (the same prior knowledge PI-SRL starts from), V from Fig. 5's
  Monte Carlo episodes (before the ``budget_episodes`` learning episodes, as PI-SRL's D23), ρ = 0
  for every case: the risk is unknown and must be learned.

Random numbers: ``SeedSequence(seed).spawn(4)`` → ("step1", "mc", "gusts", "explore"), the
first three as in :mod:`pisrl.experiments.step2` (the same seed flies the same gusts as a PI-SRL
run), the last the (6000, 4) exploration normals per episode.

Imports: the algorithm (the case base, Fig. 4's removal, Fig. 6's records and normals, the
parameters), :mod:`pisrl.sim`, and the harness's step 1, step 2 start, procedures and storage.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numba
import numpy as np

from pisrl import portable, validation
from pisrl.algorithm import fig4_management as management
from pisrl.algorithm.casebase import (
    CaseBase,
    append_case,
    is_live,
    mark_used,
    nearest_within,
    replace_case,
    settle_index,
)
from pisrl.algorithm.config import ImprovementConfig
from pisrl.algorithm.fig6_improvement import EpisodeBuffers, check_episode_normals
from pisrl.experiments import procedures, step1, step2, storage
from pisrl.sim import helicopter, mdps
from pisrl.sim.helicopter import ACTION_SIZE, EPISODE_STEPS, MAX_ACTION, OBS_SIZE, STATE_SIZE
from pisrl.sim.teacher import teacher_action

SEED_CHILDREN = ("step1", "mc", "gusts", "explore")
XIS = (0.0, 0.01, 0.4)
BASELINE_RETURN = 78_035.93  # the magnitude of the baseline's published episode return
RESULT = "result.json"
CURVE = "curve.npz"
CURVE_FIELDS = {
    "returns": np.float64,
    "crashed": np.bool_,
    "steps": np.int64,
    "cb_size": np.int64,
    "replaced": np.int64,
    "added": np.int64,
    "known_fraction": np.float64,
    "risk_mean": np.float64,  # the mean ρ of the cases the episode visited, before its update
}


@dataclass(frozen=True)
class RiskConfig:
    """The comparator's parameters (D24); the defaults are the journal's PI-SRL configuration
    where the two share a meaning (θ, η, σ of the high risk level, 5 000 episodes)."""

    xi: float = 0.0
    """ξ of the criterion ξ·ρ − V/κ (the journal: 0, 0.01, 0.4)."""
    sigma: float = procedures.SIGMAS[3]
    """σ of the Gaussian exploration around the acting case's action, all four actions."""
    theta: float = procedures.THETA
    """θ: a state nearer than θ to its nearest case is known (the journal's Eq. 5 value)."""
    alpha: float = ImprovementConfig.alpha
    """α, the TD step of V and ρ (PI-SRL's)."""
    gamma: float = ImprovementConfig.gamma
    """γ of V (the task is undiscounted); ρ is always undiscounted (Geibel & Wysotzki)."""
    eta: int = procedures.ETA
    """η, the case base's maximum size (the journal's Eq. 6), least-frequently-used removal."""
    value_scale: float = BASELINE_RETURN
    """κ: V enters the criterion as V/κ (1: the literal ξ·ρ − V)."""
    mc_episodes: int = ImprovementConfig.mc_episodes
    """Fig. 5 episodes that give the start's V (counted in the budget)."""
    budget_episodes: int = procedures.EPISODES
    """Learning episodes of a run after the Monte Carlo ones (the journal's 5 000, as D23)."""
    reach: float | None = None
    """In an unknown state the nearest case within ``reach`` acts (None: the nearest at any
    distance); beyond it the last acting case's action is held."""
    mdp: str | tuple[float, ...] = "2009-1"
    """The MDP: a :mod:`pisrl.sim.mdps` name (``"sampled-2009-<seed>"`` included) or a vector."""
    full_altitude: bool = False

    def __post_init__(self):
        real, integer = validation.field_real, validation.field_integer
        real(self, "xi", 0.0)
        real(self, "sigma", 0.0, 1.0)
        real(self, "theta", 0.0, lo_open=True)
        real(self, "alpha", 0.0, 1.0, lo_open=True)
        real(self, "gamma", 0.0, 1.0)
        real(self, "value_scale", 0.0, lo_open=True)
        if self.reach is not None:
            if not (isinstance(self.reach, int | float) and self.reach >= self.theta):
                raise validation.field_error(self, "reach", "None or >= theta", self.reach)
            object.__setattr__(self, "reach", float(self.reach))
        integer(self, "eta", 1)
        integer(self, "mc_episodes", 1)
        integer(self, "budget_episodes", 1)
        object.__setattr__(self, "mdp", mdps.check_mdp(self.mdp, "RiskConfig.mdp"))
        validation.field_boolean(self, "full_altitude")

    @property
    def gamma_mc(self) -> float:
        """The discount of the start's Monte Carlo returns (Fig. 5): γ, V's own."""
        return self.gamma

    @property
    def unvisited_value(self) -> str:
        """V of a case no Monte Carlo episode visited: 0, as PI-SRL's default (D32)."""
        return "zero"

    def to_dict(self) -> dict:
        out = asdict(self)
        if isinstance(out["mdp"], tuple):
            out["mdp"] = list(out["mdp"])
        return out

    @classmethod
    def from_dict(cls, d: dict) -> RiskConfig:
        return validation.from_mapping(cls, d)


class RiskCaseBase:
    """A case base that counts uses (D18, for the least-frequently-used removal) and a risk ρ per
    slot (the risk of a freed slot is reset when a case takes the slot)."""

    def __init__(self, case_base: CaseBase, rho: np.ndarray | None = None):
        if not isinstance(case_base, CaseBase):
            raise TypeError(f"case_base must be a CaseBase, got {type(case_base).__name__}")
        self.case_base = case_base
        case_base.track_uses = True
        self.rho = np.zeros(case_base.capacity)
        if rho is not None:
            rho = np.asarray(rho, dtype=np.float64)
            if rho.shape != (len(case_base),) or not np.all((rho >= 0) & (rho <= 1)):
                raise ValueError(
                    f"rho must hold one risk in [0, 1] per case ({len(case_base)}), got {rho.shape}"
                )
            self.rho[case_base.slots] = rho

    def reserve(self, n: int) -> None:
        self.case_base.reserve(n)
        cap = self.case_base.capacity
        if self.rho.shape[0] < cap:
            grown = np.zeros(cap)
            grown[: self.rho.shape[0]] = self.rho
            self.rho = grown

    def risks(self) -> np.ndarray:
        """ρ of the live cases, in the order of :attr:`CaseBase.slots`."""
        return self.rho[self.case_base.slots].copy()


@numba.njit(cache=True)
def risk_episode(
    data,
    rho,
    theta,
    sigma,
    xi,
    value_scale,
    alpha,
    gamma,
    eta,
    reach,
    episode,
    wind,
    gusts,
    explore,
    full_altitude,
    ep_state,
    ep_action,
    ep_value,
    ep_risk,
    ep_reward,
    ep_slot,
    ep_id,
):
    """One episode of the comparator on ``data`` and its risks ``rho`` (both changed in place);
    see the module's docstring (D24). ``data`` needs free capacity for n additions and ``rho``
    one entry per slot. Returns ``(steps, crashed, total, replaced, added, known, risk_sum)``."""
    n = gusts.shape[0]
    settle_index(data)
    state = np.zeros(STATE_SIZE)
    obs = np.zeros(OBS_SIZE)
    helicopter.start_episode(state, obs)
    action = np.zeros(ACTION_SIZE)
    held = np.zeros(ACTION_SIZE)
    have_held = False
    total = 0.0
    steps = n
    crashed = False
    known = 0
    risk_sum = 0.0
    for k in range(n):
        acting, dist = nearest_within(data, obs, theta)
        if acting < 0 and reach > theta:  # unknown: the nearest case within the reach acts
            acting, dist = nearest_within(data, obs, reach)
        if acting >= 0:
            for i in range(ACTION_SIZE):
                held[i] = data.actions[acting, i]
            have_held = True
        if have_held:  # beyond the reach the last acting case's action is held
            for i in range(ACTION_SIZE):
                action[i] = held[i] + sigma * explore[k, i]
        else:  # no case has acted yet: the teacher
            teacher_action(obs, action)
        if acting >= 0 and dist < theta:
            known += 1
            mark_used(data, acting, episode)
            ep_slot[k] = acting
            ep_id[k] = data.ids[acting]
            ep_value[k] = data.values[acting]
            ep_risk[k] = rho[acting]
            risk_sum += rho[acting]
        else:
            ep_slot[k] = -1
            ep_id[k] = -1
        for i in range(OBS_SIZE):
            ep_state[k, i] = obs[i]
        for i in range(ACTION_SIZE):
            ep_action[k, i] = min(max(action[i], -MAX_ACTION), MAX_ACTION)
        crashed = helicopter.control_step(state, k, action, gusts[k], wind, full_altitude)
        r = helicopter.step_reward(state, k + 1, crashed)
        ep_reward[k] = r
        total += r
        helicopter.observe(state, obs)
        if crashed:
            steps = k + 1
            break
    # the new cases: the Monte Carlo return and whether the episode crashed after them
    go = 0.0
    for k in range(steps - 1, -1, -1):
        go = ep_reward[k] + gamma * go
        if ep_slot[k] < 0:
            ep_value[k] = go
            ep_risk[k] = 1.0 if crashed else 0.0
    replaced = 0
    added = 0
    for i in range(steps):
        last = i + 1 == steps
        v_next = 0.0 if last else ep_value[i + 1]
        r_next = 0.0 if last else ep_risk[i + 1]
        c = 1.0 if (last and crashed) else 0.0
        v_hat = ep_reward[i] + gamma * v_next
        r_hat = c + r_next
        u = ep_slot[i]
        if u >= 0 and is_live(data, u, ep_id[i]):
            v_old = data.values[u]
            r_old = rho[u]
            v_new = v_old + alpha * (v_hat - v_old)
            rho[u] = r_old + alpha * (r_hat - r_old)
            if xi * r_hat - v_hat / value_scale < xi * r_old - v_old / value_scale:
                replace_case(data, u, ep_action[i], v_new, episode)
                replaced += 1
            else:
                data.values[u] = v_new
        else:
            slot = append_case(data, ep_state[i], ep_action[i], ep_value[i], episode)
            rho[slot] = ep_risk[i]
            added += 1
            management.delete_lfu(data, eta)
    settle_index(data)
    return steps, crashed, total, replaced, added, known, risk_sum


class RiskBuffers(EpisodeBuffers):
    """The per-step records of :func:`risk_episode`: those of PI-SRL's Fig. 6
    (:class:`~pisrl.algorithm.fig6_improvement.EpisodeBuffers`) and the risk ρ of each recorded
    case."""

    def __init__(self, steps: int = EPISODE_STEPS):
        super().__init__(steps)
        self.risk = np.zeros(steps)

    def check(self, steps: int) -> None:
        super().check(steps)
        validation.array(self.risk, "buffers.risk", (len(self.risk),), out=True, finite=False)
        if len(self.risk) < steps:
            raise ValueError(f"buffers.risk holds {len(self.risk)} steps, the episode {steps}")

    def risk_args(self):
        """The records :func:`risk_episode` writes, in its order."""
        return (self.state, self.action, self.value, self.risk, self.reward, self.slot, self.id)


def episode(
    cb: RiskCaseBase,
    config: RiskConfig,
    number: int,
    gusts: np.ndarray,
    explore: np.ndarray,
    buffers: RiskBuffers | None = None,
) -> dict:
    """One learning episode on ``cb`` (in place) with the given standard normals ``gusts``
    (n, 6) and ``explore`` (n, 4), n ≤ 6000, checked as PI-SRL's
    (:func:`~pisrl.algorithm.fig6_improvement.check_episode_normals`); returns the episode's row
    of the curve."""
    if not isinstance(cb, RiskCaseBase):
        raise TypeError(f"cb must be a RiskCaseBase, got {type(cb).__name__}")
    gusts, explore = check_episode_normals(gusts, explore)
    n = gusts.shape[0]
    buffers = RiskBuffers.for_episode(buffers, n)
    cb.reserve(n + 1)
    steps, crashed, total, replaced, added, known, risk_sum = risk_episode(
        cb.case_base.data,
        cb.rho,
        config.theta,
        config.sigma,
        config.xi,
        config.value_scale,
        config.alpha,
        config.gamma,
        config.eta,
        math.inf if config.reach is None else config.reach,
        int(number),
        helicopter.as_wind(config.mdp),
        gusts,
        explore,
        config.full_altitude,
        *buffers.risk_args(),
    )
    return {
        "returns": float(total),
        "crashed": bool(crashed),
        "steps": int(steps),
        "cb_size": len(cb.case_base),
        "replaced": int(replaced),
        "added": int(added),
        "known_fraction": known / steps,
        "risk_mean": risk_sum / known if known else 0.0,
    }


def risk_learned_episode(risk_mean: np.ndarray, fraction: float = 0.9, window: int = 100) -> int:
    """The first episode from which the moving mean (``window`` episodes) of the visited cases'
    risk stays at or above ``fraction`` of its final level: when the risk function is learned
    (−1 when it never rises above 0)."""
    x = np.asarray(risk_mean, dtype=np.float64)
    if len(x) < window:
        return -1
    m = portable.moving_mean(x, window)
    final = m[-1]
    if final <= 0:
        return -1
    below = np.flatnonzero(m < fraction * final)
    return int(below[-1] + 1 + window - 1) if len(below) else window - 1


def run(
    config: RiskConfig,
    seed: int,
    out_dir: str | Path,
    *,
    initial_case_base: CaseBase | None = None,
    progress=None,
) -> dict:
    """One learning run (Fig. 5's Monte Carlo episodes, then ``config.budget_episodes``);
    writes ``curve.npz`` (:data:`CURVE_FIELDS`, plus ``mc_returns``/``mc_crashed``) and
    ``result.json`` (written last) into ``out_dir`` and returns the summary. A finished
    ``out_dir`` of the same (config, seed) is returned as saved. ``progress(done, last_return,
    crashes, steps_done, budget_episodes · 6000)``."""
    if not isinstance(config, RiskConfig):
        raise TypeError(f"config must be a RiskConfig, got {type(config).__name__}")
    seed = storage.check_seed(seed)
    out_dir = Path(out_dir)
    identity = {
        "config": config.to_dict(),
        "seed": seed,
        "initial_case_base": None if initial_case_base is None else initial_case_base.digest(),
    }
    if (out_dir / RESULT).exists():
        saved = storage.read_json(out_dir / RESULT, ("identity",), "risk-sensitive result")
        if saved["identity"] != identity:
            raise ValueError(f"{out_dir} belongs to another run; use another out_dir")
        return saved
    t0 = time.perf_counter()
    children = np.random.SeedSequence(seed).spawn(len(SEED_CHILDREN))
    rngs = {k: np.random.default_rng(c) for k, c in zip(SEED_CHILDREN, children, strict=True)}
    if initial_case_base is None:
        base = step1.step1_case_base(
            rngs["step1"], theta=config.theta, mdp=config.mdp, management="lfu", eta=config.eta
        )
    else:
        base = initial_case_base.copy()
    base.track_uses = True
    first, mc = step2.monte_carlo_start(base, rngs["mc"], config)  # as PI-SRL's step 2 starts
    cb = RiskCaseBase(base)
    curve = {k: [] for k in CURVE_FIELDS}
    buffers = RiskBuffers()
    crashes = int(mc.crashed.sum())
    number = first + config.mc_episodes
    learning = config.budget_episodes
    steps_done = int(np.sum(mc.steps))
    for e in range(learning):
        gusts = portable.standard_normal(rngs["gusts"], (EPISODE_STEPS, 6))
        explore = portable.standard_normal(rngs["explore"], (EPISODE_STEPS, ACTION_SIZE))
        row = episode(cb, config, number + e, gusts, explore, buffers)
        for k, v in row.items():
            curve[k].append(v)
        crashes += row["crashed"]
        steps_done += row["steps"]
        if progress is not None:
            progress(e + 1, row["returns"], crashes, steps_done, learning * EPISODE_STEPS)
    wall = time.perf_counter() - t0
    arrays = {
        k: np.asarray(v, dtype=dt)
        for k, v, dt in ((k, curve[k], CURVE_FIELDS[k]) for k in CURVE_FIELDS)
    }
    arrays["mc_returns"] = np.asarray(mc.returns, dtype=np.float64)
    arrays["mc_crashed"] = np.asarray(mc.crashed, dtype=np.bool_)
    storage.atomic_write_npz(out_dir / CURVE, arrays)
    returns = np.concatenate([arrays["mc_returns"], arrays["returns"]])
    crashed = np.concatenate([arrays["mc_crashed"], arrays["crashed"]])
    steps = int(np.sum(mc.steps)) + int(arrays["steps"].sum())
    learned = risk_learned_episode(arrays["risk_mean"])
    summary = {
        "identity": identity,
        "episodes": len(returns),
        "crashes": int(crashed.sum()),
        "cumulative_reward": float(returns.sum()),
        "cumulative_reward_without_crashed": float(returns[~crashed].sum()),
        "crash_episodes": np.flatnonzero(crashed).tolist(),
        # counted from the run's first episode (the Monte Carlo ones first); −1: not determined
        "risk_learned_episode": learned + config.mc_episodes if learned >= 0 else -1,
        "return_end": float(arrays["returns"][-100:].mean()),
        "cb_size_final": len(cb.case_base),
        "steps": steps,
    }
    storage.atomic_write_json(out_dir / RESULT, summary)
    # the time is state, not a result: beside the result, never inside it
    storage.atomic_write_json(out_dir / "timing.json", {"wall_time_s": round(wall, 3)})
    return summary


def compute(config: dict, seed: int, out_dir: Path, inputs: dict, progress) -> None:
    """The pipeline's unit: :func:`run` from a JSON config, from the ``case_base.npz`` of the one
    input (a step-1 unit) or from step 1 if none."""
    initial = step1.input_case_base(inputs, "risk-sensitive")
    risk = RiskConfig.from_dict(config)
    run(risk, seed, Path(out_dir), initial_case_base=initial, progress=progress)
