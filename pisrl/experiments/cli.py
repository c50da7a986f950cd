"""The command line of the replication, ``python -m pisrl``: compute a profile, then draw it.

:func:`main` runs the two steps of a profile (:mod:`pisrl.experiments.profiles`). **Compute**: the
plan's units (:mod:`pisrl.experiments.plan`) that are missing or out of date are run and saved in
the cache (``.pisrl-cache/`` or ``--cache``) by an executor (:mod:`pisrl.experiments.executors`).
**Draw**: the draw scripts of the selected figures and the verdict table
(:mod:`pisrl.experiments.draw`). ``--list`` prints the plan, ``--only-draw`` redraws from saved
results, ``--profile search`` runs the frontier search (:mod:`pisrl.experiments.search`) instead.

Errors are one line on stderr (exit status 2 for bad input, :func:`cli`). Progress goes to stderr
(:mod:`pisrl.experiments.progress`): a live line in a terminal, plain lines in a log. :func:`cli`
sets ``NUMBA_CACHE_DIR`` to a per-user folder when it is unset.

Imports: the harness's orchestration modules (the pipeline, the plan, the profiles, the draw, the
progress line) and, for ``--profile search``, :mod:`pisrl.experiments.search`; no learner (a plan
is built and printed without compiling a kernel).
"""

from __future__ import annotations

import argparse
import contextlib
import fnmatch
import os
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from pisrl.experiments import draw, executors, storage
from pisrl.experiments.cache import Plan
from pisrl.experiments.plan import estimate, plan_units, search_estimate
from pisrl.experiments.profiles import PROFILES, ROOT_SEED, SEARCH_PROFILES, Profile
from pisrl.experiments.progress import ProgressDisplay, format_duration
from pisrl.experiments.units import PipelineError


# ---------------------------------------------------------------------------------------------
# The options
# ---------------------------------------------------------------------------------------------
class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, no usage block
        raise PipelineError(message)


#: At most this many local worker processes per CPU (more only adds memory and switching).
JOBS_PER_CPU = 4


def max_jobs() -> int:
    """The largest ``--jobs`` accepted on this machine: :data:`JOBS_PER_CPU` per CPU."""
    return JOBS_PER_CPU * (os.cpu_count() or 1)


def _jobs(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {value}")
    if value > max_jobs():
        shown = text if len(text) <= 24 else text[:20] + "…"
        raise argparse.ArgumentTypeError(
            f"must be at most {max_jobs()} ({JOBS_PER_CPU} worker processes per CPU, "
            f"{os.cpu_count() or 1} CPU(s) here), got {shown}"
        )
    return value


#: The longest ``--scheduler-timeout`` accepted, in seconds.
MAX_SCHEDULER_TIMEOUT_S = 3600.0


def _timeout(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number of seconds, got {text!r}") from None
    if not 0 < value <= MAX_SCHEDULER_TIMEOUT_S:  # NaN fails too
        raise argparse.ArgumentTypeError(
            f"must be positive and at most {MAX_SCHEDULER_TIMEOUT_S:g} seconds, got {text}"
        )
    return value


def _int_from(lowest: int, what: str) -> Callable[[str], int]:
    """An argparse type: an integer ≥ ``lowest`` (``what`` names it in the error)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}") from None
        if value < lowest:
            raise argparse.ArgumentTypeError(f"must be {what}, got {value}")
        return value

    return parse


_positive_int = _int_from(1, "a positive integer")

_seed = _int_from(0, "a non-negative integer")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="python -m pisrl.experiments.replicate",
        description="Rebuild the paper's Figures 7-11, their data, and the verdict table.",
    )
    p.add_argument(
        "--profile", default="paper", help=f"one of {', '.join(PROFILES)} (default: paper)"
    )
    p.add_argument(
        "--figures",
        default=None,
        help=f"comma-separated figures, of {', '.join(draw.FIGURES)} (default: all)",
    )
    p.add_argument(
        "--units",
        default=None,
        help="comma-separated glob patterns of unit names (with their inputs), e.g. "
        "'step2/literal/*'; default: every unit of the selected figures",
    )
    p.add_argument(
        "--jobs",
        type=_jobs,
        default=None,
        help=f"local worker processes (default: the number of CPUs; at most {JOBS_PER_CPU} "
        "per CPU)",
    )
    p.add_argument(
        "--scheduler",
        default=None,
        help="address of a Dask distributed scheduler (tcp://HOST:PORT)",
    )
    p.add_argument(
        "--scheduler-timeout",
        type=_timeout,
        default=10.0,
        help="seconds to wait for the scheduler to answer, at most "
        f"{MAX_SCHEDULER_TIMEOUT_S:g} (default: 10)",
    )
    p.add_argument("--cache", default=None, help="result cache folder (default: ./.pisrl-cache)")
    p.add_argument(
        "--out",
        default=None,
        help="output folder of the figures and the table (default: paper_figures/ for the "
        "paper profile, <cache>/figures-<profile>/ otherwise)",
    )
    p.add_argument(
        "--seed", type=_seed, default=ROOT_SEED, help=f"root seed (default: {ROOT_SEED})"
    )
    mode = p.add_mutually_exclusive_group()
    mode.add_argument(
        "--only-draw",
        "--redraw",
        dest="only_draw",
        action="store_true",
        help="draw from saved results only; never compute",
    )
    mode.add_argument("--only-compute", action="store_true", help="compute; do not draw")
    mode.add_argument("--list", action="store_true", help="print the plan and exit")
    return p


def _check_writable(folder: Path, what: str) -> None:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".write-test-", dir=folder)
        os.close(fd)
        os.unlink(tmp)
    except OSError as err:
        raise PipelineError(
            f"cannot write the {what} folder {folder}: {err.strerror or err}"
        ) from None


@dataclass
class Options:
    profile: Profile
    figures: list[str]
    units: list[str] | None
    jobs: int
    scheduler: str | None
    scheduler_timeout_s: float
    cache: Path
    out: Path
    root_seed: int
    mode: str  # "all" | "draw" | "compute" | "list"
    root: Path = field(default_factory=Path.cwd)


def parse_options(argv: Sequence[str] | None) -> Options:
    args = build_parser().parse_args(argv)
    if args.profile not in PROFILES:
        raise PipelineError(f"unknown profile {args.profile!r}; known: {', '.join(PROFILES)}")
    profile = PROFILES[args.profile]
    figures = draw.parse_figures(args.figures)
    root = Path.cwd()
    cache = Path(args.cache).expanduser().resolve() if args.cache else (root / ".pisrl-cache")
    if args.out is not None:
        out = Path(args.out).expanduser().resolve()
    elif profile.default_out is None:
        out = root / "paper_figures"
    else:
        out = cache / profile.default_out
    if profile.name != "paper" and out == (root / "paper_figures").resolve():
        raise PipelineError(
            f"paper_figures/ holds the paper profile's output; give the {profile.name} "
            "profile another --out"
        )
    if args.scheduler is not None and args.jobs is not None:
        raise PipelineError("--jobs and --scheduler exclude each other")
    mode = (
        "list"
        if args.list
        else "draw"
        if args.only_draw
        else "compute"
        if args.only_compute
        else "all"
    )
    return Options(
        profile=profile,
        figures=figures,
        units=None
        if args.units is None
        else [g.strip() for g in args.units.split(",") if g.strip()],
        jobs=args.jobs or os.cpu_count() or 1,
        scheduler=args.scheduler,
        scheduler_timeout_s=args.scheduler_timeout,
        cache=cache,
        out=out,
        root_seed=args.seed,
        mode=mode,
        root=root,
    )


# ---------------------------------------------------------------------------------------------
# Running a profile
# ---------------------------------------------------------------------------------------------
def _say(text: str) -> None:
    print(text, flush=True)


def _report_damaged(name: str, problems: Sequence[str]) -> None:
    print(
        f"replicate: unit {name}: {'; '.join(problems)}; computing it again",
        file=sys.stderr,
        flush=True,
    )


def _print_units(plan: Plan, names: Sequence[str]) -> None:
    """``--list``: a line per unit (done or to do, its name, key and folder) on stdout."""
    for n in names:
        state = "done" if plan.is_complete(n) else "to do"
        _say(f"{state:6} {n:34} {plan.keys[n]}  {plan.folder(n).relative_to(plan.cache)}")


def _executor(opts: Options, display: ProgressDisplay):
    """The executor of ``--scheduler`` (a Dask cluster) or of ``--jobs`` (local processes)."""
    if opts.scheduler is not None:
        return executors.DaskExecutor(opts.scheduler, timeout_s=opts.scheduler_timeout_s)
    return executors.LocalExecutor(opts.jobs, on_message=display.message)


def _report_failures(report) -> bool:
    """Print the failed and skipped units of a :class:`~pisrl.experiments.executors.RunReport`;
    whether there were none."""
    for n, msg in report.failed.items():
        print(f"replicate: unit {n} failed: {msg}", file=sys.stderr)
    for n in report.skipped:
        print(f"replicate: unit {n} skipped (an input failed)", file=sys.stderr)
    return report.ok


def _list_plan(opts: Options, plan: Plan, wanted: list[str]) -> int:
    """``--list``: the units and, on stderr (stdout is the list), what is left to compute."""
    _print_units(plan, plan.subset(wanted))
    cost = estimate(plan, wanted, opts.jobs)
    print(
        f"to compute: {cost['units']} unit(s), {cost['steps']:.3g} simulator steps, about "
        f"{format_duration(cost['work_s'])} of work, "
        f"{format_duration(cost['wall_s'])} on {opts.jobs} worker(s) (estimate)",
        file=sys.stderr,
    )
    return 0


def _compute(opts: Options, plan: Plan, wanted: list[str], previous: dict) -> dict | None:
    """Compute what ``wanted`` needs; the record of this compute (``previous`` when nothing was
    computed), or None when a unit failed."""
    workers = opts.jobs if opts.scheduler is None else None
    cost = estimate(plan, wanted, workers or 1)
    if cost["units"]:
        per_kind = ", ".join(f"{k} {v['units']}" for k, v in sorted(cost["kinds"].items()))
        where = f"on {workers} worker(s)" if workers else "on one worker (a cluster: less)"
        _say(
            f"plan: {cost['units']} unit(s) to compute ({per_kind}), "
            f"{cost['steps']:.3g} simulator steps, about {format_duration(cost['work_s'])} of "
            f"work: {format_duration(cost['wall_s'])} {where} (estimate)"
        )
    display = ProgressDisplay()
    executor = _executor(opts, display)
    try:
        report = executors.execute(
            plan, wanted, executor, display=display, on_damaged=_report_damaged
        )
    finally:
        executor.close()
    computed = len(report.computed)
    _say(
        f"compute: {computed} unit(s) computed, {len(report.cached)} already saved, "
        f"in {format_duration(report.wall_time_s)} on {executor.description} "
        f"(cache: {opts.cache})"
    )
    if computed:
        previous = {
            "wall_time_s": round(report.wall_time_s, 3),
            "units_computed": computed,
            "executor": executor.description,
            "profile": opts.profile.name,
            "machine": storage.machine(),
        }
    plan.write_index(opts.profile.name, opts.root_seed, {"last_compute": previous})
    return previous if _report_failures(report) else None


def _check_saved(plan: Plan, wanted: list[str]) -> None:
    """``--only-draw``: a PipelineError unless every result to draw from is saved and intact."""
    missing, damaged = [], []
    for n in plan.subset(wanted):
        complete, problems = plan.check(n)
        if problems:
            damaged.append(f"{n} ({'; '.join(problems)})")
        elif not complete:
            missing.append(n)
    if missing or damaged:
        parts = []
        if missing:
            parts.append(f"{len(missing)} result(s) missing (e.g. {missing[0]})")
        if damaged:
            parts.append(f"{len(damaged)} damaged, treated as missing: {', '.join(damaged)}")
        raise PipelineError(f"{'; '.join(parts)}; run without --only-draw")


def main(argv: Sequence[str] | None = None) -> int:
    """Compute and draw a profile (the module docstring); the exit status."""
    t_start = time.perf_counter()
    opts = parse_options(argv)
    if opts.profile.name in SEARCH_PROFILES:
        return _main_search(opts)
    if opts.scheduler is not None and opts.mode in ("all", "compute"):
        # First, before the plan is built: a wrong address fails within --scheduler-timeout.
        executors.probe_scheduler(opts.scheduler, opts.scheduler_timeout_s)
    plan = Plan(plan_units(opts.profile, opts.root_seed), opts.cache)
    wanted = draw.needed_units(list(plan.units), opts.figures)
    if opts.units is not None:
        wanted = [n for n in wanted if any(fnmatch.fnmatchcase(n, g) for g in opts.units)]
        if not wanted:
            raise PipelineError(f"no unit of the plan matches {', '.join(opts.units)}")

    if opts.mode == "list":
        return _list_plan(opts, plan, wanted)

    if opts.mode != "draw":
        _check_writable(opts.cache, "cache")
    if opts.mode != "compute":
        _check_writable(opts.out, "output")
        scripts = draw.draw_scripts(opts.root, opts.figures)
        if not (opts.root / "replication").is_dir():
            raise PipelineError(
                f"no replication/ folder in {opts.root}; run from the repository root"
            )

    previous = {}
    index_path = plan.index_path(opts.profile.name, opts.root_seed)
    with contextlib.suppress(OSError, ValueError):
        previous = storage.read_json(index_path).get("last_compute") or {}
    if opts.mode != "draw":
        previous = _compute(opts, plan, wanted, previous)
        if previous is None:
            return 1
        if opts.mode == "compute":
            return 0
    else:
        _check_saved(plan, wanted)
        index_path = draw.index_for_drawing(plan, opts, {"last_compute": previous})

    run = {
        "profile": opts.profile.to_dict(),
        "root_seed": opts.root_seed,
        "command": " ".join([draw.COMMAND, *(sys.argv[1:] if argv is None else argv)]),
        "last_compute": previous,
    }
    failures = draw.draw_figures(opts, scripts, index_path, run)
    for f in failures:
        print(f, file=sys.stderr)
    _say(f"total: {format_duration(time.perf_counter() - t_start)}")
    return 1 if failures else 0


def _list_search(opts: Options, state, plan: Plan) -> int:
    """``--list`` of the search: its validation units, and the study's trials and what is left
    (on stderr)."""
    _print_units(plan, list(plan.units))
    whole = search_estimate(state, plan, opts.jobs)
    trials = state.design.trials
    print(
        f"the search: {trials} trials ({whole['done_trials']} done) and "
        f"{whole['design_runs'] - trials} validation runs, {whole['design_steps']:.3g} "
        f"simulator steps by design, about {format_duration(whole['work_s'])} of work left, "
        f"{format_duration(whole['wall_s'])} on {opts.jobs} worker(s) ({whole['rate']} rate)",
        file=sys.stderr,
    )
    return 0


def _main_search(opts: Options) -> int:
    """``--profile search``: the study (``--jobs`` workers, local processes or Dask workers,
    each running trials of it until it has its trials), then its validation stages (units, each
    planned once the stage before is complete), then its record
    (:func:`pisrl.experiments.search.write_record`) into ``replication/search/`` of the
    repository (or ``--out``). A stopped search resumes: the study is a journal file in the
    cache, the trials' runs and the validation units are checkpointed there."""
    from pisrl.experiments import search

    t_start = time.perf_counter()
    design = search.design(opts.profile.name)
    out = opts.out
    if out == opts.cache / opts.profile.default_out and design is search.DESIGN:
        out = opts.root / "replication" / "search"  # no --out: the committed folder
    state = search.search_state(opts.root_seed, opts.cache, d=design)
    plan = Plan(state.units, opts.cache)
    if opts.mode == "list":
        return _list_search(opts, state, plan)
    if opts.mode != "draw":
        _check_writable(opts.cache, "cache")
        display = ProgressDisplay()
        executor = _executor(opts, display)
        computed = 0
        try:
            if not state.study_complete:
                prepared = search.prepare(opts.cache, design)
                if prepared["retried"]:
                    _say(f"search: trials {prepared['retried']} were left running: run again")
                workers = max(1, executor.slots)
                _say(f"search: the study, {design.trials} trials on {workers} worker(s)")
                task = {"cache": str(opts.cache), "root_seed": opts.root_seed,
                        "design_name": design.name}  # fmt: skip
                futures = [
                    executor.call("pisrl.experiments.search:run_worker", {**task, "worker": w})
                    for w in range(workers)
                ]
                for fut in futures:
                    fut.result()
                state = search.search_state(opts.root_seed, opts.cache, d=design)
                plan = Plan(state.units, opts.cache)
            while True:
                todo = [n for n in plan.units if not plan.is_complete(n)]
                if not todo:
                    break
                stages = sorted({n.split("/")[1] for n in todo})
                _say(f"search: stage {', '.join(stages)}: {len(todo)} run(s) to compute")
                report = executors.execute(
                    plan, todo, executor, display=display, on_damaged=_report_damaged
                )
                computed += len(report.computed)
                plan.write_index(opts.profile.name, opts.root_seed)
                if not _report_failures(report):
                    return 1
                state = search.search_state(opts.root_seed, opts.cache, d=design)
                plan = Plan(state.units, opts.cache)
        finally:
            executor.close()
        plan.write_index(opts.profile.name, opts.root_seed)
        _say(f"compute: {computed} validation run(s) computed (cache: {opts.cache})")
        if opts.mode == "compute":
            return 0
    _check_writable(out, "output")
    rec = search.write_record(state, opts.root_seed, out)
    done = "complete" if state.complete else "not complete yet"
    _say(
        f"search: {sum(rec['study']['counts'].values())} trial(s) and "
        f"{sum(r['stage'] != 'study' for r in rec['runs'])} validation run(s) recorded, the "
        f"search is {done}; {len(rec['chosen'])} budget(s) chosen → {out} "
        f"({format_duration(time.perf_counter() - t_start)})"
    )
    return 0


def cli(argv: Sequence[str] | None = None) -> int:
    """:func:`main` with every error as one line on stderr and a non-zero exit status.

    Sets ``NUMBA_CACHE_DIR`` to a per-user folder when it is unset
    (:func:`pisrl.experiments.executors.configure_numba_cache`), so that numba's compiled kernels
    are cached outside the installed package.
    """
    executors.configure_numba_cache()
    try:
        return main(argv)
    except PipelineError as err:
        print(f"replicate: error: {err}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # e.g. `--list | head`
        with contextlib.suppress(OSError):
            sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - keep Python's exit flush quiet
        return 0
    except KeyboardInterrupt:
        print(
            "replicate: interrupted; the finished units are saved, run again to continue",
            file=sys.stderr,
        )
        return 130
    except Exception as err:  # noqa: BLE001 - never a traceback for the user
        if os.environ.get("PISRL_DEBUG"):
            raise
        print(f"replicate: error: {type(err).__name__}: {err}", file=sys.stderr)
        return 1
