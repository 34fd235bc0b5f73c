"""Greedy insertion heuristic: the simple constructive baseline.

Start with every robot idle. Repeatedly take the cheapest single insertion (robot
with spare capacity, unvisited sensor, position in its sequence), priced as
``E[r, new sequence] - E[r, current sequence]``. Stops when every sensor is visited;
without budgets it always ends acceptable because ``robots x m_max >= sensors``. Deterministic; ties go to
the lowest robot, sensor and position.

Energies come from the action table (``actions="table"``) or from the route oracle
(``actions="oracle"``: all insertions into one robot's tour priced in one
:meth:`~mes_bench.routes.RouteOracle.tour_energies` batch); ``"auto"`` reads the table
when the problem's table is built. Both give the same plan: the oracle's tour energies
equal the table's entries bit for bit. Each robot's insertion costs are kept between
steps and re-priced only when its tour changes (the only robot whose costs change; a
visited sensor is struck out of every robot's costs), so a step prices at most one
robot's ``M x m_max`` insertions.

In oracle mode the insertions are priced lazily: a robot's candidates first get an
admissible lower bound that plans nothing (:meth:`~mes_bench.routes.RouteOracle.trusted_tour_lower_bounds`:
the tour's planned segments exactly, its new ones by their segment bounds), and a
candidate's tour is planned only while its bound could still beat the cheapest exact
insertion. The step taken is the lowest-indexed exact minimum with no bound below or equal
to it left unplanned, so the plan is the one full pricing gives, bit for bit, while far
fewer segments are planned (most insertions are far from any tour and never planned).

Battery budgets (v2): an insertion whose tour would use more than its robot's budget is not
one (its bound over the budget is enough to say so); where no insertion is left, the solve ends
with status ``no_solution`` (a construction can paint itself into that corner).

Time limit: the clock is checked before every step; when it runs out the partial plan is
returned with status ``time_limit`` (not acceptable: some sensors are not visited).
"""

from __future__ import annotations

import numpy as np

from mes_bench.problem import Problem
from mes_bench.solving.base import SolverBase, skip_reason
from mes_bench.solving.contract import Budget, Stopwatch, make_solution
from mes_bench.solving.stop import Deadline
from mes_bench.solving.actions import actions_mode, actions_skip, check_actions_option


def insertion_sequences(seq: list[int], M: int, K: int) -> np.ndarray:
    """Every single insertion into ``seq``: ``(M, K, len + 1)`` sensor indices.

    ``out[s, pos]`` is ``seq`` with ``s`` inserted before its ``pos``-th element
    (``pos = len`` appends); rows with ``pos > len`` repeat the append (masked by the caller).
    """
    L = len(seq)
    base = np.asarray(seq, dtype=np.int64)
    out = np.empty((M, K, L + 1), dtype=np.int64)
    task = np.arange(M, dtype=np.int64)
    for pos in range(K):
        p = min(pos, L)
        out[:, pos, :p] = base[:p]
        out[:, pos, p] = task
        out[:, pos, p + 1:] = base[p:]
    return out


#: Oracle mode: most candidate tours planned in one batch while settling a step.
SETTLE_BATCH = 4


class GreedyInsertion(SolverBase):
    name = "greedy"
    kind = "heuristic"
    deterministic = True
    needs_table = False
    prefers_table = True
    honours_budgets = True
    defaults = {"actions": "auto"}
    description = "cheapest-insertion construction over the action table or the route oracle"

    def __init__(self, **options):
        super().__init__(**options)
        check_actions_option(self)

    def skip(self, problem):
        return actions_skip(self, problem)

    def solve(self, problem: Problem, *, seed: int, budget: Budget):
        reason = skip_reason(self, problem)
        if reason is not None:
            return make_solution(self, problem, "skipped", None, info={"reason": reason})
        mode = actions_mode(self, problem)
        N, M, K = problem.n_robots, problem.n_sensors, problem.m_max
        deadline = Deadline(budget.time_limit_s)
        if mode == "table":
            table, E = problem.table, problem.energy_j
        with Stopwatch() as sw:
            seqs: list[list[int]] = [[] for _ in range(N)]
            base = np.zeros(N)                         # energy of each robot's current tour
            cost = np.full((N, M, K), np.inf)          # insertion costs, cached per robot
            visited = np.zeros(M, dtype=bool)

            exact = np.ones((N, M, K), dtype=bool)     # oracle mode: which costs are planned, not bounds
            oracle = problem.oracle
            B = problem.batteries_j  # battery budgets (v2): an insertion over its robot's is not one

            def price(r: int) -> None:
                L = len(seqs[r])
                if L >= K:
                    cost[r] = np.inf
                    exact[r] = True
                    return
                cand = insertion_sequences(seqs[r], M, K)            # (M, K, L + 1)
                ok = (np.arange(K) <= L)[None, :] & ~np.isin(np.arange(M), seqs[r])[:, None]
                new = np.full((M, K), np.inf)
                rows = cand[ok]
                if mode == "table":
                    new[ok] = E[r, table.indices_of(rows)] if len(rows) else []
                else:
                    lower, known = oracle.trusted_tour_lower_bounds(np.full(len(rows), r, dtype=np.int64), rows)
                    new[ok] = lower
                    exact[r] = True
                    exact[r][ok] = known
                new[new > B[r]] = np.inf  # a bound over the budget: so is the energy
                cost[r] = new - base[r]

            def settle(live: np.ndarray) -> None:
                """Plan candidates until the first minimum of ``live`` is exact and no bound at or
                below it is left (oracle mode; ``live`` is updated with ``cost``)."""
                while True:
                    open_ = ~exact & np.isfinite(live)
                    if not open_.any():
                        return
                    known = np.where(exact, live, np.inf)
                    best = known.min()
                    todo = np.flatnonzero(open_ & (live <= best))
                    if todo.size == 0:
                        return
                    if todo.size > SETTLE_BATCH:
                        todo = todo[np.argsort(live.flat[todo], kind="stable")[:SETTLE_BATCH]]
                    r, s, pos = np.unravel_index(todo, live.shape)
                    cand = np.full((len(todo), K), -1, dtype=np.int64)
                    for q, (rq, sq, pq) in enumerate(zip(r.tolist(), s.tolist(), pos.tolist())):
                        tour = seqs[rq]
                        cand[q, :len(tour) + 1] = tour[:pq] + [sq] + tour[pq:]  # sq inserted before position pq
                    e = oracle.trusted_tour_energies(r.astype(np.int64), cand)
                    e[e > B[r]] = np.inf
                    cost[r, s, pos] = e - base[r]
                    live[r, s, pos] = cost[r, s, pos]
                    exact[r, s, pos] = True

            status, steps = "done", 0
            for r in range(N):
                if deadline.expired():
                    status = "time_limit"
                    break
                price(r)
            while status == "done" and not visited.all():
                if deadline.expired():
                    status = "time_limit"
                    break
                live = np.where(visited[None, :, None], np.inf, cost)
                if mode == "oracle":
                    settle(live)
                k = int(np.argmin(live))                 # first minimum: lowest robot, sensor, position
                if not np.isfinite(live.flat[k]):  # no insertion keeps a budget: no plan
                    status = "no_solution"
                    break
                r, s, pos = np.unravel_index(k, live.shape)
                r, s, pos = int(r), int(s), int(pos)
                seqs[r].insert(pos, s)
                if mode == "oracle":
                    base[r] = problem.oracle.tour_energy(r, seqs[r])   # exact, not a running sum
                else:
                    base[r] = E[r, table.index_of(seqs[r])]
                visited[s] = True
                steps += 1
                price(r)
        tours = [tuple(t) for t in seqs]
        if status == "no_solution":
            return make_solution(self, problem, status, iterations=steps, solve_s=sw.s, info={
                "actions": mode, "reason": f"after {steps} insertions no insertion of the {int((~visited).sum())} "
                                           "sensors left keeps its robot within its battery budget"})
        return make_solution(self, problem, status, tours=tours, iterations=steps, solve_s=sw.s,
                             info={"actions": mode})
