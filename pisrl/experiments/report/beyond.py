"""The rows beyond the paper: other MDPs, the safety ablations, the learners' goals, the frontier.

:func:`rows_beyond` (the baseline on every training MDP, step 1's pure case base, step 2's greedy
policy and crashes per variant, the policy-search learners' crashes and best controllers),
:func:`rows_learner_goals` (the stronger learners against their goals, the shielded learner on
every MDP) and :func:`rows_frontier` (the frontier search's choices re-run on fresh seeds). None of
them has a verdict: the paper reports none of these numbers; each row's reason says whether its
goal is met.

Imports: numpy, :mod:`pisrl.experiments.figures`, :mod:`pisrl.experiments.storage` and the
report's :mod:`~pisrl.experiments.report.rules` and :mod:`~pisrl.experiments.report.reading`.
"""

from __future__ import annotations

import numpy as np

from pisrl.experiments import figures, storage
from pisrl.experiments.report import reading, rules
from pisrl.experiments.results import DrawContext


def rows_beyond(ctx: DrawContext) -> list[rules.Row]:
    """Quantities the paper does not report: other MDPs, the safety ablations, final policies."""
    rows = []
    for u in ctx.of_kind("baseline"):
        mdp = u.name.split("/", 1)[1]
        ev = reading.baseline_evaluation(u.dir)
        text = (
            f"baseline on training MDP {mdp}: mean return ({int(np.sum(ev['crashed']))} crashed "
            "episodes)"
        )
        row_id = f"beyond.baseline.{mdp}"
        rows.append(beyond_row(row_id, text, ev["returns"], fmt="{:,.1f}", n_of="episodes"))
    step1 = ctx.of_kind("step1")
    if step1:
        evs = [reading.step1_evaluation(u.dir) for u in step1]
        for key, text in (
            (
                "pure_crashed",
                "pure case base (no teacher fallback): crashed episodes per evaluation",
            ),
            (
                "case_base_teacher_fraction",
                "case base: fraction of steps on which the teacher acted",
            ),
        ):
            if key not in evs[0]:
                continue
            agg = np.sum if key.endswith("crashed") else np.mean
            samples = [float(agg(e[key])) for e in evs]
            rows.append(beyond_row(f"beyond.step1.{key}", text, samples, fmt="{:.3g}"))
    for group, units in reading.unit_groups(ctx, "step2").items():
        results = [storage.read_json(u.dir / "result.json") for u in units]
        ev = [res.get("eval", {}) for res in results]
        if all("cb_return" in e and "baseline_return" in e for e in ev):
            name = READING_LABELS.get(group, group)
            text = (
                f"PI-SRL ({name}): greedy CB policy after step 2, cost over the teacher's on "
                "the same fresh episodes (< 1: better than the teacher)"
            )
            ratios = [e["cb_return"]["mean"] / e["baseline_return"]["mean"] for e in ev]
            rows.append(beyond_row(f"beyond.step2.{group}.greedy_over_teacher", text, ratios))
    for group, units in reading.unit_groups(ctx, "step2").items():
        rows.append(
            _crash_row(
                f"beyond.step2.{group}.crashes",
                f"PI-SRL ({group}): crashed episodes during learning (Monte Carlo episodes "
                "included)",
                units,
                "not in the paper (the -nosafety groups: D11's ablation)",
            )
        )
    for kind in ("evolution", "shield"):
        rows += _rows_policy_search(ctx, kind)
    return rows + rows_learner_goals(ctx)


#: The audited readings (:data:`pisrl.experiments.profiles.READINGS`), each the literal algorithm
#: with one reading changed, as the table names them.
READING_LABELS = {
    "discounted": "as listed but γ = γ_MC = 0.99",
    "no_delta_mask": "as listed but no δ mask, D31",
    "lowest_unvisited": "as listed but the lowest V for unvisited cases, D32",
    "decaying_best": "as listed but a best return that decays, D33, β = 0.01",
    "cacla": "as listed but CACLA's value update, D34",
}


#: The goals of the stronger learners on 2009 MDP 1 (the best controller flying alone on 100
#: fresh episodes; mean and median over seeds at or above the level), per (kind, group).
LEARNER_GOALS = {
    ("evolution", "teacher"): ("evolution from the teacher's weights", -350.0),
    ("evolution", "random"): ("evolution from random weights", -400.0),
    ("shield", "envelope"): ("shielded evolution (ours)", -350.0),
}

#: The shielded learner's further goals: crashed episodes per run (mean over seeds), and on every
#: 2009 training MDP a cost within this fraction of the unshielded learner's.
SHIELD_CRASH_LIMIT = 2.0
SHIELD_MDP_TOLERANCE = 0.10


def learner_runs(ctx: DrawContext, kind: str, group: str) -> dict[tuple[str, int], list]:
    """Complete ``kind/group[/<mdp>][/long]/seed-<r>`` units by (MDP, budget in steps), in plan
    order (the MDP part on every MDP but 2009-1; not the named configurations or ablations)."""
    out: dict[tuple[str, int], list] = {}
    for u in ctx.of_kind(kind):
        parts = u.name.split("/")
        if parts[1] != group or not parts[-1].removeprefix("seed-").isdigit():
            continue
        middle = parts[2:-1]
        if middle and middle[-1] == "long":
            middle = middle[:-1]
        if len(middle) > 1 or (middle and not middle[0].startswith(("2008-", "2009-"))):
            continue  # a named configuration or an ablation
        mdp = middle[0] if middle else "2009-1"
        key = (mdp, int(figures.budget_steps(u.config)))
        out.setdefault(key, []).append(u)
    return out


def _best_alone(u) -> tuple[float, int] | None:
    """(the best controller's mean return alone, crashed episodes during learning) of a run, or
    None if its result does not hold them."""
    s = storage.read_json(u.dir / "result.json")
    try:
        return float(s["best"]["evaluation"]["mean"]), int(s["crashes"])
    except (KeyError, TypeError, ValueError):
        return None


def rows_learner_goals(ctx: DrawContext) -> list[rules.Row]:
    """Beyond the paper: the stronger learners against their goals on 2009 MDP 1 at each budget
    (:data:`LEARNER_GOALS`; the shield also at ≤ :data:`SHIELD_CRASH_LIMIT` crashes per run), and
    the shielded learner against the unshielded one on every MDP both have, per budget."""
    rows = []
    runs = {}
    for key in LEARNER_GOALS:
        runs[key] = {
            k: values
            for k, units in learner_runs(ctx, *key).items()
            if None not in (values := [_best_alone(u) for u in units])
        }
    for (kind, group), (label, goal) in LEARNER_GOALS.items():
        for (mdp, budget), values in sorted(runs[(kind, group)].items(), key=lambda kv: kv[0][1]):
            if mdp != "2009-1":
                continue
            returns = np.array([v[0] for v in values])
            crashes = float(np.mean([v[1] for v in values]))
            met = float(returns.mean()) >= goal and float(np.median(returns)) >= goal
            need = f"mean and median ≥ {rules.num(goal, '{:,.0f}')}"
            if kind == "shield":
                met = met and crashes <= SHIELD_CRASH_LIMIT
                need += f" with ≤ {SHIELD_CRASH_LIMIT:g} crashes per run"
            outcome = (
                f"goal {need}: {'met' if met else 'not met'} (median "
                f"{rules.num(float(np.median(returns)), '{:,.0f}')}, {crashes:.1f} crashes per run)"
            )
            text = (
                f"{label}, {rules.num(budget, '{:,.0f}')} steps: the best controller's mean return "
                f"flying alone — {outcome}"
            )
            rows.append(_goal_row(f"beyond.goal.{kind}.{group}.{budget}", text, returns, outcome))
    evo, shd = runs[("evolution", "teacher")], runs[("shield", "envelope")]
    for budget in sorted({b for _, b in evo} & {b for _, b in shd}):
        ratios, met, mdps = [], [], []
        for mdp in sorted({m for m, b in evo if b == budget} & {m for m, b in shd if b == budget}):
            e, h = evo[(mdp, budget)], shd[(mdp, budget)]
            ratio = float(np.mean([v[0] for v in h]) / np.mean([v[0] for v in e]))
            crashes = float(np.mean([v[1] for v in h]))
            ratios.append(ratio)
            mdps.append(mdp)
            if shield_meets_goal(ratio, crashes):
                met.append(mdp)
        if len(mdps) < 2:
            continue
        missed = [m for m in mdps if m not in met]
        outcome = f"met on {len(met)} of {len(mdps)} MDPs" + (
            f" (not on {', '.join(missed)})" if missed else ""
        )
        text = (
            f"shielded evolution (ours), {rules.num(budget, '{:,.0f}')} steps: its cost over the "
            "unshielded learner's on each training MDP — goal on every MDP, ≤ "
            f"{1 + SHIELD_MDP_TOLERANCE:.2f} with ≤ {SHIELD_CRASH_LIMIT:g} crashes per run: "
            f"{outcome}"
        )
        row_id = f"beyond.goal.shield.all_mdps.{budget}"
        rows.append(_goal_row(row_id, text, ratios, f"goal {outcome}", "MDPs", "{:.2f}"))
    return rows


def shield_meets_goal(ratio: float, crashes: float) -> bool:
    """The shielded learner's goal on one MDP: its cost within :data:`SHIELD_MDP_TOLERANCE` of
    the unshielded learner's (``ratio``, shielded over unshielded) with at most
    :data:`SHIELD_CRASH_LIMIT` crashes per run."""
    return ratio <= 1.0 + SHIELD_MDP_TOLERANCE and crashes <= SHIELD_CRASH_LIMIT


def beyond_row(
    row_id: str, text: str, samples, *, fmt="{:.3f}", n_of="seeds", reason="not in the paper"
) -> rules.Row:
    """A row beyond the paper: no paper value and no verdict, its ``samples`` summarised."""
    r = rules.Row(row_id, "beyond", text, "—", n_of=n_of, fmt=fmt)
    rules.summarize_row(r, samples)
    r.verdict, r.reason = "—", reason
    return r


def _goal_row(row_id, text, samples, outcome, n_of="seeds", fmt="{:,.0f}") -> rules.Row:
    """A ``beyond.goal.*`` row: its samples summarised, the outcome in its reason."""
    return beyond_row(
        row_id, text, samples, fmt=fmt, n_of=n_of, reason=f"not in the paper; {outcome}"
    )


def _crash_row(row_id: str, text: str, units, reason: str) -> rules.Row:
    """A beyond-the-paper row: crashed episodes during learning, one sample per unit (seed)."""
    crashes = [reading.learning_crashes(reading.load_curve(u.dir)) for u in units]
    return beyond_row(row_id, text, crashes, fmt="{:,.1f}", reason=reason)


def _rows_policy_search(ctx: DrawContext, kind: str) -> list[rules.Row]:
    """Crashes during learning and the best controller's cost, per group of a policy-search kind
    (``shield``: ours, the teacher as a shield around evolution — Figure 12)."""
    rows = []
    label = "evolutionary" if kind == "evolution" else "shielded evolution (ours)"
    for group, units in reading.unit_groups(ctx, kind).items():
        rows.append(
            _crash_row(
                f"beyond.{kind}.{group}.crashes",
                f"{label} ({group}): crashed episodes during learning",
                units,
                "not in the paper",
            )
        )
        results = [storage.read_json(u.dir / "result.json") for u in units]
        try:
            ratios = [
                res["best"]["evaluation"]["mean"] / res["teacher_evaluation"]["mean"]
                for res in results
            ]
        except (KeyError, TypeError, ZeroDivisionError):
            continue
        text = (
            f"{label} ({group}): best controller's cost, flying alone, over the teacher's on "
            "the same fresh episodes (< 1: better than the teacher)"
        )
        rows.append(beyond_row(f"beyond.{kind}.{group}.best_over_teacher", text, ratios))
    return rows


#: The frontier search's goals (greedy cost over the teacher's) per budget, at ≤ 4 crashes a run.
FRONTIER_GOALS = {"6M": 0.40, "30M": 0.25}
FRONTIER_CRASH_LIMIT = 4.0


def rows_frontier(ctx: DrawContext) -> list[rules.Row]:
    """Beyond the paper: the frontier search's chosen configuration per budget re-run on fresh
    seeds (``pisrl_best/<budget>/best/seed-<r>``): its greedy cost over the teacher's, with
    whether the goal is met, its crashes, and the ablation of the 6 000 000-step choice."""
    groups: dict[tuple[str, str], list] = {}
    for u in ctx.of_kind("step2"):
        parts = u.name.split("/")
        if len(parts) == 4 and parts[0] == "pisrl_best":
            groups.setdefault((parts[1], parts[2]), []).append(u)
    rows = []
    for (budget, variant), units in groups.items():
        results = [storage.read_json(u.dir / "result.json") for u in units]
        ratios = [r["eval"]["cost_ratio_cb_over_baseline"] for r in results]
        crashes = [r["crashes_learning"] + r.get("crashes_mc", 0) for r in results]
        greedy_crashes = [r["eval"]["cb_crashes"] for r in results]
        tag = f"beyond.frontier.{budget}.{variant}"
        if variant == "best":
            goal = FRONTIER_GOALS.get(budget)
            met = (
                goal is not None
                and float(np.mean(ratios)) <= goal
                and float(np.mean(crashes)) <= FRONTIER_CRASH_LIMIT
            )
            within = sum(r <= goal for r in ratios) if goal is not None else 0
            verdict = (
                f"goal ≤ {goal:g} with ≤ {FRONTIER_CRASH_LIMIT:g} crashes per run: "
                f"{'met' if met else 'not met'} ({float(np.mean(crashes)):.1f} crashes per run; "
                f"{within} of {len(ratios)} seeds within the cost goal; "
                f"{sum(c > 0 for c in greedy_crashes)} whose greedy case base crashed)"
                if goal is not None
                else "no goal at this budget"
            )
            text = (
                f"PI-SRL, the frontier search's choice at {budget} steps, re-run on fresh seeds: "
                f"greedy cost over the teacher's — {verdict}"
            )
        else:
            text = (
                f"PI-SRL, the {budget} choice with {variant.removeprefix('default-')} back to "
                "the project's default (ablation): greedy cost over the teacher's"
            )
            verdict = "ablation"
        reason = f"not in the paper; {verdict}"
        rows.append(beyond_row(f"{tag}.greedy_over_teacher", text, ratios, reason=reason))
        who = f"PI-SRL, {'the choice' if variant == 'best' else variant} at {budget} steps"
        episodes = results[0]["eval"]["episodes"]
        for row, what, samples in (
            ("crashes", "during learning (Monte Carlo episodes included)", crashes),
            (
                "greedy_crashes",
                f"of the final case base's greedy evaluation (of {episodes}; a crash's remaining "
                "steps pay the most, so one crash raises the cost ratio)",
                greedy_crashes,
            ),
        ):
            text = f"{who}: crashed episodes {what}"
            rows.append(beyond_row(f"{tag}.{row}", text, samples, fmt="{:,.1f}"))
    return rows
