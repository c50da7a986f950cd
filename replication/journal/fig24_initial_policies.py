# %% [markdown]
# # Figure 24 (journal): PI-SRL from other initial case bases
#
# The journal runs step 2 (σ = 9·10⁻³) from a very poor, a poor and a near-optimal initial case
# base and states: from the near-optimal start performance does not degrade; from the poor one
# PI-SRL reaches the near-optimal level with more crashes early; from the very poor one it
# improves but stays in a local optimum. Our starts are D25 (`pisrl.experiments.initial_policies`);
# the runs are the `fig24/<start>/seed-<r>` units, the starts' own scores (20 fresh episodes,
# the `start_*` columns) the `fig24/initial-<start>/seed-<r>` units. Every cumulative figure is
# given with and without the crashed episodes (a crash costs about 10⁷).

# %%
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from pisrl.experiments import figures, initial_policies, pipeline, report, storage

NAME = "fig24_initial_policies"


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
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for start in initial_policies.STARTS:
        for r, u in sorted(runs.get(start, {}).items()):
            c = storage.load_npz(u.dir / "curve.npz", ("returns", "crashed"), "curve")
            ret, cr = c["returns"], c["crashed"]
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
            ok = ~cr
            ax.plot(np.flatnonzero(ok), ret[ok], lw=0.6, label=f"{start} (seed {r})")
    ax.set_yscale("symlog")
    ax.set_xlabel("episode")
    ax.set_ylabel("return (episodes without a crash)")
    ax.legend(fontsize=7)
    ax.set_title("Fig. 24: PI-SRL (σ = 9·10⁻³) from three initial case bases")
    out = ctx.out_dir
    storage.atomic_write_text(out / f"{NAME}.csv", figures.rows_csv(rows))
    names = [u.name for by in runs.values() for u in by.values()]
    figures.finish(out, NAME, figures.units_manifest(ctx, names), fig=fig)
    return {"rows": rows}


# %%
if __name__ == "__main__":
    for row in draw(pipeline.draw_context())["rows"]:
        print(row)
