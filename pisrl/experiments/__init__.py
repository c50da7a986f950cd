"""The harness: runs and checkpoints, evaluations, the figures pipeline, the CLI, the report.

* :mod:`pisrl.experiments.pipeline` — units, the result cache, local and Dask executors;
* :mod:`pisrl.experiments.replicate` — the plan of the paper's figures and the command line;
* :mod:`pisrl.experiments.report` — the verdict table ``REPLICATION.md``;
* :mod:`pisrl.experiments.stats` — bootstrap intervals and summaries;
* :mod:`pisrl.experiments.storage` — atomic writes, checked loads, manifests;
* :mod:`pisrl.experiments.progress` — the progress line.
"""
