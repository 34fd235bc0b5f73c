"""The run folder's store: torn lines, appending after them, and what clear_outputs removes."""

from __future__ import annotations

import json
import math

import numpy as np

from mes_bench.bench.store import CellLog, clear_outputs, read_done


def test_read_done_of_an_empty_folder(tmp_path):
    assert read_done(tmp_path) == ({}, {})


def test_read_done_skips_torn_lines_and_lines_without_a_key(tmp_path):
    (tmp_path / "cells.jsonl").write_text(
        '{"_key": "a", "energy_j": 1.0}\n'
        '{"_key": "b", "energy_j": 2.'            # torn mid-write, then a later run appended
        '{"_key": "c", "energy_j": 3.0}\n'        # (this line is swallowed into the torn one)
        '{"energy_j": 4.0}\n'                      # no key: not a cell
        '\n'
        '{"_key": "d", "energy_j": 5.0}\n'
        '{"_key": "e", "ener', encoding="utf-8")   # torn last line
    (tmp_path / "traces.jsonl").write_text('{"_key": "a", "energy_j": [1, 2]}\n{"_key": "z"', encoding="utf-8")
    rows, traces = read_done(tmp_path)
    assert set(rows) == {"a", "d"}
    assert rows["d"] == {"_key": "d", "energy_j": 5.0}
    assert traces == {"a": {"_key": "a", "energy_j": [1, 2]}}


def test_a_later_line_with_the_same_key_wins(tmp_path):
    (tmp_path / "cells.jsonl").write_text('{"_key": "a", "v": 1}\n{"_key": "a", "v": 2}\n', encoding="utf-8")
    assert read_done(tmp_path)[0]["a"]["v"] == 2


def test_cell_log_appends_whole_lines_after_a_torn_last_line(tmp_path):
    cells, traces = tmp_path / "cells.jsonl", tmp_path / "traces.jsonl"
    cells.write_text('{"_key": "old", "v": 1}\n{"_key": "torn", "v"', encoding="utf-8")
    traces.write_text('{"_key": "old"', encoding="utf-8")
    with CellLog(tmp_path) as log:
        log.write_row({"_key": "new", "energy_j": np.float64(2.5), "n": np.int64(3), "lb": math.nan})
        log.write_trace({"_key": "new", "energy_j": [1.0, 2.0]})
    text = cells.read_text(encoding="utf-8")
    assert text.endswith("\n")
    lines = text.splitlines()
    assert lines[0] == '{"_key": "old", "v": 1}' and lines[1] == '{"_key": "torn", "v"'
    assert json.loads(lines[2]) == {"_key": "new", "energy_j": 2.5, "n": 3, "lb": None}
    assert traces.read_text(encoding="utf-8").splitlines()[1] == '{"_key": "new", "energy_j": [1.0, 2.0]}'
    rows, tr = read_done(tmp_path)
    assert set(rows) == {"old", "new"} and set(tr) == {"new"}


def test_cell_log_creates_the_logs_and_leaves_complete_files_alone(tmp_path):
    with CellLog(tmp_path) as log:
        log.write_row({"_key": "a"})
    assert (tmp_path / "cells.jsonl").read_text(encoding="utf-8") == '{"_key": "a"}\n'
    assert (tmp_path / "traces.jsonl").read_text(encoding="utf-8") == ""
    with CellLog(tmp_path) as log:  # a complete file gets no blank line
        log.write_row({"_key": "b"})
    assert (tmp_path / "cells.jsonl").read_text(encoding="utf-8") == '{"_key": "a"}\n{"_key": "b"}\n'


def test_rows_are_on_disk_before_the_log_is_closed(tmp_path):
    with CellLog(tmp_path) as log:
        log.write_row({"_key": "a"})
        assert set(read_done(tmp_path)[0]) == {"a"}  # flushed: an interruption now loses nothing


def make_outputs(folder):
    for name in ("results.csv", "groups.csv", "report.md", "cells.jsonl", "traces.jsonl", "notes.txt"):
        (folder / name).write_text("x", encoding="utf-8")
    (folder / "figures").mkdir()
    for name in ("a.png", "b_groups.png", "keep.svg"):
        (folder / "figures" / name).write_text("x", encoding="utf-8")


def test_clear_outputs_removes_report_files_and_keeps_cell_logs(tmp_path):
    make_outputs(tmp_path)
    clear_outputs(tmp_path)
    left = {p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*") if p.is_file()}
    assert left == {"cells.jsonl", "traces.jsonl", "notes.txt", "figures/keep.svg"}


def test_clear_outputs_with_cells_removes_the_logs_too(tmp_path):
    make_outputs(tmp_path)
    clear_outputs(tmp_path, cells=True)
    left = {p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*") if p.is_file()}
    assert left == {"notes.txt", "figures/keep.svg"}


def test_clear_outputs_of_an_empty_folder(tmp_path):
    clear_outputs(tmp_path, cells=True)
    assert list(tmp_path.iterdir()) == []
