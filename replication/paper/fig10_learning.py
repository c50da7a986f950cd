# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Figure 10: PI-SRL against the evolutionary winner of the 2009 competition
#
# The paper (Sec. III, Fig. 10) draws two learning curves of PI-SRL and two of the evolutionary
# neuro-controller that won the 2009 helicopter track (Martín H. & de Lope), return per episode,
# with every crashed episode marked. It reports "similar results" at the end, a mean of **4**
# crashes for PI-SRL against **161** for the evolutionary method, the evolutionary crashes early
# in learning and PI-SRL's later.
#
# Both methods learn for the journal's length: PI-SRL for 5 000 learning episodes (D23), the
# comparator for 30 000 000 steps, as many as 5 000 full episodes (the paper profile; a profile
# without the journal's length draws the runs at its own budget, the competition's 6 000 000 steps).
#
# Our evolutionary comparator is `pisrl.comparators.evolution` (a separable CMA-ES over small
# feed-forward controllers, each candidate flown for one real episode of 2009 MDP 1). Its
# operators are ours (the winner's are not in the paper), from two starts:
#
# * **from random weights** (no prior knowledge: what the paper says the winner did);
# * **from the teacher's weights** on the teacher's own linear structure.
#
# PI-SRL's runs are the pipeline's step-2 units (`pisrl.algorithm.fig6_improvement`): the literal
# algorithm (Fig. 6 as listed) and the documented variant (D9 + D10: one exploration offset per
# episode, no rudder noise). Both methods are drawn when the results index holds them; the
# figure shows the evolutionary runs alone otherwise.
#
# One figure, `fig10_learning.png`: (a) from the teacher, two runs of evolution and of PI-SRL;
# (b) evolution from random weights, two runs; (c) and (d) PI-SRL's two runs of each step-2
# configuration against the simulator steps, with their 50-episode mean and the greedy case
# base's and the baseline's evaluated returns; (e) where the crashes fall; (f) crashes per run;
# (g) final return. Data: `fig10_learning.csv` (one row per run), `fig10_learning.npz` (every
# run's curve); the summary over runs (mean, 95 % bootstrap interval, IQM) is in
# `fig10_learning.manifest.json`.
#
# Computing and drawing are separate: a run is one unit of `pisrl.experiments.pipeline`
# (`evolution/<start>/seed-<r>`, `step2/<variant>/seed-<r>`), computed by
# `python -m pisrl.experiments.replicate --figures 10`; this script reads only saved results,
# through the index the pipeline passes (`$PISRL_RESULTS`; by hand, the paper profile's index).

# %%
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from pisrl import portable
from pisrl.experiments import figures, pipeline, report, storage

NAME = "fig10_learning"

#: The replicates drawn as learning curves (the paper shows two runs of each method).
CURVE_RUNS = (0, 1)
#: The PI-SRL variant drawn in panel (a), the first of these that the index holds.
PISRL_CURVE_VARIANTS = ("variant", "literal")
#: The step-2 configurations drawn against the simulator steps in panels (c) and (d).
PISRL_PANELS = {
    "literal": "(c) PI-SRL as listed (Fig. 6)",
    "variant": "(d) PI-SRL variant: offset per episode, no rudder noise (D9, D10)",
}
PAPER = {"pisrl": 4, "evolution": 161}
N_BOOT = 10_000
WINDOW = 50  # episodes of the moving average drawn over PI-SRL's curves in (c) and (d)


def label(method: str) -> str:
    """A method's name in the figure ("evolution-random" → "evolution from random weights")."""
    if method.startswith("evolution-"):
        start = method.removeprefix("evolution-")
        return "evolution from " + ("random weights" if start == "random" else "the teacher")
    return f"PI-SRL ({method.removeprefix('pisrl-')})"


def runs_from_index(ctx) -> dict[str, dict[int, pipeline.UnitResult]]:
    """The complete Fig. 10 units of a draw context: method → replicate → unit.

    ``step2/<variant>/seed-<r>`` is method ``pisrl-<variant>``; the comparator's runs from
    ``start`` (:func:`pisrl.experiments.report.fig10_evolution_groups`: at the journal's length,
    ``evolution/<start>/long/seed-<r>``, when the plan has them) are ``evolution-<start>``.
    """
    runs: dict[str, dict[int, pipeline.UnitResult]] = {}
    for u in ctx.of_kind("step2"):
        parts = u.name.split("/")
        if len(parts) != 3 or not parts[2].startswith("seed-"):
            continue
        runs.setdefault("pisrl-" + parts[1], {})[int(parts[2].removeprefix("seed-"))] = u
    for start, units in report.fig10_evolution_groups(ctx).items():
        for u in units:
            seed = int(u.name.rsplit("/", 1)[1].removeprefix("seed-"))
            runs.setdefault("evolution-" + start, {})[seed] = u
    return dict(sorted(runs.items(), key=lambda kv: (not kv[0].startswith("pisrl"), kv[0])))


def load_run(folder: Path) -> dict:
    """A saved learning run: its curve (returns, crashed, steps) and its result.json."""
    curve = storage.load_npz(folder / "curve.npz", ("returns", "crashed", "steps"), "curve")
    return {"curve": curve, "summary": storage.read_json(folder / "result.json")}


# %% [markdown]
# ## Statistics over seeds
#
# Percentile bootstrap of the mean over seeds (10 000 resamples, a fixed generator so that a
# redraw gives the same bytes), and the interquartile mean (IQM, the mean of the middle half).


# %%
def bootstrap_ci(x, rng: np.random.Generator, n_boot: int = N_BOOT, level: float = 0.95):
    """(low, high) percentile-bootstrap interval of the mean of ``x`` (n,) over its n runs."""
    x = np.asarray(x, dtype=np.float64)
    means = x[rng.integers(0, len(x), size=(n_boot, len(x)))].mean(axis=1)
    alpha = (1.0 - level) / 2.0
    return float(np.quantile(means, alpha)), float(np.quantile(means, 1.0 - alpha))


def iqm(x) -> float:
    """Interquartile mean of ``x`` (n,): the mean of the values between the 25th and 75th
    percentiles (rliable's trimmed mean at 25 %)."""
    x = np.sort(np.asarray(x, dtype=np.float64))
    cut = int(np.floor(0.25 * len(x)))
    return float(np.mean(x[cut : len(x) - cut]))


def run_rows(runs) -> list[dict]:
    """One row per run: its crashes, where they fall, its final return and evaluation."""
    rows = []
    for method, by_rep in runs.items():
        for rep, r in sorted(by_rep.items()):
            c, s = r["curve"], r["summary"]
            crashed = np.asarray(c["crashed"], dtype=bool)
            cum = np.cumsum(c["steps"])
            config = s.get("config", {})
            # a budget of episodes (D23): the run's own steps are its budget
            budget = (
                int(cum[-1])
                if config.get("budget_episodes") is not None
                else config.get("budget_steps", int(cum[-1]))
            )
            last = int(np.flatnonzero(crashed)[-1]) if crashed.any() else None
            final = np.asarray(c["returns"][-100:])
            evaluation = s.get("best", {}).get("evaluation", {})
            rows.append(
                {
                    "method": method,
                    "replicate": rep,
                    "seed": s.get("seed"),
                    "episodes": len(crashed),
                    "steps": int(cum[-1]),
                    "crashes": int(crashed.sum()),
                    "last_crash_episode": last,
                    "last_crash_fraction_of_budget": (
                        float(cum[last] / budget) if last is not None else None
                    ),
                    "crashes_in_first_tenth": int(np.sum(crashed & (cum <= budget / 10))),
                    "final_return": float(final.mean()),
                    "final_median_return": float(np.median(final)),
                    "best_eval_mean": evaluation.get("mean"),
                    "best_eval_crashes": evaluation.get("crashes"),
                    "teacher_eval_mean": s.get("teacher_evaluation", {}).get("mean"),
                }
            )
    return rows


def summary_rows(rows) -> list[dict]:
    """Per method: n, mean, 95 % bootstrap interval and IQM of crashes and of final return."""
    out = []
    for method in dict.fromkeys(r["method"] for r in rows):
        mine = [r for r in rows if r["method"] == method]
        rng = np.random.default_rng(10)
        row = {"method": method, "n": len(mine)}
        for key in ("crashes", "final_return", "final_median_return", "best_eval_mean"):
            x = np.array([r[key] for r in mine if r[key] is not None], dtype=np.float64)
            if len(x) == 0:
                continue
            lo, hi = bootstrap_ci(x, rng)
            row |= {key: float(x.mean()), f"{key}_lo": lo, f"{key}_hi": hi, f"{key}_iqm": iqm(x)}
        fractions = [r["last_crash_fraction_of_budget"] or 0.0 for r in mine]
        row["median_last_crash_fraction"] = float(np.median(fractions))
        row["crashes_in_first_tenth"] = int(sum(r["crashes_in_first_tenth"] for r in mine))
        row["paper_crashes"] = PAPER["pisrl" if method.startswith("pisrl") else "evolution"]
        out.append(row)
    return out


# %% [markdown]
# ## Drawing
#
# (a), (b): the return of every episode of two runs per method, on a symmetric-log axis (a crash
# costs up to 10⁷, a good episode 10³), each crashed episode marked (circles: evolution,
# triangles: PI-SRL), the crash count in the legend. (c), (d): PI-SRL's runs on a linear axis
# against the step-2 simulator steps. Bottom row: where the crashes fall (cumulative crashes
# against the steps flown, every replicate), and the comparison over replicates of crashes and of
# final return (mean and 95 % bootstrap interval, the paper's means beside them).


# %%
def colour(method: str) -> str:
    if method.startswith("pisrl"):
        return "tab:green"
    return "tab:red" if method == "evolution-teacher" else "tab:purple"


def _curve_panel(ax, runs, methods, title):
    for method in methods:
        for j, rep in enumerate(r for r in CURVE_RUNS if r in runs.get(method, {})):
            c = runs[method][rep]["curve"]
            returns, crashed = np.asarray(c["returns"]), np.asarray(c["crashed"], dtype=bool)
            episodes = np.arange(1, len(returns) + 1)
            pisrl = method.startswith("pisrl")
            ax.plot(
                episodes,
                returns,
                "--" if pisrl else "-",
                color=colour(method),
                alpha=0.85 if j == 0 else 0.55,
                lw=0.8,
                label=f"{label(method)}, run {rep + 1} ({int(crashed.sum())} crashes)",
            )
            ax.plot(
                episodes[crashed],
                returns[crashed],
                "^" if pisrl else "o",
                mfc="none",
                color="tab:blue",
                ms=4,
                mew=0.7,
            )
    ax.set_yscale("symlog", linthresh=1e3)
    ax.set_xlabel("episode")
    ax.set_ylabel("return per episode")
    ax.set_title(title)
    ax.legend(fontsize=7, loc="lower right")


def _summary_panel(ax, rows, summary, key, title, xlabel, paper):
    for i, row in enumerate(summary):
        mine = [r[key] for r in rows if r["method"] == row["method"]]
        ax.plot(mine, np.full(len(mine), i) + 0.15, ".", color="grey", ms=4)
        err = [[row[key] - row[f"{key}_lo"]], [row[f"{key}_hi"] - row[key]]]
        ax.errorbar(row[key], i, xerr=err, fmt="o", color=colour(row["method"]), capsize=4)
        if paper:
            ax.plot(row["paper_crashes"], i - 0.15, "kx", ms=7, label="paper" if i == 0 else None)
    names = [label(r["method"]).replace(" from ", "\nfrom ") for r in summary]
    ax.set_yticks(
        range(len(summary)), [f"{n}\n(n = {r['n']})" for n, r in zip(names, summary, strict=True)]
    )
    ax.set_ylim(-0.6, len(summary) - 0.4)
    values = [r[key] for r in rows]
    if paper:
        ax.set_xscale("symlog", linthresh=10)
        ax.set_xlim(0, 2 * max(values + [161]) + 10)
        ax.legend(fontsize=7)
    else:
        ax.set_xscale("symlog", linthresh=1e3)
        ax.set_xlim(1.5 * min(values), 0)
    ax.set_title(title)
    ax.set_xlabel(xlabel)


def _pisrl_panel(ax, runs, variant, title):
    """One step-2 configuration's runs against its simulator steps (MC episodes included), the
    50-episode mean over the exploration noise, and the evaluated greedy case base (lines)."""
    by_rep = runs.get(f"pisrl-{variant}", {})
    baseline = None
    for rep, shade in zip(CURVE_RUNS, ("tab:green", "darkgreen"), strict=True):
        if rep not in by_rep:
            continue
        c, s = by_rep[rep]["curve"], by_rep[rep]["summary"]
        x = np.asarray(c["steps_done"]) / 1e6
        y = np.asarray(c["returns"])
        crashed = np.asarray(c["crashed"], dtype=bool)
        label_ = f"run {rep + 1} ({int(crashed.sum())} crashes)"
        ax.plot(x, y, "--", color=shade, lw=0.5, alpha=0.6, label=label_)
        if len(y) >= WINDOW:  # the trend under the exploration noise
            trend = portable.moving_mean(np.ascontiguousarray(y, dtype=np.float64), WINDOW)
            ax.plot(x[WINDOW - 1 :], trend, "-", color=shade, lw=1.8)
        ax.plot(x[crashed], np.clip(y[crashed], -1.25e5, None), "^", color="tab:blue", ms=6)
        ax.axhline(s["eval"]["cb_return"]["mean"], color=shade, lw=0.6, alpha=0.6)
        baseline = s["eval"]["baseline_return"]["mean"]
    if baseline is not None:
        ax.axhline(baseline, color="k", lw=0.8, ls=":", label="baseline (evaluation episodes)")
        ax.legend(loc="lower right", fontsize=7)
    else:
        ax.text(0.5, 0.5, "no results", transform=ax.transAxes, ha="center")
    ax.set_ylim(-1.3e5, -1.5e4)
    ax.set_xlabel("step-2 simulator steps (millions)")
    ax.set_ylabel("return per episode (crashes ▲, clipped)")
    ax.set_title(title, fontsize=9)


def figure(runs: dict, rows: list[dict], summary: list[dict]):
    """Fig. 10 from the loaded runs (method → replicate → run)."""
    fig = plt.figure(figsize=(13, 17), constrained_layout=True)
    grid = fig.add_gridspec(4, 6)
    pisrl = [m for m in PISRL_CURVE_VARIANTS if f"pisrl-{m}" in runs]
    pisrl = [f"pisrl-{pisrl[0]}"] if pisrl else [m for m in runs if m.startswith("pisrl")][:1]
    _curve_panel(
        fig.add_subplot(grid[0, :]),
        runs,
        ["evolution-teacher", *pisrl],
        "(a) from the teacher: two runs of evolution" + (" and of PI-SRL" if pisrl else ""),
    )
    _curve_panel(
        fig.add_subplot(grid[1, :]),
        runs,
        ["evolution-random"],
        "(b) evolution from random weights (no prior knowledge), two runs",
    )
    for j, (variant, title) in enumerate(PISRL_PANELS.items()):
        _pisrl_panel(fig.add_subplot(grid[2, 3 * j : 3 * j + 3]), runs, variant, title)
    ax = fig.add_subplot(grid[3, 0:2])
    for method, by_rep in runs.items():
        for k, (_, r) in enumerate(sorted(by_rep.items())):
            c = r["curve"]
            ax.step(
                np.cumsum(c["steps"]) / 1e6,
                np.cumsum(c["crashed"]),
                where="post",
                color=colour(method),
                lw=0.8,
                alpha=0.7,
                label=label(method) if k == 0 else None,
            )
    ax.set_yscale("symlog", linthresh=10)
    ax.set_xlabel("simulator steps flown (millions)")
    ax.set_ylabel("crashed episodes so far")
    ax.set_title("(e) where the crashes fall (every run)")
    ax.legend(fontsize=7)
    _summary_panel(
        fig.add_subplot(grid[3, 2:4]),
        rows,
        summary,
        "crashes",
        "(f) crashed episodes per run",
        "mean, 95 % bootstrap CI; dots: runs",
        True,
    )
    _summary_panel(
        fig.add_subplot(grid[3, 4:6]),
        rows,
        summary,
        "final_return",
        "(g) final return (last 100 episodes)",
        "mean, 95 % bootstrap CI; dots: runs",
        False,
    )
    fig.suptitle("Fig. 10: PI-SRL and the evolutionary neuro-controller on 2009 MDP 1")
    return fig


def draw(ctx) -> dict:
    """Draw Fig. 10 from the saved units of ``ctx`` (a
    :class:`pisrl.experiments.pipeline.DrawContext`): ``fig10_learning.png``, ``.csv`` (one row per
    run), ``.npz`` (every run's curve) and ``.manifest.json`` (with the summary over runs)."""
    units = runs_from_index(ctx)
    if not any(m.startswith("evolution") for m in units):
        raise FileNotFoundError(
            f"no evolution runs in {ctx.index_path}; run "
            "`python -m pisrl.experiments.replicate --figures 10`"
        )
    runs = {m: {r: load_run(u.dir) for r, u in by.items()} for m, by in units.items()}
    rows = run_rows(runs)
    summary = summary_rows(rows)
    out = ctx.out_dir
    storage.atomic_write_text(out / f"{NAME}.csv", figures.rows_csv(rows))
    arrays = {
        f"{m.replace('-', '_')}__run{r}__{k}": run["curve"][k]
        for m, by in runs.items()
        for r, run in sorted(by.items())
        for k in ("returns", "crashed", "steps", "steps_done")
        if k in run["curve"]
    }
    storage.atomic_write_npz(out / f"{NAME}.npz", arrays)
    names = [u.name for by in units.values() for u in by.values()]
    manifest = ctx.manifest(
        config={m: next(iter(by.values())).config for m, by in units.items()},
        seeds={u.name: u.seed for by in units.values() for u in by.values()},
        units=names,
        extra={
            "statistics": f"mean over runs; percentile bootstrap, {N_BOOT} resamples, 95 %",
            "summary": summary,
        },
    )
    figures.finish(out, NAME, manifest, fig=figure(runs, rows, summary), dpi=110)
    return {"runs": rows, "summary": summary}


def print_table(summary: list[dict]) -> None:
    """Ours beside the paper's: crashes and final return, mean [95 % CI] over n runs."""
    print(f"{'method':<30} {'n':>3}  {'crashes [95% CI]':<24} {'final return [95% CI]':<28} paper")
    for r in summary:
        crashes = f"{r['crashes']:.1f} [{r['crashes_lo']:.1f}, {r['crashes_hi']:.1f}]"
        final = f"{r['final_return']:.0f} [{r['final_return_lo']:.0f}, {r['final_return_hi']:.0f}]"
        print(
            f"{label(r['method']):<30} {r['n']:>3}  {crashes:<24} {final:<28} {r['paper_crashes']}"
        )


# %%
if __name__ == "__main__":
    print_table(draw(pipeline.draw_context())["summary"])
