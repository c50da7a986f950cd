"""The journal's Fig. 23: where the case base's states lie, relative to the crash limits.

Each state's 12 observations are taken in absolute value and divided by the crash limit of their
kind: 5 m/s for the velocities, 20 m for the positions, the competition's 2·π·2 rad/s for the body
rates and, for the quaternion's x, y, z, √(1 − q_w,min²) = sin 15° (a crash when abs(q_w) falls
below cos 15°, so no component of the vector part can exceed it). A value of 1 is on the limit. The
plain number beside the picture is the fraction of cases within half of every limit.

Imports: the case base, :mod:`pisrl.sim` (and step 2's run and storage in the unit).
"""

from __future__ import annotations

import math

import numpy as np

from pisrl.algorithm.casebase import CaseBase
from pisrl.sim import helicopter

OBS_NAMES = ("u", "v", "w", "x", "y", "z", "p", "q", "r", "qx", "qy", "qz")
CRASH_LIMITS = np.array(
    [helicopter.MAX_VEL] * 3
    + [helicopter.MAX_POS] * 3
    + [helicopter.MAX_RATE] * 3
    + [math.sqrt(1.0 - helicopter.MIN_QW * helicopter.MIN_QW)] * 3
)


def normalised_states(states) -> np.ndarray:
    """abs(s) / the crash limits, (n, 12), for a CaseBase or an (n, 12) array of states."""
    s = states.states if isinstance(states, CaseBase) else np.asarray(states, dtype=np.float64)
    if s.ndim != 2 or s.shape[1] != len(CRASH_LIMITS):
        raise ValueError(f"states must be (n, 12), got {s.shape}")
    return np.abs(s) / CRASH_LIMITS


def fraction_within(states, level: float = 0.5) -> float:
    """The fraction of states within ``level`` of every crash limit (NaN for no state)."""
    x = normalised_states(states)
    return float(np.all(x <= level, axis=1).mean()) if len(x) else math.nan


def snapshot_name(episode: int) -> str:
    return f"snapshot-{int(episode):07d}.npz"


def compute(config: dict, seed: int, out_dir, inputs: dict, progress) -> None:
    """The pipeline's unit of Fig. 23: a step-2 run (:func:`pisrl.experiments.step2.run`, config
    ``config["step2"]``, from the ``case_base.npz`` of the one input) that also saves the case
    base's states after each learning episode of ``config["episodes"]`` (0: the initial case
    base) as ``snapshot-<episode>.npz`` (written when taken, so a resumed run keeps them)."""
    from pathlib import Path

    from pisrl.experiments import step2, storage

    if set(config) != {"step2", "episodes"}:
        raise ValueError(f"a known-space unit takes step2 and episodes, got {sorted(config)}")
    episodes = sorted({int(e) for e in config["episodes"]})
    if not episodes or episodes[0] < 0:
        raise ValueError(f"episodes must be integers >= 0, got {config['episodes']!r}")
    if len(inputs) != 1:
        raise ValueError(f"a known-space unit reads one step-1 unit, got {sorted(inputs)}")
    out_dir = Path(out_dir)
    initial = CaseBase.load(Path(next(iter(inputs.values()))) / "case_base.npz")

    def save(episode, cb):
        if episode in episodes:
            storage.atomic_write_npz(out_dir / snapshot_name(episode), {"states": cb.states})

    save(0, initial)
    step2.run(
        step2.ImprovementConfig.from_dict(config["step2"]),
        seed,
        out_dir,
        initial_case_base=initial,
        progress=progress,
        snapshot=save,
    )
