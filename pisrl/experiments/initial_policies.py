"""The initial case bases of the journal's Fig. 24: a very poor, a poor and a near-optimal start.

The journal runs step 2 (σ = 9·10⁻³) from three other initial policies and describes them only by
their behaviour: a very poor one (crashes in nearly every episode, −108 548.03 per episode), a
poor one (occasional crashes, −91 723.89) and a near-optimal one (no crash, −13 940.1). How they
are made is decision D25 (``docs/decisions.md``):

* **very poor** and **poor**: :func:`perturb_actions` of a step-1 case base (step 1's machinery,
  the journal's configuration): every case's action gets its own fixed Gaussian error, standard
  deviation :data:`ACTION_NOISE` (0.15 and 0.06): a teacher demonstration recorded badly. Step 2's
  safety function still flies the teacher in unknown states, so the errors crash the helicopter
  only inside the known space, where they act.
* **near-optimal**: :func:`relabel_actions` of the step-1 case base by :func:`tuned_controller`, a
  (1+1)-evolution strategy on the teacher's nine gains and four biases (a better linear
  controller than the teacher): the teacher's known states, the better controller's actions.
  (:func:`imitate_controller`, recording the tuned controller's own flights as step 1 records the
  teacher, gave a start the teacher flies 99.6 % of the time: its cases are too sparse.)

The noise levels were chosen by measuring the starts' crash rates against the journal's
descriptions; :func:`score` measures a start as step 2 starts from it (the teacher in unknown
states).

Imports: the case base, the evaluations, :mod:`pisrl.sim`, :mod:`pisrl.portable` (and
:mod:`pisrl.experiments.storage` in the unit).
"""

from __future__ import annotations

import math

import numpy as np

from pisrl import portable
from pisrl.algorithm.casebase import CaseBase
from pisrl.experiments.evaluation import evaluate
from pisrl.sim import helicopter
from pisrl.sim.helicopter import ACTION_SIZE, EPISODE_STEPS, OBS_SIZE
from pisrl.sim.teacher import TEACHER_B, TEACHER_W

STARTS = ("very_poor", "poor", "near_optimal")
#: The journal's per-episode scores of the three starts (Fig. 24).
JOURNAL_SCORES = {"very_poor": -108_548.03, "poor": -91_723.89, "near_optimal": -13_940.1}
ACTION_NOISE = {"very_poor": 0.15, "poor": 0.06, "near_optimal": 0.0}
#: Flat indices of the teacher's nonzero gains (row-major in its 4 × 12 W).
TEACHER_ENTRIES = np.flatnonzero(TEACHER_W.ravel())


def _generator(rng) -> np.random.Generator:
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    return rng


def imitate_controller(
    W: np.ndarray,
    b: np.ndarray,
    rng: np.random.Generator,
    *,
    episodes: int = 10,
    theta: float = 0.3,
    action_noise: float = 0.0,
    mdp: str = "2009-1",
) -> CaseBase:
    """A case base of ``episodes`` demonstrations of ``a = W·o + b`` (see the module's
    docstring). ``rng`` draws each episode's gusts, (6000, 6), then the noise of its new cases."""
    rng = _generator(rng)
    W = np.asarray(W, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if W.shape != (ACTION_SIZE, OBS_SIZE) or b.shape != (ACTION_SIZE,):
        raise ValueError(f"W must be (4, 12) and b (4,), got {W.shape} and {b.shape}")
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be an integer >= 1, got {episodes!r}")
    if not (isinstance(theta, int | float) and theta > 0):
        raise ValueError(f"theta must be a number > 0, got {theta!r}")
    if not (isinstance(action_noise, int | float) and 0 <= action_noise <= 1):
        raise ValueError(f"action_noise must be a number in [0, 1], got {action_noise!r}")
    cb = CaseBase(OBS_SIZE, ACTION_SIZE, capacity=8192)
    cb.track_uses = True
    for e in range(episodes):
        gusts = portable.standard_normal(rng, (EPISODE_STEPS, 6))
        flight = helicopter.rollout(lambda o: portable.mat_vec(W, o) + b, mdp, gusts)
        new = []
        for k in range(len(flight.actions)):
            s = flight.observations[k]
            if len(cb) == 0 or cb.nearest(s).distance >= theta:
                new.append(k)
                cb.add(s, np.clip(flight.actions[k], -1.0, 1.0), 0.0, e)
        if action_noise > 0 and new:
            # the recorded actions of this episode's new cases, each with its own fixed error
            errors = action_noise * portable.standard_normal(rng, (len(new), ACTION_SIZE))
            for cid, err in zip(range(cb.next_id - len(new), cb.next_id), errors, strict=True):
                slot = cb.slot_of(cid)
                a = np.clip(cb.data.actions[slot] + err, -1.0, 1.0)
                cb.replace(cid, a, 0.0, e)
        if flight.crashed:
            break
    return cb


def perturb_actions(case_base: CaseBase, rng: np.random.Generator, action_noise: float) -> CaseBase:
    """A copy of ``case_base`` whose every action (in id order) is moved by its own error per
    dimension, drawn from N(0, σ²) with σ = ``action_noise``, clipped to [−1, 1]; states, ids,
    values and use counts are kept."""
    rng = _generator(rng)
    if not isinstance(case_base, CaseBase):
        raise TypeError(f"case_base must be a CaseBase, got {type(case_base).__name__}")
    if not (isinstance(action_noise, int | float) and 0 <= action_noise <= 1):
        raise ValueError(f"action_noise must be a number in [0, 1], got {action_noise!r}")
    out = case_base.copy()
    ids = np.sort(out.ids)
    errors = action_noise * portable.standard_normal(rng, (len(ids), out.n_action))
    for cid, err in zip(ids, errors, strict=True):
        slot = out.slot_of(int(cid))
        a = np.clip(out.data.actions[slot] + err, -1.0, 1.0)
        out.data.actions[slot] = a
    return out


def relabel_actions(case_base: CaseBase, W: np.ndarray, b: np.ndarray) -> CaseBase:
    """A copy of ``case_base`` whose every action is the controller's, clip(W·s + b, −1, 1), at
    the case's state."""
    if not isinstance(case_base, CaseBase):
        raise TypeError(f"case_base must be a CaseBase, got {type(case_base).__name__}")
    W = np.asarray(W, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if W.shape != (ACTION_SIZE, OBS_SIZE) or b.shape != (ACTION_SIZE,):
        raise ValueError(f"W must be (4, 12) and b (4,), got {W.shape} and {b.shape}")
    out = case_base.copy()
    slots = out.slots
    actions = portable.mat_mul(np.ascontiguousarray(out.data.states[slots]), W.T.copy()) + b
    out.data.actions[slots] = np.clip(actions, -1.0, 1.0)
    return out


def tuned_controller(
    rng: np.random.Generator, *, evaluations: int = 400, episodes: int = 4, mdp: str = "2009-1"
) -> tuple[np.ndarray, np.ndarray]:
    """(W, b): a (1+1)-evolution strategy with the one-fifth success rule on the teacher's nine
    gains and four biases, from the teacher; fitness the mean return of ``episodes`` fixed gust
    sequences (drawn first from ``rng``), ``evaluations`` candidates."""
    rng = _generator(rng)
    gusts = portable.standard_normal(rng, (episodes, EPISODE_STEPS, 6))

    def unpack(x):
        W = np.zeros(ACTION_SIZE * OBS_SIZE)
        W[TEACHER_ENTRIES] = x[: len(TEACHER_ENTRIES)]
        return W.reshape(ACTION_SIZE, OBS_SIZE), x[len(TEACHER_ENTRIES) :].copy()

    def fitness(x):
        W, b = unpack(x)
        out = helicopter.evaluate_linear(mdp, gusts, weights=W, bias=b)
        return -np.inf if out.crashed.any() else float(out.returns.mean())

    x = np.concatenate([TEACHER_W.ravel()[TEACHER_ENTRIES], TEACHER_B])
    scale = np.maximum(np.abs(x), 0.01)  # relative steps: gains of very different sizes
    f = fitness(x)
    step = 0.1
    for _ in range(evaluations):
        y = x + step * scale * portable.standard_normal(rng, len(x))
        g = fitness(y)
        if g > f:
            x, f = y, g
            step *= 1.5
        else:
            step /= math.sqrt(math.sqrt(1.5))  # 1.5^(−1/4)
    return unpack(x)


def make_start(
    name: str,
    rng: np.random.Generator,
    step1_case_base: CaseBase | None = None,
    *,
    evaluations: int = 400,
) -> CaseBase:
    """The initial case base ``name`` (one of :data:`STARTS`) from ``rng`` and the step-1 case
    base ``step1_case_base`` (required: every start changes its actions)."""
    rng = _generator(rng)
    if name not in STARTS:
        raise ValueError(f"name must be one of {STARTS}, got {name!r}")
    if step1_case_base is None:
        raise ValueError(f"the {name} start changes a step-1 case base: give step1_case_base")
    if name == "near_optimal":
        return relabel_actions(step1_case_base, *tuned_controller(rng, evaluations=evaluations))
    return perturb_actions(step1_case_base, rng, ACTION_NOISE[name])


def compute(config: dict, seed: int, out_dir, inputs: dict, progress) -> None:
    """The pipeline's unit: the start ``config["start"]`` from the seed, perturbing the
    ``case_base.npz`` of the one input (a step-1 unit); writes
    ``case_base.npz`` and ``result.json`` (its :func:`score` on 20 episodes)."""
    from pathlib import Path

    from pisrl.experiments import storage

    if set(config) - {"start", "episodes", "evaluations"}:
        raise ValueError(
            f"an initial-policy unit takes start, episodes and evaluations, got {sorted(config)}"
        )
    base = None
    for folder in inputs.values():
        base = CaseBase.load(Path(folder) / "case_base.npz")
    make, check = np.random.SeedSequence(seed).spawn(2)
    evaluations = int(config.get("evaluations", 400))
    cb = make_start(config["start"], np.random.default_rng(make), base, evaluations=evaluations)
    cb.save(Path(out_dir) / "case_base.npz")
    summary = score(cb, np.random.default_rng(check), episodes=int(config.get("episodes", 20)))
    storage.atomic_write_json(Path(out_dir) / "result.json", {"start": config["start"], **summary})


def score(case_base: CaseBase, rng: np.random.Generator, *, episodes: int = 20, theta: float = 0.3):
    """The start's policy as step 2 starts from it (the teacher in unknown states) on
    ``episodes`` fresh episodes: returns, crashes, the mean return of the episodes without a
    crash and the teacher's share of the steps."""
    rng = _generator(rng)
    gusts = portable.standard_normal(rng, (episodes, EPISODE_STEPS, 6))
    ev = evaluate(case_base, theta, "case_base", gusts)
    ok = ~ev.crashed
    return {
        "episodes": episodes,
        "crashes": int(ev.crashed.sum()),
        "mean_return": float(ev.returns.mean()),
        "mean_return_without_crashed": float(ev.returns[ok].mean()) if ok.any() else None,
        "teacher_fraction": float(ev.teacher_fraction.mean()),
        "size": len(case_base),
    }
