"""The solver contract: one shape for every solver.

::

    class Solver(Protocol):
        name: str      # "milp", "jsfp-inertia", ...
        kind: str      # "learner" | "local-search" | "exact" | "bound" | "heuristic"
        def solve(self, problem: Problem, *, seed: int, budget: Budget) -> Solution: ...

Statuses (a few honest words, like cvxpy's status map):

=================  ==========================================================
``optimal``        proven optimal plan (exact) or LP optimum (bound)
``time_limit``     stopped by the budget; ``actions`` is the best plan found,
                   not proven optimal
``no_solution``    stopped without any plan (e.g. the time limit hit before
                   an incumbent); ``actions`` is ``None``
``infeasible``     proven that no plan visits every sensor exactly once
``converged``      a learner met its stopping rule
``max_iter``       a learner ran out of iterations
``done``           a heuristic finished
``skipped``        the solver declined the instance (reason in ``info``)
``error``          an exception; message in ``info["error"]``
=================  ==========================================================
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mes_bench.problem import Problem

KINDS = ("learner", "local-search", "exact", "bound", "heuristic")
STATUSES = ("optimal", "time_limit", "no_solution", "infeasible", "converged", "max_iter",
            "done", "skipped", "error")


@dataclass(frozen=True)
class Budget:
    """Limits for one solve: wall-clock seconds and iterations (``None``: the solver's default)."""

    time_limit_s: float | None = None
    max_iter: int | None = None

    def __post_init__(self) -> None:
        if self.time_limit_s is not None and not (self.time_limit_s > 0 and math.isfinite(self.time_limit_s)):
            raise ValueError(f"time_limit_s must be a positive finite number, got {self.time_limit_s!r}")
        if self.max_iter is not None and self.max_iter < 1:
            raise ValueError(f"max_iter must be >= 1, got {self.max_iter!r}")


@dataclass
class Solution:
    """What a solver returns.

    The plan is ``tours`` (one tuple of sensor indices per robot, in visiting order) and,
    where the problem has an action table, ``actions`` (the same plan as table rows).
    ``energy_j`` and ``acceptable`` are always computed by :func:`make_solution` from the
    problem (its oracle or table), never reported by the solver itself.
    """

    solver: str
    kind: str
    status: str
    actions: np.ndarray | None
    energy_j: float
    acceptable: bool
    iterations: int | None = None
    converged_at: int | None = None
    trace_energy: np.ndarray | None = None
    trace_acceptable: np.ndarray | None = None
    lower_bound_j: float | None = None
    build_s: float = 0.0
    solve_s: float = 0.0
    info: dict[str, Any] = field(default_factory=dict)
    tours: list | None = None

    @property
    def has_plan(self) -> bool:
        return self.tours is not None


def make_solution(solver, problem: Problem, status: str, actions=None, *, tours=None, **kw) -> Solution:
    """Build a :class:`Solution` from a plan given as table rows (``actions``) or ``tours``.

    Energy and acceptability are computed from the problem. A plan given as tours also gets
    its table rows when the problem's table is built; one given as rows gets its tours.
    """
    if status not in STATUSES:
        raise ValueError(f"unknown status {status!r}")
    if actions is not None and tours is not None:
        raise ValueError("give a plan as table rows or as tours, not both")
    if actions is not None:
        actions = problem.check_actions(actions)
        tours = problem.tours_of(actions)
    elif tours is not None:
        tours = problem.check_tours(tours)
        if problem.table_built:
            actions = problem.rows_of(tours)
    if tours is not None:
        # the table is the oracle materialised: a table lookup where the rows are known
        energy = problem.team_energy(actions) if actions is not None else problem.tours_energy(tours)
        used = problem.tour_energies(tours) if problem.has_budgets else None
        acceptable = problem.tours_acceptable(tours, used)
        if used is not None:  # were the budgets binding? (v2 battery_j)
            kw["info"] = {**(kw.get("info") or {}), "tours_over_budget": int(np.sum(used > problem.batteries_j)),
                          "tours_within_1pct_of_budget": int(np.sum((used >= 0.99 * problem.batteries_j)
                                                                    & (used <= problem.batteries_j)))}
    else:
        energy, acceptable = math.nan, False
    return Solution(solver=solver.name, kind=solver.kind, status=status, actions=actions,
                    energy_j=energy, acceptable=acceptable, tours=tours, **kw)


class Stopwatch:
    """``with Stopwatch() as sw: ...; sw.s`` -- elapsed wall seconds (perf_counter)."""

    def __enter__(self) -> "Stopwatch":
        self.t0 = time.perf_counter()
        self.s = 0.0
        return self

    def __exit__(self, *exc) -> None:
        self.s = time.perf_counter() - self.t0

    def elapsed(self) -> float:
        return time.perf_counter() - self.t0
