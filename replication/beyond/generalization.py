# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # The generalized task: every learner on winds it has never seen (ours, beyond the paper)
#
# The competition scored an agent on MDPs drawn from a distribution of winds. Two questions
# (`pisrl.experiments.generalization`):
#
# * **transfer** (left): the final artefact of each reported run on 2009 MDP 1 — PI-SRL's case
#   bases flown greedily with the teacher in their unknown states, the evolved controllers flown
#   alone, the shield's controller alone and inside its shield — and the teacher, each flown
#   without learning on the sampled 2009 MDPs `sampled-2009-0`, `sampled-2009-1`, …, the same
#   episodes for every artefact: per MDP the cost over the teacher's (the mean over every run and
#   episode), its distribution over the MDPs, and the crashed episodes;
# * **learning** (right): PI-SRL (the frontier search's 6 000 000-step choice), the comparator from
#   the teacher and the shielded learner, each learning from scratch on the first sampled MDPs
#   (3 seeds each): crashes while learning against the final cost over the teacher's, beside the
#   same learners' runs on MDP 1.
#
# Writes `generalization.png`, `generalization.csv` (one row per learner and question, the
# numbers of the verdict table's generalized-task section), `generalization.md` (the same as a
# table, with the MDPs on which any crash happened) and `generalization.manifest.json`.

# %%
import matplotlib.pyplot as plt
import numpy as np

from pisrl.experiments import figures, generalization, stats, storage
from pisrl.experiments.pipeline import draw_context
from pisrl.experiments.report import generalized, row_rng

ctx = draw_context()
used = []


teacher_unit, groups = generalized.transfer_groups(ctx)
if teacher_unit is None:
    raise SystemExit("generalization: no transfer results; run `python -m pisrl` first")
teacher = generalization.load_transfer(teacher_unit.dir)
used.append(teacher_unit.name)

# %% [markdown]
# ## Transfer: the artefacts of the reported runs on the sampled MDPs

# %%
LABELS = generalized.TRANSFER_LABELS
rows, transfer = [], {}
summary_t = generalization.summarize_transfer([teacher], teacher, row_rng("generalized/teacher"))
transfer["teacher"] = summary_t
order = ["teacher", *groups]
for key in order[1:]:
    runs = [generalization.load_transfer(u.dir) for u in groups[key]]
    used += [u.name for u in groups[key]]
    transfer[key] = generalization.summarize_transfer(runs, teacher, row_rng(f"generalized/{key}"))
for key in order:
    s = transfer[key]
    rows.append({
        "question": "transfer", "learner": key, "label": LABELS.get(key, key),
        "runs": s["runs"], "mdps": s["mdps"], "episodes": s["episodes"],
        "crashed_episodes": s["crashed_episodes"], "mdp_crash_fraction": s["mdp_crash_fraction"],
        "mdps_with_a_crash": " ".join(s["mdps_with_a_crash"]),
        "cost_median": s["cost_median"], "cost_ci_low": s["cost_ci"][0],
        "cost_ci_high": s["cost_ci"][1], "teacher_share": s["assisted_mean"],
    })  # fmt: skip

# %% [markdown]
# ## Learning on the sampled MDPs, beside MDP 1


# %%
learning = {}
for key, (kind, label, _) in generalized.LEARNERS.items():
    sampled, mdp1 = generalized.learning_runs(ctx, key)
    if not sampled:
        continue
    used += [u.name for u in sampled + mdp1]
    pts = generalized.learning_points(kind, sampled)
    ref = generalized.learning_points(kind, mdp1)
    crashed_on = sorted({u.name.split("/")[3] for u, p in zip(sampled, pts, strict=True) if p[0]})
    learning[key] = (label, pts, ref)
    sc = stats.summarize(pts[:, 0], row_rng(f"generalized/learn/{key}/crashes"))
    cost_lo, cost_hi = stats.bootstrap_ci(
        pts[:, 1], row_rng(f"generalized/learn/{key}/cost"), lambda a: np.median(a, axis=1)
    )
    rows.append({
        "question": "learning", "learner": key, "label": label, "runs": len(sampled),
        "mdps": len({u.name.split("/")[3] for u in sampled}),
        "crashes_mean": sc.mean, "crashes_ci_low": sc.ci_low, "crashes_ci_high": sc.ci_high,
        "runs_with_a_crash": int((pts[:, 0] > 0).sum()), "mdps_with_a_crash": " ".join(crashed_on),
        "cost_median": float(np.median(pts[:, 1])), "cost_ci_low": cost_lo, "cost_ci_high": cost_hi,
        "mdp1_runs": len(ref), "mdp1_crashes_mean": float(ref[:, 0].mean()) if len(ref) else None,
        "mdp1_cost_median": float(np.median(ref[:, 1])) if len(ref) else None,
    })  # fmt: skip

# %% [markdown]
# ## The figure

# %%
fig, (left, right) = plt.subplots(1, 2, figsize=(16, 7), layout="constrained")
for i, key in enumerate(order):
    s = transfer[key]
    cost = np.array(s["cost_per_mdp"])
    jitter = np.linspace(-0.25, 0.25, len(cost))
    left.scatter(np.full(len(cost), i) + jitter, cost, s=8, alpha=0.5,
                 color="k" if key == "teacher" else plt.cm.tab10(i % 10))  # fmt: skip
    left.hlines(s["cost_median"], i - 0.35, i + 0.35, color="k", lw=1.5)
    left.text(i, 1.02, f"{s['crashed_episodes']} crashed\n{len(s['mdps_with_a_crash'])} MDPs",
              transform=left.get_xaxis_transform(), ha="center", fontsize=6)  # fmt: skip
left.set_xticks(range(len(order)), [LABELS.get(k, k) for k in order], rotation=35, ha="right",
                fontsize=7)  # fmt: skip
left.set_yscale("log")
left.axhline(1.0, color="0.6", ls=":", lw=0.8)
left.set_ylabel("cost over the teacher's on the same episodes, per sampled MDP (log)")
left.set_title(f"transfer, no learning: {summary_t['mdps']} sampled 2009 MDPs "
               f"× {teacher['returns'].shape[1]} episodes", pad=28)  # fmt: skip
left.grid(axis="y", alpha=0.3)
for i, (label, pts, ref) in enumerate(learning.values()):
    color = plt.cm.tab10(i)
    right.scatter(pts[:, 0], pts[:, 1], s=22, color=color, label=f"{label}: sampled MDPs")
    if len(ref):
        right.scatter(ref[:, 0], ref[:, 1], s=60, marker="*", color=color, edgecolors="k",
                      lw=0.5, label=f"{label}: MDP 1")  # fmt: skip
figures.crash_axis(right)
right.set_yscale("log")
right.axhline(1.0, color="0.6", ls=":", lw=0.8)
right.set_xlabel("crashed episodes while learning, per run (symmetric log)")
right.set_ylabel("final cost over the teacher's (log)")
right.set_title("learning from scratch on the sampled MDPs, 6 000 000 steps")
right.legend(fontsize=7)
right.grid(alpha=0.3)
fig.suptitle("The generalized task (ours, beyond the paper)")

storage.atomic_write_text(ctx.out_dir / "generalization.csv", figures.rows_csv(rows))
lines = [
    "| question | learner | runs | crashed | MDPs with a crash "
    "| cost over the teacher's, median [95 %] | the teacher's steps | on MDP 1 |",
    "| --- | --- | --- | --- | --- | --- | --- | --- |",
]
for r in rows:
    names = r["mdps_with_a_crash"].split()
    where = f"{len(names)} of {r['mdps']}" + (f": {', '.join(names)}" if names else "")
    if r["question"] == "transfer":
        crashed = f"{r['crashed_episodes']:,} of {r['episodes']:,} episodes".replace(",", " ")
        teacher_steps, mdp1 = f"{100 * r['teacher_share']:.1f} %", "—"
    else:
        crashed = f"{r['crashes_mean']:.1f} per run; {r['runs_with_a_crash']} runs with a crash"
        teacher_steps = "—"
        mdp1 = (
            f"{r['mdp1_crashes_mean']:.1f} crashes per run, cost {r['mdp1_cost_median']:.3f} "
            f"(median of {r['mdp1_runs']})"
            if r["mdp1_runs"]
            else "—"
        )
    lines.append(
        f"| {r['question']} | {r['label']} | {r['runs']} | {crashed} | {where} | "
        f"{r['cost_median']:.3f} [{r['cost_ci_low']:.3f}, {r['cost_ci_high']:.3f}] | "
        f"{teacher_steps} | {mdp1} |"
    )
storage.atomic_write_text(ctx.out_dir / "generalization.md", "\n".join(lines) + "\n")
figures.finish(
    ctx.out_dir,
    "generalization",
    figures.units_manifest(
        ctx,
        used,
        figure="The generalized task (ours, beyond the paper)",
        transfer_mdps=summary_t["mdps"],
        transfer_episodes=int(teacher["returns"].shape[1]),
        interval="95 % percentile bootstrap of the median over the sampled MDPs (transfer) or "
        "the runs (learning)",
    ),  # fmt: skip
    fig=fig,
)
