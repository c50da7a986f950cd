"""The rows of the generalized task (beyond the paper): every learner on sampled winds.

:func:`rows_generalized` gives the verdict table's section "beyond: generalized task": per final
artefact flown without learning on the sampled 2009 MDPs (``generalized/transfer/…``), its crashed
episodes, the share of the MDPs with any crash and its cost over the teacher's per MDP; per learner
that learned on sampled MDPs (``generalized/learn/…``), its crashes while learning and its final
cost over the teacher's. :func:`transfer_groups`, :data:`LEARNERS` and :func:`learning_point` are
what ``replication/beyond/generalization.py`` draws from too. No row has a verdict: the paper
flies one MDP.

Imports: numpy, :mod:`pisrl.experiments.generalization`, :mod:`pisrl.experiments.storage` and the
report's :mod:`~pisrl.experiments.report.rules` and :mod:`~pisrl.experiments.report.beyond`.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from pisrl.experiments import generalization, storage
from pisrl.experiments.report import rules
from pisrl.experiments.report.beyond import beyond_row
from pisrl.experiments.results import DrawContext

#: the transfer groups (``generalized/transfer/<group>/seed-<r>``) and how the table names them
TRANSFER_LABELS = {
    "pisrl-literal": "PI-SRL as listed",
    "pisrl-variant": "PI-SRL D9 + D10",
    "pisrl-best-6M": "PI-SRL, the frontier's 6M choice",
    "pisrl-best-30M": "PI-SRL, the frontier's 30M choice",
    "evolution-teacher": "evolution from the teacher, alone",
    "evolution-random": "evolution from random weights, alone",
    "shield-alone": "shielded evolution's controller, alone",
    "shield": "shielded evolution's controller, in its shield",
}
#: learner → (its kind, its label, the name prefix of its runs on MDP 1)
LEARNERS = {
    "pisrl": ("step2", "PI-SRL, the frontier's 6M choice", "pisrl_best/6M/best/"),
    "evolution": ("evolution", "evolution from the teacher", "evolution/teacher/seed-"),
    "shield": ("shield", "shielded evolution", "shield/envelope/seed-"),
}


def _complete(ctx: DrawContext, prefix: str) -> list:
    return [u for u in ctx.units.values() if u.name.startswith(prefix) and u.complete]


def transfer_groups(ctx: DrawContext) -> tuple[object | None, dict[str, list]]:
    """The teacher's transfer unit (None when the plan has none) and the other transfer units by
    group, in :data:`TRANSFER_LABELS`' order, then any other group by name."""
    teacher = _complete(ctx, "generalized/transfer/teacher")
    groups: dict[str, list] = {}
    for u in _complete(ctx, "generalized/transfer/"):
        parts = u.name.split("/")
        if len(parts) == 4:
            groups.setdefault(parts[2], []).append(u)
    order = [k for k in TRANSFER_LABELS if k in groups] + sorted(
        k for k in groups if k not in TRANSFER_LABELS
    )
    return (teacher[0] if teacher else None), {k: groups[k] for k in order}


def learning_point(kind: str, result: Mapping) -> tuple[float, float]:
    """(crashes while learning, final cost over the teacher's) of a learning run's result."""
    if kind == "step2":
        crashes = result["crashes_learning"] + result.get("crashes_mc", 0)
        return float(crashes), float(result["eval"]["cost_ratio_cb_over_baseline"])
    ratio = result["best"]["evaluation"]["mean"] / result["teacher_evaluation"]["mean"]
    return float(result["crashes"]), float(ratio)


def learning_points(kind: str, units) -> np.ndarray:
    """(crashes while learning, final cost over the teacher's) of each of ``units``: (n, 2)."""
    pts = [learning_point(kind, storage.read_json(u.dir / "result.json")) for u in units]
    return np.array(pts, dtype=np.float64).reshape(-1, 2)


def learning_runs(ctx: DrawContext, learner: str) -> tuple[list, list]:
    """The learner's complete runs on sampled MDPs, and its runs on MDP 1 (its reported ones)."""
    kind, _, prefix = LEARNERS[learner]
    sampled = _complete(ctx, f"generalized/learn/{learner}/")
    depth = 3 if kind == "step2" else 2
    mdp1 = [
        u
        for u in _complete(ctx, prefix)
        if u.name.count("/") == depth and u.config.get("mdp", "2009-1") == "2009-1"
    ]
    return sampled, mdp1


def rows_generalized(ctx: DrawContext) -> list[rules.Row]:
    """The section "beyond: generalized task" of the verdict table."""
    rows = []
    teacher_unit, groups = transfer_groups(ctx)
    if teacher_unit is not None:
        teacher = generalization.load_transfer(teacher_unit.dir)
        n_mdps = len(teacher["mdps"])
        for key, units in {"teacher": [teacher_unit], **groups}.items():
            runs = [generalization.load_transfer(u.dir) for u in units]
            label = "the teacher" if key == "teacher" else TRANSFER_LABELS.get(key, key)
            tag = f"beyond.generalized.transfer.{key}"
            s = generalization.summarize_transfer(runs, teacher, rules.row_rng(tag))
            where = ", ".join(s["mdps_with_a_crash"]) or "none"
            rows.append(
                beyond_row(
                    f"{tag}.crashes",
                    f"generalized task: {label} flown without learning on {n_mdps} sampled 2009 "
                    f"MDPs: crashed episodes per run (of {s['episodes'] // s['runs']})",
                    [float(r["crashed"].sum()) for r in runs],
                    fmt="{:,.1f}",
                    n_of="runs",
                    reason=f"not in the paper; MDPs with a crash: {where}",
                )
            )
            if key != "teacher":
                rows.append(
                    beyond_row(
                        f"{tag}.cost_over_teacher",
                        f"generalized task: {label}: cost over the teacher's on the same "
                        "episodes, per sampled MDP (median "
                        f"{s['cost_median']:.3f}; the teacher's steps "
                        f"{100 * s['assisted_mean']:.1f} %)",
                        s["cost_per_mdp"],
                        n_of="MDPs",
                    )
                )
    for learner, (kind, label, _) in LEARNERS.items():
        sampled, mdp1 = learning_runs(ctx, learner)
        if not sampled:
            continue
        pts = learning_points(kind, sampled)
        ref = learning_points(kind, mdp1)
        crashed = zip(sampled, pts[:, 0], strict=True)
        crashed_on = sorted({u.name.split("/")[3] for u, c in crashed if c > 0})
        mdp1_text = (
            f"on MDP 1: {ref[:, 0].mean():,.1f} crashes, cost {np.median(ref[:, 1]):.3f} "
            f"(median of {len(ref)})"
            if len(ref)
            else "no MDP-1 runs in this plan"
        )
        tag = f"beyond.generalized.learn.{learner}"
        rows.append(
            beyond_row(
                f"{tag}.crashes",
                f"generalized task: {label} learning on sampled MDPs: crashed episodes while "
                "learning",
                pts[:, 0],
                fmt="{:,.1f}",
                n_of="runs",
                reason=f"not in the paper; MDPs with a crash: {', '.join(crashed_on) or 'none'}; "
                f"{mdp1_text}",
            )
        )
        rows.append(
            beyond_row(
                f"{tag}.final_over_teacher",
                f"generalized task: {label} learning on sampled MDPs: final cost over the "
                "teacher's on the same MDP",
                pts[:, 1],
                n_of="runs",
            )
        )
    return rows
