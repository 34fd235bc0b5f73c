"""The README's headline table is what the committed reports give, and the README stays a guide."""

from __future__ import annotations

from pathlib import Path

import pytest

from mes_bench.report.headline import HeadlineError, Report, headline_table, readme_section, with_headline

ROOT = Path(__file__).resolve().parents[1]


def test_the_readme_headline_table_is_the_committed_reports():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    section = readme_section(readme)
    assert section is not None, "README.md has no headline section"
    assert section == headline_table(ROOT), "stale: run python scripts/readme_headline.py"


def test_the_readme_is_at_most_250_lines():
    assert len((ROOT / "README.md").read_text(encoding="utf-8").splitlines()) <= 250


REPORT = """# A report

- 1-120 sensors proven optimal: 3 of 4 (missed: `x` 1.00%)

## Median and worst gap over instances, by budget

Some text.

| solver | kind | 1 s, E / best-known - 1: median / worst / no plan |
|---|---|---|
| `a` | learner | 1.00% / 2.00% / 0 |
| `b` | heuristic | 3.00% / 4.00% / 2 |

### 1. Best response never reaches

The paper: in both cases.

Reproduced under 1 of 4 readings: `paper`.
"""


def test_figures_are_read_where_the_rows_say_and_a_missing_one_is_named():
    r = Report("r.md", REPORT)
    assert r.bullet("1-120 sensors proven optimal") == "3 of 4 (missed: `x` 1.00%)"
    assert r.cell("Median and worst gap", "1 s, E / best-known - 1: median / worst / no plan", solver="b") == "3.00% / 4.00% / 2"
    assert r.cell("Median and worst gap", "kind", solver="a") == "learner"
    assert r.after("1. Best response") == "Reproduced under 1 of 4 readings: `paper`."
    with pytest.raises(HeadlineError, match="r.md.*no row"):
        r.cell("Median and worst gap", "kind", solver="c")
    with pytest.raises(HeadlineError, match="r.md.*no column 'speed'"):
        r.cell("Median and worst gap", "speed", solver="a")
    with pytest.raises(HeadlineError, match="r.md.*no table"):
        r.cell("Nothing here", "kind", solver="a")
    with pytest.raises(HeadlineError, match="r.md.*no bullet"):
        r.bullet("121-250 sensors")


def test_a_report_that_lost_a_figure_stops_the_table_with_its_name(tmp_path):
    for rel in ("reports/library", "reports/anytime", "reports/scale", "reports/paper"):
        (tmp_path / rel).mkdir(parents=True)
        (tmp_path / rel / "report.md").write_text((ROOT / rel / "report.md").read_text(encoding="utf-8"),
                                                  encoding="utf-8")
    assert headline_table(tmp_path) == headline_table(ROOT)
    lib = tmp_path / "reports/library/report.md"
    lib.write_text(lib.read_text(encoding="utf-8").replace("- 121-250 sensors", "- 121-300 sensors"), encoding="utf-8")
    with pytest.raises(HeadlineError, match="reports/library/report.md.*121-250"):
        headline_table(tmp_path)
    (tmp_path / "reports/paper/report.md").unlink()
    lib.write_text((ROOT / "reports/library/report.md").read_text(encoding="utf-8"), encoding="utf-8")
    with pytest.raises(HeadlineError, match="reports/paper/report.md: cannot be read"):
        headline_table(tmp_path)


def test_the_section_is_replaced_between_its_markers_only():
    table = headline_table(ROOT)
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    before, after = readme.split(readme_section(readme))
    stale = before + table.replace("| Does", "| Did", 1) + after
    assert with_headline(stale, table) == readme
    with pytest.raises(HeadlineError, match="no headline section"):
        with_headline("# a README without markers\n", table)
