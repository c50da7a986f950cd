"""The figures pipeline: units of work, the result cache, the executors, the saved results.

The pipeline is four modules, each importable on its own; every name of them is importable from
here too (``pipeline.Plan``, ``pipeline.execute``, ``pipeline.draw_context`` …):

* :mod:`pisrl.experiments.units` — what a **unit** is (a kind, a name, a JSON configuration, a
  seed, its inputs), its code version (:func:`unit_version`: the source of its compute function
  and of every module it imports) and its seed (:func:`unit_seed`, from the root seed and its
  name only);
* :mod:`pisrl.experiments.cache` — a :class:`Plan` of units with their **keys** and folders in
  the result cache, the check that a unit's saved files are intact (:func:`check_unit`), and
  :func:`run_unit`, which computes one unit into its folder in any process, under a lock;
* :mod:`pisrl.experiments.executors` — where units run: :class:`LocalExecutor` (worker
  processes) or :class:`DaskExecutor` (a cluster), and :func:`execute`, which schedules a plan's
  units inputs first;
* :mod:`pisrl.experiments.results` — what the draw scripts read: :func:`draw_context`, the saved
  results of a plan through its index, and the manifest of a drawn figure.

Which units a profile has is :mod:`pisrl.experiments.plan`; the command line that computes and
draws them is :mod:`pisrl.experiments.cli`.

Imports: the four modules above and :mod:`pisrl.experiments.progress` (re-exported only).
"""

from __future__ import annotations

from pisrl.experiments.cache import BOOKKEEPING as BOOKKEEPING
from pisrl.experiments.cache import PARENT_CHECK_S as PARENT_CHECK_S
from pisrl.experiments.cache import PARTIAL_TIMING as PARTIAL_TIMING
from pisrl.experiments.cache import PARTIAL_TIMING_INTERVAL_S as PARTIAL_TIMING_INTERVAL_S
from pisrl.experiments.cache import PROGRESS_INTERVAL_S as PROGRESS_INTERVAL_S
from pisrl.experiments.cache import Plan as Plan
from pisrl.experiments.cache import call as call
from pisrl.experiments.cache import check_unit as check_unit
from pisrl.experiments.cache import discard_results as discard_results
from pisrl.experiments.cache import folder_lock as folder_lock
from pisrl.experiments.cache import init_worker as init_worker
from pisrl.experiments.cache import is_complete as is_complete
from pisrl.experiments.cache import resolve as resolve
from pisrl.experiments.cache import result_files as result_files
from pisrl.experiments.cache import run_unit as run_unit
from pisrl.experiments.executors import DaskExecutor as DaskExecutor
from pisrl.experiments.executors import LocalExecutor as LocalExecutor
from pisrl.experiments.executors import RunReport as RunReport
from pisrl.experiments.executors import configure_numba_cache as configure_numba_cache
from pisrl.experiments.executors import execute as execute
from pisrl.experiments.executors import interleave_kinds as interleave_kinds
from pisrl.experiments.executors import numba_cache_dir as numba_cache_dir
from pisrl.experiments.executors import probe_scheduler as probe_scheduler
from pisrl.experiments.progress import format_duration as format_duration
from pisrl.experiments.results import ENV_OUT as ENV_OUT
from pisrl.experiments.results import ENV_PROFILE as ENV_PROFILE
from pisrl.experiments.results import ENV_PUBLISH as ENV_PUBLISH
from pisrl.experiments.results import ENV_RESULTS as ENV_RESULTS
from pisrl.experiments.results import DrawContext as DrawContext
from pisrl.experiments.results import UnitResult as UnitResult
from pisrl.experiments.results import draw_context as draw_context
from pisrl.experiments.results import load_index as load_index
from pisrl.experiments.results import output_manifest as output_manifest
from pisrl.experiments.units import DEFAULT_ROOT_SEED as DEFAULT_ROOT_SEED
from pisrl.experiments.units import ORCHESTRATION_MODULES as ORCHESTRATION_MODULES
from pisrl.experiments.units import PRESENTATION_MODULES as PRESENTATION_MODULES
from pisrl.experiments.units import PipelineError as PipelineError
from pisrl.experiments.units import Unit as Unit
from pisrl.experiments.units import compute_version as compute_version
from pisrl.experiments.units import unit_seed as unit_seed
from pisrl.experiments.units import unit_version as unit_version
