"""The harness: runs and checkpoints, evaluations, the figures pipeline, the CLI, the report.

* :mod:`pisrl.experiments.step1` — step 1's resumable run, its evaluations and the θ procedure;
* :mod:`pisrl.experiments.step2` — step 2's configuration, named variants and resumable run;
* :mod:`pisrl.experiments.evaluation` — flying a case base, the teacher or the pure case base;
* :mod:`pisrl.experiments.pipeline` — units, the result cache, local and Dask executors;
* :mod:`pisrl.experiments.replicate` — the plan of the paper's figures and the command line;
* :mod:`pisrl.experiments.figures` — what the draw scripts share: output names, files, inputs;
* :mod:`pisrl.experiments.report` — the verdict table ``REPLICATION.md``;
* :mod:`pisrl.experiments.stats` — bootstrap intervals and summaries;
* :mod:`pisrl.experiments.storage` — atomic writes, checked loads, manifests;
* :mod:`pisrl.experiments.progress` — the progress line.
"""
