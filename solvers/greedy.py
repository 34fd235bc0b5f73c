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

In oracle mode the insertions are priced lazily, in three tiers of admissible lower bounds
that plan nothing: first each candidate tour's heading-free pair bounds
(:meth:`~mes_bench.routes.RouteOracle.stop_pair_bounds`, one vectorised sum per robot, less a
relative :data:`PAIR_SLACK` against rounding), then, for a candidate whose pair bound could still
beat the cheapest exact insertion, its segment bounds
(:meth:`~mes_bench.routes.RouteOracle.trusted_tour_lower_bounds`: the tour's planned segments
exactly, its new ones by their segment bounds), and a candidate's tour is planned only while that
bound could still beat it. The step taken is the lowest-indexed exact minimum with no bound below
or equal to it left unresolved, so the plan is the one full pricing gives, bit for bit, while far
fewer segments are bounded and planned (most insertions are far from any tour).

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


def pair_bounds(into: np.ndarray, out: np.ndarray, back: np.ndarray, seq: list[int]) -> np.ndarray:
    """``(M, len + 1)`` lower bounds on the energy of ``seq`` with sensor ``s`` inserted before position
    ``pos`` (``pos = len`` appends): the heading-free pair bounds of the new tour's segments, ``into`` ``(M, M)`` sensor to sensor, ``out`` and ``back`` ``(M,)`` the robot's home to
    and from each sensor (stops counted as in :meth:`~mes_bench.routes.RouteOracle.stop_pair_bounds`),
    lowered by :data:`PAIR_SLACK` of themselves."""
    M = into.shape[0]
    L = len(seq)
    t = np.asarray(seq, dtype=np.int64)
    whole = 0.0 if L == 0 else out[t[0]] + back[t[-1]] + float(into[t[:-1], t[1:]].sum())
    bound = np.empty((M, L + 1))
    for p in range(L + 1):
        if L == 0:
            d = out + back
        elif p == 0:  # home -> s -> t[0]
            d = out + into[:, t[0]] - out[t[0]]
        elif p == L:  # t[-1] -> s -> home
            d = into[t[-1], :] + back - back[t[-1]]
        else:
            d = into[t[p - 1], :] + into[:, t[p]] - into[t[p - 1], t[p]]
        bound[:, p] = whole + d
    return bound * (1.0 - PAIR_SLACK)


def lowest(values: np.ndarray, k: int) -> np.ndarray:
    """Positions of ``k`` of the smallest ``values`` (``k < len(values)``; which of equal values is left to
    the partition: the order candidates are resolved in does not change the step taken)."""
    return np.argpartition(values, k - 1)[:k]


#: Oracle mode: most candidate tours planned in one batch while settling a step.
SETTLE_BATCH = 4
#: Oracle mode: most candidates whose pair bounds are replaced by segment bounds in one batch while no
#: insertion is exact yet (after that, :data:`REFINE_CHUNK`).
REFINE_BATCH = 256
#: Oracle mode: most candidates given segment bounds in one batch afterwards (the clock is checked
#: between batches: at 1,000 sensors the candidates at or below the first exact insertion number in the
#: hundreds of thousands).
REFINE_CHUNK = 4096
#: Oracle mode: the pair bounds' sum is lowered by this share of itself, so that its rounding (another
#: order of additions than the tour energy's) cannot lift it above the energy.
PAIR_SLACK = 1e-9
#: Oracle mode tiers of a candidate's cost: a pair bound, a segment bound, the planned energy.
PAIR, SEGMENT, EXACT = 0, 1, 2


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
            padded = np.full((N, K), -1, dtype=np.int64)  # the tours as rows, -1 after their last sensor
            base = np.zeros(N)                         # energy of each robot's current tour
            cost = np.full((N, M, K), np.inf)          # insertion costs, cached per robot
            visited = np.zeros(M, dtype=bool)

            tier = np.full((N, M, K), EXACT, dtype=np.int8)  # oracle mode: what each cost is (PAIR, SEGMENT, EXACT)
            oracle = problem.oracle
            B = problem.batteries_j  # battery budgets (v2): an insertion over its robot's is not one
            if mode == "oracle":
                into, out, back = oracle.stop_pair_bounds()

            def price(r: int) -> None:
                L = len(seqs[r])
                if L >= K:
                    cost[r] = np.inf
                    tier[r] = EXACT
                    return
                ok = (np.arange(K) <= L)[None, :] & ~np.isin(np.arange(M), seqs[r])[:, None]
                new = np.full((M, K), np.inf)
                if mode == "table":
                    rows = insertion_sequences(seqs[r], M, K)[ok]    # (M, K, L + 1) candidates
                    new[ok] = E[r, table.indices_of(rows)] if len(rows) else []
                else:
                    new[:, :L + 1] = pair_bounds(into, out[r], back[r], seqs[r])
                    new[~ok] = np.inf
                    tier[r] = EXACT
                    tier[r][ok] = PAIR
                new[new > B[r]] = np.inf  # a bound over the budget: so is the energy
                cost[r] = new - base[r]

            def candidates(flat: np.ndarray) -> tuple:
                """``(r, s, pos, tours)``: the candidates at flat indices of ``cost``, their tours padded to ``K``."""
                r, s, pos = np.unravel_index(flat, cost.shape)
                col = np.arange(K)[None, :]
                at = pos[:, None]  # s inserted before position pos: the tour's sensors before it, s, the rest
                # (the rest shifted by one from the tour's padding: -1 past the new tour's end)
                cand = padded[r[:, None], np.where(col < at, col, np.maximum(col - 1, 0))]
                return r.astype(np.int64), s, pos, np.where(col == at, s[:, None], cand)

            def store(r, s, pos, energy, kind, live: np.ndarray) -> None:
                """Costs of the candidates ``(r, s, pos)`` from tour energies (or bounds) ``energy`` of tier
                ``kind``; over the robot's budget, none."""
                energy[energy > B[r]] = np.inf
                cost[r, s, pos] = energy - base[r]
                live[r, s, pos] = cost[r, s, pos]
                tier[r, s, pos] = kind

            def refine(flat: np.ndarray, live: np.ndarray) -> None:
                """Segment bounds for the candidates at ``flat`` (their pair bounds were below the cheapest exact
                insertion): exact where every segment is planned."""
                r, s, pos, cand = candidates(flat)
                lower, known = oracle.trusted_tour_lower_bounds(r, cand, memoise=False)  # few are asked twice
                store(r, s, pos, lower, np.where(known, EXACT, SEGMENT), live)

            def settle(live: np.ndarray) -> bool:
                """Plan candidates until the first minimum of ``live`` is exact and no bound at or
                below it is left (oracle mode; ``live`` is updated with ``cost``); ``False`` where the
                clock ran out first (it is checked before every batch)."""
                flat, kind = live.reshape(-1), tier.reshape(-1)  # views: updates through live, tier show
                exact = kind == EXACT
                best = flat[exact].min() if exact.any() else np.inf
                # the open candidates at or below the cheapest exact insertion; best only falls and the costs
                # outside todo do not change, so later rounds filter todo alone
                todo = np.flatnonzero(~exact & (flat <= best) & np.isfinite(flat))
                while todo.size:
                    if deadline.expired():
                        return False
                    pairs = todo[kind[todo] == PAIR]
                    if pairs.size:  # pair bounds first: segment bounds plan nothing
                        most = REFINE_BATCH if not np.isfinite(best) else REFINE_CHUNK
                        if pairs.size > most:
                            pairs = pairs[lowest(flat[pairs], most)]
                        refine(pairs, live)
                        done = pairs
                    else:
                        done = todo
                        if todo.size > SETTLE_BATCH:
                            done = todo[lowest(flat[todo], SETTLE_BATCH)]
                        r, s, pos, cand = candidates(done)
                        store(r, s, pos, oracle.trusted_tour_energies(r, cand), EXACT, live)
                    newly = done[kind[done] == EXACT]
                    if newly.size:
                        best = min(best, flat[newly].min())
                    todo = todo[(kind[todo] != EXACT) & (flat[todo] <= best) & np.isfinite(flat[todo])]
                return True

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
                if mode == "oracle" and not settle(live):
                    status = "time_limit"
                    break
                k = int(np.argmin(live))                 # first minimum: lowest robot, sensor, position
                if not np.isfinite(live.flat[k]):  # no insertion keeps a budget: no plan
                    status = "no_solution"
                    break
                r, s, pos = np.unravel_index(k, live.shape)
                r, s, pos = int(r), int(s), int(pos)
                seqs[r].insert(pos, s)
                padded[r, :len(seqs[r])] = seqs[r]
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
