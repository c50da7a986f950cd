"""The verdict rules of the table, and the row they are applied to.

A :class:`Row` is one quantity of the table: the paper's value beside ours (a
:class:`~pisrl.experiments.stats.Summary` of its samples, with a bootstrap seeded by the row id,
:func:`row_rng`), its verdict and the reason. The rules (the table prints the rule a row used):

* **a value** (a mean return, a ratio; :func:`verdict_value`): *reproduced* when the paper's value
  lies in our 95 % interval or within ±5 % of our mean (±3 points for a percentage); *partly*
  within ±20 % (±10 points); otherwise *not*.
* **a crash count** (:func:`verdict_count`): *reproduced* when the paper's count lies in our 95 %
  interval or ours is within a factor of 2 of it (or ±2 crashes); *partly* within a factor of 10
  (the same order of magnitude; or ±10 crashes); otherwise *not*. "Never crashes" is reproduced
  only by zero crashes.
* **two claims** (:func:`verdict_both`): *reproduced* when both hold, *partly* when one does.
* **a qualitative statement** (Figs. 8–11, the journal's claims): a named, measurable test, stated
  in the row that applies it (:mod:`~pisrl.experiments.report.conference`,
  :mod:`~pisrl.experiments.report.jair`).
* **no results**: the units a row needs have not been computed (:func:`no_results`).

Imports: numpy, :mod:`pisrl.experiments.stats` and :mod:`pisrl.experiments.figures` (number
formats) only.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from pisrl.experiments import figures, stats

REPORT_SEED = 20120601
#: Relative tolerances of :func:`verdict_value`.
VALUE_REPRODUCED, VALUE_PARTLY = 0.05, 0.20
#: Tolerances in percentage points for percentages.
POINTS_REPRODUCED, POINTS_PARTLY = 3.0, 10.0
#: Factors and absolute slack of :func:`verdict_count`.
COUNT_REPRODUCED, COUNT_PARTLY = 2.0, 10.0
COUNT_SLACK_REPRODUCED, COUNT_SLACK_PARTLY = 2.0, 10.0

VERDICTS = ("reproduced", "partly", "not", "no results", "—")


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
        text = num(s.mean, self.fmt)
        if s.n > 1:
            text += f" [{num(s.ci_low, self.fmt)}, {num(s.ci_high, self.fmt)}]"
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


def num(x: float, fmt: str) -> str:
    """``x`` as the table prints it: ``fmt`` (thin spaces for thousands, a true minus) or
    :data:`SCI`; "—" for a missing or non-finite value."""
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


def verdict_both(first, second) -> str:
    """Rule for a statement of two claims (the crash timing: the comparator's crashes early *and*
    PI-SRL's later; the highest risk level: more crashes *and* no better reward): *reproduced*
    when both hold, *partly* when one does, otherwise *not*."""
    if first and second:
        return "reproduced"
    return "partly" if first or second else "not"


def no_results(rows: Sequence[Row], why: str) -> list[Row]:
    for r in rows:
        r.verdict, r.reason = "no results", why
    return list(rows)
