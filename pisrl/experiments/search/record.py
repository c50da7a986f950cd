"""The frontier search after its study: the validation runs, the choice per budget, the record.

**Validation** (pipeline units, planned from the finished study, each a step-2 run with its own
step 1 on a fresh search seed):

* ``v6`` — the 5 best complete trials whose crashes are within the limit, each on search seeds
  1 and 2 at 6 000 000 steps (``search/v6/<id>/seed-<k>``); a point's 6 000 000-step score pools
  its trial's run (seed 0) and these two;
* ``v30`` — the 3 best of those by their pooled score, with at most :data:`LONG_CRASH_LIMIT`
  crashes per run at 6 000 000 steps (a margin for a run five times longer), on search seeds 3
  and 4 at 30 000 000 steps (``search/v30/<id>/seed-<k>``).

(The sizes are :class:`~pisrl.experiments.search.study.Design`'s; ``search-smoke`` is the same
at toy size, its units named ``search-smoke/…``.)

The **choice** per budget is the first of its ranking: safe points (at most
:data:`~pisrl.experiments.search.study.CRASH_LIMIT` crashes per run, mean over the runs) by their
mean greedy cost over the teacher's, then the others by crashes. No seed of the search is a seed
of a reported run (their names start with ``search/``).

**The record** (:func:`write_record`, committed under ``replication/search/``): ``trials.csv``
(every trial: its state, point, reports and outcome), ``importances.csv`` (fANOVA importances of
the parameters, :func:`importances`), ``search.json`` (the design, the study's counts and cost,
every run behind a score, the rankings, the choices) and ``chosen.json`` (read by the paper
profile, :func:`best_units`: each choice re-run on the reported seeds, and the 6 000 000-step
choice ablated one reading or ingredient at a time).

Imports: :mod:`pisrl.experiments.pipeline`, ``step2``, ``storage``; the search's space and study.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pisrl.experiments import storage
from pisrl.experiments.pipeline import Plan, Unit, unit_seed
from pisrl.experiments.search import space, study
from pisrl.experiments.search.study import CRASH_LIMIT, DESIGN, Design, run_outcome, seed_name
from pisrl.experiments.step2 import ImprovementConfig

RECORD_DIR = Path("replication") / "search"
CHOSEN_FILE = "chosen.json"
RECORD_FORMAT = "pisrl.search"
RECORD_VERSION = 2
COMPUTE = "pisrl.experiments.step2:compute"
EPISODE_STEPS = 6000
#: the crash limit (per run, at the design's budget) of the points validated at the long budget
LONG_CRASH_LIMIT = 2.0


def record_dir() -> Path:
    """The committed search record: :data:`RECORD_DIR` of the folder the command runs from (the
    pipeline runs from the repository's root, also when the package is installed elsewhere), else
    of the package's source tree."""
    for root in dict.fromkeys((Path.cwd(), storage.REPO_ROOT)):
        if (root / RECORD_DIR).is_dir():
            return root / RECORD_DIR
    return storage.REPO_ROOT / RECORD_DIR


@dataclass(frozen=True)
class Stage:
    """One validation stage."""

    name: str
    budget_steps: int
    replicates: tuple[int, ...]
    keep: int
    crash_limit: float


def stages(d: Design = DESIGN) -> tuple[Stage, ...]:
    """The validation stages of design ``d``: ``v6`` at its budget, ``v30`` at its long one."""
    return (
        Stage("v6", d.budget_steps, (1, 2), d.validate, CRASH_LIMIT),
        Stage("v30", d.long_budget_steps, (3, 4), d.long, LONG_CRASH_LIMIT),
    )


STAGES = stages()


def unit_cost(budget_steps: int, eval_episodes: int, d: Design = DESIGN) -> float:
    """Simulator steps of one run: its own step 1, the budget, three policies evaluated."""
    return float(d.step1_steps + budget_steps + 3 * eval_episodes * EPISODE_STEPS)


def design_cost(d: Design = DESIGN) -> dict:
    """The search's expected size before it runs: the study's trials at their expected length
    under the pruner (a third reach the budget), and the validation runs."""
    rung = study.PRUNER["min_resource"] * d.rung_steps
    per_trial = d.step1_steps + rung + (d.budget_steps - rung) / study.PRUNER["reduction_factor"]
    reports = d.budget_steps // d.rung_steps
    per_trial += reports * d.rung_episodes * EPISODE_STEPS  # the reports' evaluations, at most
    out = [{"stage": "study", "runs": d.trials, "steps": d.trials * per_trial}]
    for s in stages(d):
        runs = s.keep * len(s.replicates)
        out.append({"stage": s.name, "runs": runs,
                    "steps": runs * unit_cost(s.budget_steps, d.eval_episodes, d)})  # fmt: skip
    return {
        "stages": out,
        "runs": sum(s["runs"] for s in out),
        "steps": sum(s["steps"] for s in out),
    }


# ---------------------------------------------------------------------------------------------
# Scores and rankings (pure functions of saved results)
# ---------------------------------------------------------------------------------------------
def pool(outcomes: Sequence[Mapping]) -> dict:
    """Mean cost ratio and mean crashes over a point's runs."""
    if not outcomes:
        raise ValueError("pool: no run to pool")
    r = [float(o["ratio"]) for o in outcomes]
    c = [float(o["crashes"]) for o in outcomes]
    return {"ratio": float(np.mean(r)), "crashes": float(np.mean(c)), "runs": len(outcomes)}


def score_key(cid: str, pooled: Mapping, crash_limit: float = CRASH_LIMIT) -> tuple:
    """The lexicographic score (smaller is better): safe first by cost, then the unsafe ones by
    crashes and cost; a NaN cost ranks last within its group; ties by the id."""
    ratio = float(pooled["ratio"])
    ratio = math.inf if not math.isfinite(ratio) else ratio
    crashes = float(pooled["crashes"])
    if crashes <= crash_limit:
        return (0, ratio, 0.0, cid)
    return (1, crashes, ratio, cid)


def rank(pooled: Mapping[str, Mapping], crash_limit: float = CRASH_LIMIT) -> list[str]:
    """Point ids from best to worst by :func:`score_key`."""
    return sorted(pooled, key=lambda cid: score_key(cid, pooled[cid], crash_limit))


# ---------------------------------------------------------------------------------------------
# The trials of a study, as rows
# ---------------------------------------------------------------------------------------------
def trial_fields(d: Design = DESIGN) -> tuple[str, ...]:
    """The columns of ``trials.csv``."""
    reports = [f"cost_at_{k * d.rung_steps}" for k in range(1, d.budget_steps // d.rung_steps)]
    return (
        "number", "state", "anchor", "retry_of", "config_id", "cost", "crashes", "steps_done",
        "wall_time_s", *reports, *space.CHOICES, *space.RANGES,
    )  # fmt: skip


def trial_rows(trials, d: Design = DESIGN) -> list[dict]:
    """One row per trial (``optuna.trial.FrozenTrial``), in number order: state, outcome, the
    value reported at every rung of ``d``, every parameter (blank when the point has none)."""
    rows = []
    for t in sorted(trials, key=lambda t: t.number):
        row = {
            "number": t.number,
            "state": t.state.name.lower(),
            "anchor": t.user_attrs.get("anchor", ""),
            "retry_of": t.user_attrs.get("retry_of", ""),
            "config_id": t.user_attrs.get("config_id", ""),
            "cost": "" if t.value is None else repr(float(t.value)),
            "crashes": t.user_attrs.get("crashes", ""),
            "steps_done": t.user_attrs.get("steps_done", ""),
            "wall_time_s": t.user_attrs.get("wall_time_s", ""),
        }
        for k in range(1, d.budget_steps // d.rung_steps):
            v = t.intermediate_values.get(k)
            row[f"cost_at_{k * d.rung_steps}"] = "" if v is None else repr(float(v))
        for name in (*space.CHOICES, *space.RANGES):
            row[name] = t.params.get(name, "")
        rows.append(row)
    return rows


def rows_csv(rows: Sequence[Mapping], fields: Sequence[str]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(fields), lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: r.get(k, "") for k in fields})
    return buf.getvalue()


def importances(trials, *, seed: int = 0) -> list[dict]:
    """fANOVA importances (Hutter et al. 2014, Optuna's evaluator with scikit-learn's forests) of
    the parameters every trial has, for two targets: the final cost of the complete trials, and
    the cost reported at the pruner's first rung by every trial that reached it."""
    optuna = study._optuna()
    from optuna.importance import FanovaImportanceEvaluator, get_param_importances

    complete = optuna.trial.TrialState.COMPLETE
    rung = study.PRUNER["min_resource"]
    targets = {
        "final": [t for t in trials if t.state == complete and t.value is not None],
        "first_rung": [
            optuna.trial.create_trial(
                params=t.params, distributions=t.distributions, value=t.intermediate_values[rung]
            )
            for t in trials
            if rung in t.intermediate_values and math.isfinite(t.intermediate_values[rung])
        ],
    }
    out: dict[str, dict] = {}
    for target, ts in targets.items():
        if len(ts) < 4:
            continue
        tmp = optuna.create_study(direction="minimize")
        tmp.add_trials(ts)
        imp = get_param_importances(tmp, evaluator=FanovaImportanceEvaluator(seed=seed))
        for name, value in imp.items():
            out.setdefault(name, {"parameter": name})[f"importance_{target}"] = float(value)
            out[name][f"trials_{target}"] = len(ts)
    return sorted(out.values(), key=lambda r: -r.get("importance_final", 0.0))


# ---------------------------------------------------------------------------------------------
# The validation stages and the choice
# ---------------------------------------------------------------------------------------------
@dataclass
class SearchState:
    """The study's finished trials and the validation so far (from the cache)."""

    trials: list
    units: list[Unit]
    points: dict[str, dict]
    """point id → its parameters"""
    outcomes: dict[str, dict]
    """run name → its outcome (the trials' own runs and the complete validation units)"""
    stage_points: dict[str, list[str]]
    pooled: dict[str, dict[str, dict]]
    """stage → point id → its pooled outcome at the stage's budget"""
    rankings: dict[str, list[str]]
    design: Design = DESIGN
    study_complete: bool = False
    complete: bool = False


def _validation_unit(
    stage: Stage, cid: str, params: Mapping, k: int, root_seed: int, d: Design
) -> Unit:
    config = space.config_of(params, budget_steps=stage.budget_steps, eval_episodes=d.eval_episodes)
    return Unit(
        kind="step2",
        name=f"{d.name}/{stage.name}/{cid}/seed-{k}",
        compute=COMPUTE,
        config=config.to_dict(),
        seed=unit_seed(root_seed, seed_name(k)),
        cost=unit_cost(stage.budget_steps, d.eval_episodes, d),
    )


def search_state(
    root_seed: int, cache: str | Path, trials: Sequence | None = None, d: Design = DESIGN
) -> SearchState:
    """The search of design ``d`` so far: the study's trials (``trials``, default: read from the
    study in ``cache``), then each validation stage once the study (and the stage before) is
    complete."""
    cache = Path(cache)
    if trials is None:
        exists = (cache / d.study_file).exists()
        trials = study.load_study(cache, d).trials if exists else []
    optuna = study._optuna()
    state = SearchState(list(trials), [], {}, {}, {}, {}, {}, design=d)
    done = [t for t in trials if t.state == optuna.trial.TrialState.COMPLETE]
    counted = done + [t for t in trials if t.state == optuna.trial.TrialState.PRUNED]
    state.study_complete = len(counted) >= d.trials
    by_id: dict[str, list] = {}
    for t in done:
        cid = t.user_attrs["config_id"]
        state.points.setdefault(cid, dict(t.params))
        by_id.setdefault(cid, []).append(t)
    for cid, ts in by_id.items():
        t = min(ts, key=lambda t: t.number)  # a point proposed twice: its first trial
        state.outcomes[f"{d.name}/study/{cid}/seed-0"] = {
            "ratio": float(t.value), "crashes": float(t.user_attrs.get("crashes", 0.0)),
            "trial": t.number,
        }  # fmt: skip
    if not state.study_complete:
        return state
    pooled = {cid: pool([state.outcomes[f"{d.name}/study/{cid}/seed-0"]]) for cid in by_id}
    state.pooled["study"] = pooled
    state.rankings["study"] = rank(pooled)
    source = "study"
    for stage in stages(d):
        limit = stage.crash_limit
        ranking = rank(state.pooled[source], limit)
        chosen = [c for c in ranking if state.pooled[source][c]["crashes"] <= limit][: stage.keep]
        state.stage_points[stage.name] = chosen
        new = [
            _validation_unit(stage, cid, state.points[cid], k, root_seed, d)
            for cid in chosen
            for k in stage.replicates
        ]
        state.units.extend(new)
        plan = Plan(state.units, cache)
        complete = True
        for u in new:
            if not plan.is_complete(u.name):
                complete = False
                continue
            state.outcomes[u.name] = run_outcome(
                storage.read_json(plan.folder(u.name) / "result.json")
            )
        if not complete:
            return state
        state.pooled[stage.name] = {
            cid: pool(
                [
                    o
                    for name, o in state.outcomes.items()
                    if name.split("/")[2] == cid and _budget(name, d) == stage.budget_steps
                ]
            )
            for cid in chosen
        }
        state.rankings[stage.name] = rank(state.pooled[stage.name])
        source = stage.name
    state.complete = True
    return state


def _budget(run_name: str, d: Design) -> int:
    stage = run_name.split("/")[1]
    return (
        d.budget_steps if stage == "study" else {s.name: s.budget_steps for s in stages(d)}[stage]
    )


def choices(state: SearchState) -> dict[int, dict]:
    """budget → the chosen point and its search evidence (a budget whose stage is not complete
    is left out)."""
    out = {}
    d = state.design
    for budget, stage_name in ((d.budget_steps, "v6"), (d.long_budget_steps, "v30")):
        if stage_name not in state.rankings or not state.rankings[stage_name]:
            continue
        ranking = state.rankings[stage_name]
        best = ranking[0]
        pooled = state.pooled[stage_name][best]
        config = space.config_of(state.points[best], budget_steps=budget)
        out[budget] = {
            "budget_steps": budget,
            "config_id": best,
            "point": state.points[best],
            "readings": space.readings_of(state.points[best]),
            "config": full_dict(config),
            "search_ratio_mean": pooled["ratio"],
            "search_crashes_mean": pooled["crashes"],
            "search_runs": pooled["runs"],
            "safe": pooled["crashes"] <= CRASH_LIMIT,
            "stage": stage_name,
            "runners_up": [{"config_id": c, **state.pooled[stage_name][c]} for c in ranking[1:]],
        }
    return out


def full_dict(config: ImprovementConfig) -> dict:
    """Every field of ``config`` as JSON (the journal options too, unlike ``to_dict``)."""
    d = dataclasses.asdict(config)
    for name in ("sigma", "mdp"):
        if isinstance(d[name], tuple):
            d[name] = list(d[name])
    return d


# ---------------------------------------------------------------------------------------------
# The record
# ---------------------------------------------------------------------------------------------
def record(state: SearchState, root_seed: int) -> dict:
    """The whole search as JSON: design, the study's counts and cost, every scored run, the
    rankings and the choices."""
    optuna = study._optuna()
    d = state.design
    counts = {s.name.lower(): 0 for s in optuna.trial.TrialState}
    steps = 0
    wall = 0.0
    for t in state.trials:
        counts[t.state.name.lower()] += 1
        steps += int(t.user_attrs.get("steps_done", 0) or 0)
        wall += float(t.user_attrs.get("wall_time_s", 0.0) or 0.0)
    units = {u.name: u for u in state.units}
    runs = []
    for name, o in state.outcomes.items():
        _, stage, cid, seed = name.split("/")
        k = int(seed.removeprefix("seed-"))
        runs.append({
            "run": name, "stage": stage, "config_id": cid, "replicate": k,
            "seed": units[name].seed if name in units else unit_seed(root_seed, seed_name(k)),
            "budget_steps": _budget(name, d), "ratio": o["ratio"], "crashes": o["crashes"],
        })  # fmt: skip
    pruned = [
        {
            "trial": t.number, "config_id": t.user_attrs.get("config_id"),
            "budget_steps": max(t.intermediate_values) * d.rung_steps,
            "ratio": float(t.intermediate_values[max(t.intermediate_values)]),
            "crashes": float(t.user_attrs.get("crashes", 0.0)),
        }
        for t in state.trials
        if t.state == optuna.trial.TrialState.PRUNED and t.intermediate_values
    ]  # fmt: skip
    return {
        "format": RECORD_FORMAT,
        "version": RECORD_VERSION,
        "root_seed": root_seed,
        "design": {
            **dataclasses.asdict(d),
            "crash_limit": CRASH_LIMIT,
            "pruner": {"successive_halving": study.PRUNER},
            "sampler": {
                "tpe": {
                    "seed": study.SAMPLER_SEED,
                    "startup_trials": d.startup_trials,
                    "multivariate": True,
                    "group": True,
                    "constant_liar": True,
                    "constraint": f"crashes <= {CRASH_LIMIT:g}",
                }
            },
            "space": {
                "ranges": space.RANGES,
                "choices": space.CHOICES,
                "integers": sorted(space.INTEGERS),
                "listing_readings": space.READINGS,
            },
            "anchors": space.ANCHORS,
            "stages": [dataclasses.asdict(s) for s in stages(d)],
        },  # fmt: skip
        "cost": design_cost(d),
        "study": {
            "counts": counts,
            "simulator_steps": steps,
            "worker_time_s": round(wall, 1),
            "complete": state.study_complete,
        },  # fmt: skip
        "seeds": {seed_name(k): unit_seed(root_seed, seed_name(k)) for k in range(5)},
        "complete": state.complete,
        "points": {cid: state.points[cid] for cid in sorted(state.points)},
        "stages": {
            s: {"points": state.stage_points[s], "ranking": state.rankings.get(s)}
            for s in state.stage_points
        },  # fmt: skip
        "pooled": state.pooled,
        "runs": runs,
        "pruned": pruned,
        "chosen": {str(b): c for b, c in choices(state).items()},
    }


def write_record(state: SearchState, root_seed: int, out_dir: str | Path) -> dict:
    """Write ``search.json``, ``trials.csv``, ``importances.csv`` and ``chosen.json`` into
    ``out_dir`` (atomically); ``chosen.json`` holds the budgets whose choice is made."""
    out_dir = Path(out_dir)
    rec = record(state, root_seed)
    storage.atomic_write_json(out_dir / "search.json", rec)
    d = state.design
    storage.atomic_write_text(
        out_dir / "trials.csv", rows_csv(trial_rows(state.trials, d), trial_fields(d))
    )
    if state.study_complete:
        imp = importances(state.trials)
        fields = ["parameter", *sorted({k for r in imp for k in r} - {"parameter"})]
        storage.atomic_write_text(out_dir / "importances.csv", rows_csv(imp, fields))
    storage.atomic_write_json(
        out_dir / CHOSEN_FILE,
        {
            "format": RECORD_FORMAT + ".chosen",
            "version": RECORD_VERSION,
            "crash_limit": CRASH_LIMIT,
            "search_complete": state.complete,
            "chosen": list(rec["chosen"].values()),
        },
    )
    return rec


def read_chosen(path: str | Path | None = None) -> list[dict]:
    """The chosen configurations of a committed search (``[]`` when there is no file)."""
    path = Path(path) if path is not None else record_dir() / CHOSEN_FILE
    if not path.is_file():
        return []
    data = storage.read_json(path, ("chosen",), "the search's choices")
    out = []
    for c in data["chosen"]:
        ImprovementConfig.from_dict(c["config"])  # fails loudly on a damaged file
        out.append(c)
    return out


def pooled_runs(rec: Mapping, budget: int, stages: Sequence[str] | None = None) -> dict:
    """A search record's runs at ``budget`` (of ``stages``, default all), pooled per point."""
    by: dict[str, list] = {}
    for r in rec["runs"]:
        if int(r["budget_steps"]) == int(budget) and (stages is None or r["stage"] in stages):
            by.setdefault(r["config_id"], []).append(r)
    return {cid: pool(runs) for cid, runs in sorted(by.items())}


def pareto(points: Sequence[tuple[float, float]]) -> list[bool]:
    """Which of the (crashes, cost ratio) points no other point dominates (both minimised: at
    most as many crashes and at most the cost, one of them strictly less)."""
    out = []
    for i, (c, r) in enumerate(points):
        dominated = any(
            (c2 <= c and r2 <= r) and (c2 < c or r2 < r)
            for j, (c2, r2) in enumerate(points)
            if j != i
        )
        out.append(not dominated)
    return out
