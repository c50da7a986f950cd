"""The figures pipeline on a Dask cluster started as separate processes, as a user starts one on
a real cluster (``dask scheduler`` and ``dask worker``, here on loopback): the same bytes as the
local run."""

import socket
import subprocess
import sys
import time

import pytest
from test_replicate_cli import replicate, tree_digest

# Fig. 7's units at smoke size (the baseline on 2009-1 and two step-1 runs) and the 20 baselines.
UNITS = ["--profile", "smoke", "--figures", "7,mdps", "--only-compute"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _start(*args):
    return subprocess.Popen(
        [sys.executable, "-m", "dask", *args],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )


def _wait_for_workers(distributed, address: str, n: int, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            with distributed.Client(address, timeout=5) as client:
                client.wait_for_workers(n, timeout=max(1.0, deadline - time.monotonic()))
                return
        except (OSError, TimeoutError):
            time.sleep(0.5)
    raise TimeoutError(f"no {n} Dask workers at {address} after {timeout_s} s")


def test_a_cluster_of_separate_processes_gives_the_bytes_of_the_local_run(tmp_path):
    distributed = pytest.importorskip("distributed", reason="dask[distributed] is not installed")
    local = tmp_path / "local"
    r = replicate(*UNITS, "--jobs", "2", "--cache", str(local), timeout=300)
    assert r.returncode == 0, r.stderr

    address = f"tcp://127.0.0.1:{_free_port()}"
    port = address.rsplit(":", 1)[1]
    procs = [_start("scheduler", "--host", "127.0.0.1", "--port", port, "--no-dashboard")]
    try:
        procs.append(
            _start("worker", address, "--nworkers", "2", "--nthreads", "1", "--no-dashboard")
        )
        _wait_for_workers(distributed, address, 2)
        cluster = tmp_path / "cluster"
        r = replicate(*UNITS, "--scheduler", address, "--cache", str(cluster), timeout=300)
        assert r.returncode == 0, r.stderr
        assert "Dask scheduler" in r.stdout
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
    reference = tree_digest(local)
    assert len(reference) >= 3 * 21  # 21 units: result files and unit.json each
    assert tree_digest(cluster) == reference
