"""The cache proves what it reads, checkpoints are checked before they are trusted, and the
command line fails clearly on bad input: each case as a careless or hostile user meets it."""

from __future__ import annotations

import io
import json
import os
import shutil
import signal
import socket
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from test_replicate_cli import cli_command

import pisrl.storage
from pisrl.comparators import evolution as ev
from pisrl.comparators import shield as sh
from pisrl.experiments import draw, pipeline, replicate, storage
from pisrl.experiments.pipeline import LocalExecutor, Plan, Unit, execute, unit_seed

ROOT = Path(__file__).resolve().parent.parent
BASELINE = "pisrl.experiments.replicate:compute_baseline"


def tiny_plan(cache: Path) -> Plan:
    units = [
        Unit(
            "baseline",
            f"baseline/{m}",
            BASELINE,
            {"mdp": m, "episodes": 2, "steps": 30},
            unit_seed(3, f"baseline/{m}"),
        )
        for m in ("2009-1", "2008-0")
    ]
    return Plan(units, cache)


def unit_files(plan: Plan) -> dict[str, bytes]:
    return {
        f"{n}:{f.name}": f.read_bytes()
        for n in plan.units
        for f in sorted(plan.folder(n).iterdir())
        if f.name not in {"timing.json", ".lock"}
    }


@pytest.fixture
def computed_plan(tmp_path):
    plan = tiny_plan(tmp_path / "cache")
    assert execute(plan, None, LocalExecutor(1)).ok
    return plan, unit_files(plan)


# -- 1. the cache checks the SHA-256 of every result file it reads ---------------------------
def _wrong_numbers(path: Path) -> None:
    z = storage.load_npz(path)
    storage.atomic_write_npz(path, {k: np.zeros_like(v) for k, v in z.items()})


@pytest.mark.parametrize(
    ("damage", "file", "problem"),
    [
        (_wrong_numbers, "evaluation.npz", "altered or truncated"),
        (lambda p: p.write_bytes(p.read_bytes()[:100]), "evaluation.npz", "altered or truncated"),
        (lambda p: p.unlink(), "evaluation.npz", "missing"),
        (lambda p: p.write_text('{"garbage": 1}'), "result.json", "altered or truncated"),
    ],
    ids=["valid-npz-wrong-numbers", "truncated", "deleted", "garbage-json"],
)
def test_a_damaged_result_file_is_named_and_its_unit_recomputed(
    computed_plan, damage, file, problem
):
    plan, before = computed_plan
    name = "baseline/2008-0"
    damage(plan.folder(name) / file)
    complete, problems = plan.check(name)
    assert not complete and len(problems) == 1
    assert problems[0].startswith(f"{file}: {problem}")
    seen = []
    report = execute(plan, None, LocalExecutor(1), on_damaged=lambda n, p: seen.append((n, p)))
    assert report.computed == [name] and report.ok
    assert seen == [(name, problems)] and report.damaged == {name: problems}
    assert unit_files(plan) == before  # recomputed from scratch: the same bytes
    assert plan.check(name) == (True, [])


def test_a_draw_script_never_sees_a_damaged_unit_as_complete(computed_plan, tmp_path):
    plan, _ = computed_plan
    _wrong_numbers(plan.folder("baseline/2009-1") / "evaluation.npz")
    ctx = pipeline.draw_context(plan.write_index("tiny", 3), tmp_path / "out")
    assert [u.name for u in ctx.of_kind("baseline")] == ["baseline/2008-0"]
    with pytest.raises(FileNotFoundError, match=r"evaluation\.npz: altered or truncated"):
        ctx.require("baseline/2009-1")


def test_a_unit_record_naming_a_file_outside_its_folder_is_not_complete(computed_plan):
    plan, _ = computed_plan
    meta_path = plan.folder("baseline/2009-1") / "unit.json"
    meta = json.loads(meta_path.read_text())
    meta["files"]["../../elsewhere.npz"] = "0" * 64
    meta_path.write_text(json.dumps(meta))
    complete, problems = plan.check("baseline/2009-1")
    assert not complete and "outside the unit's folder" in problems[0]


def test_a_damaged_input_stops_its_reader_before_it_runs(computed_plan):
    plan, _ = computed_plan
    up = plan.units["baseline/2009-1"]
    reader = Unit("step1", "reader", BASELINE, {}, 1, inputs=(up.name,))
    plan2 = Plan([up, reader], plan.cache)
    (plan2.folder(up.name) / "evaluation.npz").write_bytes(b"truncated")
    out = pipeline.run_unit(plan2.task("reader"))
    assert out["status"] == "failed"
    assert "evaluation.npz: altered or truncated" in out["error"]


def test_a_garbage_step2_result_is_an_error_naming_the_file(tmp_path):
    from pisrl.experiments import step2

    (tmp_path / "result.json").write_text('{"garbage": 1}')
    with pytest.raises(ValueError, match=r"result\.json is not a step-2 result"):
        step2.run(step2.ImprovementConfig(), 0, tmp_path)


# -- 2. checkpoints ---------------------------------------------------------------------------
class _Stop(Exception):
    pass


def _stop_at(episode: int):
    def progress(e, *_):
        if e == episode:
            raise _Stop

    return progress


def _resign(path: Path, edit) -> None:
    """Edit a checkpoint and give it a matching digest, as a careful forger would."""
    saved = json.loads(path.read_text())
    saved.pop("digest")
    edit(saved)
    saved["digest"] = storage._canonical_digest(saved)
    path.write_text(json.dumps(saved))


def _edit_unsigned(path: Path, edit) -> None:
    saved = json.loads(path.read_text())
    edit(saved)
    path.write_text(json.dumps(saved))


#: Short episodes and evaluations for the checkpoint tests of both learners.
SHORT = {"episode_steps": 100, "eval_episodes": 1, "final_episodes": 2}
SHIELD = sh.ShieldConfig(
    shield="safety", handback_steps=0, fitness="shielded", budget_steps=2_000, **SHORT,
    checkpoint_every=5, seed_episodes=1,
)  # fmt: skip


def _set_steps(saved):
    saved["steps_done"] += 1


CHECKPOINT_DAMAGE = {
    "edited-counter": lambda p: _edit_unsigned(p, _set_steps),
    "edited-random-state": lambda p: _edit_unsigned(
        p, lambda s: s["generators"]["gusts"]["state"].update(state=12345)
    ),
    "resigned-counter": lambda p: _resign(p, _set_steps),
    "resigned-bad-generator": lambda p: _resign(
        p, lambda s: s["generators"]["gusts"].update(bit_generator="os")
    ),
    "resigned-name-outside": lambda p: _resign(
        p, lambda s: s["files"]["cases"].update(name="../../../../x/good.npz")
    ),
    "truncated-cases": lambda p: (
        p.parent / json.loads(p.read_text())["files"]["cases"]["name"]
    ).write_bytes(b"PK"),
    "not-json": lambda p: p.write_text("{"),
}


@pytest.fixture(scope="module")
def shield_runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("shield")
    whole = sh.run(SHIELD, 4, base / "whole")
    cut = base / "cut"
    with pytest.raises(_Stop):
        sh.run(SHIELD, 4, cut, progress=_stop_at(14))
    assert (cut / storage.CHECKPOINT).exists()
    return whole, cut


def _run_files(out: Path) -> dict[str, bytes]:
    return {n: (out / n).read_bytes() for n in (ev.CURVE, ev.BEST, ev.RESULT, sh.CASES)}


@pytest.mark.parametrize("damage", list(CHECKPOINT_DAMAGE))
def test_a_checkpoint_that_fails_its_checks_is_discarded_and_the_run_starts_over(
    shield_runs, tmp_path, damage
):
    whole, cut = shield_runs
    out = tmp_path / "run"
    shutil.copytree(cut, out)
    CHECKPOINT_DAMAGE[damage](out / storage.CHECKPOINT)
    seen = []
    with pytest.warns(storage.CheckpointWarning, match="discarded and the run starts over"):
        sh.run(SHIELD, 4, out, progress=lambda e, *_: seen.append(e))
    assert seen[0] == 1  # from the start, not from the checkpoint
    assert _run_files(out) == _run_files(whole.out_dir)


def test_a_sound_checkpoint_is_resumed(shield_runs, tmp_path):
    whole, cut = shield_runs
    out = tmp_path / "run"
    shutil.copytree(cut, out)
    seen = []
    sh.run(SHIELD, 4, out, progress=lambda e, *_: seen.append(e))
    assert seen[0] > 1
    assert _run_files(out) == _run_files(whole.out_dir)


EVOLUTION = ev.EvolutionConfig(
    start="teacher",
    structure="baseline",
    population=11,  # the episode counts below are generations of 11
    budget_steps=3_000,
    checkpoint_every=12,
    **SHORT,
)


def test_an_edited_evolution_checkpoint_is_discarded(tmp_path):
    whole = ev.run(EVOLUTION, 2, tmp_path / "whole")
    out = tmp_path / "cut"
    with pytest.raises(_Stop):
        ev.run(EVOLUTION, 2, out, progress=_stop_at(26))
    _resign(out / storage.CHECKPOINT, lambda s: s["log"]["returns"].pop())
    seen = []
    with pytest.warns(storage.CheckpointWarning, match="entries, not 21"):
        ev.run(EVOLUTION, 2, out, progress=lambda e, *_: seen.append(e))
    assert seen[0] == 1
    files = (ev.CURVE, ev.BEST, ev.RESULT)
    assert {n: (out / n).read_bytes() for n in files} == {
        n: (whole.out_dir / n).read_bytes() for n in files
    }


def test_another_runs_checkpoint_is_still_an_error_not_discarded(shield_runs, tmp_path):
    _, cut = shield_runs
    out = tmp_path / "run"
    shutil.copytree(cut, out)
    with pytest.raises(ValueError, match="different seed"):
        sh.run(SHIELD, 5, out)
    assert (out / storage.CHECKPOINT).exists()


# -- 3. the scheduler address -----------------------------------------------------------------
class _Listener:
    """A loopback socket that accepts connections and answers with ``reply`` (or nothing)."""

    def __init__(self, reply: bytes | None = None):
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.reply = reply
        self.accepted = threading.Event()
        self.conns = []
        self.stop = threading.Event()
        self.sock.settimeout(0.05)
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self):
        while not self.stop.is_set():
            try:
                conn, _ = self.sock.accept()
            except TimeoutError:
                continue
            except OSError:  # closed
                return
            conn.settimeout(None)
            self.conns.append(conn)
            self.accepted.set()
            if self.reply is not None:
                try:
                    conn.recv(1)  # an HTTP server answers a request
                    conn.sendall(self.reply)
                except OSError:  # the client has gone, or close() came first
                    pass

    def close(self):
        self.stop.set()
        self.thread.join(5)
        self.sock.close()
        for c in self.conns:
            c.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _no_scheduler(address: str, seconds: int) -> str:
    """The command line's one line for a listener at ``address`` that never answers."""
    return (
        f"replicate: error: no Dask scheduler at {address}: the port is open but nothing "
        f"answered within {seconds} s (--scheduler-timeout)"
    )


@pytest.mark.parametrize("reply", [None, b"HTTP/1.0 400 Bad request\r\n\r\n"], ids=["mute", "http"])
def test_a_listener_that_is_not_a_scheduler_fails_within_the_timeout(reply):
    with _Listener(reply) as listener:
        t0 = time.monotonic()
        with pytest.raises(pipeline.PipelineError, match="no Dask scheduler at"):
            pipeline.probe_scheduler(f"tcp://127.0.0.1:{listener.port}", 0.5)
        assert time.monotonic() - t0 < 3


def _replicate(*args, **kw):
    argv, env = cli_command(*args)
    return subprocess.Popen(
        argv,
        cwd=ROOT,
        env=env,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **kw,
    )


def test_the_cli_fails_within_the_timeout_for_a_mute_listener(tmp_path, capsys):
    with _Listener() as listener:
        address = f"tcp://127.0.0.1:{listener.port}"
        args = ["--cache", str(tmp_path), "--scheduler", address, "--scheduler-timeout", "1"]
        status = []
        worker = threading.Thread(target=lambda: status.append(replicate.cli(args)), daemon=True)
        worker.start()
        worker.join(10)  # bounded even when the connection hangs
        assert status == [2]
        err = capsys.readouterr().err
        assert err.strip().splitlines() == [_no_scheduler(address, 1)]


@pytest.mark.slow
def test_the_cli_gives_one_line_within_the_timeout_for_a_mute_listener(tmp_path):
    with _Listener() as listener:
        address = f"tcp://127.0.0.1:{listener.port}"
        args = ["--profile", "smoke", "--figures", "mdps", "--cache", str(tmp_path)]
        proc = _replicate(*args, "--scheduler", address, "--scheduler-timeout", "2")
        out, err = proc.communicate(timeout=40)
        assert proc.returncode == 2
        assert err.splitlines() == [_no_scheduler(address, 2)]


@pytest.mark.slow
def test_ctrl_c_while_waiting_for_a_scheduler_is_one_line(tmp_path):
    with _Listener() as listener:
        address = f"tcp://127.0.0.1:{listener.port}"
        proc = _replicate(
            "--cache", str(tmp_path), "--scheduler", address, "--scheduler-timeout", "60"
        )
        assert listener.accepted.wait(40)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=20)
        assert proc.returncode == 130
        assert len(err.strip().splitlines()) == 1 and "interrupted" in err
        assert "Traceback" not in err and "Exception ignored" not in err


# -- 4. the command line, in this process ------------------------------------------------------
@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--jobs", "5000"], "must be at most"),
        (["--jobs", "99999999999999999999"], "must be at most"),
        (["--scheduler-timeout", "1e400"], "at most 3600 seconds"),
        (["--scheduler-timeout", "nan"], "must be positive"),
        (["--figures", ""], "--figures is empty"),
    ],
)
def test_bad_numbers_are_one_line_and_exit_status_2(args, message, capsys, tmp_path):
    assert replicate.cli([*args, "--cache", str(tmp_path), "--list"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and message in err and "Traceback" not in err


def test_jobs_are_capped_by_the_cpus():
    assert replicate.parse_options(["--jobs", str(replicate.max_jobs())]).jobs > 0
    with pytest.raises(pipeline.PipelineError, match=f"at most {replicate.max_jobs()}"):
        replicate.parse_options(["--jobs", str(replicate.max_jobs() + 1)])


def test_a_cache_and_an_output_under_home_expand_the_user(monkeypatch, tmp_path):
    monkeypatch.setenv("HOME", str(tmp_path))
    opts = replicate.parse_options(["--cache", "~/x", "--out", "~/figures"])
    assert opts.cache == tmp_path / "x" and opts.out == tmp_path / "figures"


def test_numba_caches_outside_the_package(monkeypatch, tmp_path, capsys):
    env = {"XDG_CACHE_HOME": str(tmp_path)}
    assert pipeline.configure_numba_cache(env) == str(tmp_path / "pisrl" / "numba")
    env = {"NUMBA_CACHE_DIR": "/somewhere"}
    assert pipeline.configure_numba_cache(env) == "/somewhere"
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert replicate.cli(["--cache", str(tmp_path / "c"), "--figures", "mdps", "--list"]) == 0
    assert os.environ["NUMBA_CACHE_DIR"] == str(tmp_path / "xdg" / "pisrl" / "numba")
    assert not Path(os.environ["NUMBA_CACHE_DIR"]).is_relative_to(storage.PACKAGE_ROOT)


TINY_PROFILE = replicate.Profile(
    name="tiny",
    description="two baseline units of two short episodes",
    eval_episodes=2,
    baseline_mdps=("2009-1", "2008-0"),
    seeds=0,
    curve_runs=0,
    budget_steps=0,
    ablation_seeds=0,
    mdp_seeds=0,
    jair_runs=0,
    transfer_mdps=0,
    episode_steps=30,
    default_out="figures-tiny",
)

OK_SCRIPT = """
# A draw script that does not import pisrl (whose import costs seconds): the index and the
# output folder come from the environment, as for every draw script.
import json
import os
from pathlib import Path
index = json.loads(Path(os.environ["PISRL_RESULTS"]).read_text())
assert sorted(index["units"]) == ["baseline/2008-0", "baseline/2009-1"]
out = Path(os.environ["PISRL_OUT"])
(out / "{stem}.png").write_text("a figure")
(out / "{stem}.csv").write_text("its data")
if os.environ.get("PISRL_TEST_FAIL") == "{stem}":
    raise SystemExit("this draw fails on purpose")
"""


@pytest.fixture
def tiny_repo(tmp_path, monkeypatch):
    """A repository root with two draw scripts, a tiny profile and one figure that uses both."""
    root = tmp_path / "repo"
    (root / "replication").mkdir(parents=True)
    for stem in ("t_one", "t_two"):
        (root / "replication" / f"{stem}.py").write_text(OK_SCRIPT.replace("{stem}", stem))
    monkeypatch.chdir(root)
    monkeypatch.setitem(replicate.PROFILES, "tiny", TINY_PROFILE)
    monkeypatch.setattr(  # the table of figures the command line reads
        draw,
        "FIGURES",
        {"t": replicate.Figure("t", "tiny", lambda n: n.startswith("baseline/"), ("t_*.py",))},
    )
    monkeypatch.delenv("PISRL_TEST_FAIL", raising=False)
    cache, out = tmp_path / "cache", tmp_path / "out"
    args = ["--profile", "tiny", "--cache", str(cache), "--out", str(out), "--jobs", "1"]
    assert replicate.main(args) == 0
    return root, cache, out


def test_only_draw_works_on_a_read_only_cache(tiny_repo, monkeypatch, capsys):
    _, cache, out = tiny_repo
    index = cache / "runs" / "tiny-2012.json"
    before = (index.stat().st_ino, index.read_bytes())
    args = ["--profile", "tiny", "--cache", str(cache), "--out", str(out), "--only-draw"]
    assert replicate.main(args) == 0
    assert (index.stat().st_ino, index.read_bytes()) == before  # the index is not rewritten
    write = storage.atomic_write_bytes

    def read_only(path, data):
        if Path(path).resolve().is_relative_to(cache.resolve()):
            raise PermissionError(13, "Read-only file system", str(path))
        return write(path, data)

    monkeypatch.setattr(pisrl.storage, "atomic_write_bytes", read_only)  # every writer's
    (out / "REPLICATION.md").unlink()
    assert replicate.main(args) == 0, capsys.readouterr().err
    assert (out / "REPLICATION.md").is_file() and (out / "t_one.png").is_file()


def test_only_draw_names_the_damaged_units(tiny_repo):
    _, cache, out = tiny_repo
    (next(cache.glob("baseline/baseline~2008-0-*")) / "evaluation.npz").write_bytes(b"x")
    args = ["--profile", "tiny", "--cache", str(cache), "--out", str(out), "--only-draw"]
    with pytest.raises(pipeline.PipelineError, match=r"baseline/2008-0 \(evaluation\.npz: alt"):
        replicate.main(args)


def test_a_failed_draw_names_its_stale_figures_and_marks_the_table(tiny_repo, monkeypatch, capsys):
    _, cache, out = tiny_repo
    capsys.readouterr()
    monkeypatch.setenv("PISRL_TEST_FAIL", "t_two")
    args = ["--profile", "tiny", "--cache", str(cache), "--out", str(out), "--only-draw"]
    assert replicate.main(args) == 1
    err = capsys.readouterr().err
    assert "replication/t_two.py failed" in err
    assert f"these files in {out} are from an earlier draw: t_two.csv, t_two.png" in err
    md = (out / "REPLICATION.md").read_text()
    assert "Incomplete draw" in md and "`t_two.png`" in md
    assert not list(out.glob(".staging-*"))


def test_a_failed_table_leaves_no_table_that_looks_current(tiny_repo, monkeypatch, capsys):
    from pisrl.experiments import report

    _, cache, out = tiny_repo
    capsys.readouterr()

    def broken(*a, **k):
        raise RuntimeError("the table breaks")

    monkeypatch.setattr(report, "write_report", broken)
    args = ["--profile", "tiny", "--cache", str(cache), "--out", str(out), "--only-draw"]
    assert replicate.main(args) == 1
    err = capsys.readouterr().err
    assert "the verdict table failed: RuntimeError: the table breaks" in err
    assert "removed the earlier draw's REPLICATION.md" in err
    assert not (out / "REPLICATION.md").exists()


def test_a_recomputed_unit_is_reported_on_stderr(tiny_repo, capsys):
    _, cache, out = tiny_repo
    (next(cache.glob("baseline/baseline~2009-1-*")) / "result.json").write_text('{"garbage": 1}')
    capsys.readouterr()
    args = ["--profile", "tiny", "--cache", str(cache), "--out", str(out), "--jobs", "1"]
    assert replicate.main(args) == 0
    io_ = capsys.readouterr()
    assert (
        "replicate: unit baseline/2009-1: result.json: altered or truncated (its SHA-256 differs "
        "from unit.json); computing it again" in io_.err
    )
    assert "1 unit(s) computed, 1 already saved" in io_.out


# -- 5. progress in a log ---------------------------------------------------------------------
def test_progress_in_a_log_is_a_line_per_unit_and_a_heartbeat():
    from pisrl.experiments.progress import ProgressDisplay

    log = io.StringIO()  # not a terminal
    d = ProgressDisplay(log, heartbeat_s=0.05)
    d.begin(total=2, cost={"a": 100.0, "b": 100.0}, executor="this process")
    d.message(("start", "a"))
    d.message(("progress", "a", 3, -120.0, 2, 50.0, 100.0))
    time.sleep(0.3)
    d.unit_finished("a", "done")
    d.end()
    lines = log.getvalue().splitlines()
    assert lines[0] == "compute: 2 unit(s) to compute on this process"
    beats = [ln for ln in lines if ln.startswith("[0/2] running")]
    assert beats and "crashes so far 2" in beats[0] and "ETA" in beats[0]
    assert "latest: a  ep 3" in beats[0]
    assert any(ln.startswith("[1/2] done a | crashes so far 2") for ln in lines)
    assert "\r" not in log.getvalue()


def test_progress_in_a_terminal_is_one_live_line(terminal):
    from pisrl.experiments.progress import ProgressDisplay

    tty = terminal
    d = ProgressDisplay(tty, min_interval_s=0.0)
    d.begin(total=2, cost={"a": 1.0, "b": 1.0})
    d.message(("progress", "a", 7, -5.0, 1, 0.5, 1.0))
    d.unit_finished("a", "done")
    d.end()
    text = tty.getvalue()
    assert "\r" in text and "ep 7" in text and "1/2" in text and "\n" not in text.strip("\n")
