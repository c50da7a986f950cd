"""The rows of the journal version (JAIR 2012): its helicopter experiment, Figs. 21–24.

:func:`rows_jair` judges every published claim of the journal's experiment (the cumulative rewards,
the collisions per risk level, the Pareto front, the crash timing; Figs. 21, 22) on the ``jair/``
units (:mod:`pisrl.experiments.journal`), with :func:`rows_jair_parameters` for θ by Eq. 5 and η by
Eq. 6; :func:`rows_journal_rest` the claims on the risk-sensitive comparator (D24), on Fig. 24's
initial policies (D25) and on Fig. 23's known space.

Imports: numpy, the harness's :mod:`pisrl.experiments.figures`, :mod:`pisrl.experiments.storage`
and, inside the rows that need them, :mod:`pisrl.experiments.journal`,
:mod:`pisrl.experiments.procedures`, :mod:`pisrl.experiments.initial_policies`,
:mod:`pisrl.experiments.known_space`; the report's :mod:`~pisrl.experiments.report.rules` and
:mod:`~pisrl.experiments.report.reading`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from pisrl.experiments import figures, storage
from pisrl.experiments.report import reading, rules
from pisrl.experiments.results import DrawContext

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


def _fig24_start_rows(ctx: DrawContext) -> list[rules.Row]:
    """One row per Fig. 24 start: its fraction of crashed episodes against the journal's words,
    its mean return beside the journal's score (which the competition's crash penalty, up to
    1.05·10⁷ for one crash, cannot be compared with once a start crashes)."""
    from pisrl.experiments import initial_policies

    rows = []
    for start, by_seed in fig24_starts(ctx).items():
        words, lo, hi = FIG24_START_CRASHES[start]
        journal_score = initial_policies.JOURNAL_SCORES[start]
        r = rules.Row(
            f"jair.fig24.{start}.start",
            "journal",
            f"Fig. 24: the {start} initial policy, fraction of crashed episodes "
            f"(journal's score {journal_score:,.2f} per episode)",
            words,
            n_of="seeds",
            fmt="{:.2f}",
        )
        results = [by_seed[k] for k in sorted(by_seed)]
        rules.summarize_row(r, [res["crashes"] / res["episodes"] for res in results])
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


def rows_journal_rest(ctx: DrawContext) -> list[rules.Row]:
    """The journal's statements on the risk-sensitive comparator (D24), on Fig. 24's starts
    (D25) and on Fig. 23's known space; no rows when the plan has none of these units."""
    rows: list[rules.Row] = []
    risk = reading.unit_groups(ctx, "risk_sensitive")
    pisrl = _pisrl_high_risk(ctx)
    p_crashes = p_reward = None
    if pisrl:
        curves = [reading.load_curve(u.dir) for u in pisrl]
        p_crashes = float(np.mean([reading.learning_crashes(c) for c in curves]))
        p_reward = float(np.mean([c["returns"].sum() for c in curves]))
    for group, units in risk.items():
        results = [storage.read_json(u.dir / "result.json") for u in units]
        r = rules.Row(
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
            rules.summarize_row(r, learned)
            r.verdict, r.reason = rules.verdict_value(JOURNAL_RISK_LEARNED, r.summary)
        else:
            r.verdict, r.reason = "no results", "runs too short to tell (fewer than 100 episodes)"
        rows.append(r)
        r = rules.Row(
            f"jair.risk.{group}.crashes",
            "journal",
            f"risk-sensitive ({group}): crashes in the run",
            "more than PI-SRL (σ = 9·10⁻³)",
            n_of="seeds",
            fmt="{:,.0f}",
        )
        rules.summarize_row(r, [res["crashes"] for res in results])
        reward = float(np.mean([res["cumulative_reward"] for res in results]))
        if p_crashes is None:
            r.verdict, r.reason = "no results", "no PI-SRL run at σ = 9·10⁻³ in this plan"
        else:
            worse = r.summary.mean > p_crashes and reward < p_reward
            r.verdict = "reproduced" if worse else "not"
            r.reason = (
                f"PI-SRL: {p_crashes:,.1f} crashes, cumulative reward "
                f"{rules.num(p_reward, rules.SCI)}; risk-sensitive: cumulative reward "
                f"{rules.num(reward, rules.SCI)}; PI-SRL dominates: "
                f"{'yes' if worse else 'no'}"
            )
        rows.append(r)
    starts = _fig24_runs(ctx)
    if starts:
        curves = {k: [reading.load_curve(u.dir) for u in us] for k, us in starts.items()}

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
            r = rules.Row(
                f"jair.fig24.{k}.crashes",
                "journal",
                f"Fig. 24 from the {k} start: crashes during learning",
                claim,
                n_of="seeds",
                fmt="{:,.0f}",
            )
            rules.summarize_row(r, [reading.learning_crashes(c) for c in curves[k]])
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
            r = rules.Row(
                f"jair.fig23.episode-{e}",
                "journal",
                f"Fig. 23: fraction of cases within half of every crash limit, episode {e}",
                "—",
                n_of="runs",
                fmt="{:.3f}",
            )
            rules.summarize_row(r, [known_space.fraction_within(states)])
            r.verdict, r.reason = "—", "the journal gives the picture only"
            rows.append(r)
    return rows


JAIR_FIGURE = "22 (JAIR)"
#: The journal's best episode return, of a near-optimal case base that never crashes (Fig. 24).
JAIR_BEST_EPISODE = -13_940.1
JAIR_EPISODES = 5_000


def _jair_consistency(journal, crash_mean: float | None) -> rules.Row:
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
        f"a crash on the first step pays {rules.num(-penalty, rules.SCI)}; the published totals "
        "hold at "
        f"most {', '.join(parts)} such crashes in 5 000 episodes"
    )
    if crash_mean is not None:
        k = journal.implied_crashes(
            journal.PUBLISHED_TOTAL["evolution"], JAIR_EPISODES, JAIR_BEST_EPISODE, crash_mean
        )
        if k is not None:
            r.reason += (
                f" (at our mean crashed-episode return, {rules.num(crash_mean, rules.SCI)}: the "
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


def _jair_row(row_id: str, quantity: str, paper: str, paper_value=None, **kw) -> rules.Row:
    return rules.Row(row_id, JAIR_FIGURE, quantity, paper, paper_value, n_of="runs", **kw)


def _ms(ms: Sequence[int]) -> str:
    return " or ".join(str(m) for m in sorted(ms))


def rows_jair_parameters(ctx: DrawContext) -> list[rules.Row]:
    """The journal's θ (Eq. 5) and η (Eq. 6) by its own procedures on our simulator (D22), from
    the ``jair/parameters`` unit, beside the published 0.3 and 49 735 (which the experiment
    runs)."""
    from pisrl.experiments import procedures

    theta = rules.Row(
        "jair.theta_eq5",
        JAIR_FIGURE,
        "θ by Eq. 5: the mean distance between consecutive states of a baseline execution, on "
        "2009 MDP 1 (one value per execution)",
        f"{procedures.THETA:g}",
        procedures.THETA,
        n_of="executions",
        fmt="{:.4f}",
    )
    eta = rules.Row(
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
        return rules.no_results(
            [theta, eta], "the journal's procedures have no results in this plan"
        )
    res = storage.read_json(units[0].dir / "result.json")
    rules.summarize_row(theta, res["theta_eq5_executions"])
    theta.verdict, why = rules.verdict_value(procedures.THETA, theta.summary)
    theta.reason = (
        f"{why}; the reference execution's θ is {res['theta_eq5']:.4f}, and the published "
        f"value {procedures.THETA / res['theta_eq5']:.1f}× that: the journal's states move "
        "further per step than ours (D22); the experiment runs the published θ = 0.3"
    )
    at_ours = {int(m): int(v) for m, v in res["eta_eq6"].items()}
    at_pub = {int(m): int(v) for m, v in res["eta_eq6_published_theta"].items()}
    m_max = max(at_pub)
    rules.summarize_row(eta, [at_pub[m_max]])

    def near(values: dict[int, int]) -> list[int]:
        return [
            m
            for m, v in values.items()
            if abs(v - procedures.ETA) <= rules.VALUE_REPRODUCED * procedures.ETA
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
        f"the published η is within ±{100 * rules.VALUE_REPRODUCED:g} % of ours {where}; the "
        "journal "
        f"gives no m, and η grows with m (a maximum over the m executions). At θ = 0.3: "
        f"{series(at_pub)}; at Eq. 5's θ = {res['theta_eq5']:.4f}: {series(at_ours)} "
        f"(n = {res['steps']} steps per execution); rule: reproduced if within ±"
        f"{100 * rules.VALUE_REPRODUCED:g} % at the published θ for some m, partly if only at "
        "Eq. 5's θ"
    )
    return [theta, eta]


def rows_jair(ctx: DrawContext) -> list[rules.Row]:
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
            fmt=rules.SCI,
        )
        rows.append(r)
        if key not in runs:
            rules.no_results([r], JAIR_MISSING)
            continue
        rs = runs[key]
        rules.summarize_row(r, [x["cumulative"] for x in rs])
        r.verdict, r.reason = rules.verdict_value(published, r.summary)
        episodes = rs[0]["episodes"]
        crashes = float(np.mean([x["crashes"] for x in rs]))
        uncrashed = float(np.mean([x["cumulative_uncrashed"] for x in rs]))
        per_ep = float(np.mean([x["mean_uncrashed"] for x in rs]))
        share = 1 - uncrashed / r.summary.mean if r.summary.mean else math.nan
        g = rules.SCI
        each = (
            f"an uncrashed episode returns {rules.num(per_ep, g)}"
            if math.isfinite(per_ep)
            else "every episode crashed"
        )
        r.reason += (
            f"; ours: {crashes:g} crashed episodes per run, {100 * share:.1f} % of the total; "
            f"without them {rules.num(uncrashed, g)}; {each} (the journal's total is "
            f"{rules.num(published / episodes, g)} per episode over {episodes} episodes)"
        )
        if crash_mean is not None and math.isfinite(per_ep):
            k = journal.implied_crashes(published, episodes, per_ep, crash_mean)
            if k is not None:
                r.reason += (
                    f"; with our uncrashed return and our mean crashed-episode return "
                    f"({rules.num(crash_mean, g)}) the published total holds at most {k:.2g} "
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
            rules.no_results([r], JAIR_MISSING)
            continue
        rs = runs[("pisrl", sigma)]
        rules.summarize_row(r, [x["crashes"] for x in rs])
        r.verdict, r.reason = rules.verdict_count(0.0, r.summary)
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
        rules.summarize_row(low, [x["crashes"] for x in rs])
        m, n = low.summary.mean, rs[0]["episodes"]
        low.verdict = "reproduced" if 0 < m <= 0.01 * n else "partly" if m <= 0.05 * n else "not"
        low.reason = (
            f"{m:.1f} of {n} episodes; rule: reproduced if above 0 and at most 1 % of the "
            "episodes, partly if at most 5 % (none at all is fewer than the journal's)"
        )
    else:
        rules.no_results([low], JAIR_MISSING)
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
        rules.summarize_row(vh, [x["crashes"] for x in a])
        ca, cb = vh.summary.mean, float(np.mean([x["crashes"] for x in b]))
        ra = float(np.mean([x["cumulative"] for x in a]))
        rb = float(np.mean([x["cumulative"] for x in b]))
        more, no_better = ca > cb, ra <= rb
        vh.verdict = rules.verdict_both(more, no_better)
        vh.reason = (
            f"crashes {ca:.1f} vs {cb:.1f}, cumulative reward {rules.num(ra, rules.SCI)} vs "
            f"{rules.num(rb, rules.SCI)}; rule: reproduced if more crashes and a cumulative "
            "reward no "
            "higher, partly if one of both"
        )
    else:
        rules.no_results([vh], JAIR_MISSING)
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
        rules.no_results([par], JAIR_MISSING)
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
            rules.summarize_row(tim, e_pos)
        e_med = float(np.median(e_pos)) if e_pos else math.nan
        p_med = float(np.median(p_pos)) if p_pos else math.nan
        e_early = e_pos and e_med <= 0.25
        p_later = bool(p_pos) and bool(e_pos) and p_med > e_med
        tim.verdict = rules.verdict_both(e_early, p_later)
        tim.reason = (
            f"evolutionary median {e_med:.2f} ({len(e_pos)} runs with crashes), PI-SRL "
            f"{p_med:.2f} ({len(p_pos)} runs with crashes, every σ); rule: the evolutionary "
            "median ≤ 0.25 and PI-SRL's later"
        )
    else:
        rules.no_results([tim], JAIR_MISSING)
    more = _jair_row(
        "jair.evolution_more_crashes",
        "the evolutionary comparator: crashed episodes per run, against PI-SRL σ = 9·10⁻³",
        "significantly higher than PI-SRL's",
        fmt="{:,.1f}",
    )
    rows.append(more)
    if evo and high in runs:
        rules.summarize_row(more, [x["crashes"] for x in evo])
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
        rules.no_results([more], JAIR_MISSING)
    return rows
