"""The baseline's unit: the teacher flown on seeded episodes of one MDP (Fig. 7's baseline half).

:func:`compute` is the pipeline's unit of kind ``baseline`` (``baseline/<mdp>``): the
competition's baseline controller, PI-SRL's teacher, over ``episodes`` seeded episodes, its
returns and crashes saved for Fig. 7, the verdict table and the beyond-the-paper table of every
training MDP.

Imports: numpy, :mod:`pisrl.portable`, :mod:`pisrl.sim` and :mod:`pisrl.experiments.storage`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pisrl import portable
from pisrl.experiments import storage
from pisrl.sim.helicopter import evaluate_linear


def compute(config: dict, seed: int, out_dir: Path, inputs: dict, progress) -> None:
    """Fig. 7's baseline half: the teacher over ``episodes`` seeded episodes of ``mdp``.

    Episode e's gust normals are ``portable.standard_normal(default_rng(SeedSequence(seed)
    .spawn(E)[e]), (steps, 6))``, so the first k episodes do not depend on E. Writes
    ``evaluation.npz`` (returns, steps, crashed; each (E,)) and ``result.json``.
    """
    episodes, steps, mdp = int(config["episodes"]), int(config["steps"]), config["mdp"]
    children = np.random.SeedSequence(seed).spawn(episodes)
    returns = np.zeros(episodes)
    lengths = np.zeros(episodes, dtype=np.int64)
    crashed = np.zeros(episodes, dtype=np.bool_)
    chunk = 10
    for lo in range(0, episodes, chunk):
        hi = min(episodes, lo + chunk)
        normals = np.stack(
            [
                portable.standard_normal(np.random.default_rng(c), (steps, 6))
                for c in children[lo:hi]
            ]
        )
        out = evaluate_linear(mdp, normals, steps=steps)
        returns[lo:hi], lengths[lo:hi], crashed[lo:hi] = out.returns, out.steps, out.crashed
        if progress is not None:
            progress(
                hi, float(returns[hi - 1]), int(crashed[:hi].sum()), hi * steps, episodes * steps
            )
    storage.atomic_write_npz(
        out_dir / "evaluation.npz", {"returns": returns, "steps": lengths, "crashed": crashed}
    )
    storage.atomic_write_json(
        out_dir / "result.json",
        {
            "controller": "baseline",
            "mdp": mdp,
            "episodes": episodes,
            "mean_return": float(returns.mean()),
            "crashes": int(crashed.sum()),
        },
    )
