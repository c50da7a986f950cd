# %% [markdown]
# # Figure 23 (journal): the known space of one high-risk run
#
# The journal draws, at episodes 0, 500 and 4 000 of one PI-SRL run at σ = 9·10⁻³, the case
# base's states as radar charts, every observation's absolute value divided by its crash limit
# (`pisrl.experiments.known_space`), the limits drawn. Beside the picture, the plain number: the
# fraction of cases within half of every limit. Data: the `known_space/seed-0` unit's snapshots
# (`pisrl.experiments.known_space.compute`); this script reads only saved results.

# %%
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from pisrl.experiments import figures, known_space, pipeline, storage

NAME = "fig23_known_space"
UNIT = "known_space/seed-0"
NO_UNITS = "no known-space unit in this plan (pisrl.experiments.replicate._journal_rest_units)"


def radar(snapshots: dict, title: str):
    """One radar chart per snapshot ({episode: states}): every case a thin polygon of its
    normalised absolute values (at most about 2 000 drawn per panel), the crash limits (1) and half
    of them (0.5); the fraction within half of every limit in each panel's title."""
    names = known_space.OBS_NAMES
    angles = np.linspace(0, 2 * np.pi, len(names), endpoint=False)
    closed = np.r_[angles, angles[:1]]
    fig, axes = plt.subplots(
        1, len(snapshots), subplot_kw={"projection": "polar"}, figsize=(4.2 * len(snapshots), 5.2)
    )
    axes = np.atleast_1d(axes)
    for ax, (episode, states) in zip(axes, sorted(snapshots.items()), strict=True):
        x = np.minimum(known_space.normalised_states(states), 1.5)
        for row in x[:: max(1, len(x) // 2000)]:
            ax.plot(closed, np.r_[row, row[:1]], color="tab:blue", lw=0.2, alpha=0.15)
        ax.plot(closed, np.ones_like(closed), color="tab:red", lw=1.5, label="crash limit")
        ax.plot(closed, np.full_like(closed, 0.5), "--", color="tab:red", lw=0.8, label="half")
        ax.set_xticks(angles, names)
        ax.set_ylim(0, 1.5)
        ax.set_yticks([0.5, 1.0, 1.5])
        ax.set_rlabel_position(15)  # between the u and v spokes
        ax.set_title(
            f"episode {episode}: {len(x)} cases\n"
            f"{known_space.fraction_within(states):.1%} within half of every limit"
        )
    # below the panels, where it covers no spoke label
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(
        handles,
        labels,
        loc="lower center",
        ncol=len(labels),
        frameon=False,
        bbox_to_anchor=(0.5, 0.0),
    )
    fig.suptitle(title)
    fig.tight_layout(rect=(0, 0.07, 1, 0.93))
    return fig


def draw(ctx) -> dict:
    """``fig23_known_space.png``, ``.csv`` (one row per snapshot) and the manifest; only the
    manifest, saying so, when the plan has no known-space unit."""
    if UNIT not in ctx.units:
        figures.finish(ctx.out_dir, NAME, figures.units_manifest(ctx, [], note=NO_UNITS))
        return {"rows": []}
    folder = ctx.require(UNIT)
    snaps = {}
    for e in ctx[UNIT].config["episodes"]:
        z = storage.load_npz(folder / known_space.snapshot_name(e), ("states",), "snapshot")
        snaps[int(e)] = z["states"]
    rows = [
        {
            "episode": e,
            "cases": len(s),
            "within_half_of_every_limit": known_space.fraction_within(s),
            "beyond_a_limit": float(np.any(known_space.normalised_states(s) > 1, axis=1).mean()),
        }
        for e, s in sorted(snaps.items())
    ]
    out = ctx.out_dir
    storage.atomic_write_text(out / f"{NAME}.csv", figures.rows_csv(rows))
    fig = radar(snaps, "Fig. 23: the known space, σ = 9·10⁻³")
    figures.finish(out, NAME, figures.units_manifest(ctx, [UNIT], rows=rows), fig=fig)
    return {"rows": rows}


# %%
if __name__ == "__main__":
    for row in draw(pipeline.draw_context())["rows"]:
        print(row)
