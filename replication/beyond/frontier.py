# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # The safe frontier of PI-SRL (ours, beyond the paper)
#
# Crashes during learning per run (x, Monte Carlo episodes included; symmetric log) against the
# final greedy case-base policy's cost over the teacher's on the same fresh evaluation episodes
# (y; < 1 is better than the teacher), at 6 000 000 and at 30 000 000 simulator steps, each
# budget twice: PI-SRL's range on a linear axis (top; the PI-SRL points above it named in the
# panel), every learner on a log axis (bottom):
#
# * faint: every point the frontier search completed at that budget
#   (`replication/search/search.json`, `python -m pisrl --profile search`; the mean of its search
#   runs: its trial's and its validation runs'), the Pareto-optimal ones ringed and joined; the
#   6 000 000-step panels also show the pruned trials, hollow, at the cost of their last report;
# * the chosen configuration re-run on the reported seeds (`pisrl_best/<budget>/best/seed-<r>`,
#   mean with its 95 % bootstrap interval over seeds), and its ablation, one ingredient at a time
#   back to the project's default (`pisrl_best/6M/default-<ingredient>/seed-<r>`);
# * the teacher (0 crashes, 1 by definition), the reported PI-SRL variants (`step2/<variant>`),
#   the journal's risk levels (`jair/pisrl-sigma-<σ>`, 5 000 episodes, in the 30 000 000-step
#   panel, when the plan has their results), the evolutionary learners
#   (`evolution/<start>`) and the shielded ones (`shield/<variant>`), each at its own budget;
#   a learner without results is listed as missing.
#
# Beside it: the learning curves of the chosen configurations (return per episode, mean over
# seeds, 20-episode moving mean). Writes `frontier.png`, `frontier.csv` (one row per point),
# `frontier.manifest.json` and `pisrl_best.json` (the chosen configurations with their re-runs'
# seeds and means; `ImprovementConfig.from_dict(entry["config"])` loads each).

# %%
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from pisrl import portable
from pisrl.experiments import figures, search, stats, storage
from pisrl.experiments.pipeline import draw_context
from pisrl.experiments.report import row_rng

ctx = draw_context()
RECORD = Path("replication") / "search" / "search.json"
BUDGETS = (6_000_000, 30_000_000)
rec = storage.read_json(RECORD) if RECORD.is_file() else None
missing = [] if rec is not None else [f"the search record ({RECORD})"]


def step2_point(u):
    s = storage.read_json(u.dir / "result.json")
    return {"seed": u.seed, **search.run_outcome(s)}


def policy_search_point(u):
    s = storage.read_json(u.dir / "result.json")
    ratio = s["best"]["evaluation"]["mean"] / s["teacher_evaluation"]["mean"]
    return {"seed": u.seed, "ratio": float(ratio), "crashes": int(s["crashes"])}


def groups(kind, prefix_parts):
    """Complete units ``<prefix...>/<group>/seed-<r>`` of ``kind``: group → units."""
    out = {}
    for u in ctx.of_kind(kind):
        parts = u.name.split("/")
        if len(parts) == prefix_parts + 2 and parts[-1].startswith("seed-"):
            out.setdefault("/".join(parts[:-1]), []).append(u)
    return out


# %% [markdown]
# ## The points: search configurations, re-runs, the other learners

# %%
rows, used = [], []
others = []  # (budget, label, group, runs)
for key, units in groups("step2", 1).items():
    if key.startswith("search/"):
        continue
    budget = figures.budget_steps(units[0].config)  # 5 000 episodes (D23): 30 000 000 steps
    others.append((budget, f"PI-SRL {key.split('/')[1]}", "pisrl", [step2_point(u) for u in units]))
    used += [u.name for u in units]
for key, units in groups("jair_step2", 1).items():  # the journal's risk levels, when planned
    if key.startswith("jair/pisrl-sigma-"):
        sigma = key.removeprefix("jair/pisrl-sigma-")
        runs = [step2_point(u) for u in units]
        others.append((30_000_000, f"journal risk level σ = {sigma}", "journal", runs))
        used += [u.name for u in units]
for kind in ("evolution", "shield"):
    at_length = {k: v for k, v in groups(kind, 2).items() if k.endswith("/long")}
    for key, units in {**groups(kind, 1), **at_length}.items():
        if units[0].config.get("mdp", "2009-1") != "2009-1":
            continue
        budget = figures.budget_steps(units[0].config)
        label = ("shielded evolution " if kind == "shield" else "evolution from ") + key.split("/")[
            1
        ]
        others.append((budget, label, kind, [policy_search_point(u) for u in units]))
        used += [u.name for u in units]
for kind, what in (("evolution", "the evolutionary learners"), ("shield", "the shield")):
    if not any(g == kind for _, _, g, _ in others):
        missing.append(what)

best_runs = {}  # (budget label, variant) → runs
best_units = {}  # (budget label, variant) → their complete units
for key, units in groups("step2", 2).items():
    if not key.startswith("pisrl_best/"):
        continue
    _, label, variant = key.split("/")
    best_runs[(label, variant)] = [step2_point(u) for u in units]
    best_units[(label, variant)] = units
    used += [u.name for u in units]
if not best_runs:
    missing.append("the re-runs of the chosen configurations (pisrl_best/*)")


def summary(runs, tag):
    c = np.array([r["crashes"] for r in runs], dtype=np.float64)
    g = np.array([r["ratio"] for r in runs], dtype=np.float64)
    return stats.summarize(c, row_rng(f"frontier/{tag}/crashes")), stats.summarize(
        g, row_rng(f"frontier/{tag}/ratio")
    )


# %% [markdown]
# ## pisrl_best.json: each chosen configuration with its re-runs

# %%
chosen = {int(c["budget_steps"]): c for c in search.read_chosen(RECORD.parent / search.CHOSEN_FILE)}
best_json = []
for budget in BUDGETS:
    label = search.budget_label(budget)
    units = [
        u
        for u in ctx.units.values()
        if u.name.startswith(f"pisrl_best/{label}/best/seed-") and u.kind == "step2"
    ]
    if budget not in chosen or not units or not all(u.complete for u in units):
        continue
    best_json.append(
        search.best_entry(
            chosen[budget], [step2_point(u) for u in units], config=dict(units[0].config)
        )
    )
if best_json:
    storage.atomic_write_json(ctx.out_dir / "pisrl_best.json", {"best": best_json})

# %% [markdown]
# ## The figure

# %%
# Top row: PI-SRL's range of costs (linear), where the search, the re-runs and the ablation lie:
# from just below the lowest PI-SRL point of the budget up to ZOOM_TOP, the PI-SRL points above
# it named in the panel; bottom row: every learner on a log axis (the comparators end near 0.003
# of the teacher's cost, the riskiest configurations far above it). The learning curves span
# both rows.
ZOOM_TOP = 1.3


def pisrl_ratios(budget):
    """(label, mean greedy cost ratio) of every PI-SRL point of a budget's panels."""
    out = []
    if rec is not None:
        out += [("search", p["ratio"]) for p in search.pooled_runs(rec, budget).values()]
    out += [
        (lab, float(np.mean([r["ratio"] for r in runs])))
        for b, lab, g, runs in others
        if b == budget and g in ("pisrl", "journal") and runs
    ]
    label = search.budget_label(budget)
    out += [("the choice, re-run" if v == "best" else f"the choice with {v}",
             float(np.mean([r["ratio"] for r in runs])))
            for (lb, v), runs in best_runs.items() if lb == label and runs]  # fmt: skip
    return [(lab, r) for lab, r in out if np.isfinite(r)]


def zoom_range(budget):
    """The top panel's y range: 0.05 below the lowest PI-SRL point (at most 0.5), to ZOOM_TOP."""
    low = min([0.5] + [r for _, r in pisrl_ratios(budget)])
    return max(0.0, np.floor(20 * low) / 20 - 0.05), ZOOM_TOP


def above_zoom(budget):
    """The PI-SRL points above ZOOM_TOP, as one line per kind ("search: 3 points, 29–67×")."""
    high = [(lab, r) for lab, r in pisrl_ratios(budget) if r > ZOOM_TOP]
    lines = []
    searched = [r for lab, r in high if lab == "search"]
    if searched:
        lines.append(f"search: {len(searched)} points, {min(searched):.3g}–{max(searched):.3g}×")
    lines += [f"{lab}: {r:.3g}×" for lab, r in high if lab != "search"]
    return lines


fig = plt.figure(figsize=(17, 11), layout="constrained")
grid = fig.add_gridspec(2, 3)
panels = {
    (budget, zoom): fig.add_subplot(grid[0 if zoom else 1, col])
    for col, budget in enumerate(BUDGETS)
    for zoom in (True, False)
}
axes = [None, None, fig.add_subplot(grid[:, 2])]
STYLE = {
    "pisrl": ("tab:blue", "o"),
    "journal": ("tab:cyan", "^"),
    "evolution": ("tab:red", "s"),
    "shield": ("tab:green", "D"),
}
ABLATION_STYLE = ("v", "^", "<", ">", "d", "p", "h")
GROUP_MARKERS = ("o", "s", "D", "^", "v", "<", ">", "p", "h")
ablations = sorted({v for (_, v) in best_runs if v != "best"})
for (budget, zoom), ax in panels.items():
    keep = not zoom  # each point goes once into frontier.csv: from the full panel
    label = search.budget_label(budget)
    if rec is not None:
        layers = [("search", search.pooled_runs(rec, budget), "0.55")]
        if budget == rec["design"]["budget_steps"]:
            pruned = {
                f"trial-{p['trial']}": {"ratio": p["ratio"], "crashes": p["crashes"], "runs": 1,
                                        "budget_steps": p["budget_steps"]}
                for p in rec["pruned"]
                if np.isfinite(p["ratio"])
            }  # fmt: skip
            layers.append(("search-pruned", pruned, "0.7"))
        for src, pooled, color in layers:
            if not pooled:
                continue
            cids = list(pooled)
            pts = [(pooled[c]["crashes"], pooled[c]["ratio"]) for c in cids]
            front = search.pareto(pts)
            hollow = src == "search-pruned"
            b = budget
            ax.scatter(
                [p[0] for p in pts],
                [p[1] for p in pts],
                s=14,
                alpha=0.35,
                facecolors="none" if hollow else color,
                edgecolors=color,
                label=f"search: {len(pts)} "
                + ("pruned trials, at their last report" if hollow else f"points at {b / 1e6:g}M"),
            )
            if not hollow:
                fp = sorted(p for p, f in zip(pts, front, strict=True) if f)
                ax.plot(*zip(*fp, strict=True), "-", color="0.4", lw=0.8, alpha=0.6)
                ax.scatter(*zip(*fp, strict=True), s=40, facecolors="none", edgecolors="k", lw=0.8)
            for c, p, f in zip(cids, pts, front, strict=True) if keep else ():
                rows.append(
                    {
                        "panel_budget": budget,
                        "source": src,
                        "label": c,
                        "budget_steps": pooled[c].get("budget_steps", b),
                        "runs": pooled[c]["runs"],
                        "crashes_mean": p[0],
                        "ratio_mean": p[1],
                        "pareto": bool(f) and not hollow,
                    }
                )
    ax.scatter([0], [1.0], marker="*", s=160, color="k", label="teacher", zorder=5)
    for b, lab, group, runs in others:
        if b != budget or not runs:
            continue
        color, _ = STYLE[group]
        kin = [lb for bb, lb, gg, rr in others if gg == group and bb == budget and rr]
        marker = GROUP_MARKERS[kin.index(lab) % len(GROUP_MARKERS)]  # one per learner of a group
        sc, sg = summary(runs, lab)
        figures.interval_point(
            ax,
            sc,
            sg,
            fmt=marker,
            color=color,
            ms=5,
            capsize=2,
            alpha=0.8,
            label=f"{lab} (n={sc.n})",
        )
        if keep:
            rows.append(
                {"panel_budget": budget, "source": group, "label": lab, "budget_steps": b,
                 "runs": sc.n, "crashes_mean": sc.mean, "ratio_mean": sg.mean, "pareto": False}
            )  # fmt: skip
    for (lab_b, variant), runs in sorted(best_runs.items()):
        if lab_b != label or not runs:
            continue
        sc, sg = summary(runs, f"{lab_b}/{variant}")
        is_best = variant == "best"
        figures.interval_point(
            ax,
            sc,
            sg,
            fmt="P" if is_best else ABLATION_STYLE[ablations.index(variant) % len(ABLATION_STYLE)],
            color="tab:purple" if is_best else plt.cm.tab10(2 + ablations.index(variant) % 8),
            ms=11 if is_best else 6,
            capsize=3,
            zorder=6 if is_best else 4,
            label=f"chosen, re-run (n={sc.n}): {sg.mean:.3f}, {sc.mean:.1f} crashes"
            if is_best
            else f"chosen with {variant} (n={sc.n})",
        )
        if keep:
            rows.append(
                {"panel_budget": budget, "source": "pisrl_best", "label": variant,
                 "budget_steps": budget, "runs": sc.n, "crashes_mean": sc.mean,
                 "ratio_mean": sg.mean, "pareto": False}
            )  # fmt: skip
    ax.axvline(search.CRASH_LIMIT, color="tab:purple", ls=":", lw=0.8)
    figures.crash_axis(ax)
    ax.set_xlabel("crashed episodes during learning, per run (symmetric log)")
    steps = f"{budget:,} steps".replace(",", " ")
    if zoom:
        ax.set_ylim(*zoom_range(budget))
        if high := above_zoom(budget):
            note = "above this range:\n" + "\n".join(high)
            box = {"fc": "white", "ec": "0.6"}
            ax.text(0.98, 0.98, note, transform=ax.transAxes, ha="right", va="top", fontsize=7,
                    bbox=box)  # fmt: skip
        ax.set_ylabel("final greedy cost / the teacher's (< 1 better)")
        ax.set_title(f"{steps}: PI-SRL's range")
    else:
        ax.set_yscale("log")
        ax.set_ylabel("final greedy cost / the teacher's (log; < 1 better)")
        ax.set_title(f"{steps}: every learner")
        ax.legend(fontsize=6, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncols=2)
    ax.grid(alpha=0.3)

ax = axes[2]
for (lab_b, variant), _ in sorted(best_runs.items()):
    if variant != "best":
        continue
    units = best_units[(lab_b, variant)]
    curves = [storage.load_npz(u.dir / "curve.npz", ("returns", "steps_done")) for u in units]
    n = min(len(c["returns"]) for c in curves)
    if n == 0:
        continue
    ret = np.mean([c["returns"][:n] for c in curves], axis=0)
    steps = curves[0]["steps_done"][:n]
    k = min(20, n)
    smooth = portable.moving_mean(np.ascontiguousarray(ret, dtype=np.float64), k)
    ax.plot(steps[k - 1 :] / 1e6, -smooth, label=f"chosen at {lab_b} (mean of {len(curves)} seeds)")
ax.set_yscale("log")
ax.set_xlabel("step-2 simulator steps (millions)")
ax.set_ylabel("cost per episode (−return, 20-episode moving mean)")
ax.set_title("learning curves of the chosen configurations")
if ax.lines:
    ax.legend(fontsize=7)
if missing:
    fig.text(0.01, 0.005, "no results yet: " + "; ".join(missing), fontsize=6)
fig.suptitle("The safe frontier of PI-SRL (ours, beyond the paper), 2009 MDP 1")
storage.atomic_write_text(ctx.out_dir / "frontier.csv", figures.rows_csv(rows))
for m in missing:
    print(f"frontier: missing: {m}")
figures.finish(
    ctx.out_dir,
    "frontier",
    figures.units_manifest(
        ctx,
        used,
        figure="The safe frontier of PI-SRL (ours, beyond the paper)",
        search_record=RECORD.as_posix() if rec is not None else None,
        search_cost=None if rec is None else rec["cost"],
        crash_limit=search.CRASH_LIMIT,
        best_file="pisrl_best.json" if best_json else None,
        missing=missing,
        interval="95 % percentile bootstrap of the mean over seeds",
    ),
    fig=fig,
)
