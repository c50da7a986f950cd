"""The frontier search: which step-2 parameters learn well without crashing (beyond the paper).

The project's step-2 parameters (:class:`pisrl.experiments.step2.ImprovementConfig`) come from
one documented procedure; this module searches around them, with the safety function on, by
**successive halving** over a fixed, seeded set of candidate configurations, and picks one
configuration per budget: the best with at most :data:`CRASH_LIMIT` crashes per run.

The search
----------
:data:`SPACE` lists the values of each searched ingredient: σ (the D8 vector scaled by κ, the same
without rudder noise (D10), or one scalar as in the journal), the noise mode (D9), θ, Θ (absolute,
or relative to the best episode, D20), α, the case-base bound and its removal rule (Fig. 4 with μ
and φ, or the journal's least-frequently-used removal down to η, D19) and the number of Monte
Carlo episodes. :func:`candidates` draws :data:`DESIGN`'s first-stage configurations from it with a
fixed generator: the two anchors (the project's defaults and the D9 + D10 variant), then half from
the region of the earlier probe (per-episode noise, a per-dimension σ, a smaller θ, a larger or
relative Θ) and half from the whole space, without duplicates. The candidates depend on the
design only, never on a result.

Each :class:`Stage` runs its configurations at one budget on its own search replicates; the next
stage keeps the best ``keep`` of the ranking of its source stage (:func:`rank`):

========  ============  ==========  ==============  ====================================
stage     budget        replicates  configurations  chosen from
========  ============  ==========  ==============  ====================================
``s0``    2 000 000     0           30              the candidates
``s1``    6 000 000     1, 2        10              the ranking of ``s0``
``s2``    6 000 000     3, 4        3               the ranking of ``s1`` (6 000 000 steps)
``s3``    30 000 000    5, 6        3               the ranking of ``s2``, crash limit 2
========  ============  ==========  ==============  ====================================

A ranking pools every run of a configuration at the stage's budget (``s2`` ranks on the four
replicates of ``s1`` and ``s2``). The **score** is lexicographic: configurations with at most
the crash limit (mean over the runs, Monte Carlo episodes included) come first, by their mean
greedy cost over the teacher's (``eval.cost_ratio_cb_over_baseline`` of ``result.json``, paired
evaluation episodes, lower is better); the others follow by their mean crashes, then their cost;
ties by the configuration's id. The 30 000 000-step candidates are ranked with a crash limit of 2
at 6 000 000 steps, a margin for a run five times longer. The configuration chosen for a budget
(:data:`CHOICES`) is the first of the ranking of its last stage.

Seeds and determinism
---------------------
Every search run is the pipeline unit ``search/<stage>/<id>/seed-<k>`` (kind ``step2``, computed
by :func:`pisrl.experiments.step2.compute`, no input: each run builds its own step 1, D17, so it is
exactly ``step2.run(config, seed)``). Its seed is that of the name ``search/seed-<k>``
(:func:`pisrl.experiments.pipeline.unit_seed`): the configurations of a replicate fly the same
gusts (common random numbers), every stage has fresh replicates, and no seed of the search is a
seed of a reported run (their names start with ``search/``; the tests check the two sets are
disjoint). A stage's units are planned only when every unit of its source stage is complete in
the cache (:func:`plan_units`), and its choice reads only their saved ``result.json``: the same
results give the same choice, whatever the number of workers or the order they finished in.

Outputs
-------
:func:`write_record` writes ``search.json`` (the design, its estimated cost, every evaluated run
with its configuration and seed, every ranking, the choices), ``evaluated.csv`` (one row per run)
and ``chosen.json`` (the configuration chosen per budget, read by the paper profile:
:func:`best_units` re-runs each on fresh seeds and ablates the best). They are committed under
``replication/search/`` (``python -m pisrl --profile search``).
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pisrl.experiments import storage
from pisrl.experiments.pipeline import Plan, Unit, unit_seed
from pisrl.experiments.step2 import ImprovementConfig

#: Where the committed search results are, under a repository's root (``python -m pisrl
#: --profile search`` writes them there).
RECORD_DIR = Path("replication") / "search"


def record_dir() -> Path:
    """The committed search record: :data:`RECORD_DIR` of the folder the command runs from (the
    pipeline runs from the repository's root, also when the package is installed elsewhere), else
    of the package's source tree."""
    for root in dict.fromkeys((Path.cwd(), storage.REPO_ROOT)):
        if (root / RECORD_DIR).is_dir():
            return root / RECORD_DIR
    return storage.REPO_ROOT / RECORD_DIR


CHOSEN_FILE = "chosen.json"
RECORD_FORMAT = "pisrl.search"
RECORD_VERSION = 1
#: At most this many crashes per run (mean over its runs) for a configuration to count as safe.
CRASH_LIMIT = 4.0
#: Fresh episodes of each search run's paired evaluation (the reported runs use 100).
SEARCH_EVAL_EPISODES = 50
#: The seed of the candidates' generator (a constant of the design, not a replicate's seed).
CANDIDATE_SEED = 20_111
EPISODE_STEPS = 6000
#: Simulator steps of a run's own step 1 (D17: Fig. 3 with step 1's 100-episode budget).
STEP1_STEPS = 100 * EPISODE_STEPS
COMPUTE = "pisrl.experiments.step2:compute"

#: The σ of the project (D8: the spread of each action dimension in the step-1 case base).
SIGMA_SD = tuple(ImprovementConfig().sigma)


# ---------------------------------------------------------------------------------------------
# The search space: each ingredient's values, as changes to the project's defaults
# ---------------------------------------------------------------------------------------------
def _sigma(kind: str, value: float) -> dict:
    if kind == "scalar":
        return {"sigma": value}
    vec = [round(value * s, 8) for s in SIGMA_SD]
    if kind == "sd-no-rudder":
        vec[2] = 0.0
    return {"sigma": vec}


#: ingredient → {value label: the ImprovementConfig fields it sets}. The first value of each is
#: the project's default (or D9 + D10's), so that the ablation can name "back to the default".
SPACE: dict[str, dict[str, dict]] = {
    "sigma": {
        **{f"sd*{k:g}": _sigma("sd", k) for k in (1, 0.5, 2, 4)},
        **{f"sd-no-rudder*{k:g}": _sigma("sd-no-rudder", k) for k in (1, 0.5, 2, 4)},
        **{f"scalar={s:g}": _sigma("scalar", s) for s in (9e-4, 3e-3, 9e-3)},
    },
    "noise": {"per_step": {"noise": "per_step"}, "per_episode": {"noise": "per_episode"}},
    "theta": {f"{t:g}": {"theta": t} for t in (0.141, 0.1, 0.071)},
    "Theta": {
        **{f"abs={t:g}": {"Theta": t, "Theta_relative": None} for t in (1825.0, 5000.0, 15000.0)},
        **{f"rel={f:g}": {"Theta_relative": f} for f in (0.05, 0.15)},
    },
    "alpha": {f"{a:g}": {"alpha": a} for a in (0.1, 0.05, 0.2, 0.5)},
    "bound": {
        "fig4 mu=81000 phi=29": {"management": "fig4", "mu": 81_000, "phi": 29, "eta": None},
        "fig4 mu=81000 phi=100": {"management": "fig4", "mu": 81_000, "phi": 100, "eta": None},
        "fig4 mu=150000 phi=29": {"management": "fig4", "mu": 150_000, "phi": 29, "eta": None},
        "lfu eta=49735": {"management": "lfu", "eta": 49_735},
        "lfu eta=100000": {"management": "lfu", "eta": 100_000},
    },
    "mc_episodes": {f"{m}": {"mc_episodes": m} for m in (10, 5, 20)},
}
#: The fields each ingredient sets (the ablation puts them back to the defaults together).
INGREDIENT_FIELDS: dict[str, tuple[str, ...]] = {
    "sigma": ("sigma",),
    "noise": ("noise",),
    "theta": ("theta",),
    "Theta": ("Theta", "Theta_relative"),
    "alpha": ("alpha",),
    "bound": ("management", "mu", "phi", "eta", "hard_cap"),
    "mc_episodes": ("mc_episodes",),
}
#: The earlier probe's region (D9, D10, a smaller θ, a larger or relative Θ): half the candidates.
PROBE_REGION: dict[str, tuple[str, ...]] = {
    "sigma": tuple(k for k in SPACE["sigma"] if k.startswith("sd")),
    "noise": ("per_episode",),
    "theta": ("0.1", "0.071"),
    "Theta": ("abs=5000", "abs=15000", "rel=0.05", "rel=0.15"),
}
#: The two anchors: the project's defaults (literal) and the D9 + D10 variant.
ANCHORS: tuple[dict[str, str], ...] = (
    {},
    {"noise": "per_episode", "sigma": "sd-no-rudder*1"},
)


def point_config(point: Mapping[str, str], **fixed) -> ImprovementConfig:
    """The configuration of a point of :data:`SPACE` (ingredient → value label; an ingredient
    left out keeps the project's default), with ``fixed`` fields (budget, evaluation) on top."""
    changes: dict = {}
    for ingredient, label in point.items():
        if ingredient not in SPACE or label not in SPACE[ingredient]:
            raise ValueError(f"no value {label!r} of ingredient {ingredient!r} in the space")
        changes.update(SPACE[ingredient][label])
    return ImprovementConfig(**{**changes, **fixed})


#: The fields that make a configuration a point of the search (not its budget or bookkeeping).
_NOT_IDENTITY = ("budget_steps", "eval_episodes", "checkpoint_every")


def config_id(config: ImprovementConfig | Mapping) -> str:
    """A short stable id of a configuration without its budget and evaluation size."""
    d = config.to_dict() if isinstance(config, ImprovementConfig) else dict(config)
    d = ImprovementConfig.from_dict(d).to_dict()
    for k in _NOT_IDENTITY:
        d.pop(k, None)
    return hashlib.sha256(storage.dumps_json(d).encode()).hexdigest()[:10]


def candidates(n: int, rng: np.random.Generator | None = None) -> list[dict[str, str]]:
    """``n`` distinct points of :data:`SPACE`: the :data:`ANCHORS`, then alternately one from the
    probe's region (:data:`PROBE_REGION`, the other ingredients free) and one from the whole space,
    drawn with ``rng`` (default: the design's own generator, :data:`CANDIDATE_SEED`)."""
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"candidates: n must be a positive integer, got {n!r}")
    if rng is None:
        rng = np.random.default_rng(np.random.SeedSequence(CANDIDATE_SEED))
    points: list[dict[str, str]] = []
    seen: set[str] = set()

    def add(point):
        cid = config_id(point_config(point))
        if cid not in seen:
            seen.add(cid)
            points.append(dict(point))

    for a in ANCHORS:
        add(a)
    tries = 0
    while len(points) < n:
        tries += 1
        if tries > 100 * n:
            raise ValueError(f"candidates: the space has fewer than {n} distinct points")
        probe = len(points) % 2 == 0
        point = {}
        for ingredient, values in SPACE.items():
            pool = PROBE_REGION.get(ingredient) if probe else None
            pool = pool or tuple(values)
            point[ingredient] = pool[int(rng.integers(len(pool)))]
        add(point)
    return points[:n]


# ---------------------------------------------------------------------------------------------
# The design: the stages of successive halving
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Stage:
    """One rung of successive halving."""

    name: str
    budget_steps: int
    replicates: tuple[int, ...]
    """the search replicates (``search/seed-<k>``) every configuration of the stage runs on"""
    keep: int
    """configurations: the first ``keep`` of the source's ranking (of the candidates for the
    first stage)"""
    source: str | None = None
    """the stage whose ranking it keeps the best of (None: the candidates)"""
    select_crash_limit: float = CRASH_LIMIT
    """the crash limit of the source's ranking when this stage selects from it"""


@dataclass(frozen=True)
class Design:
    stages: tuple[Stage, ...]
    choices: Mapping[int, str]
    """budget → the stage whose ranking gives that budget's chosen configuration"""
    eval_episodes: int = SEARCH_EVAL_EPISODES

    def stage(self, name: str) -> Stage:
        for s in self.stages:
            if s.name == name:
                return s
        raise KeyError(f"no stage {name!r} in the design")

    def to_dict(self) -> dict:
        return {
            "stages": [dataclasses.asdict(s) for s in self.stages],
            "choices": {str(k): v for k, v in self.choices.items()},
            "eval_episodes": self.eval_episodes,
            "crash_limit": CRASH_LIMIT,
            "candidate_seed": CANDIDATE_SEED,
        }


DESIGN = Design(
    stages=(
        Stage("s0", 2_000_000, (0,), keep=30),
        Stage("s1", 6_000_000, (1, 2), keep=10, source="s0"),
        Stage("s2", 6_000_000, (3, 4), keep=3, source="s1"),
        Stage("s3", 30_000_000, (5, 6), keep=3, source="s2", select_crash_limit=2.0),
    ),
    choices={6_000_000: "s2", 30_000_000: "s3"},
)


def seed_name(replicate: int) -> str:
    """The seed name of search replicate ``replicate`` (every search seed's name starts so)."""
    return f"search/seed-{int(replicate)}"


def unit_cost(budget_steps: int, eval_episodes: int) -> float:
    """Simulator steps of one run: its own step 1, the budget, three policies evaluated."""
    return float(STEP1_STEPS + budget_steps + 3 * eval_episodes * EPISODE_STEPS)


def design_cost(design: Design = DESIGN) -> dict:
    """The whole search's size before it runs: runs and simulator steps per stage and in all."""
    per = []
    for s in design.stages:
        runs = s.keep * len(s.replicates)
        per.append(
            {
                "stage": s.name,
                "runs": runs,
                "steps": runs * unit_cost(s.budget_steps, design.eval_episodes),
            }
        )
    return {
        "stages": per,
        "runs": sum(p["runs"] for p in per),
        "steps": sum(p["steps"] for p in per),
    }


def _stage_unit(stage: Stage, point: Mapping[str, str], k: int, root_seed: int, design) -> Unit:
    config = point_config(
        point, budget_steps=stage.budget_steps, eval_episodes=design.eval_episodes
    )
    cid = config_id(config)
    return Unit(
        kind="step2",
        name=f"search/{stage.name}/{cid}/seed-{k}",
        compute=COMPUTE,
        config=config.to_dict(),
        seed=unit_seed(root_seed, seed_name(k)),
        cost=unit_cost(stage.budget_steps, design.eval_episodes),
    )


# ---------------------------------------------------------------------------------------------
# Scores and rankings (pure functions of saved results)
# ---------------------------------------------------------------------------------------------
def run_outcome(result: Mapping) -> dict:
    """(greedy cost over the teacher's, crashes) of one step-2 ``result.json``."""
    return {
        "ratio": float(result["eval"]["cost_ratio_cb_over_baseline"]),
        "crashes": int(result["crashes_learning"]) + int(result.get("crashes_mc", 0)),
    }


def pool(outcomes: Sequence[Mapping]) -> dict:
    """Mean cost ratio and mean crashes over a configuration's runs."""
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
    """Configuration ids from best to worst by :func:`score_key`."""
    return sorted(pooled, key=lambda cid: score_key(cid, pooled[cid], crash_limit))


# ---------------------------------------------------------------------------------------------
# The staged plan
# ---------------------------------------------------------------------------------------------
@dataclass
class SearchState:
    """What the cache says of the search: the units planned so far, and each stage's runs."""

    units: list[Unit]
    points: dict[str, dict[str, str]]
    """configuration id → its point of the space"""
    stage_points: dict[str, list[str]]
    """stage → the configuration ids it runs, in the order chosen"""
    outcomes: dict[str, dict]
    """unit name → its outcome (complete units only)"""
    rankings: dict[str, list[str]]
    """stage → its ranking (only once all its runs are complete)"""
    pooled: dict[str, dict[str, dict]]
    """stage → configuration id → its pooled outcome at the stage's budget"""
    complete: bool = False


def _pooled_at(state: SearchState, budget: int, cids: Sequence[str], design: Design) -> dict:
    out = {}
    for cid in cids:
        runs = [
            o
            for name, o in state.outcomes.items()
            if name.split("/")[2] == cid and design.stage(name.split("/")[1]).budget_steps == budget
        ]
        if runs:
            out[cid] = pool(runs)
    return out


def search_state(
    root_seed: int,
    cache: str | Path | None = None,
    design: Design = DESIGN,
    *,
    results: Mapping[str, Mapping] | None = None,
) -> SearchState:
    """The search so far: stage by stage, the next stage is planned once every run of its source
    is complete. Results come from the cache (``cache``, each unit checked by its key) or, for
    tests, from ``results`` (unit name → its ``result.json``); without either, only the first
    stage is planned."""
    pts = candidates(design.stages[0].keep)
    state = SearchState([], {}, {}, {}, {}, {})
    for p in pts:
        state.points[config_id(point_config(p))] = p

    def outcome(unit: Unit, plan: Plan | None):
        if results is not None:
            res = results.get(unit.name)
            return None if res is None else run_outcome(res)
        if plan is None or not plan.is_complete(unit.name):
            return None
        return run_outcome(storage.read_json(plan.folder(unit.name) / "result.json"))

    for stage in design.stages:
        if stage.source is None:
            chosen = [config_id(point_config(p)) for p in pts[: stage.keep]]
        else:
            src = design.stage(stage.source)
            if src.name not in state.rankings:
                break
            ranking = rank(state.pooled[src.name], stage.select_crash_limit)
            chosen = ranking[: stage.keep]
        state.stage_points[stage.name] = chosen
        new = [
            _stage_unit(stage, state.points[cid], k, root_seed, design)
            for cid in chosen
            for k in stage.replicates
        ]
        state.units.extend(new)
        plan = Plan(state.units, cache) if (cache is not None and results is None) else None
        done = True
        for u in new:
            o = outcome(u, plan)
            if o is None:
                done = False
            else:
                state.outcomes[u.name] = o
        if not done:
            break
        state.pooled[stage.name] = _pooled_at(state, stage.budget_steps, chosen, design)
        state.rankings[stage.name] = rank(state.pooled[stage.name])
    else:
        state.complete = True
    return state


def plan_units(root_seed: int, cache: str | Path | None = None, design: Design = DESIGN):
    """The search's units so far (see :func:`search_state`)."""
    return search_state(root_seed, cache, design).units


def choices(state: SearchState, design: Design = DESIGN) -> dict[int, dict]:
    """budget → the chosen configuration and its search evidence (budgets whose last stage is
    not complete are left out)."""
    out = {}
    for budget, stage_name in design.choices.items():
        if stage_name not in state.rankings:
            continue
        ranking = state.rankings[stage_name]
        best = ranking[0]
        pooled = state.pooled[stage_name][best]
        config = point_config(state.points[best], budget_steps=budget)
        out[budget] = {
            "budget_steps": budget,
            "config_id": best,
            "point": state.points[best],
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
    if isinstance(d["sigma"], tuple):
        d["sigma"] = list(d["sigma"])
    return d


# ---------------------------------------------------------------------------------------------
# The record
# ---------------------------------------------------------------------------------------------
EVALUATED_FIELDS = (
    "stage",
    "config_id",
    "replicate",
    "seed",
    "budget_steps",
    "ratio",
    "crashes",
    *SPACE,
)


def record(state: SearchState, root_seed: int, design: Design = DESIGN) -> dict:
    """The whole search as JSON: design, cost, every run, the rankings and the choices."""
    units = {u.name: u for u in state.units}
    runs = []
    for name, o in state.outcomes.items():
        _, stage, cid, seed = name.split("/")
        runs.append(
            {
                "unit": name,
                "stage": stage,
                "config_id": cid,
                "replicate": int(seed.removeprefix("seed-")),
                "seed": units[name].seed,
                "budget_steps": design.stage(stage).budget_steps,
                **o,
            }
        )
    return {
        "format": RECORD_FORMAT,
        "version": RECORD_VERSION,
        "root_seed": root_seed,
        "design": design.to_dict(),
        "cost": design_cost(design),
        "seeds": {seed_name(k): unit_seed(root_seed, seed_name(k)) for k in _replicates(design)},
        "complete": state.complete,
        "points": {cid: state.points[cid] for cid in sorted(state.points)},
        "configs": {
            cid: full_dict(point_config(state.points[cid])) for cid in sorted(state.points)
        },
        "stages": {
            s: {"configs": state.stage_points[s], "ranking": state.rankings.get(s)}
            for s in state.stage_points
        },
        "pooled": state.pooled,
        "runs": runs,
        "chosen": {str(b): c for b, c in choices(state, design).items()},
    }


def _replicates(design: Design) -> list[int]:
    return sorted({k for s in design.stages for k in s.replicates})


def evaluated_csv(rec: Mapping) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(EVALUATED_FIELDS)
    for r in rec["runs"]:
        point = rec["points"][r["config_id"]]
        w.writerow(
            [r["stage"], r["config_id"], r["replicate"], r["seed"], r["budget_steps"]]
            + [repr(float(r["ratio"])), r["crashes"]]
            + [point.get(i, next(iter(SPACE[i]))) for i in SPACE]
        )
    return buf.getvalue()


def write_record(state: SearchState, root_seed: int, out_dir: str | Path, design=DESIGN) -> dict:
    """Write ``search.json``, ``evaluated.csv`` and ``chosen.json`` into ``out_dir`` (atomically);
    ``chosen.json`` only holds the budgets whose choice is made."""
    out_dir = Path(out_dir)
    rec = record(state, root_seed, design)
    storage.atomic_write_json(out_dir / "search.json", rec)
    storage.atomic_write_text(out_dir / "evaluated.csv", evaluated_csv(rec))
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


# ---------------------------------------------------------------------------------------------
# The paper profile's re-runs: the choices on fresh seeds, and the ablation of the best
# ---------------------------------------------------------------------------------------------
def budget_label(budget_steps: int) -> str:
    """``6000000`` → ``"6M"`` (the unit names' budget part)."""
    if budget_steps % 1_000_000 == 0:
        return f"{budget_steps // 1_000_000}M"
    return str(budget_steps)


def ablations(config: ImprovementConfig) -> dict[str, ImprovementConfig]:
    """``config`` with one ingredient at a time back to the project's default (the ingredients
    where it differs from the default only)."""
    default = ImprovementConfig()
    out = {}
    for ingredient, fields in INGREDIENT_FIELDS.items():
        if all(getattr(config, f) == getattr(default, f) for f in fields):
            continue
        changes = {f: getattr(default, f) for f in fields}
        out[f"default-{ingredient}"] = config.replace(**changes)
    return out


def best_units(
    root_seed: int,
    *,
    seeds: int,
    overrides: Mapping,
    chosen: Sequence[Mapping] | None = None,
    budget_scale: float = 1.0,
    ablate_budgets: Sequence[int] = (6_000_000,),
) -> list[Unit]:
    """Units of the paper profile: each chosen configuration on ``seeds`` fresh seeds at its
    budget (``pisrl_best/<budget>/best/seed-<r>``), and, at ``ablate_budgets``, each ingredient of
    it back to the default (``pisrl_best/<budget>/default-<ingredient>/seed-<r>``).

    ``overrides``: the profile's step-2 overrides (evaluation size; its budget is replaced by the
    chosen one times ``budget_scale``, so that a toy profile runs toy budgets). The seeds are the
    reported step-2 runs' (``step2/seed-<r>``, common random numbers with them), never a search
    seed. Each unit runs its own step 1 (D17), like ``step2.run(config, seed)``.
    """
    chosen = read_chosen() if chosen is None else chosen
    units = []
    for c in chosen:
        budget = int(c["budget_steps"])
        label = budget_label(budget)
        config = ImprovementConfig.from_dict(c["config"])
        variants = {"best": config}
        if budget in ablate_budgets:
            variants.update(ablations(config))
        fixed = {k: v for k, v in overrides.items() if k != "budget_steps"}
        run_budget = max(int(round(budget * budget_scale)), 1)
        variants = {n: v.replace(**fixed, budget_steps=run_budget) for n, v in variants.items()}
        cost = unit_cost(run_budget, variants["best"].eval_episodes)
        for r in range(seeds):
            for name, cfg in variants.items():
                units.append(
                    Unit(
                        kind="step2",
                        name=f"pisrl_best/{label}/{name}/seed-{r}",
                        compute=COMPUTE,
                        config=cfg.to_dict(),
                        seed=unit_seed(root_seed, f"step2/seed-{r}"),
                        cost=cost,
                    )
                )
    return units


def best_entry(
    choice: Mapping, runs: Sequence[Mapping], config: ImprovementConfig | Mapping | None = None
) -> dict:
    """One entry of ``pisrl_best.json``: a chosen configuration (every field, loadable by
    :meth:`ImprovementConfig.from_dict`), the seeds of its re-runs and their means.

    ``runs``: one ``{"seed", "ratio", "crashes"}`` per re-run; ``config``: the re-runs'
    configuration (default: the search's choice at its budget).
    """
    if not runs:
        raise ValueError("best_entry: no re-run of the chosen configuration")
    if config is None:
        config = choice["config"]
    if not isinstance(config, ImprovementConfig):
        config = ImprovementConfig.from_dict(dict(config))
    pooled = pool(runs)
    return {
        "budget_steps": int(choice["budget_steps"]),
        "config": full_dict(config),
        "seeds": [int(r["seed"]) for r in runs],
        "greedy_cost_ratio_mean": pooled["ratio"],
        "crashes_mean": pooled["crashes"],
        "greedy_cost_ratios": [float(r["ratio"]) for r in runs],
        "crashes": [int(r["crashes"]) for r in runs],
        "safe": pooled["crashes"] <= CRASH_LIMIT,
        "config_id": choice.get("config_id"),
        "search": {
            k: choice.get(k) for k in ("search_ratio_mean", "search_crashes_mean", "search_runs")
        },
    }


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


def pooled_runs(rec: Mapping, budget: int) -> dict[str, dict]:
    """A search record's runs at ``budget``, pooled per configuration (all stages together)."""
    by: dict[str, list] = {}
    for r in rec["runs"]:
        if int(r["budget_steps"]) == int(budget):
            by.setdefault(r["config_id"], []).append(r)
    return {cid: pool(runs) for cid, runs in sorted(by.items())}
