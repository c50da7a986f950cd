"""The whole replication from one command: compute every result, draw every figure, write the table.

Usage (``python -m pisrl.experiments.replicate``, or ``python -m pisrl``, followed by)::

    (no option)                         # the paper profile → paper_figures/
    --profile smoke                     # tiny budgets, → .pisrl-cache/figures-smoke/
    --figures 7,10                      # only what Figures 7 and 10 need
    --only-draw                         # redraw from saved results
    --jobs 2                            # worker processes (default: one per CPU)
    --scheduler tcp://127.0.0.1:8786    # an existing Dask scheduler
    --list                              # the plan: units, keys, done or not

Two steps. **Compute**: the plan's units that are missing or out of date are run and saved in the
cache (``.pisrl-cache/`` or ``--cache``). **Draw**: the draw script of every selected figure
(under ``replication/``) runs as plain Python in a subprocess, reads the saved results and writes
its PNG, data and manifest; then the verdict table ``REPLICATION.md`` and ``replication.csv`` are
written. Run from the repository root (the scripts are found in ``./replication``).

The replication is laid out in modules, each importable on its own; this module runs the command
line and re-exports their names (``replicate.PROFILES``, ``replicate.plan_units``,
``replicate.FIGURES``, ``replicate.main`` …):

* :mod:`pisrl.experiments.profiles` — what each profile computes (:data:`PROFILES`), as data;
* :mod:`pisrl.experiments.plan` — the units of a profile (:func:`plan_units`) and their cost;
* :mod:`pisrl.experiments.draw` — which units each figure reads (:data:`FIGURES`), its draw
  scripts, how they run and publish, the verdict table;
* :mod:`pisrl.experiments.cli` — the options, :func:`main` and :func:`cli`;
* the units' compute functions live with their learners: :func:`compute_baseline`
  (:mod:`pisrl.experiments.baseline`), :func:`compute_step1`, :func:`compute_evolution`,
  :func:`compute_jair_parameters` are re-exported here under their former names.

Imports: the modules above and the learners' compute functions (re-exported only).
"""

from __future__ import annotations

import sys

# The units' compute functions under the names the plan gave them before they moved to their
# learners (a unit named by one of these strings is keyed by the function it re-exports).
from pisrl.comparators.evolution import compute as compute_evolution  # noqa: F401
from pisrl.experiments.baseline import compute as compute_baseline  # noqa: F401
from pisrl.experiments.cache import Plan as Plan
from pisrl.experiments.cli import JOBS_PER_CPU as JOBS_PER_CPU
from pisrl.experiments.cli import MAX_SCHEDULER_TIMEOUT_S as MAX_SCHEDULER_TIMEOUT_S
from pisrl.experiments.cli import Options as Options
from pisrl.experiments.cli import build_parser as build_parser
from pisrl.experiments.cli import cli as cli
from pisrl.experiments.cli import main as main
from pisrl.experiments.cli import max_jobs as max_jobs
from pisrl.experiments.cli import parse_options as parse_options
from pisrl.experiments.draw import DRAW_RECORD as DRAW_RECORD
from pisrl.experiments.draw import FIGURES as FIGURES
from pisrl.experiments.draw import REPORT_FILES as REPORT_FILES
from pisrl.experiments.draw import Figure as Figure
from pisrl.experiments.draw import draw_figures as draw_figures
from pisrl.experiments.draw import draw_scripts as draw_scripts
from pisrl.experiments.draw import needed_units as needed_units
from pisrl.experiments.draw import parse_figures as parse_figures
from pisrl.experiments.draw import run_script as run_script
from pisrl.experiments.plan import JAIR_STEP2_FIELDS as JAIR_STEP2_FIELDS
from pisrl.experiments.plan import RATE_KIN as RATE_KIN
from pisrl.experiments.plan import SECONDS_PER_STEP as SECONDS_PER_STEP
from pisrl.experiments.plan import SECONDS_PER_STEP_BY_PREFIX as SECONDS_PER_STEP_BY_PREFIX
from pisrl.experiments.plan import estimate as estimate
from pisrl.experiments.plan import jair_sigma_name as jair_sigma_name
from pisrl.experiments.plan import plan_units as plan_units
from pisrl.experiments.plan import rate_family as rate_family
from pisrl.experiments.plan import search_estimate as search_estimate
from pisrl.experiments.procedures import compute_parameters as compute_jair_parameters  # noqa: F401
from pisrl.experiments.profiles import ALL_MDPS as ALL_MDPS
from pisrl.experiments.profiles import EPISODE_STEPS as EPISODE_STEPS
from pisrl.experiments.profiles import FEW_EXTRA_SEEDS as FEW_EXTRA_SEEDS
from pisrl.experiments.profiles import PAPER as PAPER
from pisrl.experiments.profiles import PROFILES as PROFILES
from pisrl.experiments.profiles import ROOT_SEED as ROOT_SEED
from pisrl.experiments.profiles import SEARCH_PROFILES as SEARCH_PROFILES
from pisrl.experiments.profiles import Profile as Profile
from pisrl.experiments.step1 import compute as compute_step1  # noqa: F401
from pisrl.experiments.units import PipelineError as PipelineError
from pisrl.experiments.units import Unit as Unit
from pisrl.experiments.units import unit_seed as unit_seed

if __name__ == "__main__":
    sys.exit(cli())
