"""The README's headline results: a small table whose every figure is read from a committed report.

Each row of :data:`HEADLINE` names a question, the report that answers it and where in that report
the figures are (a bullet line, a table cell under a heading, or the line after a heading). The
table is written into the README between :data:`BEGIN` and :data:`END` by
``python scripts/readme_headline.py``; ``tests/test_readme_headline.py`` fails when the README's
table is not what the committed reports give, so a regenerated report that changes a headline
figure changes the README in the same commit.

A figure that cannot be found (a report renamed, a section or row gone) raises
:class:`HeadlineError` naming the report and what was looked for, never a silent blank.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

BEGIN = "<!-- headline: begin (written by scripts/readme_headline.py from the committed reports) -->"
END = "<!-- headline: end -->"


class HeadlineError(ValueError):
    """A headline figure is not where its row says it is."""


@dataclass(frozen=True)
class Report:
    """One committed markdown report, read once."""

    path: str  # relative to the repository's root
    text: str

    def bullet(self, prefix: str) -> str:
        """The rest of the first bullet line ``- <prefix>...`` (after the prefix and ``: ``)."""
        for line in self.text.splitlines():
            if line.startswith("- " + prefix):
                return line[2 + len(prefix):].lstrip(":").strip()
        raise HeadlineError(f"{self.path}: no bullet line starting with {prefix!r}")

    def after(self, heading: str) -> str:
        """The first non-empty line after a ``#`` heading whose title starts with ``heading``,
        excluding lines that are quotations of the paper (``The paper...``)."""
        lines = self.text.splitlines()
        for n, line in enumerate(lines):
            if line.startswith("#") and line.lstrip("#").strip().startswith(heading):
                for nxt in lines[n + 1:]:
                    s = nxt.strip()
                    if s.startswith("#"):
                        break
                    if s and not s.startswith("The paper"):
                        return s
        raise HeadlineError(f"{self.path}: no text under a heading starting with {heading!r}")

    def cell(self, heading: str, column: str, **where: str) -> str:
        """A cell of the first table under a heading whose title starts with ``heading``: the row whose
        cells in the named columns start with the given values (backticks ignored), in ``column``."""
        header, rows = self._table(heading)
        cols = {c: i for i, c in enumerate(header)}
        for name in (column, *where):
            if name not in cols:
                raise HeadlineError(f"{self.path}: the table under {heading!r} has no column {name!r} "
                                    f"(it has {', '.join(header)})")
        for row in rows:
            if all(_plain(row[cols[k]]).startswith(v) for k, v in where.items()):
                return row[cols[column]]
        raise HeadlineError(f"{self.path}: no row of the table under {heading!r} with {where}")

    def rows(self, heading: str) -> list[dict[str, str]]:
        """The rows of the first table under a heading whose title starts with ``heading``, as dicts."""
        header, rows = self._table(heading)
        return [dict(zip(header, row)) for row in rows]

    def find(self, pattern: str) -> str:
        """The first group of the first match of ``pattern`` in the report."""
        m = re.search(pattern, self.text)
        if m is None:
            raise HeadlineError(f"{self.path}: nothing matches {pattern!r}")
        return m.group(1)

    def _table(self, heading: str) -> tuple[list[str], list[list[str]]]:
        lines = self.text.splitlines()
        for n, line in enumerate(lines):
            if line.startswith("#") and line.lstrip("#").strip().startswith(heading):
                body = []
                for nxt in lines[n + 1:]:
                    if nxt.startswith("#"):
                        break
                    if nxt.startswith("|"):
                        body.append(nxt)
                    elif body:
                        break
                if len(body) >= 2:
                    header = _cells(body[0])
                    return header, [r for r in (_cells(b) for b in body[2:]) if len(r) == len(header)]
        raise HeadlineError(f"{self.path}: no table under a heading starting with {heading!r}")


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def _plain(x: str) -> str:
    return x.replace("`", "").strip()


@dataclass(frozen=True)
class Row:
    question: str
    report: str  # repository-relative path of the report
    answer: Callable[[Report], str]


#: The learners the seed paper names (the anytime and scale reports' ``learner`` rows among them).
PAPER_LEARNERS = ("best-response", "fictitious-play", "geometric-fp-0.3", "geometric-fp-0.1", "geometric-fp-0.05",
                  "jsfp-inertia")
_GAPS = "Median and worst gap over instances"


def _library(r: Report) -> str:
    limit = r.find(r"time limit per cell: ([0-9.]+) s")
    return f"at {float(limit):g} s an instance: " + "; ".join(f"{p}: {r.bullet(p)}" for p in (
        "1-120 sensors proven optimal", "121-250 sensors proven within 0.5%", "251-1000 sensors proven within 2%"))


def _scope(r: Report) -> str:
    n, least = len(r.rows("Per instance")), r.find(r"--min-sensors (\d+)")
    return f"over {n} library instances of {least} sensors and more"


def _best_learner(r: Report) -> tuple[str, ...]:
    """The paper's learner with the lowest median gap at 10 s in the anytime report."""
    rows = {_plain(x["solver"]): x for x in r.rows(_GAPS)}
    have = [s for s in PAPER_LEARNERS if s in rows]
    if not have:
        raise HeadlineError(f"{r.path}: none of the paper's learners ({', '.join(PAPER_LEARNERS)}) under {_GAPS!r}")

    def median(s):
        m = rows[s]["10 s, E / best-known - 1: median / worst / no plan"].split("/")[0].strip().rstrip("%")
        return float(m) if m not in ("-", "") else float("inf")

    return (min(have, key=median),)


def _gaps(solvers: Callable[[Report], tuple[str, ...]] | tuple[str, ...], scope: bool = False) -> Callable[[Report], str]:
    def answer(r: Report) -> str:
        out = []
        for s in (solvers(r) if callable(solvers) else solvers):
            kind = r.cell(_GAPS, "kind", solver=s)
            at = [r.cell(_GAPS, f"{b} s, E / best-known - 1: median / worst / no plan", solver=s)
                  for b in (1, 10)]
            out.append(f"`{s}` ({kind}) {_median_worst(at[0])} at 1 s, {_median_worst(at[1])} at 10 s")
        return "; ".join(out) + (f" ({_scope(r)})" if scope else "")

    return answer


def _median_worst(cell: str) -> str:
    parts = [p.strip() for p in cell.split("/")]
    if len(parts) != 3:
        raise HeadlineError(f"not a 'median / worst / no plan' cell: {cell!r}")
    return f"{parts[0]} / {parts[1]}" + (f" ({parts[2]} without a plan)" if parts[2] != "0" else "")


def _contest(r: Report) -> str:
    head = "Our best heuristic against `pyvrp`"
    return ", ".join(f"{r.cell(head, 'ours better, share', budget=f'{b} s')} at {b} s" for b in (1, 10))


def _learners_at_scale(r: Report) -> str:
    head = "The paper's learners at the largest size"
    rows = r.rows(head)
    largest = max(rows, key=lambda x: int(x["sensors"]))
    m, n = largest["m_max"], largest["sensors"]
    best = [x for x in rows if x["m_max"] == m and x["sensors"] == n and x["learner"].endswith("(best)")]
    if len(best) != 1:
        raise HeadlineError(f"{r.path}: no single '(best)' learner at {n} sensors under {head!r}")
    b = best[0]
    return (f"at {n} sensors (m_max {m}) the best of them is {b['learner'].replace(' (best)', '')}, "
            f"{b['bound gap']} above the bound and {b['speed-up to 1%']} faster than `branch-price` to a "
            f"proven 1%; the closest to the bound there is "
            f"{r.cell('Best solver per size', 'closest to the bound', m_max=m, sensors=n)}")


def _claims(r: Report) -> str:
    titles = ("1. Best response", "2. FP and the GFPs", "3. JSFP needs", "4. In case 2", "5. The learners")
    out = []
    for t in titles:
        line = r.after(t)
        m = re.match(r"Reproduced under (\d+) of (\d+) readings", line)
        if m is None:
            raise HeadlineError(f"{r.path}: under {t!r}, expected 'Reproduced under k of n readings', got {line!r}")
        out.append(f"claim {t[0]} {m.group(1)} of {m.group(2)}")
    return "; ".join(out)


#: The headline rows, in the order of the README's table.
HEADLINE = (
    Row("Does the exact reference (`branch-price`) prove the library?", "reports/library/report.md", _library),
    Row("Our best heuristic at equal budgets: gap E / best-known - 1, median / worst",
        "reports/anytime/report.md", _gaps(("coalition-rr",), scope=True)),
    Row("The practitioners' solvers at the same budgets", "reports/anytime/report.md", _gaps(("pyvrp", "ortools"))),
    Row("The paper's learners at the same budgets (the best of them at 10 s)", "reports/anytime/report.md",
        _gaps(_best_learner)),
    Row("Instances where our best heuristic beats `pyvrp` (exact energies)", "reports/anytime/report.md", _contest),
    Row("The paper's learners at scale: bound gap (E - bound) / E to `branch-price`'s bound", "reports/scale/report.md",
        _learners_at_scale),
    Row("The seed paper's five claims: readings under which each is reproduced", "reports/paper/report.md", _claims),
)


def headline_table(root: Path) -> str:
    """The markdown table (with its markers) from the committed reports under ``root``."""
    cache: dict[str, Report] = {}
    lines = [BEGIN, "", "| question | answer | report |", "|---|---|---|"]
    for row in HEADLINE:
        if row.report not in cache:
            path = root / row.report
            try:
                cache[row.report] = Report(row.report, path.read_text(encoding="utf-8"))
            except OSError as exc:
                raise HeadlineError(f"{row.report}: cannot be read ({exc.strerror or exc})") from None
        answer = row.answer(cache[row.report])
        lines.append(f"| {row.question} | {answer} | [{row.report}]({row.report}) |")
    lines += ["", END]
    return "\n".join(lines)


def readme_section(readme: str) -> str | None:
    """The README's headline section, markers included (``None`` when it has none)."""
    a, b = readme.find(BEGIN), readme.find(END)
    if a < 0 or b < a:
        return None
    return readme[a:b + len(END)]


def with_headline(readme: str, table: str) -> str:
    """The README with its headline section replaced by ``table`` (it must already have the markers)."""
    old = readme_section(readme)
    if old is None:
        raise HeadlineError(f"README.md has no headline section (the line {BEGIN!r} ... {END!r})")
    return readme.replace(old, table)
