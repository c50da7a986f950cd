"""The harness: runs and checkpoints, evaluations, the figures pipeline, the CLI, the report.

The runs:

* :mod:`pisrl.experiments.step1` — step 1's resumable run, its evaluations and the θ procedure;
* :mod:`pisrl.experiments.step2` — step 2's named variants, resumable run and summary;
* :mod:`pisrl.experiments.baseline` — the teacher's evaluations (the baseline units);
* :mod:`pisrl.experiments.evaluation` — flying a case base, the teacher or the pure case base;
* :mod:`pisrl.experiments.procedures`, :mod:`~pisrl.experiments.journal`,
  :mod:`~pisrl.experiments.initial_policies`, :mod:`~pisrl.experiments.known_space` — the
  journal version's procedures, statistics, Fig. 24's starts and Fig. 23's snapshots;
* :mod:`pisrl.experiments.search`, :mod:`~pisrl.experiments.generalization` — the frontier
  search and the generalized task (beyond the paper).

The pipeline and the command line:

* :mod:`pisrl.experiments.profiles` — what each profile computes, as data;
* :mod:`pisrl.experiments.plan` — the units of a profile and their cost;
* :mod:`pisrl.experiments.units`, :mod:`~pisrl.experiments.cache`,
  :mod:`~pisrl.experiments.executors`, :mod:`~pisrl.experiments.results` — a unit, its key and
  seed; the result cache and a unit computed into it; the executors; what the draw scripts
  read (all re-exported by :mod:`pisrl.experiments.pipeline`);
* :mod:`pisrl.experiments.draw` — the figures' draw scripts, run and published;
* :mod:`pisrl.experiments.cli` — the command line (``python -m pisrl``;
  :mod:`pisrl.experiments.replicate` re-exports its names);
* :mod:`pisrl.experiments.figures` — what the draw scripts share: output names, files, inputs;
* :mod:`pisrl.experiments.report` — the verdict table ``REPLICATION.md`` (the rules, the rows,
  the writer);
* :mod:`pisrl.experiments.stats` — bootstrap intervals and summaries;
* :mod:`pisrl.experiments.storage` — checkpoints, random states, manifests;
* :mod:`pisrl.experiments.progress` — the progress line.

Imports: nothing (a package of modules); ``docs/where.md`` says which module holds what.
"""
