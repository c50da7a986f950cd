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

import numpy as np

from pisrl.experiments import figures, known_space, pipeline, storage

NAME = "fig23_known_space"
UNIT = "known_space/seed-0"
NO_UNITS = "no known-space unit in this plan (pisrl.experiments.replicate._journal_rest_units)"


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
    known_space.draw_radar(snaps, out / f"{NAME}.png", "Fig. 23: the known space, σ = 9·10⁻³")
    figures.finish(out, NAME, figures.units_manifest(ctx, [UNIT], rows=rows))
    return {"rows": rows}


# %%
if __name__ == "__main__":
    for row in draw(pipeline.draw_context())["rows"]:
        print(row)
