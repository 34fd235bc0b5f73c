"""LP relaxation and randomized rounding with repair: the convex-relaxation heuristic.

1. Solve the LP relaxation of the pruned set-partitioning model (cvxpy + HiGHS,
   :func:`mes_bench.solvers._setpart.solve_model`; columns are each robot's cheapest ordering of
   each sensor set). Its value is a lower bound (``lower_bound_j``). If the LP optimum
   is integral it *is* an optimal plan and is returned as is (``info["lp_integral"]``,
   ``info["note"]``).
2. Otherwise, randomized rounding (Raghavan and Thompson, "Randomized rounding: a
   technique for provably good algorithms and algorithmic proofs", Combinatorica
   7(4):365-374, 1987), with the LP's robot rows as distributions: in each of
   ``rounds`` independent roundings every robot ``r`` samples one column ``a`` with
   probability ``x[r, a]`` (its LP values normalised to sum 1; the LP's robot
   constraints make them sum to 1 up to round-off). All roundings are sampled at once.
3. Repair, so that every sensor is visited exactly once:

   * *over-covered* sensors: while some sensor is held by two or more robots, among all
     such (sensor, robot) pairs remove the one whose removal saves the most energy,
     ``E[r, S_r] - E[r, S_r - {s}]``; so each sensor stays with the robot where removing
     it would save least, judged on the current sets;
   * *uncovered* sensors: while some sensor is unvisited, make the cheapest insertion
     ``E[r, S_r + {s}] - E[r, S_r]`` over the unvisited sensors and the robots with
     spare capacity (there is always one, since ``robots x m_max >= sensors``).

   Set energies come from the pruned table, and each robot then flies its cheapest
   ordering of its set. Identical roundings are repaired once.

   Battery budgets (v2): the LP's columns over a budget are fixed at 0, so every sampled set
   is within its robot's budget; an insertion is made only where the new set stays within
   the budget, and a rounding whose repair leaves a sensor unplaceable, or a set over its
   budget (a removal can in principle cost more), is dropped. If every rounding is dropped
   the status is ``no_solution`` (``info["roundings_over_budget"]`` counts them).
4. The cheapest repaired plan is returned (the first round reaching it on ties).

Needs the action table (``needs_table`` stays ``True``; the runner skips it, with the
reason, where the table would not fit). Its LP is the set-partitioning relaxation over
*all* columns (every sensor set of at most ``m_max`` sensors for every robot), which is
the pruned table itself, and its repair prices arbitrary sets. Without a table the
honest replacement is an LP over a column pool grown by pricing, i.e. the root of
``branch-price`` (which already reports that bound and its restricted-master plans):
rounding a restricted pool's LP is a different heuristic whose value is not the full
LP's bound, so it is not offered under this name.

The status is ``done`` even when the LP was integral (the report counts only exact
solvers as proofs of optimality); ``lower_bound_j`` is the LP value either way.

How often the LP is integral and how close the roundings get: ``docs/design-measurements.md``.

The LP gets the whole time budget; roundings stop early (status ``time_limit``) when
the budget is spent, after at least one. Without an LP optimum there is nothing to
round: status ``no_solution``.

Reported in ``info``: ``lp_integral``, ``lp_value_j``, ``fractional_columns`` (LP
values strictly between 0 and 1, tolerance ``1e-6`` as in ``lp-bound``),
``rounds_run``, ``distinct_roundings``, ``best_round`` (index of the kept rounding,
``None`` when the LP was integral), ``best_round_repairs`` (its removals plus
insertions), plus HiGHS' statistics.
"""

from __future__ import annotations

import math

import numpy as np

from mes_bench.solving.base import SolverBase, skip_reason
from mes_bench.solving.contract import Budget, Stopwatch, make_solution
from mes_bench.problem import Problem
from mes_bench.solvers._setpart import solve_model, warmup_cvxpy_highs
from mes_bench.solvers.lp_bound import INTEGRALITY_TOL

#: LP values below this are treated as 0 when sampling (interior-point round-off).
SUPPORT_TOL = 1e-9


def sample_columns(X: np.ndarray, rounds: int, rng: np.random.Generator) -> np.ndarray:
    """Sample ``rounds`` joint columns, robot ``r`` taking column ``a`` with probability ``X[r, a]``.

    Parameters
    ----------
    X
        ``(N, C)`` LP values; each row is normalised over its entries above ``SUPPORT_TOL``.
    rounds
        Number of independent roundings.
    rng
        Random generator.

    Returns
    -------
    numpy.ndarray
        ``(rounds, N)`` int64 column of each robot in each rounding.
    """
    N = X.shape[0]
    u = rng.random((rounds, N))
    out = np.empty((rounds, N), dtype=np.int64)
    for r in range(N):
        support = np.flatnonzero(X[r] > SUPPORT_TOL)
        cdf = np.cumsum(X[r, support])
        cdf /= cdf[-1]
        out[:, r] = support[np.searchsorted(cdf, u[:, r], side="right")]  # cdf[-1] == 1 > u
    return out


class _Repair:
    """Set energies by bitmask and the repair of one rounding (see the module docstring)."""

    def __init__(self, problem: Problem):
        pr = problem.pruned
        self.energy = pr.energy_j                     # (N, S)
        self.batteries_j = problem.batteries_j        # (N,) v2 budgets (inf: none)
        self.m_max = problem.table.m_max
        self.n_sensors = problem.n_sensors
        self.set_masks = [sum(1 << int(s) for s in row[row >= 0]) for row in pr.set_seqs]
        self.set_of_mask = {mask: sid for sid, mask in enumerate(self.set_masks)}

    def energy_of(self, r: int, mask: int) -> float:
        return float(self.energy[r, self.set_of_mask[mask]])

    def __call__(self, columns: np.ndarray) -> tuple[np.ndarray | None, int]:
        """Sensor set ids of the repaired plan of one rounding and the number of repair moves.

        Ties go to the lowest robot, then the lowest sensor. ``None`` for the sets where no plan
        within the battery budgets comes out of the repair.
        """
        B = self.batteries_j
        masks = [self.set_masks[int(c)] for c in columns]
        robots, sensors = range(len(masks)), range(self.n_sensors)
        moves = 0
        while True:  # over-covered sensors: drop the copy whose removal saves most
            held = [[r for r in robots if (masks[r] >> s) & 1] for s in sensors]
            pairs = [(self.energy_of(r, masks[r] & ~(1 << s)) - self.energy_of(r, masks[r]), r, s)
                     for s in sensors if len(held[s]) > 1 for r in held[s]]
            if not pairs:
                break
            _, r, s = min(pairs)  # most negative change = largest saving
            masks[r] &= ~(1 << s)
            moves += 1
        covered = 0
        for m in masks:
            covered |= m
        missing = [s for s in sensors if not (covered >> s) & 1]
        while missing:  # uncovered sensors: cheapest insertion into a robot with room (and budget)
            options = [(self.energy_of(r, masks[r] | (1 << s)) - self.energy_of(r, masks[r]), r, s)
                       for r in robots if masks[r].bit_count() < self.m_max for s in missing
                       if self.energy_of(r, masks[r] | (1 << s)) <= B[r]]
            if not options:
                return None, moves
            _, r, s = min(options)
            masks[r] |= 1 << s
            missing.remove(s)
            moves += 1
        sets = np.array([self.set_of_mask[m] for m in masks], dtype=np.int64)
        if np.any(self.energy[np.arange(len(masks)), sets] > B):
            return None, moves
        return sets, moves


class LpRound(SolverBase):
    """LP relaxation, seeded randomized rounding and a coverage repair; see the module docstring."""

    name = "lp-round"
    kind = "heuristic"
    deterministic = False
    honours_budgets = True  # over-budget columns fixed at 0; the repair inserts within budget (module docstring)
    defaults = {"rounds": 64}
    description = "LP relaxation (HiGHS via cvxpy), randomized rounding and repair"

    def __init__(self, **options):
        super().__init__(**options)
        rounds = self.options["rounds"]
        if isinstance(rounds, bool) or not isinstance(rounds, (int, np.integer)) or rounds < 1:
            raise ValueError(f"solver {self.name!r}: rounds must be an integer >= 1, got {rounds!r}")

    @classmethod
    def warmup(cls) -> None:
        warmup_cvxpy_highs()

    def solve(self, problem: Problem, *, seed: int, budget: Budget):
        import cvxpy as cp

        reason = skip_reason(self, problem)
        if reason is not None:  # called directly, not through the runner (which skips first)
            return make_solution(self, problem, "skipped", None, info={"reason": reason})

        with Stopwatch() as sw:
            m = solve_model(problem, prune=True, integer=False, time_limit_s=budget.time_limit_s)
            info = m.info
            if m.prob.status != cp.OPTIMAL or m.x.value is None:
                info.setdefault("reason", f"HiGHS stopped ({m.prob.status}) without an LP optimum")
                status = "infeasible" if m.prob.status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE) \
                    else "no_solution"
                return make_solution(self, problem, status, None, build_s=m.build_s,
                                     solve_s=sw.elapsed() - m.build_s, info=info)
            lp_value = float(m.prob.value)
            xv = np.asarray(m.x.value, dtype=float)
            frac = np.minimum(np.abs(xv), np.abs(1 - xv)) > INTEGRALITY_TOL
            info.update({"lp_value_j": lp_value, "lp_integral": bool(not frac.any()),
                         "fractional_columns": int(frac.sum())})
            data = m.data
            if not frac.any():
                actions = data.decode(xv)
                info.update({"rounds_run": 0, "distinct_roundings": 0, "best_round": None,
                             "best_round_repairs": 0, "note": "LP optimum integral: the plan is optimal"})
                status = "done"
            else:
                actions, status = self._round(problem, data, xv, seed, budget, sw, info)
        return make_solution(self, problem, status, actions, lower_bound_j=lp_value,
                             build_s=m.build_s, solve_s=sw.s - m.build_s, info=info)

    def _round(self, problem: Problem, data, xv: np.ndarray, seed: int, budget: Budget, sw: Stopwatch,
               info: dict) -> tuple[np.ndarray, str]:
        """Sample every rounding, repair each distinct one, keep the cheapest; ``(actions, status)``."""
        rounds = int(self.options["rounds"])
        X = np.clip(xv.reshape(data.n_robots, data.n_cols), 0.0, None)
        samples = sample_columns(X, rounds, np.random.default_rng(seed))
        repair = _Repair(problem)
        robots = np.arange(problem.n_robots)
        repaired: dict[tuple, tuple[float, np.ndarray, int]] = {}
        best_energy, best_round, best_sets, best_moves = math.inf, -1, None, 0
        run = 0
        for k in range(rounds):
            key = tuple(samples[k].tolist())
            if key not in repaired:
                sets, moves = repair(samples[k])
                energy = math.inf if sets is None else float(repair.energy[robots, sets].sum())
                repaired[key] = (energy, sets, moves)
            energy, sets, moves = repaired[key]
            run = k + 1
            if energy < best_energy:
                best_energy, best_round, best_sets, best_moves = energy, k, sets, moves
            if budget.time_limit_s is not None and sw.elapsed() > budget.time_limit_s:
                break
        info.update({"rounds_run": run, "distinct_roundings": len(repaired), "best_round": best_round,
                     "best_round_repairs": best_moves})
        if problem.has_budgets:
            info["roundings_over_budget"] = int(sum(v[1] is None for v in repaired.values()))
        if best_sets is None:  # every rounding's repair broke a budget
            info["reason"] = "no rounding could be repaired within the battery budgets"
            return None, "no_solution"
        actions = data.col_action[robots, best_sets]
        return actions, ("done" if run == rounds else "time_limit")
