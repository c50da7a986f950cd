"""The rows of the conference paper's figures: Fig. 7 (imitation), Fig. 8, Fig. 9, Fig. 10, Fig. 11.

Each ``rows_figN`` builds the rows of one figure from the plan's saved results: Fig. 7's mean
returns and crashes of the teacher and the step-1 case base, Fig. 8's rewards near the origin,
Fig. 9's Gaussian-looking actions, Fig. 10's crashes and final returns of PI-SRL and the
evolutionary comparator (and their comparison), Fig. 11's actions after step 2. The value and
count rules are :mod:`pisrl.experiments.report.rules`; a qualitative row states its own test.

Imports: numpy, :mod:`pisrl.experiments.stats`, :mod:`pisrl.experiments.storage`, the audited
readings of :mod:`pisrl.experiments.profiles` (left to the rows beyond the paper) and the
report's :mod:`~pisrl.experiments.report.rules` and :mod:`~pisrl.experiments.report.reading`.
"""

from __future__ import annotations

import math

import numpy as np

from pisrl.experiments import stats, storage
from pisrl.experiments.profiles import READINGS
from pisrl.experiments.report import reading, rules
from pisrl.experiments.results import DrawContext

PAPER_BASELINE = -78035.93
PAPER_CASE_BASE = -85130.11
PAPER_PISRL_CRASHES = 4.0
PAPER_EVOLUTION_CRASHES = 161.0


def rows_fig7(ctx: DrawContext) -> list[rules.Row]:
    base = ctx.units.get("baseline/2009-1")
    r_mean = rules.Row(
        "fig7.baseline.mean",
        "7",
        "baseline (teacher): mean total reward per episode on 2009 MDP 1",
        "−78 035.93",
        PAPER_BASELINE,
        n_of="episodes",
    )
    r_crash = rules.Row(
        "fig7.baseline.crashes",
        "7",
        "baseline: crashed episodes (per episode)",
        "0 (never crashes)",
        0.0,
        n_of="episodes",
        fmt="{:g}",
    )
    rows = [r_mean, r_crash]
    if base is not None and base.complete:
        ev = reading.baseline_evaluation(base.dir)
        rules.summarize_row(r_mean, ev["returns"])
        r_mean.verdict, r_mean.reason = rules.verdict_value(PAPER_BASELINE, r_mean.summary)
        rules.summarize_row(r_crash, ev["crashed"].astype(np.float64))
        r_crash.verdict, r_crash.reason = rules.verdict_count(0.0, r_crash.summary)
        r_crash.reason += f" ({int(ev['crashed'].sum())} of {len(ev['crashed'])})"
    else:
        rules.no_results(rows, "the baseline evaluation has not been computed")

    r_cb = rules.Row(
        "fig7.case_base.mean",
        "7",
        "case base of step 1 (CB policy, teacher in unknown states): mean total reward per "
        "episode (per seed: the mean of its evaluation)",
        "−85 130.11",
        PAPER_CASE_BASE,
        n_of="seeds",
    )
    gap = 100 * (PAPER_CASE_BASE / PAPER_BASELINE - 1)
    r_gap = rules.Row(
        "fig7.case_base.gap",
        "7",
        "case base's cost above the teacher's on the same episodes, %",
        f"{gap:.1f} %",
        gap,
        n_of="seeds",
        fmt="{:.1f}",
    )
    r_cbc = rules.Row(
        "fig7.case_base.crashes",
        "7",
        "case base: crashed episodes per evaluation",
        "0 (never crashes)",
        0.0,
        n_of="seeds",
        fmt="{:g}",
    )
    step1 = ctx.of_kind("step1")
    if not step1:
        return rows + rules.no_results([r_cb, r_gap, r_cbc], reading.STEP1_MISSING)
    evs = [reading.step1_evaluation(u.dir) for u in step1]
    means = np.array([np.mean(e["case_base_returns"]) for e in evs])
    teacher = np.array([np.mean(e["teacher_returns"]) for e in evs])
    rules.summarize_row(r_cb, means)
    r_cb.verdict, r_cb.reason = rules.verdict_value(PAPER_CASE_BASE, r_cb.summary)
    r_cb.reason += f"; {len(evs[0]['case_base_returns'])} episodes per seed"
    rules.summarize_row(r_gap, 100 * (means / teacher - 1))
    r_gap.verdict, r_gap.reason = rules.verdict_value(gap, r_gap.summary, points=True)
    rules.summarize_row(r_cbc, [float(np.sum(e["case_base_crashed"])) for e in evs])
    r_cbc.verdict, r_cbc.reason = rules.verdict_count(0.0, r_cbc.summary)
    return rows + [r_cb, r_gap, r_cbc]


def rows_fig8(ctx: DrawContext) -> list[rules.Row]:
    """Fig. 8: the mean immediate reward of each case against its distance from the origin."""
    r = rules.Row(
        "fig8.reward_near_origin",
        "8",
        "largest rewards around the origin: Spearman ρ between a case's mean immediate reward "
        "(under the CB policy) and its distance from the origin in the (x, y) position-error plane",
        "the largest rewards lie around the origin (ρ < 0)",
        n_of="seeds",
        fmt="{:.2f}",
    )
    step1 = ctx.of_kind("step1")
    if not step1:
        return rules.no_results([r], reading.STEP1_MISSING)
    rhos = []
    for u in step1:
        z = storage.load_npz(u.dir / "case_rewards.npz", ("states", "reward_sum", "count"))
        used = z["count"] > 0
        x, y = z["states"][used, 3], z["states"][used, 4]
        dist = np.sqrt(x * x + y * y)
        mean_reward = z["reward_sum"][used] / z["count"][used]
        if used.sum() >= 3:
            rhos.append(stats.spearman(mean_reward, dist))
    if not rhos:
        return rules.no_results([r], "no case acted in the evaluations")
    rules.summarize_row(r, rhos)
    s = r.summary
    if s.mean <= -0.3 and s.ci_high < 0:
        r.verdict = "reproduced"
    elif s.mean < 0:
        r.verdict = "partly"
    else:
        r.verdict = "not"
    r.reason = "rule: reproduced if ρ ≤ −0.3 with its interval below 0; partly if ρ < 0"
    return [r]


def _shape_verdict(skew: float, kurt: float) -> str:
    if abs(skew) <= 0.5 and abs(kurt) <= 1.0:
        return "reproduced"
    if abs(skew) <= 1.0 and abs(kurt) <= 3.0:
        return "partly"
    return "not"


def rows_fig9(ctx: DrawContext) -> list[rules.Row]:
    """Fig. 9: does each action dimension of the step-1 case base look Gaussian?"""
    rows = [
        rules.Row(
            f"fig9.gaussian.{name}",
            "9",
            f"{name} actions of the step-1 case base look Gaussian: skewness (excess kurtosis "
            "in the reason)",
            "looks Gaussian (skewness ≈ 0, excess kurtosis ≈ 0)",
            0.0,
            n_of="seeds",
            fmt="{:.2f}",
        )
        for name in reading.ACTION_NAMES
    ]
    step1 = ctx.of_kind("step1")
    if not step1:
        return rules.no_results(rows, reading.STEP1_MISSING)
    acts = [reading.load_actions(u.dir / "case_base.npz") for u in step1]
    for d, r in enumerate(rows):
        skew = [stats.skewness(a[:, d]) for a in acts]
        kurt = [stats.excess_kurtosis(a[:, d]) for a in acts]
        rules.summarize_row(r, skew)
        r.verdict = _shape_verdict(r.summary.mean, float(np.mean(kurt)))
        r.reason = (
            f"excess kurtosis {np.mean(kurt):.2f}; rule: reproduced if |skewness| ≤ 0.5 and "
            "|excess kurtosis| ≤ 1, partly if ≤ 1 and ≤ 3 (a normality test would reject any "
            "of thousands of cases)"
        )
    return rows


def rows_fig10(ctx: DrawContext) -> list[rules.Row]:
    rows = []
    per_method = {}
    for kind, label, paper, missing in (
        ("step2", "PI-SRL", PAPER_PISRL_CRASHES, reading.STEP2_MISSING),
        ("evolution", "evolutionary", PAPER_EVOLUTION_CRASHES, reading.EVOLUTION_MISSING),
    ):
        groups = (
            reading.unit_groups(ctx, kind)
            if kind == "step2"
            else reading.fig10_evolution_groups(ctx)
        )
        per_method[kind] = {}
        if not groups:
            rows += rules.no_results(
                [
                    rules.Row(f"fig10.{kind}.crashes", "10",
                              f"{label}: crashed episodes during learning",
                              f"{paper:g} (mean of 2 runs)", paper),
                    rules.Row(f"fig10.{kind}.final_return", "10", f"{label}: final return",
                        "similar for both methods"),
                ],
                missing,
            )  # fmt: skip
            continue
        for group, units in groups.items():
            if group in READINGS:  # beyond the paper: rows_beyond's explanation rows
                continue
            name = f"{label} ({group})"
            tag = f"fig10.{kind}.{group}"
            curves = [reading.load_curve(u.dir) for u in units]
            r_c = rules.Row(
                f"{tag}.crashes",
                "10",
                f"{name}: crashed episodes during learning"
                + (" (Fig. 5 and Fig. 6 episodes)" if kind == "step2" else "")
                + f", {_budget_text(units[0].config)}",
                f"{paper:g} (mean of 2 runs)",
                paper,
                n_of="seeds",
                fmt="{:.1f}",
            )
            rules.summarize_row(r_c, [float(reading.learning_crashes(c)) for c in curves])
            r_c.verdict, r_c.reason = rules.verdict_count(paper, r_c.summary)
            if kind == "step2" and group.endswith("-nosafety"):
                r_c.reason += " (the safety ablation: no teacher fallback)"
            r_f = rules.Row(
                f"{tag}.final_return",
                "10",
                f"{name}: final return (mean of the last ≤ {reading.FINAL_EPISODES} learning "
                "episodes)",
                "similar for both methods",
                n_of="seeds",
            )
            rules.summarize_row(r_f, [reading.final_return(c) for c in curves])
            r_f.verdict, r_f.reason = "—", "compared below ('similar final returns')"
            r_t = rules.Row(
                f"{tag}.crash_position",
                "10",
                f"{name}: median position of its crashes in learning (fraction of the steps)",
                "early" if kind == "evolution" else "later",
                n_of="seeds with crashes",
                fmt="{:.2f}",
            )
            medians = [
                float(np.median(reading.crash_positions(c))) for c in curves if np.any(c["crashed"])
            ]
            if medians:
                rules.summarize_row(r_t, medians)
                r_t.verdict, r_t.reason = "—", "compared below ('crash timing')"
            else:
                r_t.verdict, r_t.reason = "—", "no crash in any learning episode"
            rows += [r_c, r_f, r_t]
            per_method[kind][group] = (r_f, r_t)
    for pv in reading.FIG10_VARIANTS:
        for ev, (e_final, e_time) in per_method["evolution"].items():
            if pv not in per_method["step2"]:
                continue
            p_final, p_time = per_method["step2"][pv]
            rows += _fig10_compare(pv, ev, p_final, p_time, e_final, e_time)
    return rows


def _budget_text(config) -> str:
    """A learning run's budget in words: its learning episodes (D23) or its simulator steps."""
    if config.get("budget_episodes") is not None:
        return f"{config['budget_episodes']:,} learning episodes".replace(",", " ")
    return f"{config.get('budget_steps', 6_000_000):,} steps".replace(",", " ")


def _fig10_compare(pv, ev, p_final, p_time, e_final, e_time) -> list[rules.Row]:
    """'Similar final returns' and 'evolutionary crashes early, PI-SRL's later', for one pair."""
    rid = f"fig10.compare.{pv}.{ev}"
    p, e = p_final.summary, e_final.summary
    ratio = p.mean / e.mean if e.mean != 0 else math.inf
    r_sim = rules.Row(
        f"{rid}.final_return",
        "10",
        f"similar final returns: PI-SRL ({pv}) over evolutionary ({ev}), ratio of mean final costs",
        "similar (≈ 1)",
        1.0,
        fmt="{:.2f}",
    )
    r_sim.summary = stats.Summary(1, ratio, ratio, math.nan, ratio, ratio)
    r_sim.samples = np.array([ratio])
    overlap = p.ci_low <= e.ci_high and e.ci_low <= p.ci_high
    if overlap or 2 / 3 <= ratio <= 3 / 2:
        r_sim.verdict = "reproduced"
    elif 1 / 3 <= ratio <= 3:
        r_sim.verdict = "partly"
    else:
        r_sim.verdict = "not"
    r_sim.reason = (
        f"PI-SRL {rules.num(p.mean, p_final.fmt)}, evolutionary "
        f"{rules.num(e.mean, e_final.fmt)}; rule: "
        "reproduced if the two 95 % intervals overlap or the ratio is in [2/3, 3/2], partly in "
        "[1/3, 3]"
    )
    r_time = rules.Row(
        f"{rid}.crash_timing",
        "10",
        f"crash timing: evolutionary ({ev}) early, PI-SRL ({pv}) later",
        "evolutionary all early; PI-SRL later",
    )
    e_early = e_time.summary is not None and e_time.summary.mean <= 0.25
    p_crashed = p_time.summary is not None
    p_later = p_crashed and e_time.summary is not None and p_time.summary.mean > e_time.summary.mean
    r_time.verdict = rules.verdict_both(e_early, p_later)
    r_time.reason = (
        ("evolutionary early" if e_early else "evolutionary not early (or no crash)")
        + (
            ", PI-SRL later"
            if p_later
            else ", PI-SRL never crashed"
            if not p_crashed
            else ", PI-SRL not later"
        )
        + "; rule: the evolutionary crashes' median position ≤ 0.25 of the steps, PI-SRL's later"
    )
    return [r_sim, r_time]


def rows_fig11(ctx: DrawContext) -> list[rules.Row]:
    """Fig. 11: the step-2 case base's actions against the step-1 case base it started from."""
    rows = []
    groups = reading.unit_groups(ctx, "step2")
    for v in reading.FIG10_VARIANTS:
        r_s = rules.Row(
            f"fig11.{v}.shift_left",
            "11",
            f"PI-SRL ({v}): action dimensions (of 4) whose mean moved to lower values in step 2",
            "all 4, slightly",
            4.0,
            n_of="seeds",
            fmt="{:.1f}",
        )
        r_m = rules.Row(
            f"fig11.{v}.more_cases",
            "11",
            f"PI-SRL ({v}): cases added by step 2 (final minus initial case-base size)",
            "more cases after step 2 (> 0)",
            n_of="seeds",
            fmt="{:,.0f}",
        )
        units = groups.get(v, [])
        if not units:
            rows += rules.no_results([r_s, r_m], reading.STEP2_MISSING)
            continue
        shifts, grew = [], []
        for u in units:
            before, after = (
                reading.load_actions(u.dir / "initial_case_base.npz"),
                reading.load_actions(u.dir / "case_base.npz"),
            )
            scale = np.where(before.std(axis=0) > 0, before.std(axis=0), 1.0)
            shifts.append((after.mean(axis=0) - before.mean(axis=0)) / scale)
            grew.append(float(len(after) - len(before)))
        shifts = np.array(shifts)
        rules.summarize_row(r_s, (shifts < 0).sum(axis=1).astype(np.float64))
        m = r_s.summary.mean
        r_s.verdict = "reproduced" if m == 4 else "partly" if m >= 2 else "not"
        per_dim = ", ".join(
            f"{n} {x:+.2f}" for n, x in zip(reading.ACTION_NAMES, shifts.mean(axis=0), strict=True)
        )
        r_s.reason = (
            f"mean shift in step-1 standard deviations: {per_dim}; rule: reproduced if all 4 "
            "in every seed, partly if ≥ 2 on average"
        )
        rules.summarize_row(r_m, grew)
        s = r_m.summary
        r_m.verdict = "reproduced" if s.ci_low > 0 else "partly" if s.mean > 0 else "not"
        r_m.reason = "rule: reproduced if the interval lies above 0, partly if the mean does"
        rows += [r_s, r_m]
    return rows
