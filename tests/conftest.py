"""Shared fixtures: the golden episodes; the Hypothesis profiles ("ci" is the default)."""

from __future__ import annotations

import io
import json
import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

DATA = Path(__file__).parent / "data"

# "ci": reproducible and quick (the whole suite stays fast); "dev": a deeper search by hand,
# `HYPOTHESIS_PROFILE=dev pytest`.
settings.register_profile(
    "ci",
    deadline=None,
    max_examples=20,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile("dev", deadline=None, max_examples=300)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


@pytest.fixture(scope="session")
def golden_noisefree() -> dict:
    """The noise-free baseline episode on 2009 MDP 1 (``golden-mdp1-noisefree.json``)."""
    return json.loads((DATA / "golden-mdp1-noisefree.json").read_text())


@pytest.fixture(scope="session")
def golden_normals() -> dict[str, np.ndarray]:
    """The same episode with gust noise (``golden-mdp1-normals.npz``), as arrays."""
    with np.load(DATA / "golden-mdp1-normals.npz", allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


@pytest.fixture
def dask_scheduler():
    """The address of a one-worker, one-thread Dask cluster on the loopback (skipped without
    ``dask[distributed]``)."""
    distributed = pytest.importorskip("distributed", reason="dask[distributed] is not installed")
    with distributed.LocalCluster(
        n_workers=1,
        threads_per_worker=1,
        processes=False,
        protocol="tcp",
        host="127.0.0.1",
        dashboard_address=None,
    ) as cluster:
        yield cluster.scheduler_address


class _Terminal(io.StringIO):
    def isatty(self):
        return True


@pytest.fixture
def terminal() -> io.StringIO:
    """A text stream that says it is a terminal (for the live progress line)."""
    return _Terminal()
