"""reports/README.md stays true: every committed markdown report states its own command and
commit in its first lines, and the README's table lists it."""

from __future__ import annotations

import re

from tests.helpers import REPO

REPORTS = REPO / "reports"
HEADER_LINES = 6


def committed_reports() -> list:
    ignored = {"runs"}
    return sorted(p for p in REPORTS.rglob("*.md")
                  if p.name != "README.md" and not (set(p.relative_to(REPORTS).parts) & ignored)
                  and "cells" not in p.relative_to(REPORTS).parts)


def test_every_committed_report_states_its_command_and_commit():
    reports = committed_reports()
    assert reports  # the paper's reproduction at least
    for p in reports:
        head = "\n".join(p.read_text(encoding="utf-8").splitlines()[:HEADER_LINES])
        # a command: the CLI, pytest, or one of the committed measurement scripts (scripts/*.py)
        command = re.search(r"`(mes-bench|pytest) [^`]+`", head) or re.search(r"`python (scripts/\w+\.py)[^`]*`", head)
        assert command, f"{p}: no command in its first {HEADER_LINES} lines"
        if command.group(1).startswith("scripts/"):
            assert (REPORTS.parent / command.group(1)).is_file(), f"{p}: names a script the repository has not"
        assert re.search(r"commit `[0-9a-f]{7,40}`", head), f"{p}: no commit in its first {HEADER_LINES} lines"


def test_the_readme_lists_every_committed_report():
    readme = (REPORTS / "README.md").read_text(encoding="utf-8")
    listed = set(re.findall(r"^\| `([^`]+\.md)`", readme, flags=re.M))
    assert listed == {p.relative_to(REPORTS).as_posix() for p in committed_reports()}
