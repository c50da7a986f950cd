"""Step 1 as the replication runs it: its parameters, one run with its files, the θ procedure.

:func:`run` is one unit of the figures pipeline: Fig. 3 imitation
(:func:`pisrl.algorithm.fig3_imitation.imitate`), then the Fig. 7 evaluations of the teacher, the
case-base policy and the pure case-base policy on the same gusts, and the per-case rewards of
Fig. 8. :func:`theta_sweep` and :func:`distance_scale` are the θ procedure
(``replication/procedures/step1_theta.py``); the journal version's procedures for θ (Eq. 5) and η
(Eq. 6) are in :mod:`pisrl.experiments.procedures`.

``management="lfu"`` with ``eta`` runs step 1 with the journal's least-frequently-used removal
(D18, D19 in :mod:`pisrl.algorithm.fig4_management`); the saved case base then carries its use
counts. At the default (``"fig4"``) the configuration's dictionary, and so every file of a run,
is what it was before the option existed.

Imports: the algorithm (Fig. 3, the parameters, the case base), the evaluations,
:mod:`pisrl.sim`, :mod:`pisrl.validation`, :mod:`pisrl.experiments.storage`.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from pisrl import validation
from pisrl.algorithm.casebase import CaseBase
from pisrl.algorithm.config import ImitationConfig, check_imitation_fields
from pisrl.algorithm.fig3_imitation import imitate
from pisrl.experiments import storage
from pisrl.experiments.evaluation import (
    Evaluation,
    case_rewards,
    episode_normals,
    evaluate,
    seed_sequence,
    trace_episode,
)
from pisrl.sim import mdps
from pisrl.sim.helicopter import ACTION_SIZE, EPISODE_STEPS, OBS_SIZE

#: θ of step 1 (and of step 2, which inherits the known region), chosen by the rule of
#: ``replication/procedures/step1_theta.py`` (:func:`select_theta`): the largest candidate whose
#: case-base policy never crashed and lost at most 5 % of the teacher's mean return (0.141: −2.3 %,
#: no crash; the next candidate, 0.2, lost 5.2 %).
THETA = ImitationConfig.theta
#: μ: the largest case base whose retrieval the bench measures (≤ 10 µs per step). At
#: θ = :data:`THETA` the case base grows past μ once within the budget (near episode 70); Fig. 4
#: then deletes every case unused for more than φ episodes (about half of them) and it regrows.
MU = ImitationConfig.mu
#: φ: once ‖CB‖ > μ, Fig. 4 deletes the cases unused for more than 10 episodes.
PHI = ImitationConfig.phi
#: D3's budget: 100 imitation episodes (600 000 steps, a tenth of step 2's budget); imitation
#: keeps adding a few cases per episode, so the budget, not "no new case", ends step 1.
MAX_EPISODES = ImitationConfig.max_episodes
#: D3: stop early after an episode that added no case.
MIN_NEW_CASES = ImitationConfig.min_new_cases

#: The θ grid of ``replication/procedures/step1_theta.py`` (a factor √2 apart) and the rule's
#: tolerance.
THETA_CANDIDATES = (0.05, 0.071, 0.1, 0.141, 0.2, 0.283, 0.4, 0.566, 0.8, 1.131)
THETA_TOLERANCE = 0.05


def select_theta(thetas, mean_return, crashes, teacher_mean_return, tolerance=THETA_TOLERANCE):
    """The θ rule of step 1, stated before the sweep: the **largest** candidate θ whose case-base
    policy (teacher fallback) had no crash and a mean return at most ``tolerance`` (a fraction)
    below the teacher's mean return on the same gusts; ``None`` if no candidate qualifies.

    Arrays (K,) over candidates: ``thetas``, ``mean_return``, ``crashes``; the teacher's mean
    return is a scalar (returns are negative, so "5 % below" is ``≥ teacher − 0.05·|teacher|``).
    """
    thetas = np.asarray(thetas, dtype=float)
    ok = (np.asarray(crashes) == 0) & (
        np.asarray(mean_return, dtype=float)
        >= teacher_mean_return - tolerance * abs(teacher_mean_return)
    )
    return float(thetas[ok].max()) if ok.any() else None


@dataclass(frozen=True)
class Step1Config:
    """Step 1 as the replication runs it: Fig. 3 imitation, then the Fig. 7 evaluations."""

    theta: float = THETA
    """θ (Eq. 1 distance), :data:`THETA`."""
    mu: int = MU
    """μ, :data:`MU`."""
    phi: int = PHI
    """φ, :data:`PHI`."""
    max_episodes: int = MAX_EPISODES
    """D3 budget of imitation episodes, :data:`MAX_EPISODES`."""
    min_new_cases: int = MIN_NEW_CASES
    """D3, :data:`MIN_NEW_CASES`."""
    hard_cap: bool = True
    """D1."""
    mdp: str = "2009-1"
    """The MDP of imitation and evaluation (the paper's: 2009 training MDP 1)."""
    eval_episodes: int = 100
    """Episodes of each evaluation (teacher, case base, pure case base; the paper: 100)."""
    steps: int = EPISODE_STEPS
    """Steps per episode."""
    management: str = "fig4"
    """``"fig4"`` (Fig. 4 with μ, φ, D1) or ``"lfu"`` (D19, the journal's removal down to η)."""
    eta: int | None = None
    """η of ``management="lfu"`` (the journal's Eq. 6; :data:`pisrl.experiments.procedures.ETA`
    is the published 49 735); None with ``"fig4"``."""

    def __post_init__(self):
        # Checked, not converted: the configuration is the run's identity (result.json).
        check_imitation_fields(self, "Step1Config")
        mdps.check_wind(self.mdp, "Step1Config.mdp")
        validation.integer(self.eval_episodes, "Step1Config.eval_episodes", 1)

    def imitation(self) -> ImitationConfig:
        return ImitationConfig(
            theta=self.theta,
            mu=self.mu,
            phi=self.phi,
            max_episodes=self.max_episodes,
            min_new_cases=self.min_new_cases,
            hard_cap=self.hard_cap,
            wind=self.mdp,
            steps=self.steps,
            management=self.management,
            eta=self.eta,
        )

    def to_dict(self) -> dict:
        """JSON types; the journal options (``management``, ``eta``) only when they are not at
        their defaults, so that a default run's ``result.json`` keeps its bytes."""
        out = asdict(self)
        for name, default in _OPTION_DEFAULTS.items():
            if out[name] == default:
                del out[name]
        return out

    @classmethod
    def from_dict(cls, d) -> Step1Config:
        return validation.from_mapping(cls, d)


#: Fields added with the journal options: left out of :meth:`Step1Config.to_dict` at these values.
_OPTION_DEFAULTS = {"management": "fig4", "eta": None}


def step1_case_base(
    rng: np.random.Generator, *, theta: float | None = None, mdp: str = "2009-1", **overrides
) -> CaseBase:
    """The step-1 case base: :func:`imitate` with the defaults of :class:`Step1Config` (θ, μ, φ,
    budget), ``theta``/``mdp``/``overrides`` replacing them."""
    config = Step1Config(theta=THETA if theta is None else float(theta), mdp=mdp, **overrides)
    return imitate(config.imitation(), rng).case_base


RESULT_FORMAT = "pisrl.step1"
RESULT_VERSION = 1
EVAL_POLICIES = ("teacher", "case_base", "pure")


def run(config: Step1Config, seed: int, out_dir: str | os.PathLike, *, progress=None) -> dict:
    """Step 1 with its evaluations; writes into ``out_dir``:

    * ``case_base.npz`` — the learned case base (:meth:`CaseBase.save`);
    * ``imitation.npz`` — :class:`ImitationHistory`, one row per imitation episode;
    * ``evaluation.npz`` — for each policy of :data:`EVAL_POLICIES`, ``<policy>_returns``,
      ``_crashed``, ``_steps``, ``_teacher_fraction`` (E,), every policy on the same gusts;
    * ``case_rewards.npz`` — Fig. 8: per case (by id) ``ids``, ``states``, ``actions``,
      ``reward_sum``, ``count`` of the steps it acted on in the case-base policy's evaluation;
    * ``result.json`` — the configuration, the seed and the summary (written last).

    Every file is a pure function of (config, seed): the same bytes on every run.

    Seeds: ``SeedSequence(seed).spawn(2)`` → (imitation, evaluation); imitation episode e draws
    its gusts from the first child's Generator in order, evaluation episode e from the e-th child
    of the second (:func:`episode_normals`). A finished ``out_dir`` of the same (config, seed) is
    returned as saved. ``progress(done, last_return, crashes, steps_done, steps_total)``.
    """
    if not isinstance(config, Step1Config):
        raise TypeError(f"config must be a Step1Config, got {type(config).__name__}")
    seed = storage.check_seed(seed)
    out_dir = Path(out_dir)
    identity = {"format": RESULT_FORMAT, "version": RESULT_VERSION, "config": config.to_dict(),
                "seed": seed}  # fmt: skip
    result_path = out_dir / "result.json"
    if result_path.exists():
        saved = storage.read_json(result_path)
        for key, want in identity.items():
            if saved.get(key) != want:
                raise ValueError(
                    f"{result_path} belongs to another run ({key} differs); use another folder"
                )
        return saved
    imitation_seq, evaluation_seq = np.random.SeedSequence(seed).spawn(2)
    total_steps = (config.max_episodes + len(EVAL_POLICIES) * config.eval_episodes) * config.steps
    done = [0, 0]  # episodes, steps

    def tick(ret, crashes, steps):
        done[0] += 1
        done[1] += steps
        if progress is not None:
            progress(done[0], ret, crashes, done[1], total_steps)

    res = imitate(
        config.imitation(),
        np.random.default_rng(imitation_seq),
        on_episode=lambda row: tick(row[1], 0, row[3]),
    )
    cb = res.case_base
    cb.save(out_dir / "case_base.npz")
    storage.atomic_write_npz(out_dir / "imitation.npz", res.history._asdict())

    evals = {p: [] for p in EVAL_POLICIES}
    sums, counts = np.zeros(len(cb)), np.zeros(len(cb), dtype=np.int64)
    chunk = 10
    for lo in range(0, config.eval_episodes, chunk):
        n = min(chunk, config.eval_episodes - lo)
        normals = episode_normals(evaluation_seq, n, config.steps, first=lo)
        for policy in EVAL_POLICIES:
            if policy == "case_base":
                rewards, ev = case_rewards(cb, config.theta, normals, wind=config.mdp,
                                           steps=config.steps)  # fmt: skip
                sums += rewards.reward_sum
                counts += rewards.count
            else:
                ev = evaluate(
                    cb, config.theta, policy, normals, wind=config.mdp, steps=config.steps
                )
            evals[policy].append(ev)
            for e in range(n):
                tick(float(ev.returns[e]), 0, int(ev.steps[e]))
    arrays = {}
    for policy, parts in evals.items():
        for name in Evaluation._fields:
            arrays[f"{policy}_{name}"] = np.concatenate([getattr(p, name) for p in parts])
    storage.atomic_write_npz(out_dir / "evaluation.npz", arrays)
    storage.atomic_write_npz(
        out_dir / "case_rewards.npz",
        {"ids": cb.ids, "states": cb.states, "actions": cb.actions, "reward_sum": sums,
         "count": counts},
    )  # fmt: skip
    summary = {
        "case_base_size": len(cb),
        "case_base_digest": cb.digest(),
        "imitation_episodes": res.episodes,
        "stopped_by": res.stopped_by,
        "imitation_crashes": int(res.history.crashed.sum()),
        "cases_added_last_episode": int(res.history.added[-1]),
        "management_deletions": int(res.history.added.sum() - len(cb)),
    }
    for policy in EVAL_POLICIES:
        r = arrays[f"{policy}_returns"]
        summary[policy] = {
            "mean_return": float(r.mean()),
            "std_return": float(r.std(ddof=1)) if len(r) > 1 else float("nan"),
            "crashes": int(arrays[f"{policy}_crashed"].sum()),
            "mean_teacher_fraction": float(arrays[f"{policy}_teacher_fraction"].mean()),
        }
    # No wall time here: every result file is a pure function of (config, seed), so that two runs
    # give the same bytes (the pipeline keeps the timing in its own timing.json).
    out = {**identity, "summary": summary}
    storage.atomic_write_json(result_path, out)
    return storage.read_json(result_path)


def input_case_base(inputs: Mapping[str, os.PathLike], what: str) -> CaseBase | None:
    """The case base a pipeline unit starts from: the ``case_base.npz`` of its one input unit (a
    step-1 unit), or None for a unit without inputs (it runs step 1 itself, D17); a
    ``ValueError`` naming the ``what`` unit for more than one input."""
    if len(inputs) > 1:
        raise ValueError(f"a {what} unit reads at most one step-1 unit, got {sorted(inputs)}")
    for folder in inputs.values():
        return CaseBase.load(Path(folder) / "case_base.npz")
    return None


def compute(config: dict, seed: int, out_dir: Path, inputs: dict, progress) -> None:
    """The pipeline's unit (kinds ``step1`` and ``jair_step1``): :func:`run` from a JSON
    config."""
    run(Step1Config.from_dict(config), seed, out_dir, progress=progress)


def load_run(out_dir: str | os.PathLike) -> dict:
    """The files of a finished :func:`run`: ``result`` (dict), ``case_base`` (CaseBase) and the
    arrays of ``imitation``, ``evaluation``, ``case_rewards`` (dicts of arrays)."""
    out_dir = Path(out_dir)
    result = storage.read_json(out_dir / "result.json")
    if result.get("format") != RESULT_FORMAT:
        raise ValueError(f"{out_dir / 'result.json'} is not a step-1 result")
    return {
        "result": result,
        "case_base": CaseBase.load(out_dir / "case_base.npz"),
        **{
            name: storage.load_npz(out_dir / f"{name}.npz", what=f"step-1 {name} file")
            for name in ("imitation", "evaluation", "case_rewards")
        },
    }


# --------------------------------------------------------------------------------------------
# The θ procedure (replication/procedures/step1_theta.py)
# --------------------------------------------------------------------------------------------
def distance_scale(seed, episodes: int = 10, *, mdp="2009-1", steps: int = EPISODE_STEPS) -> dict:
    """The Eq. 1 distance scale of the teacher's states: ``episodes`` seeded baseline episodes.

    Returns arrays: ``std`` (12,) per observation; ``variance_share`` (12,) each observation's
    share of the mean squared distance between two states (2·var / Σ 2·var); ``step`` (n,) the
    distances ‖s_{k+1} − s_k‖ along the episodes; ``cross`` (n,) for every state of episodes
    1 … E−1 the distance to the nearest state of episode 0 (exact, :class:`CaseBase`);
    ``observations`` (E, steps, 12).
    """
    normals = episode_normals(seed, episodes, steps)
    obs = np.stack(
        [trace_episode(None, 1.0, "teacher", normals[e], wind=mdp, steps=steps).observations
         for e in range(episodes)]
    )  # fmt: skip
    flat = obs.reshape(-1, OBS_SIZE)
    var = flat.var(axis=0)
    step = np.sqrt((np.diff(obs, axis=1) ** 2).sum(axis=2)).ravel()
    ref = CaseBase.from_arrays(obs[0], np.zeros((steps, ACTION_SIZE)))
    cross = np.array([ref.nearest(s).distance for s in obs[1:].reshape(-1, OBS_SIZE)])
    return {
        "std": np.sqrt(var),
        "variance_share": var / var.sum(),
        "step": step,
        "cross": cross,
        "observations": obs,
    }


def theta_sweep(
    thetas,
    seed,
    *,
    selection_episodes: int = 50,
    base: Step1Config | None = None,
    progress=None,
) -> dict:
    """For each candidate θ: imitate (the same imitation gusts for every θ) with the step-1
    parameters of ``base``, then evaluate the case-base policy, the pure case-base policy and the
    teacher on ``selection_episodes`` episodes (the same gusts for every θ and policy).

    ``SeedSequence(seed).spawn(2)`` → (imitation, selection). Returns arrays over candidates
    (K,): ``theta``, ``size``, ``imitation_episodes``, ``added_last``, ``imitation_crashes``,
    ``deleted`` (by Fig. 4), ``stopped_by_budget``, and for ``cb`` (fallback) and ``pure``:
    ``<p>_mean``, ``<p>_std``, ``<p>_crashes``, ``<p>_teacher_fraction``; scalars
    ``teacher_mean``, ``teacher_std``, ``teacher_crashes``; and ``<p>_returns`` (K, E),
    ``teacher_returns`` (E,).
    """
    base = base or Step1Config()
    imitation_seq, selection_seq = seed_sequence(seed).spawn(2)
    normals = episode_normals(selection_seq, selection_episodes, base.steps)
    teacher_ev = evaluate(None, 1.0, "teacher", normals, wind=base.mdp, steps=base.steps)
    rows = []
    for k, theta in enumerate(thetas):
        config = Step1Config(**{**base.to_dict(), "theta": float(theta)})
        # Every θ imitates on the same gusts: a fresh copy of the same SeedSequence.
        res = imitate(config.imitation(), np.random.default_rng(seed_sequence(imitation_seq)))
        cb = res.case_base
        fallback = evaluate(cb, theta, "case_base", normals, wind=base.mdp, steps=base.steps)
        pure = evaluate(cb, theta, "pure", normals, wind=base.mdp, steps=base.steps)
        rows.append((theta, res, fallback, pure))
        if progress is not None:
            progress(k + 1, len(thetas), theta, len(cb))
    out = {
        "theta": np.array([r[0] for r in rows], dtype=float),
        "size": np.array([len(r[1].case_base) for r in rows], dtype=np.int64),
        "imitation_episodes": np.array([r[1].episodes for r in rows], dtype=np.int64),
        "added_last": np.array([r[1].history.added[-1] for r in rows], dtype=np.int64),
        "imitation_crashes": np.array([r[1].history.crashed.sum() for r in rows], dtype=np.int64),
        "deleted": np.array(
            [r[1].history.added.sum() - len(r[1].case_base) for r in rows], dtype=np.int64
        ),
        "stopped_by_budget": np.array([r[1].stopped_by == "max_episodes" for r in rows]),
        "teacher_mean": np.float64(teacher_ev.returns.mean()),
        "teacher_std": np.float64(teacher_ev.returns.std(ddof=1)),
        "teacher_crashes": np.int64(teacher_ev.crashed.sum()),
        "teacher_returns": teacher_ev.returns,
    }
    for name, col in (("cb", 2), ("pure", 3)):
        evs = [r[col] for r in rows]
        out[f"{name}_returns"] = np.stack([e.returns for e in evs])
        out[f"{name}_mean"] = np.array([e.returns.mean() for e in evs])
        out[f"{name}_std"] = np.array([e.returns.std(ddof=1) for e in evs])
        out[f"{name}_crashes"] = np.array([e.crashed.sum() for e in evs], dtype=np.int64)
        out[f"{name}_teacher_fraction"] = np.array([e.teacher_fraction.mean() for e in evs])
    return out
