"""pisrl: a reference replication of PI-SRL on the RL-Competition helicopter hovering task.

The package is laid out as the paper is:

* :mod:`pisrl.sim` — the helicopter simulator, the MDPs, the teacher, the Gymnasium environment
  ``pisrl/HelicopterHover-v0`` (registered on import);
* :mod:`pisrl.algorithm` — PI-SRL: the case base and one module per figure (Figs. 3–6);
* :mod:`pisrl.comparators` — the evolutionary learner and the shield;
* :mod:`pisrl.experiments` — the harness: runs, evaluations, the figures pipeline, the report;
* :mod:`pisrl.portable`, :mod:`pisrl.validation`, :mod:`pisrl.storage` — below them all:
  CPU-independent arithmetic, the checks of arguments and configurations, safe files.

The public API (:mod:`pisrl.api`): :func:`imitate` (step 1), :func:`improve` (step 2),
:func:`evolve` (the comparator, shielded with a :class:`ShieldConfig`), their configuration
classes and :class:`CaseBase`.

Imports: the public names of its subpackages (re-exported) and :mod:`pisrl.api`; no module
of the package imports ``pisrl`` itself back.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("pisrl")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.1.0"

from pisrl.algorithm.casebase import CaseBase
from pisrl.algorithm.config import ImitationConfig, ImprovementConfig
from pisrl.algorithm.fig3_imitation import ImitationResult
from pisrl.api import EvolutionRun, evolve, imitate, improve
from pisrl.comparators.evolution import EvolutionConfig
from pisrl.comparators.shield import ShieldConfig
from pisrl.experiments.step2 import ImprovementResult
from pisrl.sim.env import ENV_ID, register

register()

__all__ = [
    "ENV_ID",
    "CaseBase",
    "EvolutionConfig",
    "EvolutionRun",
    "ImitationConfig",
    "ImitationResult",
    "ImprovementConfig",
    "ImprovementResult",
    "ShieldConfig",
    "__version__",
    "evolve",
    "imitate",
    "improve",
]
