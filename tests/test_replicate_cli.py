"""`python -m pisrl.experiments.replicate` as a user runs it: one-line errors, resumable, and the
same bytes whatever the executor."""

import contextlib
import hashlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pisrl.experiments import pipeline

ROOT = Path(__file__).resolve().parent.parent
# The smoke profile's baseline units: 20 small units, enough to be killed in the middle.
SMALL = ["--profile", "smoke", "--figures", "mdps"]


def cli_command(*args) -> tuple[list[str], dict]:
    """The command line as a user runs it, and its environment."""
    env = {**os.environ, "PYTHONHASHSEED": "0"}
    env.pop("PISRL_DEBUG", None)
    return [sys.executable, "-m", "pisrl.experiments.replicate", *args], env


def replicate(*args, cwd=ROOT, timeout=120, **kw):
    argv, env = cli_command(*args)
    return subprocess.run(
        argv,
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
        stdin=subprocess.DEVNULL,
        **kw,
    )


def tree_digest(folder: Path) -> dict:
    """SHA-256 of every file under ``folder`` except timings, locks, logs and indexes."""
    out = {}
    for f in sorted(folder.rglob("*")):
        rel = f.relative_to(folder).as_posix()
        if not f.is_file() or f.name in {"timing.json", ".lock"}:
            continue
        if rel.startswith(("logs/", "runs/")) or f.name.startswith("."):
            continue
        out[rel] = hashlib.sha256(f.read_bytes()).hexdigest()
    return out


@pytest.fixture(scope="module")
def computed(tmp_path_factory):
    """One uninterrupted computation of the small units, with one worker."""
    cache = tmp_path_factory.mktemp("reference") / "cache"
    r = replicate(*SMALL, "--only-compute", "--jobs", "1", "--cache", str(cache))
    assert r.returncode == 0, r.stderr
    return cache


@pytest.mark.parametrize(
    "args, message",
    [
        (["--profile", "huge"], "unknown profile 'huge'"),
        (["--figures", "7,13"], "unknown figure 13"),
        (["--figures", ""], "--figures is empty"),
        (["--figures", " , "], "--figures is empty"),
        (["--jobs", "0"], "must be a positive integer"),
        (["--jobs", "-3"], "must be a positive integer"),
        (["--jobs", "two"], "must be a positive integer"),
        (["--seed", "-1"], "non-negative"),
        (["--scheduler", "tcp://127.0.0.1:9", "--scheduler-timeout", "0.5"], "cannot reach"),
        (["--scheduler", "nowhere", "--scheduler-timeout", "0.5"], "bad scheduler address"),
        (["--jobs", "2", "--scheduler", "tcp://127.0.0.1:9"], "exclude each other"),
        (["--profile", "smoke", "--out", "paper_figures"], "another --out"),
        (["--only-draw", "--only-compute"], "not allowed with"),
        (["--bogus"], "unrecognized arguments"),
        (["--units", "nothing/*"], "no unit of the plan matches"),
        (["--scheduler-timeout", "0"], "must be positive"),
    ],
)
def test_bad_input_is_one_line_on_stderr_and_a_failure_that_touches_nothing(
    computed, args, message
):
    before = tree_digest(computed)
    r = replicate(*args, "--cache", str(computed))
    assert r.returncode != 0
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert message in lines[0] and "Traceback" not in r.stderr
    assert tree_digest(computed) == before


def test_an_unwritable_output_folder_is_one_line(computed, tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    before = tree_digest(computed)
    r = replicate(*SMALL, "--cache", str(computed), "--out", str(blocker / "figures"))
    assert r.returncode != 0
    assert len(r.stderr.strip().splitlines()) == 1 and "cannot write the output" in r.stderr
    assert tree_digest(computed) == before


def test_only_draw_without_results_says_what_to_do(tmp_path):
    r = replicate(
        *SMALL, "--only-draw", "--cache", str(tmp_path / "empty"), "--out", str(tmp_path / "o")
    )
    assert r.returncode != 0 and "run without --only-draw" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_the_list_shows_every_unit_with_its_state(computed):
    r = replicate(*SMALL, "--list", "--cache", str(computed))
    assert r.returncode == 0
    lines = r.stdout.strip().splitlines()  # a line per unit; the estimate goes to stderr
    assert len(lines) == 20 and all(line.startswith("done") for line in lines)
    assert "to compute: 0 unit(s)" in r.stderr


def test_a_killed_run_continues_where_it_stopped_and_ends_with_the_same_bytes(computed, tmp_path):
    cache = tmp_path / "cache"
    env = {**os.environ, "PYTHONHASHSEED": "0"}
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "pisrl.experiments.replicate",
            *SMALL,
            "--only-compute",
            "--jobs",
            "1",
            "--cache",
            str(cache),
        ],
        cwd=ROOT,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    deadline = time.monotonic() + 60
    done = 0
    while time.monotonic() < deadline and proc.poll() is None:
        done = len(list(cache.glob("baseline/*/unit.json")))
        if done >= 2:
            break
        time.sleep(0.005)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    done = len(list(cache.glob("baseline/*/unit.json")))
    assert 2 <= done < 20, f"the kill came at {done} of 20 units"
    r = replicate(*SMALL, "--only-compute", "--jobs", "2", "--cache", str(cache))
    assert r.returncode == 0, r.stderr
    assert f"{20 - done} unit(s) computed, {done} already saved" in r.stdout
    assert tree_digest(cache) == tree_digest(computed)


def _session(sid: int) -> list[int]:
    """The processes of session ``sid`` (Linux: read from /proc)."""
    out = []
    for p in Path("/proc").iterdir():
        if p.name.isdigit():
            with contextlib.suppress(OSError):
                if os.getsid(int(p.name)) == sid:
                    out.append(int(p.name))
    return out


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads the processes from /proc")
def test_a_killed_command_leaves_no_worker_computing(tmp_path):
    cache = tmp_path / "cache"
    proc = subprocess.Popen(
        [sys.executable, "-m", "pisrl.experiments.replicate", *SMALL, "--only-compute",
         "--jobs", "2", "--cache", str(cache)],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
    )  # fmt: skip
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and len(_session(proc.pid)) < 3:  # the workers started
        time.sleep(0.05)
    assert len(_session(proc.pid)) >= 3
    proc.kill()  # the command alone, not its session: its workers must notice and end
    proc.wait()
    deadline = time.monotonic() + 4 * pipeline.PARENT_CHECK_S + 10
    while time.monotonic() < deadline and _session(proc.pid):
        time.sleep(0.1)
    left = _session(proc.pid)
    for pid in left:  # do not leave them behind whatever the outcome
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGKILL)
    assert left == []


def test_one_two_workers_and_dask_give_identical_result_files(computed, tmp_path, dask_scheduler):
    two = tmp_path / "two"
    r = replicate(*SMALL, "--only-compute", "--jobs", "2", "--cache", str(two))
    assert r.returncode == 0, r.stderr
    assert tree_digest(two) == tree_digest(computed)
    dask = tmp_path / "dask"
    r = replicate(*SMALL, "--only-compute", "--scheduler", dask_scheduler, "--cache", str(dask))
    assert r.returncode == 0, r.stderr
    assert "Dask scheduler" in r.stdout
    assert tree_digest(dask) == tree_digest(computed)
    assert len(tree_digest(computed)) == 20 * 3  # evaluation.npz, result.json, unit.json


def test_draw_and_table_from_saved_results_without_computing(computed, tmp_path):
    pytest.importorskip("matplotlib", reason="the figures extra (matplotlib) is not installed")
    out = tmp_path / "figures"
    t0 = time.monotonic()
    r = replicate(*SMALL, "--only-draw", "--cache", str(computed), "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert time.monotonic() - t0 < 30
    names = ["png", "csv", "npz", "manifest.json"]
    for name in [f"beyond_mdps.{n}" for n in names] + [
        "REPLICATION.md",
        "replication.csv",
        "replication-samples.npz",
    ]:
        assert (out / name).is_file(), name
    assert "compute:" not in r.stdout


@pytest.mark.slow
def test_the_smoke_profile_runs_end_to_end(tmp_path):
    out = tmp_path / "figures"
    r = replicate(
        "--profile", "smoke", "--cache", str(tmp_path / "cache"), "--out", str(out), timeout=600
    )
    assert r.returncode == 0, r.stderr
    assert (out / "REPLICATION.md").is_file() and (out / "replication.csv").is_file()


def test_every_script_under_replication_is_in_the_plan_once_and_exists():
    """No orphan script: each one is a figure's (or a procedure's), and each figure's exists."""
    from pisrl.experiments.replicate import FIGURES, draw_scripts

    on_disk = sorted(p.relative_to(ROOT / "replication") for p in ROOT.glob("replication/**/*.py"))
    planned = [Path(s) for f in FIGURES.values() for s in f.scripts]
    assert sorted(planned) == on_disk
    assert all(len(found) == 1 for found in draw_scripts(ROOT, list(FIGURES)).values())
    assert {p.parts[0] for p in on_disk} == {"paper", "procedures", "beyond", "journal"}


def test_the_drawn_files_share_the_figures_name(tmp_path):
    """Every output is `<name>.<suffix>` of one figure and every figure ends with its manifest."""
    pytest.importorskip("matplotlib", reason="the figures extra (matplotlib) is not installed")
    out = tmp_path / "figures"
    r = replicate(*SMALL, "--cache", str(tmp_path / "cache"), "--out", str(out))
    assert r.returncode == 0, r.stderr
    from pisrl.experiments import storage

    manifest = storage.read_json(out / "beyond_mdps.manifest.json")
    assert manifest["files"] == ["beyond_mdps.png", "beyond_mdps.csv", "beyond_mdps.npz"]
    assert all((out / f).is_file() for f in manifest["files"])
