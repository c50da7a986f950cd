"""The README's headline table: rendered from the committed verdict table, never typed."""

from pathlib import Path

import pytest

from pisrl.experiments.report import headline

ROOT = Path(__file__).resolve().parent.parent
CSV = ROOT / "paper_figures" / "replication.csv"


def row(mean, lo="", hi="", n="10", verdict="—"):
    return {"mean": str(mean), "ci_low": str(lo), "ci_high": str(hi), "n": n, "verdict": verdict}


@pytest.mark.skipif(not CSV.is_file(), reason="paper_figures/ has no table yet")
def test_the_readme_table_is_the_one_rendered_from_paper_figures():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert headline.readme_block(text) == headline.block(headline.read_rows(CSV)), (
        "run `python -m pisrl.experiments.report.headline --write`"
    )


def test_placeholders_print_the_mean_interval_percentage_count_and_journal_style():
    rows = {
        "a": row(-77979.85, -78114.25, -77846.72, n="100", verdict="reproduced"),
        "b": row(0.1312),
        "c": row(-6.62e9, verdict="not"),
    }
    entry = headline.Entry(
        "q", "p", "{a:,.0f} {a|ci:,.0f} ({a|n}); {b|pct:.0f}; {c:sci}; {missing:.1f}"
    )
    out = headline.render(rows, [entry]).splitlines()[-1]
    assert out == (
        "| q | p | −77 980 [−78 114, −77 847] (100); 13 %; −6.62·10⁹; — | reproduced / not |"
    )


def test_the_verdict_says_beyond_the_paper_only_when_no_row_has_one():
    rows = {"a": row(1.0), "b": row(2.0, verdict="partly"), "c": row(3.0, verdict="partly")}
    assert headline.verdict(headline.Entry("q", "p", "{a} {b} {c}"), rows) == "partly"
    assert headline.verdict(headline.Entry("q", "p", "{a}"), rows) == headline.BEYOND
    none = headline.Entry("q", "p", "{x} / {y}")
    assert headline.render(rows, [none]).splitlines()[-1] == f"| q | p | {headline.NOT_DRAWN} | — |"


def test_write_replaces_only_the_block_and_check_sees_a_stale_one(tmp_path):
    csv_path = tmp_path / "replication.csv"
    csv_path.write_text(
        "id,mean,ci_low,ci_high,n,verdict\nfig7.baseline.mean,-1000,-1100,-900,100,reproduced\n",
        encoding="utf-8",
    )
    readme = tmp_path / "README.md"
    readme.write_text(f"before\n\n{headline.BEGIN}\nold\n{headline.END}\n\nafter\n", "utf-8")
    args = ["--csv", str(csv_path), "--readme", str(readme)]
    assert headline.main([*args, "--check"]) == 1
    assert headline.main([*args, "--write"]) == 0
    text = readme.read_text(encoding="utf-8")
    assert text.startswith("before\n\n") and text.endswith("\n\nafter\n")
    assert "| −1 000 [−1 100, −900]; — crashed episodes | reproduced |" in text
    assert headline.main([*args, "--check"]) == 0
    assert headline.main([*args, "--missing"]) == 1
    assert headline.main([*args, "--missing", "--ignore", "*"]) == 0


def test_a_readme_without_the_markers_or_a_missing_table_is_a_clear_error(tmp_path, capsys):
    with pytest.raises(ValueError, match="no headline block"):
        headline.readme_block("# a README\n")
    assert headline.main(["--check", "--csv", str(tmp_path / "none.csv")]) == 2
    assert "no verdict table at" in capsys.readouterr().err
