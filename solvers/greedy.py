"""Greedy insertion heuristic: the simple constructive baseline.

Start with every robot idle. Repeatedly take the cheapest single insertion (robot
with spare capacity, unvisited sensor, position in its sequence), priced by the
action table: ``E[r, new sequence] - E[r, current sequence]``. Stops when every
sensor is visited; always ends acceptable because ``robots x m_max >= sensors``.
Deterministic; ties go to the lowest robot, sensor and position.
"""

from __future__ import annotations

import math

import numpy as np

from mes_bench.solving.base import SolverBase
from mes_bench.solving.contract import Budget, Stopwatch, make_solution
from mes_bench.problem import Problem


class GreedyInsertion(SolverBase):
    name = "greedy"
    kind = "heuristic"
    deterministic = True
    defaults = {}
    description = "cheapest-insertion construction over the action table"

    def solve(self, problem: Problem, *, seed: int, budget: Budget):
        table = problem.table
        E = problem.energy_j
        N, M, K = problem.n_robots, problem.n_sensors, table.m_max
        with Stopwatch() as sw:
            seqs: list[list[int]] = [[] for _ in range(N)]
            current = np.zeros(N, dtype=np.int64)  # row 0: empty action
            unvisited = set(range(M))
            steps = 0
            while unvisited:
                best = (math.inf, -1, -1, -1)
                for r in range(N):
                    if len(seqs[r]) >= K:
                        continue
                    base = E[r, current[r]]
                    for s in sorted(unvisited):
                        for pos in range(len(seqs[r]) + 1):
                            cand = seqs[r][:pos] + [s] + seqs[r][pos:]
                            delta = E[r, table.index_of(cand)] - base
                            if delta < best[0]:
                                best = (delta, r, s, pos)
                _, r, s, pos = best
                if r < 0:  # cannot happen for validated instances (robots x m_max >= M)
                    break
                seqs[r].insert(pos, s)
                current[r] = table.index_of(seqs[r])
                unvisited.discard(s)
                steps += 1
        return make_solution(self, problem, "done", current, iterations=steps, solve_s=sw.s)
