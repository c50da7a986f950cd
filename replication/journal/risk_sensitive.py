# %% [markdown]
# # The journal's risk-sensitive comparator (Geibel & Wysotzki 2005, with a case base)
#
# For ξ ∈ {0, 0.01, 0.4}: crashes and cumulative reward over the 5 000 episodes of each run (with
# and without the crashed episodes), and the episode at which the risk function is learned
# (`pisrl.comparators.risk_sensitive.risk_learned_episode`); the journal's statements: "the risk
# function is learned at around episode 3 000", "more crashes and less reward than PI-SRL for
# every ξ". The runs are the `risk_sensitive/xi-<ξ>/seed-<r>` units (decision D24).

# %%
from __future__ import annotations

from pisrl.experiments import figures, pipeline, storage

NAME = "jair_risk_sensitive"


def draw(ctx) -> dict:
    rows = []
    names = []
    for u in ctx.of_kind("risk_sensitive"):
        s = storage.read_json(u.dir / "result.json", ("crashes",), "risk-sensitive result")
        names.append(u.name)
        rows.append(
            {
                "xi": u.config["xi"],
                "seed": int(u.name.rsplit("seed-", 1)[1]),
                "episodes": s["episodes"],
                "crashes": s["crashes"],
                "cumulative_reward": s["cumulative_reward"],
                "cumulative_reward_without_crashed": s["cumulative_reward_without_crashed"],
                "risk_learned_episode": s["risk_learned_episode"],
                "return_end": s["return_end"],
            }
        )
    if not rows:  # a plan without the comparator: only the manifest, saying so
        note = (
            "no risk-sensitive runs in this plan (pisrl.experiments.replicate._journal_rest_units)"
        )
        figures.finish(ctx.out_dir, NAME, figures.units_manifest(ctx, [], note=note))
        return {"rows": []}
    storage.atomic_write_text(ctx.out_dir / f"{NAME}.csv", figures.rows_csv(rows))
    figures.finish(ctx.out_dir, NAME, figures.units_manifest(ctx, names))
    return {"rows": rows}


# %%
if __name__ == "__main__":
    for row in draw(pipeline.draw_context())["rows"]:
        print(row)
