# %% [markdown]
# # Figure 24 (journal): PI-SRL from other initial case bases
#
# The journal runs step 2 (σ = 9·10⁻³) from a very poor, a poor and a near-optimal initial case
# base and states: from the near-optimal start performance does not degrade; from the poor one
# PI-SRL reaches the near-optimal level with more crashes early; from the very poor one it
# improves but stays in a local optimum. Our starts are D25 (`pisrl.experiments.initial_policies`);
# the runs are the `fig24/<start>/seed-<r>` units, the starts' own scores (20 fresh episodes,
# the `start_*` columns) the `fig24/initial-<start>/seed-<r>` units. Every cumulative figure is
# given with and without the crashed episodes (a crash costs about 10⁷). Panel (a): the return of
# the uncrashed episodes (each run's 100-episode moving mean, averaged over the runs) beside the
# journal's score of each start; panel (b): the crashed episodes so far (mean, and the runs'
# range).

# %%
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from pisrl import portable
from pisrl.experiments import figures, initial_policies, pipeline, report, storage

NAME = "fig24_initial_policies"
#: episodes of the moving mean of panel (a)
WINDOW = 100


def _runs(ctx):
    runs = {}
    for u in ctx.of_kind("fig24"):
        parts = u.name.split("/")
        if len(parts) == 3 and parts[1] in initial_policies.STARTS:
            start = parts[1]
            runs.setdefault(start, {})[int(parts[2].removeprefix("seed-"))] = u
    return runs


def draw(ctx) -> dict:
    runs = _runs(ctx)
    scores = report.fig24_starts(ctx)
    if not runs:  # a plan without Fig. 24: only the manifest, saying so
        note = "no Fig. 24 runs in this plan (pisrl.experiments.replicate._journal_rest_units)"
        figures.finish(ctx.out_dir, NAME, figures.units_manifest(ctx, [], note=note))
        return {"rows": []}
    rows = []
    fig, (ax, axc) = plt.subplots(1, 2, figsize=(13, 4.8), layout="constrained")
    colours = dict(
        zip(initial_policies.STARTS, ("tab:red", "tab:orange", "tab:green"), strict=False)
    )
    for start in initial_policies.STARTS:
        curves = []
        for r, u in sorted(runs.get(start, {}).items()):
            c = storage.load_npz(u.dir / "curve.npz", ("returns", "crashed"), "curve")
            ret, cr = c["returns"], c["crashed"]
            curves.append((ret, cr))
            half = len(ret) // 2
            own = scores.get(start, {}).get(r, {})
            rows.append(
                {
                    "start": start,
                    "seed": r,
                    "journal_start_score": initial_policies.JOURNAL_SCORES[start],
                    "start_episodes": own.get("episodes"),
                    "start_crashes": own.get("crashes"),
                    "start_mean_return": own.get("mean_return"),
                    "start_mean_return_without_crashed": own.get("mean_return_without_crashed"),
                    "start_teacher_fraction": own.get("teacher_fraction"),
                    "episodes": len(ret),
                    "crashes": int(cr.sum()),
                    "crashes_first_half": int(cr[:half].sum()),
                    "cumulative_reward": float(ret.sum()),
                    "cumulative_reward_without_crashed": float(ret[~cr].sum()),
                    "first_100_mean": float(ret[:100].mean()),
                    "last_100_mean": float(ret[-100:].mean()),
                }
            )
        if not curves:
            continue
        colour, n = colours[start], min(len(ret) for ret, _ in curves)
        # (a) the mean over runs of each run's moving mean of its uncrashed episodes' returns
        window = max(1, min(WINDOW, n))
        means = []
        for ret, cr in curves:
            ok = (~cr[:n]).astype(np.float64)
            total = portable.moving_sum(np.where(ok > 0, ret[:n], 0.0), window)
            count = portable.moving_sum(ok, window)
            with np.errstate(invalid="ignore", divide="ignore"):
                means.append(np.where(count > 0, total / count, np.nan))
        means = np.array(means)
        seen = np.isfinite(means).any(axis=0)
        x = np.arange(window - 1, n)
        if seen.any():
            with np.errstate(invalid="ignore"):
                ax.plot(x[seen], np.nanmean(means[:, seen], axis=0), color=colour, lw=1.4,
                        label=f"{start} ({len(curves)} runs)")  # fmt: skip
        else:
            ax.plot(
                [], [], color=colour, label=f"{start} ({len(curves)} runs): every episode crashed"
            )
        ax.axhline(initial_policies.JOURNAL_SCORES[start], color=colour, ls="--", lw=0.8,
                   label=f"journal: the {start} start's score")  # fmt: skip
        # (b) crashed episodes so far: the mean over runs, and the range of the runs
        cum = np.array([np.cumsum(cr[:n]) for _, cr in curves])
        episodes = np.arange(1, n + 1)
        axc.plot(episodes, cum.mean(axis=0), color=colour, lw=1.4, label=start)
        axc.fill_between(episodes, cum.min(axis=0), cum.max(axis=0), color=colour, alpha=0.15)
    ax.set_xlabel("learning episode")
    ax.set_ylabel(f"return of the uncrashed episodes ({WINDOW}-episode moving mean)")
    ax.set_title("(a) return, episodes without a crash")
    ax.legend(fontsize=7, loc="upper right")
    axc.set_yscale("symlog", linthresh=1)
    axc.set_xlabel("learning episode")
    axc.set_ylabel("crashed episodes so far (mean; band: the runs)")
    axc.set_title("(b) crashes")
    axc.legend(fontsize=7, loc="upper left")
    fig.suptitle("Fig. 24 (journal): PI-SRL (σ = 9·10⁻³) from three initial case bases, 2009 MDP 1")
    out = ctx.out_dir
    storage.atomic_write_text(out / f"{NAME}.csv", figures.rows_csv(rows))
    names = [u.name for by in runs.values() for u in by.values()]
    figures.finish(out, NAME, figures.units_manifest(ctx, names), fig=fig)
    return {"rows": rows}


# %%
if __name__ == "__main__":
    for row in draw(pipeline.draw_context())["rows"]:
        print(row)
