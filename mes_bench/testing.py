"""The conformance kit: :func:`check_solver` runs every contract check on one solver.

In the spirit of scikit-learn's ``check_estimator``: a third-party solver (entry point
``mes_bench.solvers``) can be checked with the same suite the project runs over every
registered solver::

    from mes_bench.testing import check_solver
    check_solver("my-solver")          # a registered name
    check_solver(MySolver)             # or a class (default options)

Each check raises ``AssertionError`` with a message naming the solver and the check. The
instances are small random ones (the ``turn-line`` planner, no cache), so the whole kit
takes seconds for a fast solver.
"""

from __future__ import annotations

import math
import time
from typing import Callable

import numpy as np

from mes_bench.actions import build_action_table
from mes_bench.generate import generate_instance
from mes_bench.paths import make_planner
from mes_bench.problem import Problem
from mes_bench.routes import RouteOracle
from mes_bench.solving.base import SolverBase
from mes_bench.solving.contract import KINDS, STATUSES, Budget, Solution

#: Statuses a solver may return for each kind (``skipped`` and ``error`` are always allowed).
KIND_STATUSES = {
    "exact": {"optimal", "time_limit", "no_solution", "infeasible"},
    "bound": {"optimal", "time_limit", "no_solution", "infeasible"},
    "heuristic": {"done", "time_limit", "no_solution"},
    "learner": {"converged", "max_iter", "time_limit", "done"},
    "local-search": {"converged", "max_iter", "time_limit", "done"},
}


def small_problem(n_robots: int, n_sensors: int, m_max: int, seed: int, *, table: bool = True) -> Problem:
    """A random instance's problem with the fast ``turn-line`` planner, never cached.

    With ``table`` the problem has its action table and an oracle seeded from it; without,
    only a fresh oracle (what solvers see where no table fits).
    """
    inst = generate_instance(n_robots, n_sensors, m_max, seed)
    planner = make_planner("turn-line", inst)
    if not table:
        return Problem(None, inst.name, oracle=RouteOracle(inst, planner))
    t = build_action_table(inst, planner, use_cache=False)
    return Problem(t, inst.name, oracle=RouteOracle.from_table(inst, planner, t))


def reference_table(problem: Problem):
    """The problem's action table, or one built independently of its oracle when it has none."""
    if problem.has_table:
        return problem.table
    inst = problem.oracle.instance
    return build_action_table(inst, make_planner("turn-line", inst), use_cache=False)


def _factory(name_or_class) -> tuple[str, Callable[..., SolverBase]]:
    if isinstance(name_or_class, str):
        from mes_bench.registry import get_solver

        return name_or_class, lambda **kw: get_solver(name_or_class, **kw)
    cls = name_or_class
    return cls.name, lambda **kw: cls(**kw)


#: The checks' time limit, and the shorter one an anytime solver (``is_anytime()``: it searches until
#: its limit) gets, so that the kit's dozen solves of tiny problems stay short.
CHECK_LIMIT_S = 30.0
ANYTIME_LIMIT_S = 1.0


def _solve(make, problem, seed=0, limit=None, **options) -> Solution:
    solver = make(**options)
    if limit is None:
        limit = ANYTIME_LIMIT_S if solver.is_anytime() else CHECK_LIMIT_S
    return solver.solve(problem, seed=seed, budget=Budget(time_limit_s=limit))


def check_declaration(name: str, make) -> None:
    """Name, kind, options and the capability flags are well formed; unknown options raise."""
    solver = make()
    assert solver.name == name, f"{name}: the solver calls itself {solver.name!r}"
    assert solver.kind in KINDS, f"{name}: kind {solver.kind!r} is not one of {KINDS}"
    assert isinstance(solver.options, dict), f"{name}: options must be a dict"
    assert isinstance(solver.is_deterministic(), bool), f"{name}: is_deterministic() must return a bool"
    try:
        make(no_such_option_xyz=1)
    except ValueError:
        pass
    else:
        raise AssertionError(f"{name}: an unknown option was accepted")


def check_solution_matches_table(name: str, make, problem: Problem) -> None:
    """Energy and acceptability are the table's; the status fits the kind."""
    sol = _solve(make, problem)
    assert isinstance(sol, Solution), f"{name}: solve() returned {type(sol).__name__}, not a Solution"
    assert sol.solver == name and sol.kind == make().kind, f"{name}: the solution names {sol.solver!r}/{sol.kind!r}"
    assert sol.status in STATUSES, f"{name}: unknown status {sol.status!r}"
    allowed = KIND_STATUSES[sol.kind] | {"skipped", "error"}
    assert sol.status in allowed, f"{name}: status {sol.status!r} for a {sol.kind} solver"
    if sol.tours is None:
        assert sol.actions is None, f"{name}: table rows without tours"
        assert sol.kind == "bound" or sol.status in ("skipped", "no_solution", "infeasible"), \
            f"{name}: no plan with status {sol.status!r}"
        assert math.isnan(sol.energy_j) and not sol.acceptable, f"{name}: energy or acceptability without a plan"
        return
    tours = sol.tours
    assert len(tours) == problem.n_robots, f"{name}: the plan is not one tour per robot"
    table = reference_table(problem)
    expected = float(sum(table.energy_j[r, table.index_of(t)] for r, t in enumerate(tours)))
    assert abs(sol.energy_j - expected) <= 1e-9 * max(1.0, expected), f"{name}: energy {sol.energy_j} != {expected}"
    if sol.actions is not None:
        a = sol.actions
        assert a.shape == (problem.n_robots,) and a.min() >= 0 and a.max() < problem.n_actions, \
            f"{name}: the plan is not one action row per robot"
        assert [tuple(table.sequence(int(x))) for x in a] == [tuple(t) for t in tours], \
            f"{name}: table rows and tours disagree"
    visits = np.zeros(problem.n_sensors, int)
    for t in tours:
        for s in t:
            visits[s] += 1
    assert sol.acceptable == bool(np.all(visits == 1)), f"{name}: acceptable flag disagrees with the plan"
    if sol.kind == "exact" and sol.status == "optimal":
        assert sol.acceptable, f"{name}: an 'optimal' plan that is not acceptable"
        assert sol.lower_bound_j is not None and sol.lower_bound_j <= sol.energy_j * (1 + 1e-9), \
            f"{name}: an optimal plan needs a lower bound not above its energy"


def check_reproducible(name: str, make, problem: Problem) -> None:
    """The same seed gives the same answer; a deterministic solver gives it for every seed."""
    s1, s2 = _solve(make, problem, seed=3), _solve(make, problem, seed=3)
    assert s1.status == s2.status, f"{name}: same seed, statuses {s1.status} and {s2.status}"
    assert s1.tours == s2.tours, f"{name}: same seed, different plans"
    if make().is_deterministic():
        s3 = _solve(make, problem, seed=4)
        same = s3.tours == s1.tours
        assert same and s3.status == s1.status, f"{name}: declared deterministic, but seeds 3 and 4 differ"


def check_time_limit(name: str, make, problem: Problem, limit: float = 0.5, slack: float = 1.0) -> None:
    """``solve`` returns within the time limit plus a generous slack."""
    make().warmup()
    t0 = time.perf_counter()
    sol = _solve(make, problem, limit=limit)
    wall = time.perf_counter() - t0
    assert wall <= limit + slack, f"{name}: took {wall:.2f} s on a {limit} s budget"
    if sol.status == "optimal" and sol.kind == "exact":
        assert sol.acceptable, f"{name}: 'optimal' under a time limit without an acceptable plan"


def check_degenerate_instances(name: str, make) -> None:
    """One robot, one sensor, more robots than sensors: exact solvers prove, heuristics cover."""
    for shape in ((1, 3, 3), (2, 1, 1), (1, 1, 1), (4, 2, 1)):
        problem = small_problem(*shape, seed=1)
        sol = _solve(make, problem)
        if sol.status == "skipped":
            continue
        if sol.kind == "exact":
            assert sol.status == "optimal" and sol.acceptable, f"{name}: {shape}: {sol.status}"
        if sol.kind in ("heuristic", "local-search"):
            assert sol.acceptable, f"{name}: {shape}: {sol.kind} plan not acceptable"
        if sol.kind == "bound":
            assert sol.lower_bound_j is not None and sol.lower_bound_j > 0, f"{name}: {shape}: no positive bound"


def check_skip(name: str, make, problem: Problem) -> None:
    """``skip`` returns ``None`` or a non-empty reason; where it gives one for a problem (here, or on
    the same problem's table alone, without its oracle), ``solve`` called anyway returns ``skipped``."""
    for p in (problem, Problem(problem.table, problem.name)):
        reason = make().skip(p)
        assert reason is None or (isinstance(reason, str) and reason.strip()), f"{name}: skip() returned {reason!r}"
        if reason is not None:
            sol = _solve(make, p)
            assert sol.status == "skipped", f"{name}: skip() gave {reason!r} but solve() returned {sol.status!r}"


def check_against_brute_force(name: str, make, seeds=range(3)) -> None:
    """Exact solvers match brute force; bounds stay below it; plans never beat it."""
    from mes_bench.solvers.brute_force import BruteForce

    for seed in seeds:
        n, m = 2 + seed % 2, 3 + seed
        problem = small_problem(n, m, max(2, -(-m // n)), seed=100 + seed)
        brute = BruteForce().solve(problem, seed=0, budget=Budget())
        assert brute.status == "optimal"
        sol = _solve(make, problem)
        tol = 1e-9 * brute.energy_j
        if sol.kind == "exact" and sol.status == "optimal":
            assert abs(sol.energy_j - brute.energy_j) <= 1e-6 * brute.energy_j, \
                f"{name}: optimum {sol.energy_j} != brute force {brute.energy_j}"
        if sol.lower_bound_j is not None and math.isfinite(sol.lower_bound_j):
            assert sol.lower_bound_j <= brute.energy_j + tol, f"{name}: bound above the optimum"
        if sol.acceptable:
            assert sol.energy_j >= brute.energy_j - tol, f"{name}: an acceptable plan below the optimum"


def check_solver(name_or_class) -> None:
    """Run every conformance check on a registered name or a solver class."""
    name, make = _factory(name_or_class)
    check_declaration(name, make)
    small, medium = small_problem(3, 5, 2, seed=11), small_problem(6, 10, 3, seed=5)
    check_skip(name, make, small)
    check_solution_matches_table(name, make, small)
    if not make().needs_table:  # where no table exists, energies come from the oracle alone
        check_solution_matches_table(name, make, small_problem(3, 5, 2, seed=11, table=False))
    check_reproducible(name, make, medium)
    check_time_limit(name, make, small_problem(8, 12, 3, seed=2))
    check_degenerate_instances(name, make)
    check_against_brute_force(name, make)
