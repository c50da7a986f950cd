# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Beyond the paper (ours): does Figure 12's picture of MDP 1 hold on all ten 2009 MDPs?
#
# One table: for every 2009 training MDP, the teacher, evolution from the teacher's weights
# (unshielded) and evolution under the envelope shield (`pisrl.comparators.shield`, defaults):
# crashes during learning and the return of the best controller flying alone over 100 fresh
# episodes, mean over seeds with the 95 % percentile bootstrap interval (n is given: MDP 1 has ten
# seeds, the others fewer, see `pisrl.comparators.shield.plan_units`), one table per budget (the
# profile's and, where the profile has them, the journal's 30 000 000 steps), with the shield's
# goal counted: at most 2 crashes a run and a cost within 10 % of the unshielded learner's. The two
# evolutionary learners of a replicate share their seed (common random numbers). PI-SRL is not in
# the table: its step 1 and step 2 exist as units for MDP 1 only. The 2008 MDPs (constant wind) are
# added as rows when their units exist (fewer seeds: they were cheap, not planned for ten).
#
# Reads saved results only, through the pipeline's index (`python -m pisrl.experiments.replicate`
# computes); writes `all_mdps.csv`, `all_mdps.md` and `all_mdps.manifest.json` into the output
# folder (`paper_figures/` for the paper profile).

# %%
import csv
import io

import numpy as np

from pisrl.comparators import shield as sh
from pisrl.experiments import figures, report, stats, storage
from pisrl.experiments.pipeline import draw_context
from pisrl.experiments.report import row_rng

ctx = draw_context()
MDPS = [f"{y}-{i}" for y in (2009, 2008) for i in range(10)]  # 2008 rows only with results


# %% [markdown]
# ## The data: per MDP and learner, one value per seed

# %%
per = {}  # (mdp, budget, learner) -> list of (crashes, best return alone, takeovers, teacher)
used = []
for who, group in (("evolution", "teacher"), ("shield", "envelope")):
    for (mdp, budget), units in report.learner_runs(ctx, who, group).items():
        for u in units:
            s = storage.read_json(u.dir / "result.json")
            row = (
                s["crashes"],
                s["best"]["evaluation"]["mean"],
                s.get("takeover_fraction", float("nan")),
                s["teacher_evaluation"]["mean"],
            )
            per.setdefault((mdp, budget, who), []).append(row)
            used.append(u.name)


def summ(values, key):
    if not values:
        return None
    return stats.summarize(np.asarray(values, dtype=np.float64), row_rng(key))


BUDGETS = sorted({k[1] for k in per})
table = []
for budget, mdp in ((b, m) for b in BUDGETS for m in MDPS):
    evo, shd = per.get((mdp, budget, "evolution"), []), per.get((mdp, budget, "shield"), [])
    if not (evo or shd):
        continue
    teacher = [r[3] for r in evo + shd]
    tag = mdp if budget == min(BUDGETS) else f"{mdp}/{budget}"  # the first budget's keys as before
    cells = {
        "mdp": mdp,
        "budget_steps": budget,
        "teacher": summ(teacher, f"all_mdps/{tag}/teacher"),
        "evo_crashes": summ([r[0] for r in evo], f"all_mdps/{tag}/evo/crashes"),
        "evo_return": summ([r[1] for r in evo], f"all_mdps/{tag}/evo/return"),
        "shield_crashes": summ([r[0] for r in shd], f"all_mdps/{tag}/shield/crashes"),
        "shield_return": summ([r[1] for r in shd], f"all_mdps/{tag}/shield/return"),
        "shield_takeovers": summ([r[2] for r in shd], f"all_mdps/{tag}/shield/takeovers"),
        "paired_gain": summ(
            [b[1] - a[1] for a, b in zip(evo, shd, strict=False)], f"all_mdps/{tag}/paired"
        ),
    }
    # the goal of the shield: at most 2 crashes a run, a return within 10 % of evolution's
    ev_mean, sh_mean = cells["evo_return"], cells["shield_return"]
    cells["shield_over_evolution"] = (
        sh_mean.mean / ev_mean.mean if ev_mean is not None and sh_mean is not None else None
    )
    table.append(cells)

COLUMNS = [
    "teacher",
    "evo_crashes",
    "evo_return",
    "shield_crashes",
    "shield_return",
    "shield_takeovers",
]
buf = io.StringIO()
w = csv.writer(buf, lineterminator="\n")
head = ["mdp", "budget_steps"]
for c in COLUMNS:
    head += [f"{c}_n", f"{c}_mean", f"{c}_ci_low", f"{c}_ci_high"]
w.writerow([*head, "shield_over_evolution"])
for row in table:
    out = [row["mdp"], row["budget_steps"]]
    for c in COLUMNS:
        s = row[c]
        out += [0, "", "", ""] if s is None else [s.n, s.mean, s.ci_low, s.ci_high]
    ratio = row["shield_over_evolution"]
    w.writerow([*out, "" if ratio is None else ratio])
storage.atomic_write_text(ctx.out_dir / "all_mdps.csv", buf.getvalue())


def fmt(s, digits=0, pct=False):
    if s is None:
        return "—"
    k = 100.0 if pct else 1.0
    f = f"{{:,.{digits}f}}"
    return f"{f.format(k * s.mean)} [{f.format(k * s.ci_low)}, {f.format(k * s.ci_high)}]"


ENVELOPE = sh.VARIANTS["envelope"]


def pct(fraction: float) -> str:
    return f"{100 * fraction:.0f} %"


GOAL = (
    f"at most {report.SHIELD_CRASH_LIMIT:g} crashes a run and a cost within "
    f"{pct(report.SHIELD_MDP_TOLERANCE)} of evolution's, a ratio ≤ "
    f"{1 + report.SHIELD_MDP_TOLERANCE:.2f}"
)


lines = [
    "# Beyond the paper (ours): Figure 12's comparison on the 2009 (and 2008) training MDPs",
    "",
    "Crashes during learning and the return of the best controller flying alone (100 fresh "
    "episodes), mean [95 % percentile-bootstrap interval over seeds]; n seeds per cell; one "
    "table per learning budget. Evolution starts at the teacher's weights; the shielded learner "
    f"is the same with the envelope shield ({pct(ENVELOPE.velocity)} of the velocity and "
    f"position limits, {pct(ENVELOPE.rate)} of the rate limit, {pct(ENVELOPE.attitude)} of the "
    f"30° tilt looked {ENVELOPE.tilt_horizon:g} s ahead at the current body rate; the teacher "
    "flies the rest of an episode after a takeover; a takeover is charged as a crash for "
    "selection only). The last column is the shielded learner's cost over the "
    f"unshielded one's (its goal: {GOAL}). Generated by `replication/beyond/all_mdps.py` from "
    "saved units.",
]
for budget in BUDGETS:
    rows = [r for r in table if r["budget_steps"] == budget]
    lines += [
        "",
        f"## {budget:,} learning steps".replace(",", " "),
        "",
        "| MDP | n | teacher return | evolution: crashes | evolution: return | shielded: crashes "
        "| shielded: return | shielded: episodes taken over (%) | shielded / evolution |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        n = max((row[c].n for c in COLUMNS[1:] if row[c] is not None), default=0)
        ratio = row["shield_over_evolution"]
        lines.append(
            f"| {row['mdp']} | {n} | {fmt(row['teacher'])} | {fmt(row['evo_crashes'], 1)} | "
            f"{fmt(row['evo_return'])} | {fmt(row['shield_crashes'], 1)} | "
            f"{fmt(row['shield_return'])} | {fmt(row['shield_takeovers'], 1, pct=True)} | "
            f"{'—' if ratio is None else f'{ratio:.2f}'} |"
        )
    met = [
        r
        for r in rows
        if r["shield_over_evolution"] is not None
        and report.shield_meets_goal(r["shield_over_evolution"], r["shield_crashes"].mean)
    ]
    lines += [
        "",
        f"The shielded learner meets its goal ({GOAL}) on {len(met)} of {len(rows)} MDPs at "
        "this budget.",
    ]
every = [r for k, v in per.items() for r in v if k[2] == "shield"]
evo_all = [r for k, v in per.items() for r in v if k[2] == "evolution"]
lines += [
    "",
    f"Over every MDP and budget: evolution crashed {sum(r[0] for r in evo_all)} times in "
    f"{len(evo_all)} runs, the shielded learner {sum(r[0] for r in every)} times in "
    f"{len(every)} runs.",
]
md = "\n".join(lines) + "\n"
storage.atomic_write_text(ctx.out_dir / "all_mdps.md", md)
print(md)

# %%
figures.finish(
    ctx.out_dir,
    "all_mdps",
    figures.units_manifest(
        ctx,
        used,
        table="beyond the paper: Figure 12's comparison on the ten 2009 training MDPs",
        interval="95 % percentile bootstrap of the mean over seeds, 2000 resamples",
    ),
)
