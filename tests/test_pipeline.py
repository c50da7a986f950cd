"""The units, their cache and the executors: results keyed by what made them, the same bytes
whatever runs them."""

import json
import os
from pathlib import Path

import numpy as np
import pytest

from pisrl.experiments import cache, pipeline, storage
from pisrl.experiments.pipeline import LocalExecutor, Plan, Unit, execute, unit_seed

BASELINE = "pisrl.experiments.replicate:compute_baseline"


def tiny_units(root_seed=7, mdps=("2009-1", "2008-0", "2009-4"), episodes=3, steps=40):
    return [
        Unit(
            kind="baseline",
            name=f"baseline/{m}",
            compute=BASELINE,
            config={"mdp": m, "episodes": episodes, "steps": steps},
            seed=unit_seed(root_seed, f"baseline/{m}"),
            cost=episodes * steps,
        )
        for m in mdps
    ]


def folder_bytes(plan: Plan) -> dict:
    """Every file of every complete unit folder (bookkeeping included but timing.json)."""
    out = {}
    for name in plan.units:
        folder = plan.folder(name)
        for f in sorted(folder.rglob("*")):
            if f.is_file() and f.name not in {"timing.json", ".lock"}:
                out[f"{name}:{f.relative_to(folder)}"] = f.read_bytes()
    return out


# -- seeds ----------------------------------------------------------------------------------
def test_a_unit_seed_depends_only_on_the_root_seed_and_its_own_name():
    assert unit_seed(2012, "step2/literal/seed-3") == unit_seed(2012, "step2/literal/seed-3")
    assert unit_seed(2012, "step2/literal/seed-3") != unit_seed(2012, "step2/literal/seed-4")
    assert unit_seed(2012, "step2/literal/seed-3") != unit_seed(2013, "step2/literal/seed-3")
    assert 0 <= unit_seed(0, "x") < 2**63
    # Adding units to a plan never changes the seeds (hence the numbers) of the others.
    few = {u.name: u.seed for u in tiny_units(mdps=("2009-1",))}
    many = {u.name: u.seed for u in tiny_units(mdps=("2008-3", "2009-1", "2009-9"))}
    assert few["baseline/2009-1"] == many["baseline/2009-1"]


def test_the_seed_formula_is_the_documented_one():
    import hashlib

    digest = hashlib.sha256(b"pisrl:2012:baseline/2009-1").digest()
    assert unit_seed(2012, "baseline/2009-1") == int.from_bytes(digest[:8], "little") >> 1


# -- keys and folders -----------------------------------------------------------------------
def test_the_key_changes_with_config_seed_inputs_and_code_but_not_with_the_name(tmp_path):
    def key(**kw):
        base = {"kind": "baseline", "name": "a", "compute": BASELINE, "config": {"x": 1}, "seed": 1}
        base.update(kw)
        return Plan([Unit(**base)], tmp_path, version="v1").keys[base["name"]]

    k = key()
    assert key(name="b") == k
    assert key(config={"x": 2}) != k
    assert key(seed=2) != k
    assert key(kind="step1") != k
    assert (
        Plan([Unit("baseline", "a", BASELINE, {"x": 1}, 1)], tmp_path, version="v2").keys["a"] != k
    )
    up = Unit("baseline", "up", BASELINE, {"x": 1}, 1)
    down = Unit("step1", "down", BASELINE, {}, 3, inputs=("up",))
    up2 = Unit("baseline", "up", BASELINE, {"x": 9}, 1)
    assert Plan([up, down], tmp_path).keys["down"] != Plan([up2, down], tmp_path).keys["down"]


def test_folders_are_named_by_kind_name_and_key(tmp_path):
    plan = Plan(tiny_units(), tmp_path)
    f = plan.folder("baseline/2009-1")
    assert f.parent == tmp_path.resolve() / "baseline"
    assert f.name == f"baseline~2009-1-{plan.keys['baseline/2009-1']}"


def test_a_bad_plan_is_rejected(tmp_path):
    u = tiny_units()[0]
    with pytest.raises(ValueError, match="two units"):
        Plan([u, u], tmp_path)
    with pytest.raises(ValueError, match="not in the plan"):
        Plan([Unit("step1", "s", BASELINE, {}, 0, inputs=("nope",))], tmp_path)
    with pytest.raises(ValueError, match="cycle"):
        Plan(
            [
                Unit("a", "x", BASELINE, {}, 0, inputs=("y",)),
                Unit("a", "y", BASELINE, {}, 0, inputs=("x",)),
            ],
            tmp_path,
        )
    with pytest.raises(ValueError, match="kind"):
        Unit("Bad Kind", "x", BASELINE)
    with pytest.raises(ValueError, match="seed"):
        Unit("a", "x", BASELINE, seed=-1)
    with pytest.raises(ValueError):
        Unit("a", "x", BASELINE, config={"nan": float("nan")})


def test_compute_version_ignores_the_presentation_modules(tmp_path, monkeypatch):
    pkg = tmp_path / "pkg"
    (pkg / "experiments").mkdir(parents=True)
    (pkg / "learner.py").write_text("x = 1\n")
    (pkg / "experiments" / "report.py").write_text("y = 1\n")
    monkeypatch.setattr(storage, "PACKAGE_ROOT", pkg)
    v = pipeline.compute_version()
    (pkg / "experiments" / "report.py").write_text("y = 2\n")
    assert pipeline.compute_version() == v
    (pkg / "learner.py").write_text("x = 2\n")
    assert pipeline.compute_version() != v


def test_a_unit_version_follows_only_the_modules_its_compute_function_imports(
    tmp_path, monkeypatch
):
    pkg = tmp_path / "pkg"
    (pkg / "experiments").mkdir(parents=True)
    (pkg / "sim").mkdir()
    (pkg / "sim" / "dynamics.py").write_text("g = 9.81\n")
    (pkg / "learner.py").write_text("from pisrl.sim import dynamics\n")
    (pkg / "other.py").write_text("z = 0\n")
    (pkg / "experiments" / "replicate.py").write_text(
        "def compute_a(c):\n    from pisrl import learner\n\ndef compute_b(c):\n    pass\n"
    )
    monkeypatch.setattr(storage, "PACKAGE_ROOT", pkg)
    a, b = (
        pipeline.unit_version("pisrl.experiments.replicate:compute_a"),
        pipeline.unit_version("pisrl.other:z"),
    )
    (pkg / "sim" / "dynamics.py").write_text("g = 9.8\n")  # a transitive import of compute_a
    assert pipeline.unit_version("pisrl.experiments.replicate:compute_a") != a
    assert pipeline.unit_version("pisrl.other:z") == b
    a = pipeline.unit_version("pisrl.experiments.replicate:compute_a")
    (pkg / "experiments" / "replicate.py").write_text(
        "def compute_a(c):\n    from pisrl import learner\n\ndef compute_b(c):\n    return 1\n"
    )
    assert (
        pipeline.unit_version("pisrl.experiments.replicate:compute_a") == a
    )  # a neighbour changed


# -- running --------------------------------------------------------------------------------
def test_units_are_computed_once_then_found_in_the_cache(tmp_path):
    plan = Plan(tiny_units(), tmp_path)
    first = execute(plan, None, LocalExecutor(1))
    assert sorted(first.computed) == sorted(plan.units) and first.ok
    meta = json.loads((plan.folder("baseline/2009-1") / "unit.json").read_text())
    assert meta["key"] == plan.keys["baseline/2009-1"]
    assert set(meta["files"]) == {"evaluation.npz", "result.json"}
    ev = storage.load_npz(plan.folder("baseline/2009-1") / "evaluation.npz")
    assert ev["returns"].shape == (3,) and not ev["crashed"].any()
    again = execute(plan, None, LocalExecutor(1))
    assert again.computed == [] and sorted(again.cached) == sorted(plan.units)


def test_an_unfinished_unit_folder_is_computed_again(tmp_path):
    plan = Plan(tiny_units(), tmp_path)
    execute(plan, None, LocalExecutor(1))
    before = folder_bytes(plan)
    folder = plan.folder("baseline/2008-0")
    (folder / "unit.json").unlink()  # as if killed before the end
    (folder / "evaluation.npz").write_bytes(b"half")
    report = execute(plan, None, LocalExecutor(1))
    assert report.computed == ["baseline/2008-0"]
    assert folder_bytes(plan) == before


def test_the_baseline_episodes_do_not_depend_on_how_many_are_flown(tmp_path):
    few = Plan(tiny_units(episodes=2), tmp_path / "a")
    many = Plan(tiny_units(episodes=5), tmp_path / "b")
    execute(few, None, LocalExecutor(1))
    execute(many, None, LocalExecutor(1))
    a = storage.load_npz(few.folder("baseline/2009-1") / "evaluation.npz")["returns"]
    b = storage.load_npz(many.folder("baseline/2009-1") / "evaluation.npz")["returns"]
    np.testing.assert_array_equal(a, b[:2])


def test_a_failed_unit_is_reported_and_its_readers_skipped_while_the_rest_runs(tmp_path):
    good = tiny_units(mdps=("2009-1",))[0]
    bad = Unit(
        "baseline", "baseline/bad", BASELINE, {"mdp": "2077-1", "episodes": 1, "steps": 5}, 1
    )
    reader = Unit("step1", "step1/seed-0", BASELINE, {}, 2, inputs=("baseline/bad",))
    plan = Plan([good, bad, reader], tmp_path)
    report = execute(plan, None, LocalExecutor(1))
    assert report.computed == ["baseline/2009-1"]
    assert list(report.failed) == ["baseline/bad"] and "2077" in report.failed["baseline/bad"]
    assert report.skipped == ["step1/seed-0"] and not report.ok
    assert "Traceback" in (plan.folder("baseline/bad") / "error.log").read_text()
    assert not plan.is_complete("baseline/bad")


def test_a_subset_brings_its_inputs(tmp_path):
    up = tiny_units(mdps=("2009-1",))[0]
    down = Unit("baseline", "baseline/again", BASELINE, dict(up.config), 5, inputs=(up.name,))
    other = tiny_units(mdps=("2008-0",))[0]
    plan = Plan([up, other, down], tmp_path)
    assert plan.subset(["baseline/again"]) == ["baseline/2009-1", "baseline/again"]
    report = execute(plan, ["baseline/again"], LocalExecutor(1))
    assert sorted(report.computed) == ["baseline/2009-1", "baseline/again"]
    assert not plan.is_complete("baseline/2008-0")


def test_progress_messages_reach_the_display(tmp_path):
    seen = []
    plan = Plan(tiny_units(mdps=("2009-1",), episodes=12), tmp_path)
    pipeline.PROGRESS_INTERVAL_S, old = 0.0, pipeline.PROGRESS_INTERVAL_S
    try:
        execute(plan, None, LocalExecutor(1, on_message=seen.append))
    finally:
        pipeline.PROGRESS_INTERVAL_S = old
    assert seen[0] == ("start", "baseline/2009-1")
    last = seen[-1]
    assert last[:3] == ("progress", "baseline/2009-1", 12) and last[5] == last[6] == 12 * 40


def test_in_this_process_each_unit_is_reported_finished_before_the_next_starts(tmp_path):
    calls = []

    class Display:
        def begin(self, **kw):
            pass

        def unit_queued(self, name):
            calls.append(("queued", name))

        def unit_finished(self, name, status):
            calls.append((status, name))

        def end(self):
            pass

    plan = Plan(tiny_units(), tmp_path)
    execute(plan, None, LocalExecutor(1), display=Display())
    assert len(calls) == 2 * len(plan.units)
    for i in range(0, len(calls), 2):  # queued a, done a, queued b, done b, …
        assert calls[i][0] == "queued" and calls[i + 1] == ("done", calls[i][1])


def test_one_and_two_worker_processes_give_the_same_bytes(tmp_path):
    a = Plan(tiny_units(), tmp_path / "one")
    b = Plan(tiny_units(), tmp_path / "two")
    execute(a, None, LocalExecutor(1))
    ex = LocalExecutor(2)
    try:
        report = execute(b, None, ex)
    finally:
        ex.close()
    assert report.ok and sorted(report.computed) == sorted(b.units)
    assert folder_bytes(a) == {k: v for k, v in folder_bytes(b).items()}
    assert len(folder_bytes(a)) == 3 * 3


def test_the_dask_executor_gives_the_same_bytes(tmp_path, dask_scheduler):
    a = Plan(tiny_units(), tmp_path / "local")
    b = Plan(tiny_units(), tmp_path / "dask")
    execute(a, None, LocalExecutor(1))
    ex = pipeline.DaskExecutor(dask_scheduler)
    try:
        report = execute(b, None, ex)
    finally:
        ex.close()
    assert report.ok
    assert folder_bytes(a) == folder_bytes(b)


def test_an_unreachable_scheduler_is_one_clear_error():
    pytest.importorskip("distributed", reason="dask[distributed] is not installed")
    with pytest.raises(pipeline.PipelineError, match="cannot reach"):
        pipeline.DaskExecutor("tcp://127.0.0.1:9", timeout_s=0.5)
    with pytest.raises(pipeline.PipelineError, match="bad scheduler address"):
        pipeline.DaskExecutor("no port here", timeout_s=0.5)


# -- the draw scripts' side -----------------------------------------------------------------
def test_draw_context_finds_the_results_through_the_index(tmp_path, monkeypatch):
    plan = Plan(tiny_units(), tmp_path / "cache")
    execute(plan, ["baseline/2009-1"], LocalExecutor(1))
    index = plan.write_index("smoke", 7)
    monkeypatch.setenv(pipeline.ENV_RESULTS, str(index))
    monkeypatch.setenv(pipeline.ENV_OUT, str(tmp_path / "out"))
    ctx = pipeline.draw_context()
    assert ctx.profile == "smoke" and ctx.root_seed == 7
    assert list(ctx.units) == list(plan.units)  # plan order, not alphabetical
    assert [u.name for u in ctx.of_kind("baseline")] == ["baseline/2009-1"]
    assert ctx.require("baseline/2009-1") == plan.folder("baseline/2009-1")
    with pytest.raises(FileNotFoundError, match="missing"):
        ctx.require("baseline/2008-0")
    with pytest.raises(KeyError, match="no unit"):
        ctx["nope"]
    m = ctx.manifest(config={"a": 1}, seeds=[1], units=["baseline/2009-1"])
    assert m["units"] == {"baseline/2009-1": plan.keys["baseline/2009-1"]}
    assert m["profile"] == "smoke" and m["wall_time_s"] >= 0
    assert (tmp_path / "out").is_dir()


def test_no_index_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="run `python -m pisrl.experiments.replicate`"):
        pipeline.draw_context(tmp_path / "none.json", tmp_path / "out")


def test_result_files_leave_out_bookkeeping_hidden_and_checkpoint_files(tmp_path):
    for name in [
        "curve.npz",
        "sub/x.json",
        "unit.json",
        "timing.json",
        ".lock",
        ".a.tmp",
        "checkpoint.json",
    ]:
        p = tmp_path / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(name)
    assert set(pipeline.result_files(tmp_path)) == {"curve.npz", "sub/x.json"}


def test_format_duration():
    assert pipeline.format_duration(42.2) == "42 s"
    assert pipeline.format_duration(185) == "3 min 05 s"
    assert pipeline.format_duration(3720) == "1 h 02 min"
    assert pipeline.format_duration(float("nan")) == "?"


def test_the_progress_line_shows_episode_return_crashes_and_eta(terminal):
    from pisrl.experiments.progress import ProgressDisplay

    stream = terminal
    d = ProgressDisplay(stream, min_interval_s=0.0)
    d.begin(total=2, cost={"a": 100.0, "b": 100.0})
    d.message(("start", "a"))
    d.message(("progress", "a", 17, -81234.5, 2, 50.0, 100.0))
    line = d.line()
    assert "ep 17" in line and "-81 234.5" in line and "crashes 2" in line and "ETA" in line
    assert "\r" in stream.getvalue()
    d.unit_finished("a", "done")
    assert d.line().startswith("[1/2]")
    d.end()


def test_run_unit_never_raises_for_a_failing_compute(tmp_path):
    task = Plan(
        [Unit("baseline", "b", BASELINE, {"mdp": "2009-1", "episodes": 0, "steps": 5}, 1)],
        tmp_path,
    ).task("b")
    out = pipeline.run_unit(task)
    assert out["status"] == "failed" and out["error"]
    assert Path(out["log"]).is_file()
    assert os.path.isdir(task["dir"])


def test_a_resumed_unit_counts_the_time_of_its_interrupted_attempts(tmp_path, monkeypatch):
    task = Plan(tiny_units(episodes=20, steps=40)[:1], tmp_path).task("baseline/2009-1")
    folder = Path(task["dir"])
    # an attempt that failed after spending time: its clock is saved
    monkeypatch.setattr(cache, "PARTIAL_TIMING_INTERVAL_S", 0.0)  # where run_unit reads it
    failing = {**task, "config": {**task["config"], "steps": -1}}
    assert pipeline.run_unit(failing)["status"] == "failed"
    assert (folder / pipeline.PARTIAL_TIMING).is_file()
    # an attempt killed later had saved more; the finishing attempt adds it and removes the file
    storage.atomic_write_json(folder / pipeline.PARTIAL_TIMING, {"wall_time_s": 100.0})
    assert pipeline.run_unit(task)["status"] == "done"
    timing = storage.read_json(folder / "timing.json")
    assert timing["wall_time_s"] == pytest.approx(100.0 + timing["attempt_s"], abs=1e-3)
    assert 0 < timing["attempt_s"] < 100
    assert not (folder / pipeline.PARTIAL_TIMING).exists()
    assert pipeline.is_complete(folder, task["key"])
    # a finished unit whose files no longer match starts over with its clock at zero
    storage.atomic_write_json(folder / pipeline.PARTIAL_TIMING, {"wall_time_s": 50.0})
    (folder / "evaluation.npz").write_bytes(b"damaged")
    assert pipeline.run_unit(task)["status"] == "done"
    assert storage.read_json(folder / "timing.json")["wall_time_s"] < 50
