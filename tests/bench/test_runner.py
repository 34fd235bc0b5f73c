"""The runner: solver selection, the cells of a run, and a tiny run that resumes."""

from __future__ import annotations

import json

import pandas as pd
import pytest

from mes_bench.bench.config import RunConfig
from mes_bench.results import relative_gap
from mes_bench.bench.runner import cells_for, resolve_solvers, run
from mes_bench.report.run import write_report
from mes_bench.errors import InputErrors
from mes_bench.fileio import atomic_write_text
from mes_bench.generate import generate_instance


# -- resolve_solvers ---------------------------------------------------------------------------------
@pytest.mark.parametrize("names, expected, added", [
    (["greedy"], ["milp", "greedy"], True),                    # no exact solver: the reference joins
    (["lp-bound", "jsfp-marden"], ["milp", "lp-bound", "jsfp-marden"], True),  # a bound is not exact
    (["greedy", "milp"], ["greedy", "milp"], False),           # order kept
    (["brute-force", "greedy"], ["brute-force", "greedy"], False),
    (["milp-compact"], ["milp-compact"], False),
    (["greedy", "cbba", "greedy", "cbba"], ["milp", "greedy", "cbba"], True),  # duplicates dropped
    (["milp", "milp"], ["milp"], False),
])
def test_resolve_solvers(names, expected, added):
    assert resolve_solvers(names) == (expected, added)


def test_resolve_solvers_rejects_unknown_names_and_names_only_those():
    with pytest.raises(KeyError) as err:
        resolve_solvers(["greedy", "gready", "milpp"])
    msg = str(err.value)
    assert "gready, milpp" in msg and "registered:" in msg
    assert "unknown solver(s) greedy" not in msg


# -- cells_for ---------------------------------------------------------------------------------------
UNITS = [object(), object()]  # cells_for only counts the units


def test_deterministic_solvers_run_one_seed():
    config = RunConfig(solvers=["milp", "greedy", "jsfp-marden", "cbba"], seeds=3, seed0=5)
    expected = []
    for i in (0, 1):
        expected += [(i, "milp", 5), (i, "greedy", 5),
                     (i, "jsfp-marden", 5), (i, "jsfp-marden", 6), (i, "jsfp-marden", 7),
                     (i, "cbba", 5)]  # one CBBA run is deterministic
    assert cells_for(UNITS, config.solvers, config) == expected


def test_cbba_with_restarts_runs_every_seed():
    config = RunConfig(solvers=["cbba", "milp"], seeds=3, seed0=0, solver_options={"restarts": 3})
    assert cells_for(UNITS[:1], config.solvers, config) == [(0, "cbba", 0), (0, "cbba", 1), (0, "cbba", 2),
                                                           (0, "milp", 0)]


def test_one_seed_is_one_cell_per_solver_and_unit():
    config = RunConfig(solvers=["jsfp-marden", "milp"], seeds=1, seed0=9)
    assert cells_for(UNITS, config.solvers, config) == [(0, "jsfp-marden", 9), (0, "milp", 9),
                                                       (1, "jsfp-marden", 9), (1, "milp", 9)]


# -- run ---------------------------------------------------------------------------------------------
@pytest.fixture
def tiny_file(tmp_path):
    path = tmp_path / "tiny.json"
    atomic_write_text(path, generate_instance(2, 3, 2, seed=1, name="tiny").to_json())
    return path


def config(**kw) -> RunConfig:
    return RunConfig(solvers=["greedy", "jsfp-marden"], seeds=2, planner="turn-line", figures=False,
                     time_limit_s=30.0, **kw)


def test_run_writes_its_files_and_a_second_run_resumes_every_cell(tmp_path, tiny_file, monkeypatch):
    out = tmp_path / "out"
    first = run([tiny_file], config(), out, progress=False)
    assert first.reference_added and first.errors == 0
    assert not (out / "report.md").exists()  # the runner never writes the report
    write_report(out)
    for name in ("results.csv", "run.json", "report.md", "cells.jsonl", "traces.jsonl"):
        assert (out / name).is_file(), name
    df = pd.read_csv(out / "results.csv")
    # milp (added) and greedy are deterministic: one seed; jsfp-marden: two
    assert sorted(zip(df["solver"], df["seed"])) == [("greedy", 0), ("jsfp-marden", 0), ("jsfp-marden", 1),
                                                     ("milp", 0)]
    assert not df["resumed"].any()
    cells = [json.loads(line) for line in (out / "cells.jsonl").read_text().splitlines()]
    assert len(cells) == 4 and all(c.get("_key") for c in cells)
    assert "## tiny" in (out / "report.md").read_text()
    # gaps against the MILP's optimum, by the paper's formula
    opt = df.loc[df["solver"] == "milp", "energy_j"].iloc[0]
    for _, r in df[df["acceptable"]].iterrows():
        assert r["gap"] == pytest.approx(float(relative_gap(r["energy_j"], opt)), abs=1e-12)
    assert df.loc[df["solver"] == "milp", "gap"].iloc[0] == 0

    import mes_bench.bench.execute as execute

    monkeypatch.setattr(execute, "_job", lambda *a: (_ for _ in ()).throw(AssertionError("ran a cell")))
    second = run([tiny_file], config(), out, progress=False)
    write_report(out)
    again = pd.read_csv(out / "results.csv")
    assert again["resumed"].all() and len(again) == 4
    cols = ["instance", "solver", "seed", "status", "energy_j", "acceptable", "gap", "routes"]
    pd.testing.assert_frame_equal(again[cols], df[cols])
    assert len((out / "cells.jsonl").read_text().splitlines()) == 4  # nothing appended
    assert "4 cells were reused" in (out / "report.md").read_text()
    assert second.errors == 0


def test_bad_input_writes_nothing(tmp_path, tiny_file):
    bad = tmp_path / "bad.json"
    bad.write_text('{"schema_version": 1, "robots": []}', encoding="utf-8")
    with pytest.raises(InputErrors):
        run([tiny_file, bad], config(), tmp_path / "out1", progress=False)
    with pytest.raises(KeyError, match="no-such-solver"):
        run([tiny_file], RunConfig(solvers=["no-such-solver"], figures=False), tmp_path / "out2", progress=False)
    with pytest.raises(ValueError, match="gamma"):
        run([tiny_file], RunConfig(solvers=["fictitious-play"], solver_options={"gamma": 1.5}, figures=False),
            tmp_path / "out3", progress=False)
    assert not any((tmp_path / d).exists() for d in ("out1", "out2", "out3"))
