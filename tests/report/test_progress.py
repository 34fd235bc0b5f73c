"""Progress: one bar per stage, whose total is known when it starts and whose count matches what
the stage writes (units prepared, cells in cells.jsonl; the note says how many rows they make)."""

from __future__ import annotations

import json

import pandas as pd
import pytest

from mes_bench.bench import runner
from mes_bench.bench.config import RunConfig
from mes_bench.generate import generate_instance
from mes_bench.partition import split
from mes_bench.progress import Progress


def test_counts_follow_start_and_advance():
    p = Progress(enabled=False)
    with p:
        p.start("tables", 2)
        p.advance("a")
        p.advance("b")
        p.start("cells", 3, note="-> 1 rows")
        p.advance()
    assert p.counts == {"tables": [2, 2], "cells": [1, 3]}
    with pytest.raises(ValueError, match="total must be >= 0"):
        Progress(enabled=False).start("x", -1)


def test_a_partitioned_run_counts_units_and_cells_as_written(tmp_path, monkeypatch):
    inst = None
    for seed in range(40):  # a small team that splits into at least two groups with sensors
        cand = generate_instance(3, 5, 2, seed=seed, side=30.0, comm_range=12.0, name="split")
        if sum(1 for g in split(cand, boundary_cells=None).groups if g.instance is not None) >= 2:
            inst = cand
            break
    assert inst is not None
    f = tmp_path / "split.json"
    f.write_text(inst.to_json(), encoding="utf-8")
    bars: list[Progress] = []

    class Recording(Progress):
        def __init__(self, enabled=True):
            super().__init__(enabled=False)
            bars.append(self)

    notes = {}
    real_start = Progress.start

    def start(self, label, total, note=""):
        notes[label] = note
        real_start(self, label, total, note)

    monkeypatch.setattr(runner, "Progress", Recording)
    monkeypatch.setattr(Recording, "start", start)
    config = RunConfig(solvers=["brute-force", "greedy"], planner="turn-line", figures=False, use_cache=False, partition="both")
    out = tmp_path / "run"
    runner.run([f], config, out, progress=False)
    (bar,) = bars
    groups = sum(1 for g in split(inst, boundary_cells=None).groups if g.instance is not None)
    stage = next(k for k in bar.counts if k != "cells")
    assert bar.counts[stage] == [groups + 1, groups + 1]  # the whole team and each group: units, not instances
    assert notes[stage] == "teams + groups of 1 inst."
    written = (out / "cells.jsonl").read_text(encoding="utf-8").splitlines()
    assert bar.counts["cells"] == [len(written), len(written)] == [2 * (groups + 1)] * 2  # two solvers
    rows = pd.read_csv(out / "results.csv")
    assert len(rows) == 2 * 2  # per solver: team row, partition row
    # and what the cells' budgets add up to: every cell 60 s, one at a time
    assert notes["cells"] == f"-> {len(rows)} rows; time budgets add up to {len(written) * 60 / 60:.1f} min"
    assert all(json.loads(line) for line in written)
