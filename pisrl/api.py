"""The public API: the two steps of PI-SRL and the comparator, each one call.

Each function runs in memory and returns a result object; ``out_dir`` is optional. With a folder,
the run writes its files there (checkpoints included) and a finished or interrupted run in the
same folder is returned or resumed; without one, the files go to a temporary folder that is
removed once the result has been read back into memory.

Every function takes one integer ``seed``; the run makes one ``numpy.random.SeedSequence`` from
it and spawns it into named children (see each run's module), so the same seed gives the same
numbers.

Imports: the algorithm, the comparators and the harness's runs (:mod:`pisrl.experiments.step2`,
:mod:`pisrl.experiments.storage`): the top of the package, imported only by ``pisrl``.
"""

from __future__ import annotations

import dataclasses
import os
import tempfile
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pisrl.algorithm.casebase import CaseBase
from pisrl.algorithm.config import ImitationConfig, ImprovementConfig
from pisrl.algorithm.fig3_imitation import ImitationResult
from pisrl.algorithm.fig3_imitation import imitate as _imitate
from pisrl.comparators import evolution, shield
from pisrl.comparators.evolution import EvolutionConfig, EvolutionResult
from pisrl.comparators.shield import ShieldConfig
from pisrl.experiments import step2, storage
from pisrl.experiments.step2 import ImprovementResult


@contextmanager
def _folder(out_dir: str | os.PathLike | None):
    if out_dir is not None:
        yield Path(out_dir).expanduser()
        return
    with tempfile.TemporaryDirectory(prefix="pisrl-") as tmp:
        yield Path(tmp)


def imitate(
    config: ImitationConfig | None = None,
    *,
    seed: int | np.random.Generator = 0,
    case_base: CaseBase | None = None,
) -> ImitationResult:
    """Step 1 of PI-SRL (Fig. 3 with Fig. 4): a case base that imitates the teacher.

    ``config`` defaults to :class:`ImitationConfig` ``()`` (θ = 0.141, μ = 50 000, φ = 10, at most
    100 episodes on 2009 training MDP 1). ``seed`` is an integer or a ``numpy.random.Generator``
    (episode e draws its gusts from it in order). ``case_base`` is continued in place if given.
    """
    if isinstance(seed, np.random.Generator):
        rng = seed
    else:
        rng = np.random.default_rng(storage.check_seed(seed))
    return _imitate(ImitationConfig() if config is None else config, rng, case_base)


def improve(
    case_base: CaseBase | None = None,
    config: ImprovementConfig | None = None,
    *,
    seed: int = 0,
    out_dir: str | os.PathLike | None = None,
    progress=None,
) -> ImprovementResult:
    """Step 2 of PI-SRL (Fig. 5, then Fig. 6 with Eq. 2 until the budget is spent).

    ``case_base`` is the step-1 case base (copied; ``None`` runs step 1 first, D17). ``config``
    defaults to :class:`ImprovementConfig` ``()``, the literal algorithm with the documented
    parameters. The result holds the final case base, the learning curve and the summary with its
    paired final evaluation; ``result.out_dir`` is ``None`` when no folder was given.
    """
    config = ImprovementConfig() if config is None else config
    with _folder(out_dir) as folder:
        result = step2.run(config, seed, folder, initial_case_base=case_base, progress=progress)
        if out_dir is None:
            result.out_dir = None
    return result


@dataclass
class EvolutionRun:
    """A finished evolutionary run in memory: the summary and its arrays."""

    result: EvolutionResult
    """the summary (``result.json``); its ``out_dir`` is ``None`` when no folder was given"""
    curve: dict[str, np.ndarray]
    """per candidate episode: returns, crashed, steps, generation, … (``curve.npz``)"""
    best: dict[str, np.ndarray]
    """the best controller: its parameter vector ``theta`` and its weights (``best.npz``)"""


def evolve(
    config: EvolutionConfig | None = None,
    *,
    seed: int = 0,
    out_dir: str | os.PathLike | None = None,
    progress=None,
) -> EvolutionRun:
    """The evolutionary comparator, or the shielded learner when ``config`` is a
    :class:`ShieldConfig`. ``config`` defaults to :class:`EvolutionConfig` ``()``."""
    config = EvolutionConfig() if config is None else config
    learner = shield if isinstance(config, ShieldConfig) else evolution
    with _folder(out_dir) as folder:
        result = learner.run(config, seed, folder, progress=progress)
        curve = dict(result.curve())
        best = dict(evolution.load_best(folder))
    if out_dir is None:
        result = dataclasses.replace(result, out_dir=None)
    return EvolutionRun(result, curve, best)
