"""The README's headline table, rendered from a drawn ``replication.csv`` — never typed by hand.

Each entry of :data:`ENTRIES` is one line of the table: the quantity, what the paper says (fixed
text), and what we measured as a template over rows of the verdict table. A placeholder names a
row and how to print it:

* ``{row.id:FMT}`` — the row's mean, with a format of :func:`~pisrl.experiments.report.rules.num`
  (``,.0f``, ``.3f``, … or ``sci``);
* ``{row.id|ci:FMT}`` — its 95 % interval, ``[low, high]``;
* ``{row.id|pct:FMT}`` — the mean × 100, followed by `` %``;
* ``{row.id|n}`` — its number of runs, seeds or episodes.

The verdict column joins the distinct verdicts of the rows an entry reads ("beyond the paper"
when none has one). A row the CSV does not have prints "—", and an entry none of whose rows it
has says "not in this draw", so a table drawn before a row existed still renders.

``python -m pisrl.experiments.report.headline --write`` puts the table rendered from
``paper_figures/replication.csv`` between the README's markers (``nox -s figures`` does it after
drawing); ``--check`` exits 1 when they differ (the test suite checks the same); ``--missing``
exits 1 when the CSV lacks a row an entry reads (the smoke pipeline checks its own draw,
``--ignore`` leaving out the rows named after the paper's budgets).

Imports: :mod:`pisrl.experiments.report.rules`, :mod:`pisrl.experiments.storage` and the
standard library.
"""

from __future__ import annotations

import argparse
import csv
import fnmatch
import math
import re
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from pisrl.experiments import storage
from pisrl.experiments.report import rules

BEGIN = (
    "<!-- headline: generated from paper_figures/replication.csv by "
    "`python -m pisrl.experiments.report.headline --write`; do not edit by hand -->"
)
END = "<!-- /headline -->"
BEYOND = "beyond the paper"
NOT_DRAWN = "not in this draw"
_PLACEHOLDER = re.compile(r"\{([A-Za-z0-9_.\-]+)(?:\|(ci|pct|n))?(?::([^{}]*))?\}")


@dataclass(frozen=True)
class Entry:
    """One line of the headline table (the module docstring gives the template's syntax)."""

    quantity: str
    paper: str
    ours: str


ENTRIES: tuple[Entry, ...] = (
    Entry(
        "baseline (teacher), mean return, 100 episodes",
        "−78 035.93, no crash",
        "{fig7.baseline.mean:,.0f} {fig7.baseline.mean|ci:,.0f}; "
        "{fig7.baseline.crashes:.0f} crashed episodes",
    ),
    Entry(
        "step-1 case base (θ = 0.141), mean return",
        "−85 130.11, no crash",
        "{fig7.case_base.mean:,.0f} {fig7.case_base.mean|ci:,.0f} ({fig7.case_base.mean|n} "
        "seeds); {fig7.case_base.crashes:.0f} crashed episodes; "
        "{beyond.step1.case_base_teacher_fraction|pct:.0f} of the steps by the teacher",
    ),
    Entry(
        "pure case base, no teacher fallback",
        "—",
        "{beyond.step1.pure_crashed:.0f} of 100 episodes crash (mean of "
        "{beyond.step1.pure_crashed|n} seeds)",
    ),
    Entry(
        "PI-SRL crashes during learning (5 000 episodes), per run",
        "mean 4",
        "literal {fig10.step2.literal.crashes:.1f}, variant D9 + D10 "
        "{fig10.step2.variant.crashes:.1f} ({fig10.step2.literal.crashes|n} seeds each)",
    ),
    Entry(
        "PI-SRL without the safety function: crashed episodes per run, of 5 000",
        "—",
        "literal {fig10.step2.literal-nosafety.crashes:,.0f}, variant "
        "{fig10.step2.variant-nosafety.crashes:,.0f} ({fig10.step2.literal-nosafety.crashes|n} "
        "seeds each)",
    ),
    Entry(
        "PI-SRL greedy policy after step 2, cost over the teacher's",
        "—",
        "literal {beyond.step2.literal.greedy_over_teacher:.3f} "
        "{beyond.step2.literal.greedy_over_teacher|ci:.3f}, variant "
        "{beyond.step2.variant.greedy_over_teacher:.3f} "
        "{beyond.step2.variant.greedy_over_teacher|ci:.3f}",
    ),
    Entry(
        "evolutionary crashes during learning (30 000 000 steps), per run",
        "mean 161, all early",
        "from the teacher {fig10.evolution.teacher.crashes:,.1f} "
        "{fig10.evolution.teacher.crashes|ci:,.1f}, from random weights "
        "{fig10.evolution.random.crashes:,.0f} {fig10.evolution.random.crashes|ci:,.0f}; "
        "median position of a run's crashes {fig10.evolution.teacher.crash_position:.3f} / "
        "{fig10.evolution.random.crash_position:.4f} of its steps",
    ),
    Entry(
        "final returns of both methods",
        "similar",
        "evolution from the teacher {fig10.evolution.teacher.final_return:,.0f}, PI-SRL "
        "{fig10.step2.literal.final_return:,.0f}: "
        "{fig10.compare.literal.teacher.final_return:,.0f} × apart",
    ),
    Entry(
        "journal: crashes per run at σ = 0, 9·10⁻⁵, 9·10⁻⁴ (5 000 episodes)",
        "none",
        "{jair.no_collisions.sigma-0:.1f}, {jair.no_collisions.sigma-9e-05:.1f}, "
        "{jair.no_collisions.sigma-0.0009:.1f} ({jair.no_collisions.sigma-0|n} runs each)",
    ),
    Entry(
        "journal: crashes per run at σ = 9·10⁻³",
        "“a low number”",
        "{jair.low_crashes.sigma-0.009:.1f} {jair.low_crashes.sigma-0.009|ci:.1f}",
    ),
    Entry(
        "journal: crashes per run at σ = 9·10⁻² / of the comparator",
        "more, no better reward / significantly more than PI-SRL, early",
        "{jair.very_high.sigma-0.09:,.0f} / {jair.evolution_more_crashes:,.0f}; the "
        "comparator's crashes at a median {jair.crash_timing:.2f} of its run",
    ),
    Entry(
        "journal: cumulative rewards, comparator / σ = 9·10⁻³ / σ = 9·10⁻⁴",
        "−7.13·10⁷ / −7.57·10⁷ / −18.01·10⁷",
        "{jair.total.evolution:sci} / {jair.total.sigma-0.009:sci} / {jair.total.sigma-0.0009:sci}",
    ),
    Entry(
        "journal: θ by Eq. 5, η by Eq. 6 (at θ = 0.3)",
        "0.3, 49 735",
        "{jair.theta_eq5:.3f}; {jair.eta_eq6:,.0f}",
    ),
    Entry(
        "journal: risk-sensitive comparator, episode its risk function is learned (ξ = 0) / "
        "crashed episodes per run",
        "~3 000 / more than PI-SRL",
        "{jair.risk.xi-0.learned:,.0f} / {jair.risk.xi-0.crashes:,.0f} of 5 000",
    ),
    Entry(
        "journal Fig. 24: PI-SRL's crashes per run from a near-optimal / poor / very poor start",
        "keeps its level / reaches the near-optimal level / improves",
        "{jair.fig24.near_optimal.crashes:.1f} / {jair.fig24.poor.crashes:,.0f} / "
        "{jair.fig24.very_poor.crashes:,.0f}",
    ),
    Entry(
        "shielded evolution (ours): crashes per run; best controller's return at 6 000 000 / "
        "30 000 000 steps",
        "—",
        "{beyond.shield.envelope.crashes:.1f}; {beyond.goal.shield.envelope.6000000:,.0f} / "
        "{beyond.goal.shield.envelope.30000000:,.0f}",
    ),
    Entry(
        "PI-SRL's safe frontier (ours): the search's choice re-run, greedy cost over the "
        "teacher's at 6 000 000 / 30 000 000 steps",
        "—",
        "{beyond.frontier.6M.best.greedy_over_teacher:.3f} "
        "{beyond.frontier.6M.best.greedy_over_teacher|ci:.3f} / "
        "{beyond.frontier.30M.best.greedy_over_teacher:.3f}; crashes per run while learning "
        "{beyond.frontier.6M.best.crashes:,.1f} / {beyond.frontier.30M.best.crashes:,.1f}, in "
        "the final case base's 100 greedy episodes {beyond.frontier.6M.best.greedy_crashes:,.1f} "
        "/ {beyond.frontier.30M.best.greedy_crashes:,.1f}",
    ),
    Entry(
        "the generalized task (ours): crashed episodes per run (of 500) flown without learning "
        "on 50 sampled winds, teacher / PI-SRL as listed / the frontier's 6M choice / evolution "
        "from the teacher",
        "—",
        "{beyond.generalized.transfer.teacher.crashes:,.1f} / "
        "{beyond.generalized.transfer.pisrl-literal.crashes:,.1f} / "
        "{beyond.generalized.transfer.pisrl-best-6M.crashes:,.1f} / "
        "{beyond.generalized.transfer.evolution-teacher.crashes:,.1f}",
    ),
    Entry(
        "the generalized task (ours): crashes per run while learning on sampled winds, PI-SRL "
        "/ evolution / shield",
        "—",
        "{beyond.generalized.learn.pisrl.crashes:,.1f} / "
        "{beyond.generalized.learn.evolution.crashes:,.1f} / "
        "{beyond.generalized.learn.shield.crashes:,.1f}",
    ),
)


def read_rows(path: str | Path) -> dict[str, dict[str, str]]:
    """The rows of a ``replication.csv`` by id."""
    with open(path, encoding="utf-8", newline="") as f:
        return {r["id"]: r for r in csv.DictReader(f)}


def _float(text: str | None) -> float | None:
    try:
        x = float(text) if text not in (None, "") else None
    except ValueError:
        return None
    return x if x is not None and math.isfinite(x) else None


def _fill(match: re.Match, rows: Mapping[str, Mapping[str, str]]) -> str:
    row_id, what, fmt = match.group(1), match.group(2), match.group(3)
    row = rows.get(row_id)
    if row is None:
        return "—"
    if what == "n":
        return row.get("n") or "—"
    spec = rules.SCI if fmt == rules.SCI else "{:" + (fmt or ",.3g") + "}"
    if what == "ci":
        lo, hi = _float(row.get("ci_low")), _float(row.get("ci_high"))
        return f"[{rules.num(lo, spec)}, {rules.num(hi, spec)}]"
    mean = _float(row.get("mean"))
    if what == "pct":
        return "—" if mean is None else f"{rules.num(100.0 * mean, spec)} %"
    return rules.num(mean, spec)


def row_ids(entry: Entry) -> list[str]:
    """The rows an entry reads, in order, each once."""
    return list(dict.fromkeys(m.group(1) for m in _PLACEHOLDER.finditer(entry.ours)))


def verdict(entry: Entry, rows: Mapping[str, Mapping[str, str]]) -> str:
    """The distinct verdicts of the rows an entry reads, joined by " / " ("beyond the paper"
    when none of them has one)."""
    found = [(rows[i].get("verdict") or "").strip() for i in row_ids(entry) if i in rows]
    verdicts = [v for v in found if v and v != "—"]
    return " / ".join(dict.fromkeys(verdicts)) or (BEYOND if found else "—")


def render(rows: Mapping[str, Mapping[str, str]], entries: Sequence[Entry] = ENTRIES) -> str:
    """The headline table in Markdown, from the rows of a ``replication.csv``."""
    lines = ["| quantity | paper | ours | verdict |", "| --- | --- | --- | --- |"]
    for e in entries:
        if any(i in rows for i in row_ids(e)):
            ours = _PLACEHOLDER.sub(lambda m: _fill(m, rows), e.ours)
        else:
            ours = NOT_DRAWN
        lines.append(f"| {e.quantity} | {e.paper} | {ours} | {verdict(e, rows)} |")
    return "\n".join(lines) + "\n"


def block(rows: Mapping[str, Mapping[str, str]]) -> str:
    """The README's block: the markers around the rendered table."""
    return f"{BEGIN}\n{render(rows)}{END}"


def readme_block(text: str) -> str:
    """The headline block of a README's text; a clear error when it has none."""
    start, stop = text.find(BEGIN), text.find(END)
    if start < 0 or stop < start:
        raise ValueError(f"the README has no headline block (the markers {BEGIN!r} … {END!r})")
    return text[start : stop + len(END)]


def main(argv: Sequence[str] | None = None) -> int:
    """Check or rewrite the README's headline table; the exit status."""
    p = argparse.ArgumentParser(
        prog="python -m pisrl.experiments.report.headline", description=__doc__.splitlines()[0]
    )
    # Paths from the repository root, where the pipeline runs too.
    p.add_argument("--csv", type=Path, default=Path("paper_figures") / "replication.csv")
    p.add_argument("--readme", type=Path, default=Path("README.md"))
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--write", action="store_true", help="rewrite the README's block")
    mode.add_argument("--check", action="store_true", help="exit 1 when the block is stale")
    mode.add_argument(
        "--missing", action="store_true", help="exit 1 when the CSV lacks a row an entry reads"
    )
    p.add_argument(
        "--ignore",
        action="append",
        default=[],
        metavar="GLOB",
        help="with --missing: row ids not to require (repeatable)",
    )
    opts = p.parse_args(argv)
    try:
        return _run(opts)
    except (OSError, ValueError) as err:
        print(f"headline: {err}", file=sys.stderr)
        return 2


def _run(opts: argparse.Namespace) -> int:
    """:func:`main` once its arguments are parsed."""
    if not opts.csv.is_file():
        raise FileNotFoundError(f"no verdict table at {opts.csv}; draw it first (nox -s figures)")
    rows = read_rows(opts.csv)
    if opts.missing:
        wanted = dict.fromkeys(i for e in ENTRIES for i in row_ids(e))
        absent = [
            i
            for i in wanted
            if i not in rows and not any(fnmatch.fnmatchcase(i, g) for g in opts.ignore)
        ]
        for i in absent:
            print(f"{opts.csv}: no row {i!r}, which the README's headline table reads")
        return 1 if absent else 0
    new = block(rows)
    if not (opts.write or opts.check):
        print(new)
        return 0
    text = opts.readme.read_text(encoding="utf-8")
    old = readme_block(text)
    if opts.check:
        if old != new:
            print(f"{opts.readme}: the headline table is not {opts.csv}'s; run with --write")
            return 1
        return 0
    if old != new:
        storage.atomic_write_text(opts.readme, text.replace(old, new))
    return 0


if __name__ == "__main__":
    sys.exit(main())
