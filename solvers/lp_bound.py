"""Convex lower bound: the LP relaxation of the set-partitioning model (cvxpy + HiGHS).

Solved on the pruned columns, whose LP relaxation is at least as tight as the full
table's (every full column is dominated by its set's cheapest ordering), so the
bound is valid for both exact models. Reports whether the LP optimum is already
integral (then it is a plan and the bound is tight).
"""

from __future__ import annotations

import numpy as np

from mes_bench.solving.base import SolverBase
from mes_bench.solving.contract import Budget, make_solution
from mes_bench.problem import Problem
from mes_bench.solvers._setpart import setpart_bytes, solve_model, warmup_cvxpy_highs

INTEGRALITY_TOL = 1e-6


class LpBound(SolverBase):
    """LP relaxation of the pruned set-partitioning model: a lower bound, no plan."""

    name = "lp-bound"
    kind = "bound"
    deterministic = True
    defaults = {}
    honours_budgets = True
    description = "LP relaxation of the set-partitioning model (lower bound)"

    @classmethod
    def warmup(cls) -> None:
        warmup_cvxpy_highs()

    def memory_bytes(self, sizes, *, table: bool = True) -> int:
        """Working memory of the pruned model (:func:`mes_bench.solvers._setpart.setpart_bytes`)."""
        return setpart_bytes(sizes, prune=True)

    def solve(self, problem: Problem, *, seed: int, budget: Budget):
        import cvxpy as cp

        m = solve_model(problem, prune=True, integer=False, time_limit_s=budget.time_limit_s)
        prob, info, x = m.prob, m.info, m.x
        lower = None
        if prob.status == cp.OPTIMAL and x.value is not None:
            lower = float(prob.value)
            xv = np.asarray(x.value)
            frac = np.minimum(np.abs(xv), np.abs(1 - xv)) > INTEGRALITY_TOL
            info["integral"] = bool(not frac.any())
            info["fractional_columns"] = int(frac.sum())
            status = "optimal"
        elif prob.status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
            status = "infeasible"
        else:
            status = "no_solution"
            info.setdefault("reason", f"HiGHS stopped ({prob.status}) without an LP optimum")
        return make_solution(self, problem, status, None, lower_bound_j=lower,
                             build_s=m.build_s, solve_s=m.solve_s, info=info)
