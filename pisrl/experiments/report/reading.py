"""Reading a plan's saved results for the rows: evaluations, learning curves, groups of units.

What every kind of row reads: a baseline's or a step-1 unit's evaluation, a learning run's curve
(:func:`load_curve`) with its crashes (:func:`learning_crashes`, :func:`crash_positions`) and its
final return (:func:`final_return`), the case bases' actions, and the complete units of a kind
grouped by configuration (:func:`unit_groups`, :func:`fig10_evolution_groups`).

Imports: numpy and the harness's :mod:`pisrl.experiments.storage` and
:mod:`pisrl.experiments.results` (the draw context).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from pisrl.experiments import storage
from pisrl.experiments.results import DrawContext

ACTION_NAMES = ("aileron", "elevator", "rudder", "collective")
#: Fig. 10 draws these step-2 variants; Fig. 11's rows use them too.
FIG10_VARIANTS = ("literal", "variant")
#: Learning episodes whose mean is a run's "final return" (at most a tenth of the run).
FINAL_EPISODES = 100


def baseline_evaluation(unit_dir: Path) -> dict:
    return storage.load_npz(unit_dir / "evaluation.npz", ("returns", "crashed"), "evaluation")


def step1_evaluation(unit_dir: Path) -> dict:
    need = ("case_base_returns", "case_base_crashed", "teacher_returns")
    return storage.load_npz(unit_dir / "evaluation.npz", need, "step-1 evaluation")


def load_curve(unit_dir: Path) -> dict:
    return storage.load_npz(unit_dir / "curve.npz", ("returns", "crashed", "steps"), "curve")


def load_actions(path: Path) -> np.ndarray:
    return storage.load_npz(path, ("actions",), "case base")["actions"]


def final_return(curve: dict, episodes: int = FINAL_EPISODES) -> float:
    """Mean return of the last ``min(episodes, ⌈n/10⌉)`` learning episodes of a curve (n,)."""
    r = np.asarray(curve["returns"], dtype=np.float64)
    k = max(1, min(episodes, math.ceil(len(r) / 10)))
    return float(r[-k:].mean())


def learning_crashes(curve: dict) -> int:
    """Crashed episodes of a run: its learning episodes and, for step 2, its Fig. 5 episodes."""
    n = int(np.sum(curve["crashed"]))
    if "mc_crashed" in curve:
        n += int(np.sum(curve["mc_crashed"]))
    return n


def crash_positions(curve: dict) -> np.ndarray:
    """Where each crash happened, as a fraction of the run's simulator steps (0 = start)."""
    steps = np.cumsum(np.asarray(curve["steps"], dtype=np.float64))
    crashed = np.asarray(curve["crashed"], dtype=bool)
    return steps[crashed] / steps[-1] if len(steps) else np.zeros(0)


def unit_groups(ctx: DrawContext, kind: str) -> dict[str, list]:
    """Complete units of ``kind`` named ``kind/<group>/seed-<r>``, by group, in plan order."""
    out: dict[str, list] = {}
    for u in ctx.of_kind(kind):
        parts = u.name.split("/")
        if len(parts) == 3:  # not kind/<group>/<mdp>/seed-<r>: other MDPs, beyond the paper
            out.setdefault(parts[1], []).append(u)
    return out


def fig10_evolution_groups(ctx: DrawContext) -> dict[str, list]:
    """The comparator's runs that Fig. 10 sets beside PI-SRL, by start: those at the journal's
    length (``evolution/<start>/long/seed-<r>``, 30 000 000 steps, as long as PI-SRL's 5 000
    episodes) when the plan has them, else those at the profile's budget
    (``evolution/<start>/seed-<r>``)."""
    long: dict[str, list] = {}
    for u in ctx.of_kind("evolution"):
        parts = u.name.split("/")
        if len(parts) == 4 and parts[2] == "long" and parts[3].startswith("seed-"):
            long.setdefault(parts[1], []).append(u)
    return long or unit_groups(ctx, "evolution")


STEP1_MISSING = "step 1 (Fig. 3) has no results in this plan yet"
STEP2_MISSING = "step 2 (Fig. 6) has no results in this plan yet"
EVOLUTION_MISSING = "the evolutionary learner (Fig. 10) has no results in this plan yet"
