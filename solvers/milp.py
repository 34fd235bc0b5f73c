"""Exact reference: the set-partitioning MILP, cvxpy + HiGHS.

``milp`` solves the pruned model (cheapest ordering per sensor set; exact, and the
strongest baseline); ``milp-full`` solves every ordering, as the paper poses it.

HiGHS is called with ``mip_rel_gap=0`` (its default 1e-4 would call a 0.01% gap
"optimal") and the budget's time limit. Options (the measurements are in
``docs/design-measurements.md``):

* pruned model (``milp``): presolve ``off`` (the pruned model has nothing left to
  presolve and the root LP already gives the optimum);
* full model (``milp-full``): HiGHS' default ``choose`` (presolve removes the dominated
  orderings);
* ``threads`` made no difference (the model solves at the root node) and HiGHS fixes
  its thread pool once per process, so it is not an option here.

``presolve`` is an option of both solvers, for users measuring their own machine.

Guard: when the time limit fires before HiGHS has an incumbent, cvxpy reports
``user_limit`` with an all-zero ``x`` that violates the constraints. The status is
taken from HiGHS' own ``primal_solution_status`` and the decoded assignment is checked
against the constraints; without a valid plan the result is ``no_solution``.
"""

from __future__ import annotations

from mes_bench.solving.base import SolverBase
from mes_bench.solving.contract import Budget
from mes_bench.problem import Problem
from mes_bench.solvers._setpart import exact_solution, setpart_bytes, solve_model, warmup_cvxpy_highs

class _SetPartitionMilp(SolverBase):
    kind = "exact"
    deterministic = True
    prune = True
    honours_budgets = True
    defaults = {"presolve": "off"}

    @classmethod
    def warmup(cls) -> None:
        warmup_cvxpy_highs()

    def memory_bytes(self, sizes, *, table: bool = True) -> int:
        """Working memory of the model (:func:`mes_bench.solvers._setpart.setpart_bytes`)."""
        return setpart_bytes(sizes, prune=self.prune)

    def solve(self, problem: Problem, *, seed: int, budget: Budget):
        m = solve_model(problem, prune=self.prune, integer=True, time_limit_s=budget.time_limit_s,
                        mip_rel_gap=0.0, presolve=self.options["presolve"])
        return exact_solution(self, problem, m.prob, m.info, lambda: m.data.decode(m.x.value),
                              m.build_s, m.solve_s)


class Milp(_SetPartitionMilp):
    """Set-partitioning MILP on the pruned table (cheapest ordering per sensor set)."""

    name = "milp"
    prune = True
    description = "exact MILP (HiGHS via cvxpy), pruned to the cheapest ordering per sensor set"


class MilpFull(_SetPartitionMilp):
    """Set-partitioning MILP on the full table (every ordering), as the paper poses it."""

    name = "milp-full"
    prune = False
    defaults = {"presolve": "choose"}
    description = "exact MILP (HiGHS via cvxpy) over every ordering, as the paper poses it"

