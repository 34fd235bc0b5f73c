"""The compact route MILP (``milp-compact``) against the set-partitioning optimum, and its guards."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

import mes_bench.solvers.milp_compact as compact
from mes_bench.actions import build_action_table
from mes_bench.solving.contract import Budget
from mes_bench.instance import load_instance
from mes_bench.paths import make_planner
from mes_bench.problem import Problem
from mes_bench.registry import get_solver, solver_class
from tests.helpers import PAPER, make_problem

# (robots, sensors, m_max, seed, planner): one robot, one sensor, m_max 1..3, headings at
# sensors (continuous), m_max 4 (the (W) rows) and m_max 5 (where only MTZ stops cycles)
CASES = [
    (1, 1, 1, 0, "turn-line"),
    (2, 1, 1, 1, "turn-line"),
    (3, 3, 1, 2, "turn-line"),
    (1, 3, 3, 3, "turn-line"),
    (2, 4, 2, 4, "turn-line"),
    (3, 5, 2, 5, "turn-line"),
    (2, 5, 3, 6, "turn-line"),
    (3, 6, 3, 7, "turn-line"),
    (4, 7, 2, 8, "turn-line"),
    (4, 8, 3, 9, "turn-line"),
    (1, 2, 2, 10, "continuous"),
    (2, 4, 2, 11, "continuous"),
    (3, 5, 3, 12, "continuous"),
    (2, 6, 3, 13, "continuous"),
    (3, 7, 3, 14, "continuous"),
    (2, 6, 4, 15, "turn-line"),
    (1, 5, 5, 0, "turn-line"),
]


def _solve(name: str, problem: Problem, limit: float = 60.0):
    return get_solver(name).solve(problem, seed=0, budget=Budget(time_limit_s=limit))


def _encode(data: compact.CompactData, tours: list[list[int]]) -> np.ndarray:
    """The arc vector of one sensor sequence per robot."""
    index = {(int(a), int(b)): k for k, (a, b) in enumerate(data.arcs)}
    x = np.zeros((data.n_robots, len(data.arcs)))
    home = data.n_sensors
    for r, seq in enumerate(tours):
        nodes = [home, *seq, home] if seq else []
        for a, b in zip(nodes, nodes[1:]):
            x[r, index[a, b]] = 1.0
    return x.reshape(-1)


def test_registered_as_a_deterministic_exact_solver():
    cls = solver_class("milp-compact")
    assert cls is compact.MilpCompact and cls.kind == "exact" and cls.deterministic


@pytest.mark.parametrize("case", CASES, ids=lambda c: "{}x{}_m{}_s{}_{}".format(*c))
def test_equals_the_set_partitioning_optimum(case):
    *shape, seed, planner = case
    problem = make_problem(*shape, seed=seed, planner=planner)
    ref = _solve("milp", problem)
    sol = _solve("milp-compact", problem)
    assert ref.status == "optimal" and sol.status == "optimal" and sol.acceptable
    assert sol.energy_j == pytest.approx(ref.energy_j, rel=1e-9)
    assert sol.lower_bound_j == pytest.approx(ref.energy_j, rel=1e-6)
    # the model prices the decoded tours exactly as the action table does
    assert sol.info["objective_function_value"] == pytest.approx(sol.energy_j, rel=1e-9)
    assert sol.build_s > 0 and sol.solve_s >= 0 and sol.info["binaries"] > 0


@pytest.mark.parametrize("name", ["case1", "case2"])
def test_paper_cases_with_the_continuous_planner(name):
    inst = load_instance(PAPER / f"{name}.json")
    problem = Problem(build_action_table(inst, make_planner("continuous", inst), use_cache=False), inst.name)
    ref, sol = _solve("milp", problem), _solve("milp-compact", problem)
    assert sol.status == "optimal" and sol.acceptable
    assert sol.energy_j == pytest.approx(ref.energy_j, rel=1e-9)
    assert sol.info["objective_function_value"] == pytest.approx(sol.energy_j, rel=1e-9)


def test_continuous_segments_depend_on_the_next_node():
    """The continuous cases above test headings only if a segment's energy depends on ``c``."""
    problem = make_problem(3, 5, 3, seed=12, planner="continuous")
    tri, energy = problem.table.segment_triples, problem.table.segment_energy_j
    M = problem.n_sensors
    # segments from home to one sensor, then on to different next nodes
    ab = (tri[:, 0] == M) & (tri[:, 1] == 0)
    assert ab.sum() >= 2 and np.ptp(energy[0, ab]) > 1e-6


def test_decode_accepts_tours_and_rejects_everything_else():
    problem = make_problem(3, 5, 2, seed=4)
    data = compact.build_data(problem)
    ref = _solve("milp", problem)
    tours = [problem.table.sequence(a) for a in ref.actions]
    assert data.decode(_encode(data, tours)) == tours
    assert data.decode(np.zeros(data.n_robots * len(data.arcs))) == [[]] * data.n_robots
    assert data.decode(None) is None
    assert data.decode(np.full(data.n_robots * len(data.arcs), np.nan)) is None
    three_sensors = [[0, 1, 2], [3, 4], []]  # longer than m_max = 2
    assert data.decode(_encode(data, three_sensors)) is None
    x = _encode(data, [[0], [1, 2], [3, 4]]).reshape(data.n_robots, -1)
    index = {(int(a), int(b)): k for k, (a, b) in enumerate(data.arcs)}
    stray = x.copy()
    stray[0, index[3, 4]] = 1.0  # an arc off robot 0's path
    assert data.decode(stray.reshape(-1)) is None
    twice = x.copy()
    twice[0, index[5, 4]] = twice[0, index[4, 5]] = 1.0  # leaves home twice
    assert data.decode(twice.reshape(-1)) is None


def test_guard_with_a_simulated_user_limit(monkeypatch):
    """user_limit with an all-zero x is no_solution; a valid incumbent is a time_limit plan."""
    import cvxpy as cp

    problem = make_problem(3, 4, 2, seed=0)
    ref = _solve("milp", problem)
    data = compact.build_data(problem)
    incumbent = {"x": np.zeros(len(data.cost_x))}

    def fake_unpack(self, *args, **kwargs):  # what cvxpy leaves after HiGHS' time limit
        for v in self.variables():  # the arcs decide; z and p get any value within their bounds
            v.value = incumbent["x"] if v.attributes["boolean"] else np.ones(v.shape)
        self._status = cp.USER_LIMIT

    import mes_bench.solvers._setpart as setpart  # the guard is shared with milp

    monkeypatch.setattr(cp.Problem, "unpack_results", fake_unpack)
    monkeypatch.setattr(setpart, "highs_info", lambda prob: {"primal_solution_status": 0})
    sol = _solve("milp-compact", problem, limit=1)
    assert sol.status == "no_solution" and sol.actions is None and math.isnan(sol.energy_j)
    assert "without a feasible plan" in sol.info["reason"]
    # even if HiGHS claimed an incumbent, all robots at home is not a plan
    monkeypatch.setattr(setpart, "highs_info", lambda prob: {"primal_solution_status": 2})
    sol = _solve("milp-compact", problem, limit=1)
    assert sol.status == "no_solution" and sol.actions is None
    # nor are tours with a sensor left out
    tours = [problem.table.sequence(a) for a in ref.actions]
    incumbent["x"] = _encode(data, [t[:-1] for t in tours])
    assert _solve("milp-compact", problem, limit=1).status == "no_solution"
    # a valid incumbent found before the limit is a plan, not proven optimal
    incumbent["x"] = _encode(data, tours)
    sol = _solve("milp-compact", problem, limit=1)
    assert sol.status == "time_limit" and sol.acceptable
    np.testing.assert_array_equal(sol.actions, ref.actions)


@pytest.mark.parametrize("limit", [0.01, 0.3])
def test_a_time_limit_never_gives_an_invalid_plan(limit):
    problem = make_problem(8, 12, 3, seed=2)
    t0 = time.perf_counter()
    sol = _solve("milp-compact", problem, limit=limit)
    assert time.perf_counter() - t0 <= limit + 1.0
    assert sol.status in ("no_solution", "time_limit", "optimal")
    if sol.status == "no_solution":
        assert sol.actions is None and math.isnan(sol.energy_j)
    else:
        assert sol.acceptable
        assert sol.energy_j >= _solve("milp", problem).energy_j * (1 - 1e-9)
