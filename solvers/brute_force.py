"""Exact by enumeration: every joint action of the full table, vectorised in chunks.

Independent of the MILP and of pruning (it enumerates every ordering), which is what
makes it a check on both. It refuses, with a reason, when the joint space exceeds
``max_joint`` (default 2e7 joint actions).
"""

from __future__ import annotations

import math

import numpy as np

from mes_bench.solving.base import SolverBase
from mes_bench.solving.contract import Budget, Stopwatch, make_solution
from mes_bench.problem import Problem

CHUNK = 1 << 20


class BruteForce(SolverBase):
    """Enumerate all joint actions; keep the cheapest acceptable one (first on ties)."""

    name = "brute-force"
    kind = "exact"
    deterministic = True
    defaults = {"max_joint": 20_000_000}
    honours_budgets = True
    description = "exhaustive enumeration of the joint action space (small instances only)"

    def memory_bytes(self, sizes, *, table: bool = True) -> int:
        """Working memory: one chunk's digits, sizes, masks and energies (not the table's size)."""
        n, w = sizes.n_robots, sizes.words
        chunk = min(CHUNK, sizes.n_actions ** n)
        return int(chunk * (8 * n * 3 + 8 * n * w + 32) + 16 * sizes.n_actions * w)

    def solve(self, problem: Problem, *, seed: int, budget: Budget):
        N, n, M = problem.n_robots, problem.n_actions, problem.n_sensors
        joint = n ** N
        limit = int(self.options["max_joint"])
        if joint > limit:
            return make_solution(self, problem, "skipped", None, info={
                "reason": f"joint space {n}^{N} = {joint:.3g} exceeds max_joint = {limit:.3g}"})
        E = problem.energy_j
        batteries = problem.batteries_j  # v2 budgets (inf: none): a joint action over one is no plan
        sizes = problem.table.sizes.astype(np.int64)
        masks = problem.table.masks  # (n, W)
        full = np.zeros(masks.shape[1], dtype=np.uint64)
        for s in range(M):
            full[s // 64] |= np.uint64(1) << np.uint64(s % 64)
        radix = np.array([n ** (N - 1 - r) for r in range(N)], dtype=np.int64)
        best_e, best_j = math.inf, -1
        status = "optimal"
        with Stopwatch() as sw:
            for start in range(0, joint, CHUNK):
                j = np.arange(start, min(start + CHUNK, joint), dtype=np.int64)
                digits = (j[:, None] // radix[None, :]) % n  # (chunk, N)
                total = sizes[digits].sum(axis=1)
                ok = total == M
                if ok.any():
                    d = digits[ok]
                    cover = np.bitwise_or.reduce(masks[d], axis=1)  # (k, W)
                    ok_idx = np.flatnonzero(np.all(cover == full, axis=1))
                    if len(ok_idx):
                        d = d[ok_idx]
                        tours = E[np.arange(N)[None, :], d]  # (k, N)
                        e = np.where((tours <= batteries[None, :]).all(axis=1), tours.sum(axis=1), math.inf)
                        k = int(np.argmin(e))
                        if e[k] < best_e:
                            best_e, best_j = float(e[k]), int(j[ok][ok_idx[k]])
                if budget.time_limit_s is not None and sw.elapsed() > budget.time_limit_s:
                    status = "time_limit"
                    break
        info = {"joint_actions": joint}
        if best_j < 0:
            status = "infeasible" if status == "optimal" else "no_solution"
            return make_solution(self, problem, status, None, solve_s=sw.s, info=info)
        actions = (best_j // radix) % n
        lower = best_e if status == "optimal" else None
        return make_solution(self, problem, status, actions, lower_bound_j=lower,
                             solve_s=sw.s, info=info)
