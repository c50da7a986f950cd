"""The frontier search: which step-2 parameters learn well without crashing (beyond the paper).

A study on Optuna over every published value of step 2's parameters and beyond each, the
readings of the listings included (:mod:`~pisrl.experiments.search.space`); trials pruned by
successive halving on their greedy cost at intermediate budgets, their crashes a constraint of
the TPE sampler (:mod:`~pisrl.experiments.search.study`); the best trials validated on fresh
search seeds at 6 000 000 and 30 000 000 steps, a choice per budget, and the record committed
under ``replication/search/`` (:mod:`~pisrl.experiments.search.record`); the paper profile's
re-runs of the choices on the reported seeds, and the ablation
(:mod:`~pisrl.experiments.search.reruns`).
``python -m pisrl --profile search`` (``nox -s search``) runs it; ``docs/figures/frontier.md``
describes it with its numbers.

The names below are the package's public interface (what the pipeline and the draw scripts use).

Imports: its own modules, which import numpy, Optuna (lazily), the step-2 run and the pipeline.
"""

from pisrl.experiments.search.record import (
    CHOSEN_FILE,
    RECORD_DIR,
    STAGES,
    SearchState,
    choices,
    design_cost,
    importances,
    pareto,
    pool,
    pooled_runs,
    rank,
    read_chosen,
    record_dir,
    search_state,
    stages,
    trial_fields,
    trial_rows,
    write_record,
)
from pisrl.experiments.search.reruns import (
    INGREDIENT_FIELDS,
    ablations,
    best_entry,
    best_units,
    budget_label,
)
from pisrl.experiments.search.study import (
    CRASH_LIMIT,
    DESIGN,
    DESIGNS,
    Design,
    design,
    finished,
    finished_trials,
    load_study,
    prepare,
    run_outcome,
    run_worker,
    seed_name,
)

__all__ = [
    "CHOSEN_FILE",
    "CRASH_LIMIT",
    "INGREDIENT_FIELDS",
    "RECORD_DIR",
    "STAGES",
    "DESIGN",
    "DESIGNS",
    "Design",
    "design",
    "SearchState",
    "ablations",
    "best_entry",
    "best_units",
    "budget_label",
    "choices",
    "design_cost",
    "finished",
    "finished_trials",
    "importances",
    "load_study",
    "pareto",
    "pool",
    "pooled_runs",
    "stages",
    "prepare",
    "rank",
    "read_chosen",
    "record_dir",
    "run_outcome",
    "run_worker",
    "search_state",
    "seed_name",
    "trial_fields",
    "trial_rows",
    "write_record",
]
