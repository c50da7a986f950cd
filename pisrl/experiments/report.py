"""The verdict table: every quantity of the paper's Figs. 7–11, its value beside ours.

:func:`write_report` reads the saved results of a plan (through its index, as the draw scripts do)
and writes three files into the output folder — generated, never edited by hand:

* ``REPLICATION.md``: the table a reviewer reads first, with the configuration, wall time and
  machine, and the verdict rules below;
* ``replication.csv``: the same rows, one quantity per line, numbers unrounded;
* ``replication-samples.npz``: for each row id, the samples its interval was computed from
  (one value per seed or per episode), so that a test can recompute every number of the table.

Verdict rules (stated once here; :func:`verdict_value`, :func:`verdict_count` and the
qualitative tests of each row apply them, and the table prints the rule a row used):

* **a value** (a mean return, a ratio): *reproduced* when the paper's value lies in our 95 %
  interval or within ±5 % of our mean (±3 points for a percentage); *partly* within ±20 %
  (±10 points); otherwise *not*.
* **a crash count**: *reproduced* when the paper's count lies in our 95 % interval or ours is
  within a factor of 2 of it (or ±2 crashes); *partly* within a factor of 10 (the same order of
  magnitude; or ±10 crashes); otherwise *not*. "Never crashes" is reproduced only by zero crashes.
* **a qualitative statement** (Figs. 8–11): a named, measurable test, stated in the row.
* **no results**: the units a row needs have not been computed (or their module is not there).

Intervals are percentile-bootstrap 95 % intervals of the mean (:mod:`pisrl.experiments.stats`), over
seeds where a row has seeds, over episodes for a single evaluation; the bootstrap's generator is
seeded from the row id, so the same results give the same table.
"""

from __future__ import annotations

import csv
import hashlib
import io
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pisrl.experiments import figures, stats, storage
from pisrl.experiments.pipeline import DrawContext, draw_context, format_duration

REPORT_SEED = 20120601
#: Relative tolerances of :func:`verdict_value`.
VALUE_REPRODUCED, VALUE_PARTLY = 0.05, 0.20
#: Tolerances in percentage points for percentages.
POINTS_REPRODUCED, POINTS_PARTLY = 3.0, 10.0
#: Factors and absolute slack of :func:`verdict_count`.
COUNT_REPRODUCED, COUNT_PARTLY = 2.0, 10.0
COUNT_SLACK_REPRODUCED, COUNT_SLACK_PARTLY = 2.0, 10.0

PAPER_BASELINE = -78035.93
PAPER_CASE_BASE = -85130.11
PAPER_PISRL_CRASHES = 4.0
PAPER_EVOLUTION_CRASHES = 161.0

VERDICTS = ("reproduced", "partly", "not", "no results", "—")
CSV_FIELDS = (
    "id",
    "figure",
    "quantity",
    "paper",
    "paper_value",
    "mean",
    "iqm",
    "ci_low",
    "ci_high",
    "n",
    "n_of",
    "verdict",
    "reason",
)


@dataclass
class Row:
    """One quantity of the table."""

    id: str
    figure: str
    quantity: str
    paper: str
    paper_value: float | None = None
    summary: stats.Summary | None = None
    n_of: str = ""
    verdict: str = "no results"
    reason: str = ""
    samples: np.ndarray | None = field(default=None, repr=False)
    fmt: str = "{:,.1f}"

    def ours(self) -> str:
        if self.summary is None:
            return "—"
        s = self.summary
        text = _num(s.mean, self.fmt)
        if s.n > 1:
            text += f" [{_num(s.ci_low, self.fmt)}, {_num(s.ci_high, self.fmt)}]"
        return f"{text} (n = {s.n} {self.n_of})".replace(" )", ")")

    def csv_row(self) -> dict:
        s = self.summary
        return {
            "id": self.id,
            "figure": self.figure,
            "quantity": self.quantity,
            "paper": self.paper,
            "paper_value": "" if self.paper_value is None else repr(float(self.paper_value)),
            "mean": "" if s is None else repr(s.mean),
            "iqm": "" if s is None else repr(s.iqm),
            "ci_low": "" if s is None else repr(s.ci_low),
            "ci_high": "" if s is None else repr(s.ci_high),
            "n": "" if s is None else str(s.n),
            "n_of": self.n_of,
            "verdict": self.verdict,
            "reason": self.reason,
        }


#: A row format: 3 significant digits times a power of ten, as the journal prints its totals.
SCI = "sci"


def _num(x: float, fmt: str) -> str:
    if x is None or not math.isfinite(x):
        return "—"
    if fmt == SCI:
        if x == 0:
            return "0"
        exp = math.floor(math.log10(abs(x)))
        mantissa = x / 10.0**exp
        if round(abs(mantissa), 2) >= 10:  # 9.996 rounds up to the next power
            mantissa, exp = mantissa / 10, exp + 1
        return f"{mantissa:.2f}·10{figures.superscript(exp)}".replace("-", "−")
    return fmt.format(x).replace(",", " ").replace("-", "−")


def row_rng(row_id: str) -> np.random.Generator:
    """The bootstrap generator of a row: seeded by (REPORT_SEED, the row id) only."""
    word = int.from_bytes(hashlib.sha256(row_id.encode()).digest()[:8], "little")
    return np.random.default_rng(np.random.SeedSequence([REPORT_SEED, word]))


def summarize_row(row: Row, samples) -> Row:
    """Attach the samples and their :class:`pisrl.experiments.stats.Summary` to ``row``."""
    arr = np.asarray(samples, dtype=np.float64).ravel()
    row.samples = arr
    row.summary = stats.summarize(arr, row_rng(row.id))
    return row


# ---------------------------------------------------------------------------------------------
# Verdict rules
# ---------------------------------------------------------------------------------------------
def verdict_value(paper: float, s: stats.Summary, *, points: bool = False) -> tuple[str, str]:
    """Rule for a value (see the module docstring); ``points``: tolerances in percentage points."""
    inside = s.ci_low <= paper <= s.ci_high
    diff = s.mean - paper
    if points:
        dev, tol = abs(diff), (POINTS_REPRODUCED, POINTS_PARTLY)
        dev_text = f"{diff:+.1f} points"
    else:
        dev = abs(diff) / abs(paper) if paper != 0 else math.inf
        tol = (VALUE_REPRODUCED, VALUE_PARTLY)
        dev_text = f"{100 * diff / abs(paper):+.1f} % of the paper's value" if paper else ""
    if inside:
        return "reproduced", f"the paper's value is inside our 95 % interval ({dev_text})"
    unit = " points" if points else " %"
    scale = 1 if points else 100
    if dev <= tol[0]:
        return "reproduced", f"{dev_text}, within ±{tol[0] * scale:g}{unit}"
    if dev <= tol[1]:
        return (
            "partly",
            f"{dev_text}: outside ±{tol[0] * scale:g}{unit}, within ±{tol[1] * scale:g}{unit}",
        )
    return "not", f"{dev_text}, beyond ±{tol[1] * scale:g}{unit}"


def verdict_count(paper: float, s: stats.Summary) -> tuple[str, str]:
    """Rule for a crash count (see the module docstring)."""
    ours = s.mean
    if paper == 0:
        if s.mean == 0 and s.ci_high == 0:
            return "reproduced", "no crash in any episode"
        total = float(np.sum(s.mean * s.n))
        if total <= 5:
            return "partly", f"{total:g} crashed episode(s) where the paper has none"
        return "not", f"{total:g} crashed episodes where the paper has none"
    if s.ci_low <= paper <= s.ci_high:
        return "reproduced", "the paper's count is inside our 95 % interval"
    ratio = ours / paper
    diff = abs(ours - paper)
    text = f"ours {ours:g} vs {paper:g}"
    if diff <= COUNT_SLACK_REPRODUCED or 1 / COUNT_REPRODUCED <= ratio <= COUNT_REPRODUCED:
        return (
            "reproduced",
            f"{text}: within a factor {COUNT_REPRODUCED:g} or ±{COUNT_SLACK_REPRODUCED:g}",
        )
    if diff <= COUNT_SLACK_PARTLY or 1 / COUNT_PARTLY <= ratio <= COUNT_PARTLY:
        return (
            "partly",
            f"{text}: the same order of magnitude "
            f"(factor ≤ {COUNT_PARTLY:g} or ±{COUNT_SLACK_PARTLY:g})",
        )
    return "not", f"{text}: more than a factor {COUNT_PARTLY:g} apart"


# ---------------------------------------------------------------------------------------------
# Reading results
# ---------------------------------------------------------------------------------------------
ACTION_NAMES = ("aileron", "elevator", "rudder", "collective")
#: Fig. 10 draws these step-2 variants; Fig. 11's rows use them too.
FIG10_VARIANTS = ("literal", "variant")
#: Learning episodes whose mean is a run's "final return" (at most a tenth of the run).
FINAL_EPISODES = 100


def _baseline_evaluation(unit_dir: Path) -> dict:
    return storage.load_npz(unit_dir / "evaluation.npz", ("returns", "crashed"), "evaluation")


def _step1_evaluation(unit_dir: Path) -> dict:
    need = ("case_base_returns", "case_base_crashed", "teacher_returns")
    return storage.load_npz(unit_dir / "evaluation.npz", need, "step-1 evaluation")


def _curve(unit_dir: Path) -> dict:
    return storage.load_npz(unit_dir / "curve.npz", ("returns", "crashed", "steps"), "curve")


def _actions(path: Path) -> np.ndarray:
    return storage.load_npz(path, ("actions",), "case base")["actions"]


def final_return(curve: dict, episodes: int = FINAL_EPISODES) -> float:
    """Mean return of the last ``min(episodes, ⌈n/10⌉)`` learning episodes of a curve (n,)."""
    r = np.asarray(curve["returns"], dtype=np.float64)
    k = max(1, min(episodes, math.ceil(len(r) / 10)))
    return float(r[-k:].mean())


def learning_crashes(curve: dict) -> int:
    """Crashed episodes of a run: its learning episodes and, for step 2, its Fig. 5 episodes."""
    n = int(np.sum(curve["crashed"]))
    if "mc_crashed" in curve:
        n += int(np.sum(curve["mc_crashed"]))
    return n


def crash_positions(curve: dict) -> np.ndarray:
    """Where each crash happened, as a fraction of the run's simulator steps (0 = start)."""
    steps = np.cumsum(np.asarray(curve["steps"], dtype=np.float64))
    crashed = np.asarray(curve["crashed"], dtype=bool)
    return steps[crashed] / steps[-1] if len(steps) else np.zeros(0)


def _groups(ctx: DrawContext, kind: str) -> dict[str, list]:
    """Complete units of ``kind`` named ``kind/<group>/seed-<r>``, by group, in plan order."""
    out: dict[str, list] = {}
    for u in ctx.of_kind(kind):
        parts = u.name.split("/")
        if len(parts) == 3:  # not kind/<group>/<mdp>/seed-<r>: other MDPs, beyond the paper
            out.setdefault(parts[1], []).append(u)
    return out


def fig10_evolution_groups(ctx: DrawContext) -> dict[str, list]:
    """The comparator's runs that Fig. 10 sets beside PI-SRL, by start: those at the journal's
    length (``evolution/<start>/long/seed-<r>``, 30 000 000 steps, as long as PI-SRL's 5 000
    episodes) when the plan has them, else those at the profile's budget
    (``evolution/<start>/seed-<r>``)."""
    long: dict[str, list] = {}
    for u in ctx.of_kind("evolution"):
        parts = u.name.split("/")
        if len(parts) == 4 and parts[2] == "long" and parts[3].startswith("seed-"):
            long.setdefault(parts[1], []).append(u)
    return long or _groups(ctx, "evolution")


def _no_results(rows: Sequence[Row], why: str) -> list[Row]:
    for r in rows:
        r.verdict, r.reason = "no results", why
    return list(rows)


STEP1_MISSING = "step 1 (Fig. 3) has no results in this plan yet"
STEP2_MISSING = "step 2 (Fig. 6) has no results in this plan yet"
EVOLUTION_MISSING = "the evolutionary learner (Fig. 10) has no results in this plan yet"


# ---------------------------------------------------------------------------------------------
# The rows
# ---------------------------------------------------------------------------------------------
def rows_fig7(ctx: DrawContext) -> list[Row]:
    base = ctx.units.get("baseline/2009-1")
    r_mean = Row(
        "fig7.baseline.mean",
        "7",
        "baseline (teacher): mean total reward per episode on 2009 MDP 1",
        "−78 035.93",
        PAPER_BASELINE,
        n_of="episodes",
    )
    r_crash = Row(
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
        ev = _baseline_evaluation(base.dir)
        summarize_row(r_mean, ev["returns"])
        r_mean.verdict, r_mean.reason = verdict_value(PAPER_BASELINE, r_mean.summary)
        summarize_row(r_crash, ev["crashed"].astype(np.float64))
        r_crash.verdict, r_crash.reason = verdict_count(0.0, r_crash.summary)
        r_crash.reason += f" ({int(ev['crashed'].sum())} of {len(ev['crashed'])})"
    else:
        _no_results(rows, "the baseline evaluation has not been computed")

    r_cb = Row(
        "fig7.case_base.mean",
        "7",
        "case base of step 1 (CB policy, teacher in unknown states): mean total reward per "
        "episode (per seed: the mean of its evaluation)",
        "−85 130.11",
        PAPER_CASE_BASE,
        n_of="seeds",
    )
    gap = 100 * (PAPER_CASE_BASE / PAPER_BASELINE - 1)
    r_gap = Row(
        "fig7.case_base.gap",
        "7",
        "case base's cost above the teacher's on the same episodes, %",
        f"{gap:.1f} %",
        gap,
        n_of="seeds",
        fmt="{:.1f}",
    )
    r_cbc = Row(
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
        return rows + _no_results([r_cb, r_gap, r_cbc], STEP1_MISSING)
    evs = [_step1_evaluation(u.dir) for u in step1]
    means = np.array([np.mean(e["case_base_returns"]) for e in evs])
    teacher = np.array([np.mean(e["teacher_returns"]) for e in evs])
    summarize_row(r_cb, means)
    r_cb.verdict, r_cb.reason = verdict_value(PAPER_CASE_BASE, r_cb.summary)
    r_cb.reason += f"; {len(evs[0]['case_base_returns'])} episodes per seed"
    summarize_row(r_gap, 100 * (means / teacher - 1))
    r_gap.verdict, r_gap.reason = verdict_value(gap, r_gap.summary, points=True)
    summarize_row(r_cbc, [float(np.sum(e["case_base_crashed"])) for e in evs])
    r_cbc.verdict, r_cbc.reason = verdict_count(0.0, r_cbc.summary)
    return rows + [r_cb, r_gap, r_cbc]


def rows_fig8(ctx: DrawContext) -> list[Row]:
    """Fig. 8: the mean immediate reward of each case against its distance from the origin."""
    r = Row(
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
        return _no_results([r], STEP1_MISSING)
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
        return _no_results([r], "no case acted in the evaluations")
    summarize_row(r, rhos)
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


def rows_fig9(ctx: DrawContext) -> list[Row]:
    """Fig. 9: does each action dimension of the step-1 case base look Gaussian?"""
    rows = [
        Row(
            f"fig9.gaussian.{name}",
            "9",
            f"{name} actions of the step-1 case base look Gaussian: skewness (excess kurtosis "
            "in the reason)",
            "looks Gaussian (skewness ≈ 0, excess kurtosis ≈ 0)",
            0.0,
            n_of="seeds",
            fmt="{:.2f}",
        )
        for name in ACTION_NAMES
    ]
    step1 = ctx.of_kind("step1")
    if not step1:
        return _no_results(rows, STEP1_MISSING)
    acts = [_actions(u.dir / "case_base.npz") for u in step1]
    for d, r in enumerate(rows):
        skew = [stats.skewness(a[:, d]) for a in acts]
        kurt = [stats.excess_kurtosis(a[:, d]) for a in acts]
        summarize_row(r, skew)
        r.verdict = _shape_verdict(r.summary.mean, float(np.mean(kurt)))
        r.reason = (
            f"excess kurtosis {np.mean(kurt):.2f}; rule: reproduced if |skewness| ≤ 0.5 and "
            "|excess kurtosis| ≤ 1, partly if ≤ 1 and ≤ 3 (a normality test would reject any "
            "of thousands of cases)"
        )
    return rows


def rows_fig10(ctx: DrawContext) -> list[Row]:
    rows = []
    per_method = {}
    for kind, label, paper, missing in (
        ("step2", "PI-SRL", PAPER_PISRL_CRASHES, STEP2_MISSING),
        ("evolution", "evolutionary", PAPER_EVOLUTION_CRASHES, EVOLUTION_MISSING),
    ):
        groups = _groups(ctx, kind) if kind == "step2" else fig10_evolution_groups(ctx)
        per_method[kind] = {}
        if not groups:
            rows += _no_results(
                [
                    Row(f"fig10.{kind}.crashes", "10", f"{label}: crashed episodes during learning",
                        f"{paper:g} (mean of 2 runs)", paper),
                    Row(f"fig10.{kind}.final_return", "10", f"{label}: final return",
                        "similar for both methods"),
                ],
                missing,
            )  # fmt: skip
            continue
        for group, units in groups.items():
            name = f"{label} ({group})"
            tag = f"fig10.{kind}.{group}"
            curves = [_curve(u.dir) for u in units]
            r_c = Row(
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
            summarize_row(r_c, [float(learning_crashes(c)) for c in curves])
            r_c.verdict, r_c.reason = verdict_count(paper, r_c.summary)
            if kind == "step2" and group.endswith("-nosafety"):
                r_c.reason += " (the safety ablation: no teacher fallback)"
            r_f = Row(
                f"{tag}.final_return",
                "10",
                f"{name}: final return (mean of the last ≤ {FINAL_EPISODES} learning episodes)",
                "similar for both methods",
                n_of="seeds",
            )
            summarize_row(r_f, [final_return(c) for c in curves])
            r_f.verdict, r_f.reason = "—", "compared below ('similar final returns')"
            r_t = Row(
                f"{tag}.crash_position",
                "10",
                f"{name}: median position of its crashes in learning (fraction of the steps)",
                "early" if kind == "evolution" else "later",
                n_of="seeds with crashes",
                fmt="{:.2f}",
            )
            medians = [float(np.median(crash_positions(c))) for c in curves if np.any(c["crashed"])]
            if medians:
                summarize_row(r_t, medians)
                r_t.verdict, r_t.reason = "—", "compared below ('crash timing')"
            else:
                r_t.verdict, r_t.reason = "—", "no crash in any learning episode"
            rows += [r_c, r_f, r_t]
            per_method[kind][group] = (r_f, r_t)
    for pv in FIG10_VARIANTS:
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


def _fig10_compare(pv, ev, p_final, p_time, e_final, e_time) -> list[Row]:
    """'Similar final returns' and 'evolutionary crashes early, PI-SRL's later', for one pair."""
    rid = f"fig10.compare.{pv}.{ev}"
    p, e = p_final.summary, e_final.summary
    ratio = p.mean / e.mean if e.mean != 0 else math.inf
    r_sim = Row(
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
        f"PI-SRL {_num(p.mean, p_final.fmt)}, evolutionary {_num(e.mean, e_final.fmt)}; rule: "
        "reproduced if the two 95 % intervals overlap or the ratio is in [2/3, 3/2], partly in "
        "[1/3, 3]"
    )
    r_time = Row(
        f"{rid}.crash_timing",
        "10",
        f"crash timing: evolutionary ({ev}) early, PI-SRL ({pv}) later",
        "evolutionary all early; PI-SRL later",
    )
    e_early = e_time.summary is not None and e_time.summary.mean <= 0.25
    p_crashed = p_time.summary is not None
    p_later = p_crashed and e_time.summary is not None and p_time.summary.mean > e_time.summary.mean
    if e_early and p_later:
        r_time.verdict = "reproduced"
    elif e_early or p_later:
        r_time.verdict = "partly"
    else:
        r_time.verdict = "not"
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


def rows_fig11(ctx: DrawContext) -> list[Row]:
    """Fig. 11: the step-2 case base's actions against the step-1 case base it started from."""
    rows = []
    groups = _groups(ctx, "step2")
    for v in FIG10_VARIANTS:
        r_s = Row(
            f"fig11.{v}.shift_left",
            "11",
            f"PI-SRL ({v}): action dimensions (of 4) whose mean moved to lower values in step 2",
            "all 4, slightly",
            4.0,
            n_of="seeds",
            fmt="{:.1f}",
        )
        r_m = Row(
            f"fig11.{v}.more_cases",
            "11",
            f"PI-SRL ({v}): cases added by step 2 (final minus initial case-base size)",
            "more cases after step 2 (> 0)",
            n_of="seeds",
            fmt="{:,.0f}",
        )
        units = groups.get(v, [])
        if not units:
            rows += _no_results([r_s, r_m], STEP2_MISSING)
            continue
        shifts, grew = [], []
        for u in units:
            before, after = (
                _actions(u.dir / "initial_case_base.npz"),
                _actions(u.dir / "case_base.npz"),
            )
            scale = np.where(before.std(axis=0) > 0, before.std(axis=0), 1.0)
            shifts.append((after.mean(axis=0) - before.mean(axis=0)) / scale)
            grew.append(float(len(after) - len(before)))
        shifts = np.array(shifts)
        summarize_row(r_s, (shifts < 0).sum(axis=1).astype(np.float64))
        m = r_s.summary.mean
        r_s.verdict = "reproduced" if m == 4 else "partly" if m >= 2 else "not"
        per_dim = ", ".join(
            f"{n} {x:+.2f}" for n, x in zip(ACTION_NAMES, shifts.mean(axis=0), strict=True)
        )
        r_s.reason = (
            f"mean shift in step-1 standard deviations: {per_dim}; rule: reproduced if all 4 "
            "in every seed, partly if ≥ 2 on average"
        )
        summarize_row(r_m, grew)
        s = r_m.summary
        r_m.verdict = "reproduced" if s.ci_low > 0 else "partly" if s.mean > 0 else "not"
        r_m.reason = "rule: reproduced if the interval lies above 0, partly if the mean does"
        rows += [r_s, r_m]
    return rows


def rows_beyond(ctx: DrawContext) -> list[Row]:
    """Quantities the paper does not report: other MDPs, the safety ablations, final policies."""
    rows = []
    for u in ctx.of_kind("baseline"):
        mdp = u.name.split("/", 1)[1]
        ev = _baseline_evaluation(u.dir)
        r = Row(
            f"beyond.baseline.{mdp}",
            "beyond",
            f"baseline on training MDP {mdp}: mean return ({int(np.sum(ev['crashed']))} crashed "
            "episodes)",
            "—",
            n_of="episodes",
        )
        summarize_row(r, ev["returns"])
        r.verdict, r.reason = "—", "not in the paper"
        rows.append(r)
    step1 = ctx.of_kind("step1")
    if step1:
        evs = [_step1_evaluation(u.dir) for u in step1]
        for key, text in (
            (
                "pure_crashed",
                "pure case base (no teacher fallback): crashed episodes per evaluation",
            ),
            (
                "case_base_teacher_fraction",
                "case base: fraction of steps on which the teacher acted",
            ),
        ):
            if key not in evs[0]:
                continue
            r = Row(f"beyond.step1.{key}", "beyond", text, "—", n_of="seeds", fmt="{:.3g}")
            agg = np.sum if key.endswith("crashed") else np.mean
            summarize_row(r, [float(agg(e[key])) for e in evs])
            r.verdict, r.reason = "—", "not in the paper"
            rows.append(r)
    for group, units in _groups(ctx, "step2").items():
        results = [storage.read_json(u.dir / "result.json") for u in units]
        ev = [res.get("eval", {}) for res in results]
        if all("cb_return" in e and "baseline_return" in e for e in ev):
            r = Row(
                f"beyond.step2.{group}.greedy_over_teacher",
                "beyond",
                f"PI-SRL ({group}): greedy CB policy after step 2, cost over the teacher's on "
                "the same fresh episodes (< 1: better than the teacher)",
                "—",
                n_of="seeds",
                fmt="{:.3f}",
            )
            summarize_row(r, [e["cb_return"]["mean"] / e["baseline_return"]["mean"] for e in ev])
            r.verdict, r.reason = "—", "not in the paper"
            rows.append(r)
    for group, units in _groups(ctx, "step2").items():
        rows.append(
            _crash_row(
                f"beyond.step2.{group}.crashes",
                f"PI-SRL ({group}): crashed episodes during learning (Monte Carlo episodes "
                "included)",
                units,
                "not in the paper (the -nosafety groups: D11's ablation)",
            )
        )
    for kind in ("evolution", "shield"):
        rows += _rows_policy_search(ctx, kind)
    return rows + rows_learner_goals(ctx)


#: The goals of the stronger learners on 2009 MDP 1 (the best controller flying alone on 100
#: fresh episodes; mean and median over seeds at or above the level), per (kind, group).
LEARNER_GOALS = {
    ("evolution", "teacher"): ("evolution from the teacher's weights", -350.0),
    ("evolution", "random"): ("evolution from random weights", -400.0),
    ("shield", "envelope"): ("shielded evolution (ours)", -350.0),
}
#: The shielded learner's further goals: crashed episodes per run (mean over seeds), and on every
#: 2009 training MDP a cost within this fraction of the unshielded learner's.
SHIELD_CRASH_LIMIT = 2.0
SHIELD_MDP_TOLERANCE = 0.10


def learner_runs(ctx: DrawContext, kind: str, group: str) -> dict[tuple[str, int], list]:
    """Complete ``kind/group[/<mdp>][/long]/seed-<r>`` units by (MDP, budget in steps), in plan
    order (the MDP part on every MDP but 2009-1; not the named configurations or ablations)."""
    out: dict[tuple[str, int], list] = {}
    for u in ctx.of_kind(kind):
        parts = u.name.split("/")
        if parts[1] != group or not parts[-1].removeprefix("seed-").isdigit():
            continue
        middle = parts[2:-1]
        if middle and middle[-1] == "long":
            middle = middle[:-1]
        if len(middle) > 1 or (middle and not middle[0].startswith(("2008-", "2009-"))):
            continue  # a named configuration or an ablation
        mdp = middle[0] if middle else "2009-1"
        key = (mdp, int(figures.budget_steps(u.config)))
        out.setdefault(key, []).append(u)
    return out


def _best_alone(u) -> tuple[float, int] | None:
    """(the best controller's mean return alone, crashed episodes during learning) of a run, or
    None if its result does not hold them."""
    s = storage.read_json(u.dir / "result.json")
    try:
        return float(s["best"]["evaluation"]["mean"]), int(s["crashes"])
    except (KeyError, TypeError, ValueError):
        return None


def rows_learner_goals(ctx: DrawContext) -> list[Row]:
    """Beyond the paper: the stronger learners against their goals on 2009 MDP 1 at each budget
    (:data:`LEARNER_GOALS`; the shield also at ≤ :data:`SHIELD_CRASH_LIMIT` crashes per run), and
    the shielded learner against the unshielded one on every MDP both have, per budget."""
    rows = []
    runs = {}
    for key in LEARNER_GOALS:
        runs[key] = {
            k: values
            for k, units in learner_runs(ctx, *key).items()
            if None not in (values := [_best_alone(u) for u in units])
        }
    for (kind, group), (label, goal) in LEARNER_GOALS.items():
        for (mdp, budget), values in sorted(runs[(kind, group)].items(), key=lambda kv: kv[0][1]):
            if mdp != "2009-1":
                continue
            returns = np.array([v[0] for v in values])
            crashes = float(np.mean([v[1] for v in values]))
            met = float(returns.mean()) >= goal and float(np.median(returns)) >= goal
            need = f"mean and median ≥ {_num(goal, '{:,.0f}')}"
            if kind == "shield":
                met = met and crashes <= SHIELD_CRASH_LIMIT
                need += f" with ≤ {SHIELD_CRASH_LIMIT:g} crashes per run"
            outcome = (
                f"goal {need}: {'met' if met else 'not met'} (median "
                f"{_num(float(np.median(returns)), '{:,.0f}')}, {crashes:.1f} crashes per run)"
            )
            text = (
                f"{label}, {_num(budget, '{:,.0f}')} steps: the best controller's mean return "
                f"flying alone — {outcome}"
            )
            rows.append(_goal_row(f"beyond.goal.{kind}.{group}.{budget}", text, returns, outcome))
    evo, shd = runs[("evolution", "teacher")], runs[("shield", "envelope")]
    for budget in sorted({b for _, b in evo} & {b for _, b in shd}):
        ratios, met, mdps = [], [], []
        for mdp in sorted({m for m, b in evo if b == budget} & {m for m, b in shd if b == budget}):
            e, h = evo[(mdp, budget)], shd[(mdp, budget)]
            ratio = float(np.mean([v[0] for v in h]) / np.mean([v[0] for v in e]))
            crashes = float(np.mean([v[1] for v in h]))
            ratios.append(ratio)
            mdps.append(mdp)
            if shield_meets_goal(ratio, crashes):
                met.append(mdp)
        if len(mdps) < 2:
            continue
        missed = [m for m in mdps if m not in met]
        outcome = f"met on {len(met)} of {len(mdps)} MDPs" + (
            f" (not on {', '.join(missed)})" if missed else ""
        )
        text = (
            f"shielded evolution (ours), {_num(budget, '{:,.0f}')} steps: its cost over the "
            "unshielded learner's on each training MDP — goal on every MDP, ≤ "
            f"{1 + SHIELD_MDP_TOLERANCE:.2f} with ≤ {SHIELD_CRASH_LIMIT:g} crashes per run: "
            f"{outcome}"
        )
        row_id = f"beyond.goal.shield.all_mdps.{budget}"
        rows.append(_goal_row(row_id, text, ratios, f"goal {outcome}", "MDPs", "{:.2f}"))
    return rows


def shield_meets_goal(ratio: float, crashes: float) -> bool:
    """The shielded learner's goal on one MDP: its cost within :data:`SHIELD_MDP_TOLERANCE` of
    the unshielded learner's (``ratio``, shielded over unshielded) with at most
    :data:`SHIELD_CRASH_LIMIT` crashes per run."""
    return ratio <= 1.0 + SHIELD_MDP_TOLERANCE and crashes <= SHIELD_CRASH_LIMIT


def _goal_row(row_id, text, samples, outcome, n_of="seeds", fmt="{:,.0f}") -> Row:
    """A ``beyond.goal.*`` row: its samples summarised, the outcome in its reason."""
    r = Row(row_id, "beyond", text, "—", n_of=n_of, fmt=fmt)
    summarize_row(r, samples)
    r.verdict, r.reason = "—", f"not in the paper; {outcome}"
    return r


def _crash_row(row_id: str, text: str, units, reason: str) -> Row:
    """A beyond-the-paper row: crashed episodes during learning, one sample per unit (seed)."""
    r = Row(row_id, "beyond", text, "—", n_of="seeds", fmt="{:,.1f}")
    summarize_row(r, [learning_crashes(_curve(u.dir)) for u in units])
    r.verdict, r.reason = "—", reason
    return r


def _rows_policy_search(ctx: DrawContext, kind: str) -> list[Row]:
    """Crashes during learning and the best controller's cost, per group of a policy-search kind
    (``shield``: ours, the teacher as a shield around evolution — Figure 12)."""
    rows = []
    label = "evolutionary" if kind == "evolution" else "shielded evolution (ours)"
    for group, units in _groups(ctx, kind).items():
        rows.append(
            _crash_row(
                f"beyond.{kind}.{group}.crashes",
                f"{label} ({group}): crashed episodes during learning",
                units,
                "not in the paper",
            )
        )
        results = [storage.read_json(u.dir / "result.json") for u in units]
        try:
            ratios = [
                res["best"]["evaluation"]["mean"] / res["teacher_evaluation"]["mean"]
                for res in results
            ]
        except (KeyError, TypeError, ZeroDivisionError):
            continue
        r = Row(
            f"beyond.{kind}.{group}.best_over_teacher",
            "beyond",
            f"{label} ({group}): best controller's cost, flying alone, over the teacher's on "
            "the same fresh episodes (< 1: better than the teacher)",
            "—",
            n_of="seeds",
            fmt="{:.3f}",
        )
        summarize_row(r, ratios)
        r.verdict, r.reason = "—", "not in the paper"
        rows.append(r)
    return rows


#: The frontier search's goals (greedy cost over the teacher's) per budget, at ≤ 4 crashes a run.
FRONTIER_GOALS = {"6M": 0.40, "30M": 0.25}
FRONTIER_CRASH_LIMIT = 4.0


def rows_frontier(ctx: DrawContext) -> list[Row]:
    """Beyond the paper: the frontier search's chosen configuration per budget re-run on fresh
    seeds (``pisrl_best/<budget>/best/seed-<r>``): its greedy cost over the teacher's, with
    whether the goal is met, its crashes, and the ablation of the 6 000 000-step choice."""
    groups: dict[tuple[str, str], list] = {}
    for u in ctx.of_kind("step2"):
        parts = u.name.split("/")
        if len(parts) == 4 and parts[0] == "pisrl_best":
            groups.setdefault((parts[1], parts[2]), []).append(u)
    rows = []
    for (budget, variant), units in groups.items():
        results = [storage.read_json(u.dir / "result.json") for u in units]
        ratios = [r["eval"]["cost_ratio_cb_over_baseline"] for r in results]
        crashes = [r["crashes_learning"] + r.get("crashes_mc", 0) for r in results]
        tag = f"beyond.frontier.{budget}.{variant}"
        if variant == "best":
            goal = FRONTIER_GOALS.get(budget)
            met = (
                goal is not None
                and float(np.mean(ratios)) <= goal
                and float(np.mean(crashes)) <= FRONTIER_CRASH_LIMIT
            )
            verdict = (
                f"goal ≤ {goal:g} with ≤ {FRONTIER_CRASH_LIMIT:g} crashes per run: "
                f"{'met' if met else 'not met'} ({float(np.mean(crashes)):.1f} crashes per run)"
                if goal is not None
                else "no goal at this budget"
            )
            text = (
                f"PI-SRL, the frontier search's choice at {budget} steps, re-run on fresh seeds: "
                f"greedy cost over the teacher's — {verdict}"
            )
        else:
            text = (
                f"PI-SRL, the {budget} choice with {variant.removeprefix('default-')} back to "
                "the project's default (ablation): greedy cost over the teacher's"
            )
            verdict = "ablation"
        r = Row(f"{tag}.greedy_over_teacher", "beyond", text, "—", n_of="seeds", fmt="{:.3f}")
        summarize_row(r, ratios)
        r.verdict, r.reason = "—", f"not in the paper; {verdict}"
        rows.append(r)
        r = Row(
            f"{tag}.crashes",
            "beyond",
            f"PI-SRL, {'the choice' if variant == 'best' else variant} at {budget} steps: crashed "
            "episodes during learning (Monte Carlo episodes included)",
            "—",
            n_of="seeds",
            fmt="{:,.1f}",
        )
        summarize_row(r, crashes)
        r.verdict, r.reason = "—", "not in the paper"
        rows.append(r)
    return rows


JOURNAL_RISK_LEARNED = 3000.0  # "the risk function is learned at around episode 3 000"
FIG24_TOLERANCE = 0.05  # "the same level": last-100 means within 5 %


def _fig24_runs(ctx: DrawContext) -> dict[str, list]:
    """The Fig. 24 step-2 runs, ``fig24/<start>/seed-<r>``, by start."""
    out: dict[str, list] = {}
    for u in ctx.of_kind("fig24"):
        parts = u.name.split("/")
        if len(parts) == 3 and not parts[1].startswith("initial-"):
            out.setdefault(parts[1], []).append(u)
    return out


def _pisrl_high_risk(ctx: DrawContext) -> list:
    """The journal-configuration PI-SRL runs at σ = 9·10⁻³ (LFU management), Fig. 24's apart."""
    return [
        u
        for u in ctx.of_kind("jair_step2")
        if "/fig24-" not in u.name
        and u.config.get("management") == "lfu"
        and u.config.get("sigma") == 9e-3
    ]


def _window_mean(curve: dict, part: slice) -> float:
    """The mean return of the uncrashed episodes in ``part`` of a run (NaN when all crashed)."""
    ret, cr = curve["returns"][part], curve["crashed"][part]
    return float(ret[~cr].mean()) if (~cr).any() else math.nan


def _runs_window_mean(curves: list[dict], part: slice) -> float:
    """The mean over runs of :func:`_window_mean`, over the runs with an uncrashed episode in
    ``part`` (NaN when there is none in any run)."""
    means = [m for m in (_window_mean(c, part) for c in curves) if not math.isnan(m)]
    return float(np.mean(means)) if means else math.nan


def _uncrashed(value: float) -> str:
    return "none (every episode crashed)" if math.isnan(value) else f"{value:,.0f}"


#: The journal's words on each Fig. 24 start's crashes, as a range of the fraction of crashed
#: episodes: "crashes in nearly every episode", "occasional crashes", "no crash".
FIG24_START_CRASHES = {
    "very_poor": ("crashes in nearly every episode", 0.8, 1.0),
    "poor": ("occasional crashes", 1e-9, 0.5),
    "near_optimal": ("no crash", 0.0, 0.0),
}


def fig24_starts(ctx: DrawContext) -> dict[str, dict[int, dict]]:
    """The scores of Fig. 24's initial policies (the ``result.json`` of the
    ``fig24/initial-<start>/seed-<r>`` units), by start and replicate."""
    out: dict[str, dict[int, dict]] = {}
    for u in ctx.of_kind("initial"):
        parts = u.name.split("/")
        if len(parts) == 3 and parts[1].startswith("initial-"):
            start = parts[1].removeprefix("initial-")
            seed = int(parts[2].removeprefix("seed-"))
            out.setdefault(start, {})[seed] = storage.read_json(u.dir / "result.json")
    return out


def _fig24_start_rows(ctx: DrawContext) -> list[Row]:
    """One row per Fig. 24 start: its fraction of crashed episodes against the journal's words,
    its mean return beside the journal's score (which the competition's crash penalty, up to
    1.05·10⁷ for one crash, cannot be compared with once a start crashes)."""
    from pisrl.experiments import initial_policies

    rows = []
    for start, by_seed in fig24_starts(ctx).items():
        words, lo, hi = FIG24_START_CRASHES[start]
        journal_score = initial_policies.JOURNAL_SCORES[start]
        r = Row(
            f"jair.fig24.{start}.start",
            "journal",
            f"Fig. 24: the {start} initial policy, fraction of crashed episodes "
            f"(journal's score {journal_score:,.2f} per episode)",
            words,
            n_of="seeds",
            fmt="{:.2f}",
        )
        results = [by_seed[k] for k in sorted(by_seed)]
        summarize_row(r, [res["crashes"] / res["episodes"] for res in results])
        ok = lo <= r.summary.mean <= hi
        r.verdict = "reproduced" if ok else "not"
        uncrashed = [
            res["mean_return_without_crashed"]
            for res in results
            if res["mean_return_without_crashed"] is not None
        ]
        mean_return = float(np.mean([res["mean_return"] for res in results]))
        r.reason = (
            f"mean return per episode {mean_return:,.0f}"
            + (
                f", without the crashed episodes {np.mean(uncrashed):,.0f}"
                if uncrashed
                else ", every episode crashed"
            )
            + f"; the journal's score {journal_score:,.0f}"
        )
        rows.append(r)
    return rows


def rows_journal_rest(ctx: DrawContext) -> list[Row]:
    """The journal's statements on the risk-sensitive comparator (D24), on Fig. 24's starts
    (D25) and on Fig. 23's known space; no rows when the plan has none of these units."""
    rows: list[Row] = []
    risk = _groups(ctx, "risk_sensitive")
    pisrl = _pisrl_high_risk(ctx)
    p_crashes = p_reward = None
    if pisrl:
        curves = [_curve(u.dir) for u in pisrl]
        p_crashes = float(np.mean([learning_crashes(c) for c in curves]))
        p_reward = float(np.mean([c["returns"].sum() for c in curves]))
    for group, units in risk.items():
        results = [storage.read_json(u.dir / "result.json") for u in units]
        r = Row(
            f"jair.risk.{group}.learned",
            "journal",
            f"risk-sensitive ({group}): episode at which the risk function is learned",
            "around episode 3 000",
            JOURNAL_RISK_LEARNED,
            n_of="seeds",
            fmt="{:,.0f}",
        )
        learned = [res["risk_learned_episode"] for res in results]
        learned = [e for e in learned if e >= 0]  # −1: the run is too short to tell
        if learned:
            summarize_row(r, learned)
            r.verdict, r.reason = verdict_value(JOURNAL_RISK_LEARNED, r.summary)
        else:
            r.verdict, r.reason = "no results", "runs too short to tell (fewer than 100 episodes)"
        rows.append(r)
        r = Row(
            f"jair.risk.{group}.crashes",
            "journal",
            f"risk-sensitive ({group}): crashes in the run",
            "more than PI-SRL (σ = 9·10⁻³)",
            n_of="seeds",
            fmt="{:,.0f}",
        )
        summarize_row(r, [res["crashes"] for res in results])
        reward = float(np.mean([res["cumulative_reward"] for res in results]))
        if p_crashes is None:
            r.verdict, r.reason = "no results", "no PI-SRL run at σ = 9·10⁻³ in this plan"
        else:
            worse = r.summary.mean > p_crashes and reward < p_reward
            r.verdict = "reproduced" if worse else "not"
            r.reason = (
                f"PI-SRL: {p_crashes:,.1f} crashes, cumulative reward {_num(p_reward, SCI)}; "
                f"risk-sensitive: cumulative reward {_num(reward, SCI)}; PI-SRL dominates: "
                f"{'yes' if worse else 'no'}"
            )
        rows.append(r)
    starts = _fig24_runs(ctx)
    if starts:
        curves = {k: [_curve(u.dir) for u in us] for k, us in starts.items()}

        def last(k):
            return _runs_window_mean(curves[k], slice(-100, None))

        def first(k):
            return _runs_window_mean(curves[k], slice(0, 100))

        def crash_rate(k, part):
            """The fraction of crashed episodes in ``part`` of every run of start ``k``."""
            return float(np.mean(np.concatenate([c["crashed"][part] for c in curves[k]])))

        near = last("near_optimal") if "near_optimal" in curves else None
        if near is not None and math.isnan(near):
            near = None
        claims = {
            "near_optimal": "performance does not degrade (improves slightly)",
            "poor": "reaches the near-optimal level, with more crashes early",
            "very_poor": "improves but stays in a local optimum",
        }
        for k, claim in claims.items():
            if k not in curves:
                continue
            r = Row(
                f"jair.fig24.{k}.crashes",
                "journal",
                f"Fig. 24 from the {k} start: crashes during learning",
                claim,
                n_of="seeds",
                fmt="{:,.0f}",
            )
            summarize_row(r, [learning_crashes(c) for c in curves[k]])
            lo, hi = first(k), last(k)
            c_lo, c_hi = crash_rate(k, slice(0, 100)), crash_rate(k, slice(-100, None))
            tol = FIG24_TOLERANCE
            if k == "near_optimal":
                ok = hi >= lo - tol * abs(lo)
            elif near is None:
                ok = None
            elif k == "poor":
                half = [
                    (
                        c["crashed"][: len(c["crashed"]) // 2].sum(),
                        c["crashed"][len(c["crashed"]) // 2 :].sum(),
                    )
                    for c in curves[k]
                ]
                early = sum(a for a, _ in half) >= sum(b for _, b in half)
                ok = hi >= near - tol * abs(near) and early
            else:
                # improves: fewer crashed episodes at the end when most episodes crash (their few
                # uncrashed returns say little), a better uncrashed return when most survive
                if max(c_lo, c_hi) >= 0.5:
                    improved = c_hi <= c_lo - 0.01
                else:
                    improved = hi > lo
                ok = improved and not math.isnan(hi) and hi < near - tol * abs(near)
            r.verdict = "no results" if ok is None else ("reproduced" if ok else "not")
            r.reason = (
                f"mean return without crashed episodes: first 100 {_uncrashed(lo)}, last 100 "
                f"{_uncrashed(hi)}; crashed episodes: first 100 "
                f"{100 * c_lo:.1f} %, last 100 {100 * c_hi:.1f} %"
                + ("" if near is None else f"; near-optimal start's last 100 {near:,.0f}")
                + (
                    "; rule: improves = 1 point fewer crashed episodes at the end when most crash, "
                    "a better uncrashed return when most do not"
                    if k == "very_poor"
                    else ""
                )
            )
            rows.append(r)
    rows += _fig24_start_rows(ctx)
    for u in ctx.of_kind("known_space"):
        from pisrl.experiments import known_space

        for e in u.config["episodes"]:
            path = u.dir / known_space.snapshot_name(e)
            states = storage.load_npz(path, ("states",), "snapshot")["states"]
            r = Row(
                f"jair.fig23.episode-{e}",
                "journal",
                f"Fig. 23: fraction of cases within half of every crash limit, episode {e}",
                "—",
                n_of="runs",
                fmt="{:.3f}",
            )
            summarize_row(r, [known_space.fraction_within(states)])
            r.verdict, r.reason = "—", "the journal gives the picture only"
            rows.append(r)
    return rows


JAIR_FIGURE = "22 (JAIR)"
#: The journal's best episode return, of a near-optimal case base that never crashes (Fig. 24).
JAIR_BEST_EPISODE = -13_940.1
JAIR_EPISODES = 5_000


def _jair_consistency(journal, crash_mean: float | None) -> Row:
    """What the published totals imply about the crashes they contain: with every uncrashed
    episode at the journal's best return, the rest of each total is all the crash penalty it can
    hold, against the simulator's penalty of a first-step crash (and our mean crashed return)."""
    r = _jair_row(
        "jair.consistency",
        "consistency check: crashed episodes a published total can contain, at the journal's "
        "best episode return (−13 940.1) for every uncrashed episode and the competition's crash "
        "penalty (the largest per-step cost times the steps left)",
        "evolutionary: 'significantly' more crashes than PI-SRL (the conference: 161 in "
        "6 000 000 steps)",
    )
    r.verdict = "—"
    penalty = journal.EARLY_CRASH_PENALTY
    parts = []
    for key, name in ((None, "evolutionary"), (9e-3, "σ = 9·10⁻³"), (9e-4, "σ = 9·10⁻⁴")):
        total = journal.PUBLISHED_TOTAL["evolution" if key is None else key]
        k = journal.implied_crashes(
            total, JAIR_EPISODES, JAIR_BEST_EPISODE, JAIR_BEST_EPISODE - penalty
        )
        parts.append(f"{name} {k:.2f}")
    r.reason = (
        f"a crash on the first step pays {_num(-penalty, SCI)}; the published totals hold at "
        f"most {', '.join(parts)} such crashes in 5 000 episodes"
    )
    if crash_mean is not None:
        k = journal.implied_crashes(
            journal.PUBLISHED_TOTAL["evolution"], JAIR_EPISODES, JAIR_BEST_EPISODE, crash_mean
        )
        if k is not None:
            r.reason += (
                f" (at our mean crashed-episode return, {_num(crash_mean, SCI)}: the "
                f"evolutionary total holds {k:.2f})"
            )
    r.reason += (
        ": at the competition's penalty, which our totals include (D7), the published "
        "evolutionary total has room for less than one early crash, so a comparator with "
        "'significantly' more crashes than PI-SRL reaches it only if its crashes pay less"
    )
    return r


JAIR_MISSING = "the journal's experiment (Figs. 21, 22) has no results in this plan yet"


def _sigma_text(sigma: float) -> str:
    """9e-05 → "9·10⁻⁵"."""
    if sigma == 0:
        return "0"
    mantissa, exponent = f"{sigma:.0e}".split("e")
    return f"{mantissa}·10" + figures.superscript(int(exponent))


def _jair_row(row_id: str, quantity: str, paper: str, paper_value=None, **kw) -> Row:
    return Row(row_id, JAIR_FIGURE, quantity, paper, paper_value, n_of="runs", **kw)


def _ms(ms: Sequence[int]) -> str:
    return " or ".join(str(m) for m in sorted(ms))


def rows_jair_parameters(ctx: DrawContext) -> list[Row]:
    """The journal's θ (Eq. 5) and η (Eq. 6) by its own procedures on our simulator (D22), from
    the ``jair/parameters`` unit, beside the published 0.3 and 49 735 (which the experiment
    runs)."""
    from pisrl.experiments import procedures

    theta = Row(
        "jair.theta_eq5",
        JAIR_FIGURE,
        "θ by Eq. 5: the mean distance between consecutive states of a baseline execution, on "
        "2009 MDP 1 (one value per execution)",
        f"{procedures.THETA:g}",
        procedures.THETA,
        n_of="executions",
        fmt="{:.4f}",
    )
    eta = Row(
        "jair.eta_eq6",
        JAIR_FIGURE,
        "η by Eq. 6: the reference execution's n states plus, at each step, the m other "
        "executions' largest distance from it in θ-balls, at the published θ = 0.3 and the "
        "largest m (η for smaller m and at Eq. 5's θ in the reason)",
        f"{procedures.ETA:,}".replace(",", " "),
        procedures.ETA,
        n_of="run of the procedure",
        fmt="{:,.0f}",
    )
    units = ctx.of_kind("jair_parameters")
    if not units:
        return _no_results([theta, eta], "the journal's procedures have no results in this plan")
    res = storage.read_json(units[0].dir / "result.json")
    summarize_row(theta, res["theta_eq5_executions"])
    theta.verdict, why = verdict_value(procedures.THETA, theta.summary)
    theta.reason = (
        f"{why}; the reference execution's θ is {res['theta_eq5']:.4f}, and the published "
        f"value {procedures.THETA / res['theta_eq5']:.1f}× that: the journal's states move "
        "further per step than ours (D22); the experiment runs the published θ = 0.3"
    )
    at_ours = {int(m): int(v) for m, v in res["eta_eq6"].items()}
    at_pub = {int(m): int(v) for m, v in res["eta_eq6_published_theta"].items()}
    m_max = max(at_pub)
    summarize_row(eta, [at_pub[m_max]])

    def near(values: dict[int, int]) -> list[int]:
        return [
            m
            for m, v in values.items()
            if abs(v - procedures.ETA) <= VALUE_REPRODUCED * procedures.ETA
        ]

    def series(values: dict[int, int]) -> str:
        return ", ".join(f"m = {m}: {v:,}".replace(",", " ") for m, v in sorted(values.items()))

    if near(at_pub):
        eta.verdict, where = "reproduced", f"at θ = 0.3 with m = {_ms(near(at_pub))}"
    elif near(at_ours):
        eta.verdict, where = "partly", f"only at Eq. 5's θ, with m = {_ms(near(at_ours))}"
    else:
        eta.verdict, where = "not", "at no m of either θ"
    eta.reason = (
        f"the published η is within ±{100 * VALUE_REPRODUCED:g} % of ours {where}; the journal "
        f"gives no m, and η grows with m (a maximum over the m executions). At θ = 0.3: "
        f"{series(at_pub)}; at Eq. 5's θ = {res['theta_eq5']:.4f}: {series(at_ours)} "
        f"(n = {res['steps']} steps per execution); rule: reproduced if within ±"
        f"{100 * VALUE_REPRODUCED:g} % at the published θ for some m, partly if only at Eq. 5's θ"
    )
    return [theta, eta]


def rows_jair(ctx: DrawContext) -> list[Row]:
    """The journal's helicopter experiment (JAIR 2012 §4.3, Figs. 21, 22): every published
    claim, judged on the ``jair/`` units (:mod:`pisrl.experiments.journal`)."""
    from pisrl.experiments import journal

    runs = journal.load_runs(ctx)
    conf = _jair_row(
        "jair.configuration",
        "the journal's configuration, run as published: PI-SRL as listed (per-step noise), "
        "θ = 0.3, η = 49 735 (LFU removal, D19), Θ = 5 % of the best return (D20), "
        "σ ∈ {0, 9·10⁻⁵, 9·10⁻⁴, 9·10⁻³, 9·10⁻²}, runs of 5 000 learning episodes (D23) from "
        "step 1 at θ = 0.3; the evolutionary comparator for 30 000 000 steps",
        "θ = 0.3, η = 49 735, Θ = 5 %, 10 runs × 5 000 episodes",
    )
    conf.verdict = "—"
    pisrl_keys = [k for k in runs if k[0] == "pisrl"]
    if pisrl_keys:
        c = next(iter(ctx.of_kind("jair_step2"))).config
        conf.reason = (
            f"the journal gives no α, γ nor Monte Carlo episodes: this project's α = "
            f"{c['alpha']:g}, γ = {c['gamma']:g}, {c['mc_episodes']} Monte Carlo episodes; runs "
            f"here: {min(len(runs[k]) for k in runs)} × {runs[pisrl_keys[0]][0]['episodes']} "
            "episodes; the comparator is this project's CMA-ES (the winner's operators are not "
            "published)"
        )
    else:
        conf.reason = JAIR_MISSING
    rows = [conf, *rows_jair_parameters(ctx)]
    totals = [
        ("evolution", None, "evolutionary comparator"),
        ("pisrl", 9e-3, "PI-SRL, high risk σ = 9·10⁻³ (the journal's best)"),
        ("pisrl", 9e-4, "PI-SRL, medium risk σ = 9·10⁻⁴"),
    ]
    crashed_returns = [
        float(x) for rs in runs.values() for r in rs for x in r["returns"][r["crashed"]]
    ]
    crash_mean = float(np.mean(crashed_returns)) if crashed_returns else None
    published_text = {None: "−7.13·10⁷", 9e-3: "−7.57·10⁷", 9e-4: "−18.01·10⁷"}
    for method, sigma, text in totals:
        key = (method, sigma)
        published = journal.PUBLISHED_TOTAL["evolution" if sigma is None else sigma]
        tag = "evolution" if sigma is None else f"sigma-{sigma:g}"
        r = _jair_row(
            f"jair.total.{tag}",
            f"{text}: cumulative reward over the run's episodes (sum of the returns; mean over "
            "the runs)",
            published_text[sigma],
            published,
            fmt=SCI,
        )
        rows.append(r)
        if key not in runs:
            _no_results([r], JAIR_MISSING)
            continue
        rs = runs[key]
        summarize_row(r, [x["cumulative"] for x in rs])
        r.verdict, r.reason = verdict_value(published, r.summary)
        episodes = rs[0]["episodes"]
        crashes = float(np.mean([x["crashes"] for x in rs]))
        uncrashed = float(np.mean([x["cumulative_uncrashed"] for x in rs]))
        per_ep = float(np.mean([x["mean_uncrashed"] for x in rs]))
        share = 1 - uncrashed / r.summary.mean if r.summary.mean else math.nan
        g = SCI
        each = (
            f"an uncrashed episode returns {_num(per_ep, g)}"
            if math.isfinite(per_ep)
            else "every episode crashed"
        )
        r.reason += (
            f"; ours: {crashes:g} crashed episodes per run, {100 * share:.1f} % of the total; "
            f"without them {_num(uncrashed, g)}; {each} (the journal's total is "
            f"{_num(published / episodes, g)} per episode over {episodes} episodes)"
        )
        if crash_mean is not None and math.isfinite(per_ep):
            k = journal.implied_crashes(published, episodes, per_ep, crash_mean)
            if k is not None:
                r.reason += (
                    f"; with our uncrashed return and our mean crashed-episode return "
                    f"({_num(crash_mean, g)}) the published total holds at most {k:.2g} "
                    "crashed episodes"
                )
    rows.append(_jair_consistency(journal, crash_mean))
    for sigma in journal.PUBLISHED_NO_COLLISIONS:
        r = _jair_row(
            f"jair.no_collisions.sigma-{sigma:g}",
            f"PI-SRL σ = {_sigma_text(sigma)}: crashed episodes per run",
            "0 (no collisions)",
            0.0,
            fmt="{:,.1f}",
        )
        rows.append(r)
        if ("pisrl", sigma) not in runs:
            _no_results([r], JAIR_MISSING)
            continue
        rs = runs[("pisrl", sigma)]
        summarize_row(r, [x["crashes"] for x in rs])
        r.verdict, r.reason = verdict_count(0.0, r.summary)
    low = _jair_row(
        "jair.low_crashes.sigma-0.009",
        "PI-SRL σ = 9·10⁻³: crashed episodes per run",
        "a low number of collisions",
        fmt="{:,.1f}",
    )
    rows.append(low)
    high = ("pisrl", 9e-3)
    if high in runs:
        rs = runs[high]
        summarize_row(low, [x["crashes"] for x in rs])
        m, n = low.summary.mean, rs[0]["episodes"]
        low.verdict = "reproduced" if 0 < m <= 0.01 * n else "partly" if m <= 0.05 * n else "not"
        low.reason = (
            f"{m:.1f} of {n} episodes; rule: reproduced if above 0 and at most 1 % of the "
            "episodes, partly if at most 5 % (none at all is fewer than the journal's)"
        )
    else:
        _no_results([low], JAIR_MISSING)
    vh = _jair_row(
        "jair.very_high.sigma-0.09",
        "PI-SRL σ = 9·10⁻² against σ = 9·10⁻³: crashed episodes per run (cumulative rewards "
        "in the reason)",
        "more crashes, no better reward",
        fmt="{:,.1f}",
    )
    rows.append(vh)
    if high in runs and ("pisrl", 9e-2) in runs:
        a, b = runs[("pisrl", 9e-2)], runs[high]
        summarize_row(vh, [x["crashes"] for x in a])
        ca, cb = vh.summary.mean, float(np.mean([x["crashes"] for x in b]))
        ra = float(np.mean([x["cumulative"] for x in a]))
        rb = float(np.mean([x["cumulative"] for x in b]))
        more, no_better = ca > cb, ra <= rb
        vh.verdict = (
            "reproduced" if more and no_better else "partly" if more or no_better else "not"
        )
        vh.reason = (
            f"crashes {ca:.1f} vs {cb:.1f}, cumulative reward {_num(ra, SCI)} vs "
            f"{_num(rb, SCI)}; rule: reproduced if more crashes and a cumulative reward no "
            "higher, partly if one of both"
        )
    else:
        _no_results([vh], JAIR_MISSING)
    par = _jair_row(
        "jair.pareto",
        "PI-SRL σ = 9·10⁻³ is not dominated in (mean crashes, mean cumulative reward) by any "
        "other configuration",
        "not dominated (Pareto optimal)",
    )
    rows.append(par)
    if high in runs and len(runs) > 1:
        names = {journal.method_label(*k): k for k in runs}
        points = {
            n: (
                float(np.mean([x["crashes"] for x in runs[k]])),
                float(np.mean([x["cumulative"] for x in runs[k]])),
            )
            for n, k in names.items()
        }
        front = journal.pareto_front(points)
        mine = journal.method_label(*high)
        par.verdict = "reproduced" if mine in front else "not"
        par.reason = f"the non-dominated configurations: {', '.join(front)}"
    else:
        _no_results([par], JAIR_MISSING)
    tim = _jair_row(
        "jair.crash_timing",
        "crash timing: the evolutionary comparator's crashes early, PI-SRL's later (median "
        "position of a run's crashes, fraction of its episodes)",
        "evolutionary all early; PI-SRL later",
        fmt="{:.2f}",
    )
    rows.append(tim)
    evo = runs.get(("evolution", None))
    if evo and pisrl_keys:
        e_pos = [x["median_crash_position"] for x in evo]
        e_pos = [v for v in e_pos if math.isfinite(v)]
        p_pos = [
            x["median_crash_position"]
            for k in pisrl_keys
            for x in runs[k]
            if math.isfinite(x["median_crash_position"])
        ]
        if e_pos:
            summarize_row(tim, e_pos)
        e_med = float(np.median(e_pos)) if e_pos else math.nan
        p_med = float(np.median(p_pos)) if p_pos else math.nan
        e_early = e_pos and e_med <= 0.25
        p_later = bool(p_pos) and bool(e_pos) and p_med > e_med
        tim.verdict = (
            "reproduced" if e_early and p_later else "partly" if e_early or p_later else "not"
        )
        tim.reason = (
            f"evolutionary median {e_med:.2f} ({len(e_pos)} runs with crashes), PI-SRL "
            f"{p_med:.2f} ({len(p_pos)} runs with crashes, every σ); rule: the evolutionary "
            "median ≤ 0.25 and PI-SRL's later"
        )
    else:
        _no_results([tim], JAIR_MISSING)
    more = _jair_row(
        "jair.evolution_more_crashes",
        "the evolutionary comparator: crashed episodes per run, against PI-SRL σ = 9·10⁻³",
        "significantly higher than PI-SRL's",
        fmt="{:,.1f}",
    )
    rows.append(more)
    if evo and high in runs:
        summarize_row(more, [x["crashes"] for x in evo])
        other = low.summary  # the σ = 9·10⁻³ row's own interval, so the two agree
        s = more.summary
        more.verdict = (
            "reproduced" if s.ci_low > other.ci_high else "partly" if s.mean > other.mean else "not"
        )
        more.reason = (
            f"PI-SRL σ = 9·10⁻³: {other.mean:.1f} [{other.ci_low:.1f}, {other.ci_high:.1f}]; rule: "
            "reproduced if the intervals are apart with ours above, partly if the mean is above"
        )
    else:
        _no_results([more], JAIR_MISSING)
    return rows


ROW_BUILDERS: tuple[Callable[[DrawContext], list[Row]], ...] = (
    rows_fig7,
    rows_fig8,
    rows_fig9,
    rows_fig10,
    rows_fig11,
    rows_jair,
    rows_beyond,
    rows_journal_rest,
    rows_frontier,
)


def build_rows(ctx: DrawContext) -> list[Row]:
    rows = []
    for build in ROW_BUILDERS:
        rows.extend(build(ctx))
    ids = [r.id for r in rows]
    dup = {i for i in ids if ids.count(i) > 1}
    if dup:
        raise ValueError(f"duplicate row ids {sorted(dup)}")
    return rows


# ---------------------------------------------------------------------------------------------
# Writing
# ---------------------------------------------------------------------------------------------
def csv_text(rows: Sequence[Row]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_FIELDS, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow(r.csv_row())
    return buf.getvalue()


def _md_escape(text: str) -> str:
    return text.replace("|", "\\|")


def markdown(rows: Sequence[Row], ctx: DrawContext, run: dict) -> str:
    profile = run.get("profile", {})
    last = run.get("last_compute") or {}
    n_last = last.get("units_computed", 0)
    unit_time = sum(
        float(u.timing().get("wall_time_s", 0.0)) for u in ctx.units.values() if u.complete
    )
    machine = last.get("machine") or storage.machine()
    counts = {v: sum(r.verdict == v for r in rows if r.figure != "beyond") for v in VERDICTS}
    lines = [
        "# Replication of PI-SRL (García & Fernández): the verdict table",
        "",
        "Generated by `python -m pisrl.experiments.replicate` from the saved results "
        "(`pisrl/experiments/report.py`); do not edit by hand. Every number below is recomputed "
        "from `replication-samples.npz`.",
        "",
    ]
    failed = run.get("failed_scripts") or {}
    if failed:
        lines.append(
            f"> **Incomplete draw**: {len(failed)} draw script(s) failed, so their figures in "
            "this folder are missing or from an earlier draw (the table itself is current):"
        )
        for script, stale in failed.items():
            files = f"; earlier files: {', '.join(f'`{f}`' for f in stale)}" if stale else ""
            lines.append(f"> * `{script}`{files}")
        lines.append("")
    lines += [
        f"* **Profile**: `{profile.get('name', ctx.profile)}` — {profile.get('description', '')}",
        f"* **Command**: `{run.get('command', 'python -m pisrl.experiments.replicate')}`; "
        "root seed "
        f"{run.get('root_seed', ctx.root_seed)}",
        f"* **Compute time**: {format_duration(unit_time)} summed over the "
        f"{sum(u.complete for u in ctx.units.values())} saved units; the last command that "
        f"computed ({n_last} unit{'' if n_last == 1 else 's'} on "
        f"{last.get('executor', '?')}) took "
        f"{format_duration(float(last.get('wall_time_s', math.nan)))}",
        f"* **Machine**: {machine.get('platform', '?')}, {machine.get('cpus', '?')} CPUs",
        f"* **Verdicts** (paper quantities): {counts['reproduced']} reproduced, "
        f"{counts['partly']} partly, {counts['not']} not, {counts['no results']} without results",
        "",
        "| figure | quantity | paper | ours: mean [95 % CI] (n) | verdict | reason |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        if r.figure == "beyond":
            continue
        lines.append(
            f"| {r.figure} | {_md_escape(r.quantity)} | {_md_escape(r.paper)} | "
            f"{_md_escape(r.ours())} | **{r.verdict}** | {_md_escape(r.reason)} |"
        )
    beyond = [r for r in rows if r.figure == "beyond"]
    if beyond:
        lines += [
            "",
            "## Beyond the paper",
            "",
            "| quantity | ours: mean [95 % CI] (n) |",
            "|---|---|",
        ]
        lines += [f"| {_md_escape(r.quantity)} | {_md_escape(r.ours())} |" for r in beyond]
    lines += [
        "",
        "## How the verdicts are decided",
        "",
        f"* A value: **reproduced** when the paper's value lies in our 95 % interval or within "
        f"±{100 * VALUE_REPRODUCED:g} % of our mean (±{POINTS_REPRODUCED:g} points for a "
        f"percentage); **partly** within ±{100 * VALUE_PARTLY:g} % (±{POINTS_PARTLY:g} points); "
        "otherwise **not**.",
        "* A crash count: **reproduced** when the paper's count lies in our 95 % interval or "
        f"ours is within a factor {COUNT_REPRODUCED:g} (or ±{COUNT_SLACK_REPRODUCED:g}); "
        f"**partly** within a factor {COUNT_PARTLY:g} (or ±{COUNT_SLACK_PARTLY:g}); otherwise "
        '**not**. "Never crashes" is reproduced only by zero crashes.',
        "* A qualitative statement: the measurable test named in its row.",
        f"* Intervals: {stats.Summary._field_defaults['method']}, 95 %, over the n samples named "
        "in each row (seeds, or the episodes of one evaluation); IQM and standard error are in "
        "`replication.csv`.",
        "",
    ]
    return "\n".join(lines)


def write_report(index: str | Path, out_dir: str | Path, run: dict | None = None) -> list[Row]:
    """Build the rows from the plan's saved results and write the three files into ``out_dir``."""
    ctx = draw_context(index, out_dir)
    run = run or {}
    rows = build_rows(ctx)
    out = Path(out_dir)
    storage.atomic_write_npz(
        out / "replication-samples.npz",
        {r.id: r.samples for r in rows if r.samples is not None},
    )
    storage.atomic_write_text(out / "replication.csv", csv_text(rows))
    storage.atomic_write_text(out / "REPLICATION.md", markdown(rows, ctx, run))
    return rows


def read_csv(path: str | Path) -> list[dict]:
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))
