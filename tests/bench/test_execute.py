"""Parallel and distributed runs, resuming, and partitioned teams, end to end."""

from __future__ import annotations

import json

import pandas as pd
import pytest

from mes_bench.fileio import atomic_write_text
from mes_bench.generate import generate_instance
from mes_bench.bench.config import RunConfig
from mes_bench.bench.runner import run
from mes_bench.report.run import write_report
from tests.helpers import PAPER

SAME = ["instance", "solver", "seed", "status", "energy_j", "acceptable", "gap", "iterations", "routes"]
SOLVERS = ["milp", "greedy", "jsfp-marden", "coalition-br"]


def results(out) -> pd.DataFrame:
    return pd.read_csv(out / "results.csv")[SAME]


def config(**kw) -> RunConfig:
    return RunConfig(solvers=SOLVERS, seeds=2, time_limit_s=60, figures=False, **kw)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("ref")
    run([PAPER], config(), out, progress=False)
    return results(out)


@pytest.mark.slow
def test_worker_processes_give_the_same_table(tmp_path, reference):
    run([PAPER], config(jobs=2), tmp_path, progress=False)
    write_report(tmp_path)
    pd.testing.assert_frame_equal(results(tmp_path), reference)
    assert (pd.read_csv(tmp_path / "results.csv")["workers"] == 2).all()
    assert "measured in parallel" in (tmp_path / "report.md").read_text()


def test_dask_local_cluster_gives_the_same_table(tmp_path, reference):
    distributed = pytest.importorskip("dask.distributed")
    # threads: the scheduler and client path is what is under test (pickling to worker processes
    # is the worker-process test's); two worker processes importing the stack cost a minute of CI
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        run([PAPER], config(scheduler=client), tmp_path, progress=False)
    pd.testing.assert_frame_equal(results(tmp_path), reference)


def test_an_interrupted_run_resumes_and_equals_an_uninterrupted_one(tmp_path, reference, monkeypatch):
    import mes_bench.bench.execute as execute

    real = execute._job
    calls = {"n": 0}

    def flaky(*args):
        calls["n"] += 1
        if calls["n"] > 5:
            raise KeyboardInterrupt
        return real(*args)

    monkeypatch.setattr(execute, "_job", flaky)
    with pytest.raises(KeyboardInterrupt):
        run([PAPER], config(), tmp_path, progress=False)
    assert not (tmp_path / "results.csv").exists()
    done = (tmp_path / "cells.jsonl").read_text().splitlines()
    assert len(done) == 5
    # a torn last line (killed mid-write) is ignored, not fatal
    with open(tmp_path / "cells.jsonl", "a") as f:
        f.write('{"instance": "cas')
    monkeypatch.setattr(execute, "_job", real)
    calls["n"] = 0
    run([PAPER], config(), tmp_path, progress=False)
    pd.testing.assert_frame_equal(results(tmp_path), reference)
    df = pd.read_csv(tmp_path / "results.csv")
    assert df["resumed"].sum() == 5
    # a third run reuses everything and runs nothing
    monkeypatch.setattr(execute, "_job", lambda *a: (_ for _ in ()).throw(AssertionError("ran a cell")))
    run([PAPER], config(), tmp_path, progress=False)
    assert pd.read_csv(tmp_path / "results.csv")["resumed"].all()
    # --fresh discards them
    monkeypatch.setattr(execute, "_job", real)
    run([PAPER], config(), tmp_path, progress=False, fresh=True)
    assert not pd.read_csv(tmp_path / "results.csv")["resumed"].any()


def test_changed_options_are_not_reused(tmp_path):
    run([PAPER / "case1.json"], RunConfig(solvers=["jsfp-marden"], figures=False), tmp_path, progress=False)
    run([PAPER / "case1.json"], RunConfig(solvers=["jsfp-marden"], solver_options={"utility": "paper"},
                                          figures=False), tmp_path, progress=False)
    df = pd.read_csv(tmp_path / "results.csv")
    assert bool(df.loc[df["solver"] == "milp", "resumed"].iloc[0])  # the reference: same identity
    assert not bool(df.loc[df["solver"] == "jsfp-marden", "resumed"].iloc[0])
    assert json.loads(df.loc[df["solver"] == "jsfp-marden", "options"].iloc[0])["utility"] == "paper"


@pytest.mark.slow
def test_partitioned_team_rows_add_up(tmp_path):
    inst = generate_instance(8, 16, 3, seed=4, comm_range=8.0, name="split8")
    path = tmp_path / "split8.json"
    atomic_write_text(path, inst.to_json())
    out = tmp_path / "out"
    # turn-line: the bookkeeping under test does not depend on the planner, and its tables are instant
    run([path], RunConfig(solvers=["milp", "greedy"], figures=True, planner="turn-line"), out,
        progress=False)  # voronoi: the default
    write_report(out)
    team = pd.read_csv(out / "results.csv")
    groups = pd.read_csv(out / "groups.csv")
    assert team["groups"].iloc[0] == groups["group"].nunique() > 1
    for solver in ("milp", "greedy"):
        t = team[team["solver"] == solver].iloc[0]
        g = groups[groups["solver"] == solver]
        assert t["energy_j"] == pytest.approx(g["energy_j"].sum(), rel=1e-12)
        assert bool(t["acceptable"])
        routes = json.loads(t["routes"])
        assert set(routes) == set(inst.robot_ids)
        assert sorted(s for r in routes.values() for s in r) == sorted(inst.sensor_ids)
    assert team.loc[team["solver"] == "milp", "gap"].iloc[0] == 0
    text = (out / "report.md").read_text()
    assert "communication groups (cliques: every two robots of a group in range" in text and "_groups.png" in text
    # with --partition none the same instance is one problem (and no worse: groups only restrict it)
    run([path], RunConfig(solvers=["milp"], partition="none", figures=False, planner="turn-line"), tmp_path / "whole",
        progress=False)
    whole = pd.read_csv(tmp_path / "whole" / "results.csv")
    assert whole["groups"].iloc[0] == 1
    assert whole["energy_j"].iloc[0] <= team.loc[team["solver"] == "milp", "energy_j"].iloc[0] + 1e-9
    # --groups component: the groups are the graph's connected components, and the report says so
    from mes_bench.partition import communication_graph, connected_groups

    comps = connected_groups(communication_graph(inst))
    run([path], RunConfig(solvers=["milp"], groups="component", figures=False, planner="turn-line"),
        tmp_path / "comp", progress=False)
    write_report(tmp_path / "comp")
    cg = pd.read_csv(tmp_path / "comp" / "groups.csv")
    ct = pd.read_csv(tmp_path / "comp" / "results.csv")
    assert ct["groups"].iloc[0] == len(comps)
    assert ct["energy_j"].iloc[0] == pytest.approx(cg["energy_j"].sum(), rel=1e-12)
    assert whole["energy_j"].iloc[0] <= ct["energy_j"].iloc[0] + 1e-9
    assert "connected components: robots that reach each other" in (tmp_path / "comp" / "report.md").read_text()

