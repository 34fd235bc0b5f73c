"""The results table: the paper's relative gap, gaps against the best proven optimum, team rows."""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mes_bench.bench.cell import Prepared
from mes_bench.results import RESULT_COLUMNS, add_gaps, finish_table, relative_gap, team_rows
from mes_bench.generate import generate_instance
from mes_bench.partition import split


# -- relative_gap ------------------------------------------------------------------------------------
@pytest.mark.parametrize("x, y, expected", [
    (3.0, 4.0, 0.25),           # |3 - 4| / 4
    (4.0, 3.0, 0.25),           # symmetric
    (110.0, 100.0, 10 / 110),
    (100.0, 100.0, 0.0),
    (0.0, 0.0, 0.0),            # equal values are no gap, even at zero
    (0.0, 2.0, 1.0),
    (493.2 * 1.253, 493.2, 0.253 / 1.253),
])
def test_relative_gap_is_the_papers_delta(x, y, expected):
    assert float(relative_gap(x, y)) == pytest.approx(expected, rel=1e-12, abs=1e-15)


def test_relative_gap_is_elementwise_and_silent():
    x = np.array([3.0, 0.0, 5.0, np.nan, 7.0])
    y = np.array([4.0, 0.0, 5.0, 2.0, np.nan])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        d = relative_gap(x, y)
    np.testing.assert_allclose(d[:3], [0.25, 0.0, 0.0], rtol=0, atol=1e-15)
    assert np.isnan(d[3]) and np.isnan(d[4])  # a missing value has no gap


# -- add_gaps ----------------------------------------------------------------------------------------
def rows_for_gaps() -> pd.DataFrame:
    nan = math.nan
    rows = [
        # instance, solver, kind, status, energy, bound, acceptable
        ("I1", "milp", "exact", "optimal", 100.0, nan, True),
        ("I1", "milp-full", "exact", "optimal", 100.5, nan, True),   # a worse "optimum": not the reference
        ("I1", "brute-force", "exact", "time_limit", 90.0, nan, True),  # not proven: not the reference
        ("I1", "greedy", "heuristic", "done", 110.0, nan, True),
        ("I1", "jsfp-marden", "learner", "max_iter", 95.0, nan, False),
        ("I1", "lp-bound", "bound", "optimal", nan, 96.0, False),
        ("I2", "greedy", "heuristic", "done", 50.0, nan, True),
        ("I2", "milp", "exact", "no_solution", nan, nan, False),
        ("I3", "milp", "exact", "optimal", 20.0, nan, True),
        ("I3", "cbba", "learner", "converged", 25.0, nan, True),
    ]
    return pd.DataFrame(rows, columns=["instance", "solver", "kind", "status", "energy_j", "lower_bound_j",
                                       "acceptable"])


def test_add_gaps_against_the_best_proven_optimum():
    df = rows_for_gaps()
    out = add_gaps(df)
    assert "gap" not in df  # the input is not modified
    gap = dict(zip(zip(out["instance"], out["solver"]), out["gap"]))
    assert gap["I1", "milp"] == 0.0
    assert gap["I1", "milp-full"] == pytest.approx(0.5 / 100.5)
    assert gap["I1", "brute-force"] == pytest.approx(10 / 100)
    assert gap["I1", "greedy"] == pytest.approx(10 / 110)
    assert math.isnan(gap["I1", "jsfp-marden"])          # not acceptable: a different task
    assert gap["I1", "lp-bound"] == pytest.approx(4 / 100)  # the bound's value, not its energy
    assert math.isnan(gap["I2", "greedy"]) and math.isnan(gap["I2", "milp"])  # no proven optimum
    assert gap["I3", "cbba"] == pytest.approx(5 / 25)       # each instance its own reference


def test_where_a_run_proves_nothing_gaps_go_to_the_librarys_reference():
    df = rows_for_gaps()
    refs = {"I1": {"best_known_j": 80.0, "lower_bound_j": 80.0, "status": "proven"},   # the run proved I1 itself
            "I2": {"best_known_j": 48.0, "lower_bound_j": 40.0, "status": "open"},
            "I3": {"best_known_j": 20.0, "lower_bound_j": 20.0, "status": "proven"}}
    out = add_gaps(df, refs)
    gap = dict(zip(zip(out["instance"], out["solver"]), out["gap"]))
    label = dict(zip(out["instance"], out["reference"]))
    assert label["I1"] == "team optimum" and gap["I1", "greedy"] == pytest.approx(10 / 110)  # its own proof wins
    assert label["I2"] == "library bound" and gap["I2", "greedy"] == pytest.approx((50 - 40) / 50)
    proven_only = add_gaps(df[df["instance"] == "I2"], {"I2": {"best_known_j": 48.0, "lower_bound_j": 48.0,
                                                               "status": "proven"}})
    assert set(proven_only["reference"]) == {"library optimum"}
    assert proven_only.loc[proven_only["solver"] == "greedy", "gap"].iloc[0] == pytest.approx(2 / 50)
    # an open reference without a bound gives no gap
    none = add_gaps(df[df["instance"] == "I2"], {"I2": {"best_known_j": 48.0, "lower_bound_j": math.nan,
                                                        "status": "open"}})
    assert none["gap"].isna().all() and set(none["reference"]) == {""}


# -- team_rows ---------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def team():
    """A generated 5 x 7 instance whose communication range splits it into three groups, one empty."""
    inst = generate_instance(5, 7, 3, seed=0, comm_range=5.0, name="team")
    part = split(inst, boundary_cells=None)
    sizes = [(len(g.robots), len(g.sensors)) for g in part.groups]
    assert len(sizes) == 3 and sum(s == 0 for _, s in sizes) == 1 and sum(s for _, s in sizes) == 7
    units = [Prepared(g.instance, Path("team.json"), None, parent=inst.name, group=g.index, partition=part)
             for g in part.groups if g.instance is not None]
    return inst, part, units


def plan_of(group) -> dict[str, list[str]]:
    """The group's sensors dealt to its robots in chunks of m_max (a valid plan)."""
    m = 3
    ids = list(group.sensor_ids)
    return {rid: ids[k * m:(k + 1) * m] for k, rid in enumerate(group.robot_ids)}


def group_row(g, solver="greedy", seed=0, energy=10.0, **over) -> dict:
    row = {"instance": f"team/g{g.index}", "parent": "team", "group": g.index, "file": "team.json",
           "solver": solver, "kind": "heuristic", "seed": seed, "status": "done", "energy_j": energy,
           "lower_bound_j": math.nan, "acceptable": True, "iterations": None, "converged_at": None,
           "build_s": 0.5, "solve_s": 1.0, "wall_s": 2.0, "routes": json.dumps(plan_of(g)),
           "options": "{}", "n_robots": len(g.robots), "n_sensors": len(g.sensors), "m_max": 3,
           "actions_per_robot": 10 * (g.index + 1), "planner": "turn-line", "energy_engine": "analytic",
           "table_build_s": 0.25, "table_cached": False, "time_limit_s": 60.0, "info": "{}", "error": "",
           "resumed": False}
    row.update(over)
    return row


def lookup(rows, solver, seed=0):
    found = [r for r in rows if r["solver"] == solver and r["seed"] == seed]
    assert len(found) <= 1
    return found[0] if found else None


def test_team_row_adds_up_the_groups(team):
    inst, part, units = team
    g0, g2 = (part.groups[u.group] for u in units)
    rows = [group_row(g0, energy=12.5, iterations=3, table_cached=True),
            group_row(g2, energy=30.25, iterations=7, table_cached=True)]
    out, groups = team_rows(rows, {"team": units}, {"team": inst})
    assert groups == rows
    (t,) = out
    assert (t["instance"], t["group"], t["groups"], t["solver"], t["seed"]) == ("team", None, 2, "greedy", 0)
    assert t["energy_j"] == 12.5 + 30.25
    assert (t["build_s"], t["solve_s"], t["wall_s"], t["table_build_s"]) == (1.0, 2.0, 4.0, 0.5)
    assert t["iterations"] == 7 and t["table_cached"] is True and t["resumed"] is False
    assert t["acceptable"] is True and t["status"] == "done" and t["error"] == ""
    assert (t["n_robots"], t["n_sensors"], t["actions_per_robot"]) == (5, 7, 30)
    routes = json.loads(t["routes"])
    assert list(routes) == inst.robot_ids  # every robot, in instance order; the empty group's robot has []
    empty = next(g for g in part.groups if not g.sensors)
    assert all(routes[r] == [] for r in empty.robot_ids)
    assert sorted(s for r in routes.values() for s in r) == sorted(inst.sensor_ids)
    info = json.loads(t["info"])
    assert info["groups"] == 2 and info["moved_sensors"] == len(part.moves)
    assert math.isnan(t["lower_bound_j"])


def test_unpartitioned_rows_pass_through(team):
    inst, part, units = team
    plain = group_row(part.groups[0], group=None, parent="other", instance="other")
    out, groups = team_rows([plain], {"team": units}, {"team": inst})
    assert out == [{**plain, "groups": 1}] and groups == []


def test_team_is_acceptable_only_if_the_union_visits_every_sensor_once(team):
    inst, part, units = team
    g0, g2 = (part.groups[u.group] for u in units)
    short = plan_of(g2)
    short[g2.robot_ids[0]] = short[g2.robot_ids[0]][1:]  # drops one sensor (the row still says acceptable)
    twice = plan_of(g2)
    twice[g2.robot_ids[-1]] = twice[g2.robot_ids[-1]] + [g0.sensor_ids[0]]  # visits a sensor of g0 again
    rows = [group_row(g0, "a"), group_row(g2, "a", routes=json.dumps(short)),
            group_row(g0, "b"), group_row(g2, "b", routes=json.dumps(twice)),
            group_row(g0, "c"), group_row(g2, "c", acceptable=False),
            group_row(g0, "d"), group_row(g2, "d")]
    out, _ = team_rows(rows, {"team": units}, {"team": inst})
    assert [lookup(out, s)["acceptable"] for s in "abcd"] == [False, False, False, True]


def test_a_missing_group_row_drops_the_team_row(team):
    inst, part, units = team
    g0, g2 = (part.groups[u.group] for u in units)
    rows = [group_row(g0, "greedy", 0), group_row(g2, "greedy", 0),
            group_row(g0, "greedy", 1),                      # seed 1 of g2 is missing
            group_row(g2, "cbba", 0)]                        # g0 of cbba is missing
    out, groups = team_rows(rows, {"team": units}, {"team": inst})
    assert [(r["solver"], r["seed"]) for r in out] == [("greedy", 0)]
    assert len(groups) == 4


def test_a_group_without_a_plan(team):
    inst, part, units = team
    g0, g2 = (part.groups[u.group] for u in units)
    rows = [group_row(g0, status="done"),
            group_row(g2, status="error", energy=math.nan, acceptable=False, routes="", error="RuntimeError: x")]
    (t,), _ = team_rows(rows, {"team": units}, {"team": inst})
    assert t["status"] == "error" and t["error"] == "RuntimeError: x"
    assert math.isnan(t["energy_j"]) and t["routes"] == "" and t["acceptable"] is False


@pytest.mark.parametrize("statuses, expected", [
    (("done", "time_limit"), "time_limit"),
    (("max_iter", "converged"), "max_iter"),
    (("converged", "converged"), "converged"),
    (("time_limit", "no_solution"), "no_solution"),
    (("skipped", "optimal"), "skipped"),
])
def test_team_status_is_the_worst_groups(team, statuses, expected):
    inst, part, units = team
    rows = [group_row(part.groups[u.group], status=s) for u, s in zip(units, statuses)]
    (t,), _ = team_rows(rows, {"team": units}, {"team": inst})
    assert t["status"] == expected


def test_team_bound_nash_and_resumed(team):
    inst, part, units = team
    g0, g2 = (part.groups[u.group] for u in units)
    rows = [group_row(g0, "a", lower_bound_j=4.0, info='{"nash": true}', resumed=True),
            group_row(g2, "a", lower_bound_j=6.5, info='{"nash": false}', resumed=True),
            group_row(g0, "b", lower_bound_j=4.0, resumed=True),
            group_row(g2, "b", lower_bound_j=math.nan, resumed=False),
            group_row(g0, "c", info='{"nash": true}'), group_row(g2, "c", info='{"nash": true}')]
    out, _ = team_rows(rows, {"team": units}, {"team": inst})
    a, b, c = (lookup(out, s) for s in "abc")
    assert a["lower_bound_j"] == 10.5 and math.isnan(b["lower_bound_j"])
    assert json.loads(a["info"])["nash"] is False and "nash" not in json.loads(b["info"])
    assert json.loads(c["info"])["nash"] is True
    assert a["resumed"] is True and b["resumed"] is False


def test_team_nash_needs_every_groups_flag(team):
    inst, part, units = team
    g0, g2 = (part.groups[u.group] for u in units)
    rows = [group_row(g0, info='{"nash": true}'),
            group_row(g2, status="error", energy=math.nan, acceptable=False, routes="", info='{"traceback": "..."}')]
    (t,), _ = team_rows(rows, {"team": units}, {"team": inst})
    assert json.loads(t["info"]).get("nash") is not True


# -- finish_table ------------------------------------------------------------------------------------
def test_finish_table_orders_columns_rows_and_adds_gaps():
    df = rows_for_gaps()
    df["seed"] = 0
    table = finish_table(df.to_dict("records"))
    assert list(table.columns) == RESULT_COLUMNS
    assert list(table["instance"]) == sorted(table["instance"])
    # within an instance, solvers keep the order they first appeared in
    assert list(table.loc[table["instance"] == "I1", "solver"]) == [
        "milp", "milp-full", "brute-force", "greedy", "jsfp-marden", "lp-bound"]
    assert table.loc[(table["instance"] == "I1") & (table["solver"] == "greedy"), "gap"].iloc[0] == \
        pytest.approx(10 / 110)
    assert table["git_commit"].notna().all() and table["python"].notna().all()


def test_a_negative_bound_is_stored_as_zero():
    rows = rows_for_gaps().to_dict("records")
    rows.append({"instance": "I2", "solver": "branch-price", "kind": "exact", "status": "time_limit",
                 "energy_j": 60.0, "lower_bound_j": -5.0, "acceptable": True})
    table = finish_table(rows)
    bp = table[table["solver"] == "branch-price"].iloc[0]
    assert bp["lower_bound_j"] == 0.0 and (table["lower_bound_j"].dropna() >= 0).all()
