# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Figure 10, PI-SRL half: learning curves of two runs, crashed episodes marked
#
# The paper's Fig. 10 draws two PI-SRL learning curves (return per episode, green dashed) with
# each crashed episode marked (blue triangles); a mean of 4 crashes per run, and "collisions occur
# in more advanced steps of the learning process". Here: replicates 0 and 1 of the literal
# algorithm (Fig. 6 as listed) and of the documented variant (D9 + D10: one exploration offset per
# episode, no rudder noise), each against the step-2 simulator steps, with the greedy case-base
# policy's and the baseline's evaluated returns as reference lines. The evolution half is drawn by
# `fig10_evolution.py` from the same kind of `curve.npz`.
#
# Reads saved results only (the index in `$PISRL_RESULTS`, else the step-2 runner's
# `.pisrl-cache/runs/step2-2012.json`); writes `fig10_pisrl.png`, `fig10_pisrl.csv`,
# `fig10_pisrl.npz` and `fig10_pisrl.manifest.json` into `$PISRL_OUT` (default `paper_figures/`).

# %%
from __future__ import annotations

import io
import os
from pathlib import Path

import matplotlib

matplotlib.use(os.environ.get("MPLBACKEND", "Agg"))
import matplotlib.pyplot as plt
import numpy as np

from pisrl.experiments import pipeline, storage

STEP2_INDEX = Path(".pisrl-cache") / "runs" / f"step2-{pipeline.DEFAULT_ROOT_SEED}.json"
VARIANTS = ("literal", "variant")
RUNS = (0, 1)
WINDOW = 50  # episodes of the moving average drawn over each curve


def context() -> pipeline.DrawContext:
    if os.environ.get(pipeline.ENV_RESULTS) or not STEP2_INDEX.exists():
        return pipeline.draw_context()
    return pipeline.draw_context(STEP2_INDEX)


# %% [markdown]
# ## Data: the curves of the runs (compute nothing, read the saved curve.npz)

# %%
ctx = context()
rows, arrays, used = [], {}, []
for name in VARIANTS:
    for r in RUNS:
        unit = f"step2/{name}/seed-{r}"
        if unit not in ctx.units or not ctx[unit].complete:
            print(f"missing {unit}: skipped")
            continue
        folder = ctx.require(unit)
        curve = storage.load_npz(folder / "curve.npz", ("returns", "crashed", "steps_done"))
        result = storage.read_json(folder / "result.json")
        used.append(unit)
        key = f"{name}_seed{r}"
        for field in ("returns", "crashed", "steps_done", "episode", "cb_size", "updated"):
            arrays[f"{key}_{field}"] = curve[field]
        arrays[f"{key}_eval_cb"] = np.array(result["eval"]["cb_return"]["mean"])
        arrays[f"{key}_eval_baseline"] = np.array(result["eval"]["baseline_return"]["mean"])
        for i in range(len(curve["returns"])):
            rows.append(
                (
                    name,
                    r,
                    i,
                    int(curve["steps_done"][i]),
                    float(curve["returns"][i]),
                    bool(curve["crashed"][i]),
                )
            )
out = ctx.out_dir
storage.atomic_write_npz(out / "fig10_pisrl.npz", arrays)
csv = "variant,run,learning_episode,steps_done,return,crashed\n" + "".join(
    f"{v},{r},{i},{s},{ret:.6f},{int(c)}\n" for v, r, i, s, ret, c in rows
)
storage.atomic_write_text(out / "fig10_pisrl.csv", csv)

# %% [markdown]
# ## Draw (from the saved npz)

# %%
data = storage.load_npz(out / "fig10_pisrl.npz")
fig, axes = plt.subplots(1, len(VARIANTS), figsize=(12, 4.2), sharey=True)
for ax, name in zip(np.atleast_1d(axes), VARIANTS, strict=True):
    for r, colour in zip(RUNS, ("tab:green", "darkgreen"), strict=True):
        key = f"{name}_seed{r}"
        if f"{key}_returns" not in data:
            continue
        x = data[f"{key}_steps_done"] / 1e6
        y = data[f"{key}_returns"]
        c = data[f"{key}_crashed"]
        ax.plot(
            x, y, "--", color=colour, lw=0.5, alpha=0.6, label=f"run {r} ({int(c.sum())} crashes)"
        )
        if len(y) >= WINDOW:  # the trend under the exploration noise
            trend = np.convolve(y, np.ones(WINDOW) / WINDOW, mode="valid")
            ax.plot(x[WINDOW - 1 :], trend, "-", color=colour, lw=1.8)
        ax.plot(x[c], np.clip(y[c], -1.25e5, None), "^", color="tab:blue", ms=6)
        ax.axhline(float(data[f"{key}_eval_cb"]), color=colour, lw=0.6, alpha=0.6)
    if f"{name}_seed0_eval_baseline" in data:
        ax.axhline(
            float(data[f"{name}_seed0_eval_baseline"]),
            color="k",
            lw=0.8,
            ls=":",
            label="baseline (100 episodes)",
        )
    ax.set_title(
        {
            "literal": "PI-SRL as listed (Fig. 6)",
            "variant": "variant: offset per episode, no rudder noise (D9, D10)",
        }[name]
    )
    ax.set_xlabel("step-2 simulator steps (millions)")
    ax.set_ylim(-1.3e5, -1.5e4)
    ax.legend(loc="lower right", fontsize=8)
np.atleast_1d(axes)[0].set_ylabel("return per episode (crashes ▲, clipped at the axis)")
fig.suptitle(
    "Figure 10 (PI-SRL half), MDP 2009-1: return per learning episode (dashed) and its "
    f"{WINDOW}-episode mean (solid)\nhorizontal lines: the greedy case base after step 2 over "
    "100 fresh episodes; dotted: the baseline",
    fontsize=10,
)
fig.tight_layout()
buf = io.BytesIO()
fig.savefig(buf, format="png", dpi=120, metadata={"Software": None})
storage.atomic_write_bytes(out / "fig10_pisrl.png", buf.getvalue())
storage.atomic_write_json(
    out / "fig10_pisrl.manifest.json",
    ctx.manifest(
        config={"variants": VARIANTS, "runs": RUNS}, seeds=[ctx[u].seed for u in used], units=used
    ),
)
print("wrote", out / "fig10_pisrl.png")
