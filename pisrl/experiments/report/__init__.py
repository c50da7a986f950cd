"""The verdict table: every quantity of the paper (Figs. 7–11) and the journal, ours beside it.

:func:`write_report` reads the saved results of a plan (through its index, as the draw scripts do)
and writes ``REPLICATION.md``, ``replication.csv`` and ``replication-samples.npz`` into the output
folder. The package, one module per responsibility:

* :mod:`~pisrl.experiments.report.rules` — the verdict rules (a value, a crash count) and the
  :class:`Row` they are applied to;
* :mod:`~pisrl.experiments.report.reading` — reading the saved results the rows need;
* :mod:`~pisrl.experiments.report.conference` — the rows of the conference paper's Figs. 7–11;
* :mod:`~pisrl.experiments.report.jair` — the rows of the journal version (Figs. 21–24);
* :mod:`~pisrl.experiments.report.beyond` — the rows beyond the paper (other MDPs, ablations, the
  learners' goals, the frontier);
* :mod:`~pisrl.experiments.report.table` — every row built, and the three files written.

Every name of them is importable from here (``report.write_report``, ``report.verdict_value`` …).
Intervals are percentile-bootstrap 95 % intervals of the mean (:mod:`pisrl.experiments.stats`),
over seeds where a row has seeds, over episodes for a single evaluation; the bootstrap's
generator is seeded from the row id, so the same results give the same table. The report only
presents saved results: no unit's key depends on it.

Imports: its own modules (re-exported only).
"""

from __future__ import annotations

from pisrl.experiments.report.beyond import FRONTIER_CRASH_LIMIT as FRONTIER_CRASH_LIMIT
from pisrl.experiments.report.beyond import FRONTIER_GOALS as FRONTIER_GOALS
from pisrl.experiments.report.beyond import LEARNER_GOALS as LEARNER_GOALS
from pisrl.experiments.report.beyond import SHIELD_CRASH_LIMIT as SHIELD_CRASH_LIMIT
from pisrl.experiments.report.beyond import SHIELD_MDP_TOLERANCE as SHIELD_MDP_TOLERANCE
from pisrl.experiments.report.beyond import learner_runs as learner_runs
from pisrl.experiments.report.beyond import rows_beyond as rows_beyond
from pisrl.experiments.report.beyond import rows_frontier as rows_frontier
from pisrl.experiments.report.beyond import rows_learner_goals as rows_learner_goals
from pisrl.experiments.report.beyond import shield_meets_goal as shield_meets_goal
from pisrl.experiments.report.conference import PAPER_BASELINE as PAPER_BASELINE
from pisrl.experiments.report.conference import PAPER_CASE_BASE as PAPER_CASE_BASE
from pisrl.experiments.report.conference import PAPER_EVOLUTION_CRASHES as PAPER_EVOLUTION_CRASHES
from pisrl.experiments.report.conference import PAPER_PISRL_CRASHES as PAPER_PISRL_CRASHES
from pisrl.experiments.report.conference import rows_fig7 as rows_fig7
from pisrl.experiments.report.conference import rows_fig8 as rows_fig8
from pisrl.experiments.report.conference import rows_fig9 as rows_fig9
from pisrl.experiments.report.conference import rows_fig10 as rows_fig10
from pisrl.experiments.report.conference import rows_fig11 as rows_fig11
from pisrl.experiments.report.generalized import rows_generalized as rows_generalized
from pisrl.experiments.report.jair import FIG24_START_CRASHES as FIG24_START_CRASHES
from pisrl.experiments.report.jair import FIG24_TOLERANCE as FIG24_TOLERANCE
from pisrl.experiments.report.jair import JAIR_BEST_EPISODE as JAIR_BEST_EPISODE
from pisrl.experiments.report.jair import JAIR_EPISODES as JAIR_EPISODES
from pisrl.experiments.report.jair import JAIR_FIGURE as JAIR_FIGURE
from pisrl.experiments.report.jair import JAIR_MISSING as JAIR_MISSING
from pisrl.experiments.report.jair import JOURNAL_RISK_LEARNED as JOURNAL_RISK_LEARNED
from pisrl.experiments.report.jair import fig24_starts as fig24_starts
from pisrl.experiments.report.jair import rows_jair as rows_jair
from pisrl.experiments.report.jair import rows_jair_parameters as rows_jair_parameters
from pisrl.experiments.report.jair import rows_journal_rest as rows_journal_rest
from pisrl.experiments.report.reading import ACTION_NAMES as ACTION_NAMES
from pisrl.experiments.report.reading import EVOLUTION_MISSING as EVOLUTION_MISSING
from pisrl.experiments.report.reading import FIG10_VARIANTS as FIG10_VARIANTS
from pisrl.experiments.report.reading import FINAL_EPISODES as FINAL_EPISODES
from pisrl.experiments.report.reading import STEP1_MISSING as STEP1_MISSING
from pisrl.experiments.report.reading import STEP2_MISSING as STEP2_MISSING
from pisrl.experiments.report.reading import baseline_evaluation as baseline_evaluation
from pisrl.experiments.report.reading import crash_positions as crash_positions
from pisrl.experiments.report.reading import fig10_evolution_groups as fig10_evolution_groups
from pisrl.experiments.report.reading import final_return as final_return
from pisrl.experiments.report.reading import learning_crashes as learning_crashes
from pisrl.experiments.report.reading import load_actions as load_actions
from pisrl.experiments.report.reading import load_curve as load_curve
from pisrl.experiments.report.reading import step1_evaluation as step1_evaluation
from pisrl.experiments.report.reading import unit_groups as unit_groups
from pisrl.experiments.report.rules import COUNT_PARTLY as COUNT_PARTLY
from pisrl.experiments.report.rules import COUNT_REPRODUCED as COUNT_REPRODUCED
from pisrl.experiments.report.rules import COUNT_SLACK_PARTLY as COUNT_SLACK_PARTLY
from pisrl.experiments.report.rules import COUNT_SLACK_REPRODUCED as COUNT_SLACK_REPRODUCED
from pisrl.experiments.report.rules import POINTS_PARTLY as POINTS_PARTLY
from pisrl.experiments.report.rules import POINTS_REPRODUCED as POINTS_REPRODUCED
from pisrl.experiments.report.rules import REPORT_SEED as REPORT_SEED
from pisrl.experiments.report.rules import SCI as SCI
from pisrl.experiments.report.rules import VALUE_PARTLY as VALUE_PARTLY
from pisrl.experiments.report.rules import VALUE_REPRODUCED as VALUE_REPRODUCED
from pisrl.experiments.report.rules import VERDICTS as VERDICTS
from pisrl.experiments.report.rules import Row as Row
from pisrl.experiments.report.rules import no_results as no_results
from pisrl.experiments.report.rules import num as num
from pisrl.experiments.report.rules import row_rng as row_rng
from pisrl.experiments.report.rules import summarize_row as summarize_row
from pisrl.experiments.report.rules import verdict_both as verdict_both
from pisrl.experiments.report.rules import verdict_count as verdict_count
from pisrl.experiments.report.rules import verdict_value as verdict_value
from pisrl.experiments.report.table import CSV_FIELDS as CSV_FIELDS
from pisrl.experiments.report.table import ROW_BUILDERS as ROW_BUILDERS
from pisrl.experiments.report.table import build_rows as build_rows
from pisrl.experiments.report.table import csv_text as csv_text
from pisrl.experiments.report.table import markdown as markdown
from pisrl.experiments.report.table import read_csv as read_csv
from pisrl.experiments.report.table import write_report as write_report
