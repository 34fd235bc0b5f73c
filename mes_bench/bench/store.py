"""The files of a run folder, and what makes a run resumable.

* ``cells.jsonl``: one line per finished cell, appended (and flushed) as cells finish;
* ``traces.jsonl``: each learner cell's per-iteration team energy and acceptability;
* ``results.csv``, ``groups.csv``, ``report.md``, ``figures/``: written at the end.

A cell already in ``cells.jsonl`` with the same identity (:func:`mes_bench.bench.cell.cell_key`)
is not run again. The report files of an earlier run are removed before anything runs, so
a folder never holds a complete-looking table this run did not write.
"""

from __future__ import annotations

import json
from pathlib import Path

from mes_bench.bench.cell import jsonable

REPORT_FILES = ("results.csv", "groups.csv", "report.md")
CELL_FILES = ("cells.jsonl", "traces.jsonl")


def clear_outputs(out_dir: Path, *, cells: bool = False) -> None:
    """Remove an earlier run's report files (and its cell logs if ``cells``)."""
    for name in REPORT_FILES + (CELL_FILES if cells else ()):
        (out_dir / name).unlink(missing_ok=True)
    figs = out_dir / "figures"
    if figs.is_dir():
        for f in figs.glob("*.png"):
            f.unlink()


def read_done(out_dir: Path) -> tuple[dict[str, dict], dict[str, dict]]:
    """Finished rows and traces of earlier runs in ``out_dir``, by cell key (torn last lines skipped)."""
    rows, traces = {}, {}
    for name, target in (("cells.jsonl", rows), ("traces.jsonl", traces)):
        path = out_dir / name
        if not path.exists():
            continue
        for line in path.read_text(encoding="utf-8").splitlines():
            try:
                item = json.loads(line)
            except json.JSONDecodeError:
                continue  # a line cut short by an interruption
            key = item.get("_key")
            if key:
                target[key] = item
    return rows, traces


def _end_with_newline(path: Path) -> None:
    if path.exists() and path.stat().st_size:
        with open(path, "rb+") as f:
            f.seek(-1, 2)
            if f.read(1) != b"\n":
                f.write(b"\n")


class CellLog:
    """Appends finished cells and traces to the run folder's logs (``with CellLog(dir) as log``)."""

    def __init__(self, out_dir: Path):
        self.out_dir = out_dir

    def __enter__(self) -> "CellLog":
        for name in CELL_FILES:  # a line torn by an interruption must not swallow the next one
            _end_with_newline(self.out_dir / name)
        self._cells = open(self.out_dir / "cells.jsonl", "a", encoding="utf-8")
        self._traces = open(self.out_dir / "traces.jsonl", "a", encoding="utf-8")
        return self

    def __exit__(self, *exc) -> None:
        self._cells.close()
        self._traces.close()

    def write_row(self, row: dict) -> None:
        self._cells.write(json.dumps({k: jsonable(v) for k, v in row.items()}) + "\n")
        self._cells.flush()

    def write_trace(self, item: dict) -> None:
        self._traces.write(json.dumps(item) + "\n")
        self._traces.flush()
