"""One cell: error and skipped rows, the row's columns, the resume identity, jsonable."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

import mes_bench.registry as registry
from mes_bench.actions import build_action_table
from mes_bench.bench.cell import Prepared, cell_key, jsonable, run_cell, run_job
from mes_bench.bench.config import RunConfig
from mes_bench.results import RESULT_COLUMNS
from mes_bench.generate import generate_instance
from mes_bench.paths import make_planner
from mes_bench.problem import Problem
from mes_bench.solving.base import SolverBase
from mes_bench.solving.contract import make_solution

#: The columns of a cell's row, typed out from the runner's documentation.
ROW_COLUMNS = {
    "instance", "parent", "group", "file", "partition", "actions", "solver", "kind", "seed", "error", "options", "status",
    "energy_j",
    "lower_bound_j", "acceptable", "iterations", "converged_at", "build_s", "solve_s", "routes", "info",
    "wall_s", "n_robots", "n_sensors", "m_max", "actions_per_robot", "planner", "energy_engine",
    "table_build_s", "table_cached", "time_limit_s", "oracle",
}


class Raises(SolverBase):
    name, kind, defaults = "test-raises", "heuristic", {"level": 1}

    def solve(self, problem, *, seed, budget):
        raise RuntimeError(f"boom at seed {seed}")


class Declines(SolverBase):
    name, kind, deterministic = "test-declines", "exact", True

    def skip(self, problem):
        return f"{problem.n_sensors} sensors is more than I take"

    def solve(self, problem, *, seed, budget):  # pragma: no cover - must not be called
        raise AssertionError("solve called although skip declined")


class SkipRaises(Declines):
    name = "test-skip-raises"

    def skip(self, problem):
        raise ValueError("cannot even decide")


class Plans(SolverBase):
    """A1 visits (T1, T2), A2 visits (T3); a two-entry trace and numpy values in ``info``."""

    name, kind = "test-plans", "learner"

    def solve(self, problem, *, seed, budget):
        t = problem.table
        actions = [t.index_of([0, 1]), t.index_of([2])]
        return make_solution(self, problem, "converged", actions, iterations=2, converged_at=1,
                             trace_energy=np.array([9.0, 8.0]), trace_acceptable=np.array([False, True]),
                             build_s=0.25, solve_s=0.5, lower_bound_j=None,
                             info={"count": np.int64(3), "share": np.float32(0.5)})


class NumpyFlag(Plans):
    name = "test-numpy-flag"

    def solve(self, problem, *, seed, budget):
        sol = super().solve(problem, seed=seed, budget=budget)
        sol.info = {"nash": np.bool_(True)}
        return sol


@pytest.fixture
def fakes(monkeypatch):
    registry.solver_names()  # load the built-ins, then register into a throw-away copy
    monkeypatch.setattr(registry, "_SPECS", dict(registry._SPECS))
    for cls in (Raises, Declines, SkipRaises, Plans, NumpyFlag):
        registry.register(cls)


@pytest.fixture(scope="module")
def prep() -> Prepared:
    inst = generate_instance(2, 3, 2, seed=1, name="cell-test")
    table = build_action_table(inst, make_planner("turn-line", inst), use_cache=False)
    return Prepared(inst, Path("somewhere/cell-test.json"), Problem(table, inst.name))


def config(**kw) -> RunConfig:
    kw.setdefault("solvers", ["milp"])
    kw.setdefault("time_limit_s", 5.0)
    return RunConfig(planner="turn-line", figures=False, **kw)


def common(row, prep, solver, seed):
    assert set(row) == ROW_COLUMNS
    assert set(row) - {"parent", "group"} <= set(RESULT_COLUMNS)
    assert (row["instance"], row["parent"], row["group"], row["file"]) == (
        "cell-test", "cell-test", None, str(Path("somewhere/cell-test.json")))
    assert (row["solver"], row["seed"]) == (solver, seed)
    # 2 robots, 3 sensors, m_max 2: 1 + 3 + 3 * 2 actions
    assert (row["n_robots"], row["n_sensors"], row["m_max"], row["actions_per_robot"]) == (2, 3, 2, 10)
    assert (row["planner"], row["energy_engine"], row["time_limit_s"]) == ("turn-line", "analytic", 5.0)
    assert row["wall_s"] >= 0


def test_a_raising_solver_gives_an_error_row_with_its_message(fakes, prep):
    row = run_cell(prep, "test-raises", 3, config(solver_options={"level": 2, "utility": "paper"}))
    common(row, prep, "test-raises", 3)
    assert row["status"] == "error" and row["kind"] == "heuristic"
    assert row["error"] == "RuntimeError: boom at seed 3"
    assert "boom at seed 3" in json.loads(row["info"])["traceback"]
    assert math.isnan(row["energy_j"]) and row["acceptable"] is False and row["routes"] == ""
    # the run-wide options reach the solver only where it reads them
    assert json.loads(row["options"]) == {"level": 2}


def test_a_declining_solver_gives_a_skipped_row_with_its_reason(fakes, prep):
    row = run_cell(prep, "test-declines", 0, config())
    common(row, prep, "test-declines", 0)
    assert row["status"] == "skipped" and row["error"] == ""
    assert json.loads(row["info"]) == {"reason": "3 sensors is more than I take"}
    assert math.isnan(row["energy_j"]) and row["acceptable"] is False and row["routes"] == ""
    assert json.loads(row["options"]) == {}


def test_a_skip_hook_that_raises_is_an_error_row(fakes, prep):
    row = run_cell(prep, "test-skip-raises", 0, config())
    assert row["status"] == "error" and row["error"] == "ValueError: cannot even decide"


def test_a_plan_row_is_priced_from_the_table(fakes, prep):
    row = run_cell(prep, "test-plans", 1, config())
    trace = row.pop("_trace")
    common(row, prep, "test-plans", 1)
    t = prep.problem.table
    expected = t.energy_j[0, t.index_of([0, 1])] + t.energy_j[1, t.index_of([2])]
    assert row["status"] == "converged" and row["error"] == ""
    assert row["energy_j"] == pytest.approx(expected, rel=1e-12) and row["acceptable"] is True
    assert json.loads(row["routes"]) == {"A1": ["T1", "T2"], "A2": ["T3"]}
    assert (row["iterations"], row["converged_at"], row["build_s"], row["solve_s"]) == (2, 1, 0.25, 0.5)
    assert math.isnan(row["lower_bound_j"])
    assert json.loads(row["info"]) == {"count": 3, "share": 0.5}
    assert trace == {"energy_j": [9.0, 8.0], "acceptable": [False, True]}
    assert (row["table_build_s"], row["table_cached"]) == (t.build_s, t.cached)


def test_a_numpy_boolean_in_info_does_not_crash_the_cell(fakes, prep):
    row = run_cell(prep, "test-numpy-flag", 0, config())
    assert json.loads(row["info"]) == {"nash": True}


# -- the resume identity ---------------------------------------------------------------------------
def test_cell_key_changes_with_what_changes_the_result(prep):
    base = cell_key(prep, "jsfp-marden", 0, config())
    changed = [
        cell_key(prep, "jsfp-marden", 1, config()),                                     # seed
        cell_key(prep, "jsfp-inertia", 0, config()),                                    # solver
        cell_key(prep, "jsfp-marden", 0, config(solver_options={"utility": "paper"})),  # an option it reads
        cell_key(prep, "jsfp-marden", 0, config(solver_options={"alpha": 0.25})),
        cell_key(prep, "jsfp-marden", 0, config(time_limit_s=6.0)),                     # time limit
        cell_key(prep, "jsfp-marden", 0, config(time_limit_s=None)),
        cell_key(prep, "jsfp-marden", 0, config(max_iter=50)),                          # iteration cap
        cell_key(Prepared(prep.instance, prep.file, prep.problem, group=1), "jsfp-marden", 0, config()),  # unit
    ]
    assert all(k != base for k in changed)
    assert len(set(changed)) == len(changed)


def test_cell_key_ignores_what_does_not_change_the_result(prep):
    base = cell_key(prep, "jsfp-marden", 0, config())
    same = [
        cell_key(prep, "jsfp-marden", 0, config(jobs=2)),
        cell_key(prep, "jsfp-marden", 0, config(seeds=7)),
        cell_key(prep, "jsfp-marden", 0, config(solvers=["greedy", "cbba"])),
        cell_key(prep, "jsfp-marden", 0, config(partition="none", use_cache=False)),
        cell_key(prep, "jsfp-marden", 0, config(solver_options={"alpha": 0.5})),       # the default, spelt out
        cell_key(prep, "jsfp-marden", 0, config(solver_options={"presolve": "on"})),   # milp's, not read here
        cell_key(Prepared(prep.instance, Path("elsewhere.json"), prep.problem), "jsfp-marden", 0, config()),
    ]
    assert all(k == base for k in same)


def test_cell_key_depends_on_the_table(prep):
    other = generate_instance(2, 3, 2, seed=2, name="cell-test")  # same name, other geometry
    table = build_action_table(other, make_planner("turn-line", other), use_cache=False)
    moved = Prepared(other, prep.file, Problem(table, other.name))
    assert cell_key(moved, "milp", 0, config()) != cell_key(prep, "milp", 0, config())


# -- jsonable --------------------------------------------------------------------------------------
@pytest.mark.parametrize("value, expected, kind", [
    (np.int64(7), 7, int),
    (np.int32(-2), -2, int),
    (np.float32(0.5), 0.5, float),
    (np.array([[1, 2], [3, 4]]), [[1, 2], [3, 4]], list),
    (math.nan, None, type(None)),
    (math.inf, None, type(None)),
    (-math.inf, None, type(None)),
    (1.5, 1.5, float),
    ("text", "text", str),
    (None, None, type(None)),
])
def test_jsonable(value, expected, kind):
    out = jsonable(value)
    assert out == expected and type(out) is kind
    json.dumps(out, allow_nan=False)  # plain JSON


@pytest.mark.parametrize("value", [np.float64("nan"), np.float32("inf")])
def test_jsonable_numpy_non_finite_is_none(value):
    assert jsonable(value) is None


def test_jsonable_numpy_bool():
    out = jsonable(np.bool_(True))
    assert out is True


def test_the_planner_is_warmed_outside_the_clock_without_touching_the_oracle(monkeypatch):
    """One throwaway segment per process and planner class, planned by the planner, not the oracle."""
    import mes_bench.bench.cell as cell
    from mes_bench.routes import RouteOracle

    from tests.helpers import CountingPlanner

    inst = generate_instance(2, 3, 2, seed=1)
    counting = CountingPlanner(make_planner("turn-line", inst))
    oracle = RouteOracle(inst, counting)
    prep = Prepared(inst, Path("x.json"), Problem(None, inst.name, oracle=oracle))
    monkeypatch.setattr(cell, "_WARM_PLANNERS", set())
    cell.warm_planner(prep)
    cell.warm_planner(prep)  # once per process and class
    assert (counting.calls, counting.rows) == (1, 1)
    assert oracle.stats()["segments_planned"] == 0 and oracle.stats()["segments_stored"] == 0


def _oracle_rows(inst, order, oracle):
    """Each solver's row of ``order``, run in that order on one unit prepared without a table."""
    from mes_bench.bench.runner import prepare

    config = RunConfig(solvers=list(order), planner="turn-line", figures=False, oracle=oracle, time_limit_s=60.0)
    prep = prepare([(Path(f"{inst.name}.json"), inst)], config, need_table=False)[0]
    # as a run does, each solver is warmed before its clock (run_job): in a fresh environment numba
    # compiles branch-price's start-plan kernels on first use, and a first cell that paid that
    # inside its time shares would take another path
    return {name: run_job(prep, name, 0, config) for name in order}


def test_a_cold_cell_does_not_depend_on_the_cells_run_before_it():
    inst = generate_instance(4, 9, 3, seed=2, name="order")
    alone = _oracle_rows(inst, ["branch-price"], "cold")["branch-price"]
    after = _oracle_rows(inst, ["greedy", "coalition-br", "branch-price"], "cold")["branch-price"]
    keys = ("status", "energy_j", "routes", "segments_planned", "oracle")
    assert alone["status"] == "optimal" and alone["segments_planned"] > 0 and alone["oracle"] == "cold"
    assert {k: after[k] for k in keys} == {k: alone[k] for k in keys}
    # the shared oracle is what the setting changes: there the earlier cells planned segments for it
    shared = _oracle_rows(inst, ["greedy", "coalition-br", "branch-price"], "shared")["branch-price"]
    assert shared["oracle"] == "shared" and shared["energy_j"] == alone["energy_j"]
    assert shared["segments_planned"] > alone["segments_planned"]  # the unit's counter: every cell's segments


def test_an_auto_time_limit_grows_with_the_instance_and_is_recorded_per_row():
    from mes_bench.bench.config import AUTO_MAX_S, AUTO_MIN_S, auto_time_limit

    assert auto_time_limit(10) == AUTO_MIN_S and auto_time_limit(200) == 4.0 and auto_time_limit(10**6) == AUTO_MAX_S
    assert all(auto_time_limit(m) <= auto_time_limit(m + 1) for m in range(0, 2000, 7))
    config = RunConfig(solvers=["greedy"], planner="turn-line", figures=False, time_limit_s="auto")
    with pytest.raises(ValueError, match="auto"):
        config.budget
    small, big = generate_instance(2, 6, 3, seed=1), generate_instance(30, 150, 5, seed=1)
    assert config.budget_for(small).time_limit_s == 1.0 and config.budget_for(big).time_limit_s == 3.0
    prep = Prepared(small, Path("x.json"), Problem(build_action_table(small, make_planner("turn-line", small),
                                                                       use_cache=False), small.name))
    row = run_cell(prep, "greedy", 0, config)
    assert row["time_limit_s"] == 1.0
    assert json.loads(cell_key(prep, "greedy", 0, config))["time_limit_s"] == 1.0
    with pytest.raises(ValueError):
        RunConfig(solvers=["greedy"], time_limit_s="soon")
