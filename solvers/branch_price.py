"""Exact branch-and-price over routes: no action table, segments planned only where pricing looks.

The model is the set partitioning of ``milp``, over *routes* instead of table rows: a column
is one robot's route (the cheapest ordering of a sensor set), every robot flies exactly one
column (the empty route is a column of cost 0) and every sensor is in exactly one::

    min  sum_p c_p x_p   s.t.   sum_{p of robot r} x_p = 1  (dual mu_r),
                                sum_{p visits s} x_p = 1    (dual pi_s),   x >= 0 (LP), binary.

**Column generation.** The restricted master LP holds the columns generated so far and is
solved with HiGHS through ``highspy`` directly (columns are added with ``addCols``, which
keeps the basis). A route ``p`` of robot ``r`` has reduced cost ``c_p - mu_r - sum_{s in p}
pi_s``, so pricing robot ``r`` is the route oracle's best routes under the node prizes
``pi`` worth more than ``-mu_r`` (:meth:`mes_bench.routes.RouteOracle.best_routes`,
exact labelling; all robots in one call, so each level of the search is one planner batch).
Every round gives a valid lower bound on the node's LP optimum (Lasdon; Farley)::

    z_LB = z_RMP + sum_r min(0, min reduced cost of robot r)

and column generation at a node stops when no route has a negative reduced cost
(``z_LB = z_RMP``). Every row also has an artificial column so that the master stays feasible
under branching. Its cost caps the row's dual (``pi_s <= cost``), which is what keeps pricing
tractable: the set-partitioning master is highly degenerate, and with artificials priced far
above any route (the textbook "big M") the first rounds' duals sit at that cap, every sensor
looks worth a fortune and the labelling cannot prune (10 x 40 with ``m_max`` 8 ran out of
labels in the sixth round that way). So the artificials start cheap, at ``artificial_cost``
times the start plan's energy per sensor, and a row whose artificial a converged LP still uses
has its cost raised tenfold (only that row), until the LP does without them or the cost passes
``BIG_CAP`` times the start plan's energy, when the node is called infeasible (pruned). The
lower bound is valid whatever the costs are (artificials only relax the master; their
reduced costs are nonnegative at the LP's optimum).

**Integer solutions.** A start plan (each sensor to its nearest robot with room, each robot
its cheapest ordering: :func:`nearest_start`) gives an incumbent before the first LP; the
restricted master is solved as a MIP over the generated columns (HiGHS) at the root and then
every ``mip_every`` nodes, improving the incumbent. Before each such MIP a price-and-dive
(:meth:`BranchPrice._dive`, option ``dive_time_share`` of the time left, 0 turns it off)
fixes the routes the node's LP flies at 1 and its most flown fractional one, prices again and
repeats until the LP is integral: a plan, and columns that fit together for the MIP. (The
nearest-robot start is 20-25% above the optimum on the instances measured; the root MIP alone
left ``big_50x200`` 3.3% above its bound after 10 minutes.) ``info["dive_s"]`` includes the
dive's pricing and LP time, which are also in ``pricing_s`` and ``lp_s``.

**Branching** on robot-sensor assignments ``y_rs = sum_{p of r visits s} x_p``: the most
fractional one (closest to 1/2; ties by index) gives a child where robot ``r`` must visit ``s``
(other robots may not) and one where it may not. Pricing enforces it through the oracle's
``required``/``forbidden`` sensors, the master by fixing the columns that violate it to 0.
When every ``y`` is integral each robot's columns in the LP share one sensor set, so the
LP solution is a plan. Nodes are taken best bound first; the search ends when no open node's
bound is below the incumbent (status ``optimal``) or on the time limit (status
``time_limit``, with the incumbent, ``lower_bound_j`` the smallest open bound, and the proven
gap in ``info``).

The action table is never built; ``--time-limit`` bounds the whole solve, segment planning
included (the deadline is checked between pricing calls, LPs and nodes). Pricing also has a
memory budget (option ``max_labels``, the labels of one level of the oracle's search): when a level would exceed it, the
search stops as on the clock (status ``time_limit``, the incumbent and the bound proved so
far, with the round's bound from
:meth:`~mes_bench.routes.RouteOracle.route_value_bounds` in place of exact pricing) and
``info["stopped_by"]`` says which limit stopped it.
"""

from __future__ import annotations

import heapq
import math
import time
from dataclasses import dataclass, field

import numpy as np

from mes_bench.problem import Problem, nearest_sets
from mes_bench.routes import LabelLimitError, PricingTimeout
from mes_bench.routes.pricing import MAX_LABELS
from mes_bench.solving.base import SolverBase
from mes_bench.solving.contract import Budget, make_solution
from mes_bench.solving.stop import Deadline

#: Relative tolerance on reduced costs and bounds (of the incumbent's energy).
TOL = 1e-9
#: Largest artificial cost tried before a node is called infeasible (times the incumbent's energy;
#: beyond about this HiGHS' tolerances stop telling the artificials' costs from the routes').
BIG_CAP = 1e3


class _LPFailure(RuntimeError):
    """HiGHS ended a restricted master LP neither optimal nor on the clock."""


def nearest_start(problem: Problem) -> list[tuple[int, ...]]:
    """A feasible plan fast: sensors to their nearest robot with room, each set in its cheapest order.

    Sensors are taken in order of their distance to the nearest robot (closest first) and
    given to the nearest robot with spare capacity (``m_max``); each robot then flies the
    exact cheapest ordering of its set (:meth:`~mes_bench.routes.RouteOracle.cheapest_orders`).
    """
    oracle = problem.oracle
    sets = nearest_sets(problem)
    tours: list[tuple[int, ...]] = [()] * problem.n_robots
    busy = [r for r in range(problem.n_robots) if sets[r]]
    if busy:
        width = max(len(sets[r]) for r in busy)
        arr = np.full((len(busy), width), -1, dtype=np.int64)
        for i, r in enumerate(busy):
            arr[i, :len(sets[r])] = sets[r]
        _, orders = oracle.cheapest_orders(np.array(busy), arr)
        for i, r in enumerate(busy):
            tours[r] = tuple(int(s) for s in orders[i] if s >= 0)
    return tours


def decision_masks(decisions, N: int, M: int) -> tuple[np.ndarray, np.ndarray]:
    """``(forbidden, required)`` ``(N, M)`` masks of branching decisions ``(robot, sensor, must_visit)``.

    ``must_visit``: the robot visits the sensor and no other robot does; else the robot does not.
    """
    forbidden = np.zeros((N, M), dtype=bool)
    required = np.zeros((N, M), dtype=bool)
    for r, s, must in decisions:
        if must:
            required[r, s] = True
            forbidden[np.arange(N) != r, s] = True
        else:
            forbidden[r, s] = True
    return forbidden, required


@dataclass
class _Node:
    bound: float
    decisions: tuple  # ((robot, sensor, must_visit), ...)
    depth: int = 0


@dataclass
class _Master:
    """The restricted master in HiGHS: rows robots then sensors, columns artificials then routes."""

    N: int
    M: int
    art_cost: float  # the artificials' starting cost (every row)
    robots: list = field(default_factory=list)     # robot of each route column
    sets: list = field(default_factory=list)       # frozenset of sensors of each route column
    orders: list = field(default_factory=list)     # the ordering
    costs: list = field(default_factory=list)
    index: dict = field(default_factory=dict)      # (robot, frozenset) -> column
    ok: np.ndarray | None = None                   # columns the current node allows

    def __post_init__(self):
        import highspy

        from mes_bench.solvers._setpart import silence_highs_banner

        silence_highs_banner()
        self.h = h = highspy.Highs()
        self.retries = 0  # LPs solved again from scratch after a non-optimal warm start (solve)
        h.setOptionValue("output_flag", False)
        self.inf = highspy.kHighsInf
        n = self.N + self.M
        empty_i = np.array([], dtype=np.int32)
        h.addRows(n, np.ones(n), np.ones(n), 0, empty_i, empty_i, np.array([], dtype=float))
        # artificials: one per row (robot rows need them when a branch forbids a robot's empty route)
        idx = np.arange(n, dtype=np.int32)
        self.art_costs = np.full(n, float(self.art_cost))
        self.cover = np.zeros((64, self.M), dtype=bool)  # column x sensor incidence (rows past the count unused)
        h.addCols(n, self.art_costs, np.zeros(n), np.full(n, self.inf), n, idx, idx, np.ones(n))
        self.n_art = n

    def add(self, robot: int, order: tuple, cost: float) -> bool:
        key = (robot, frozenset(order))
        j = self.index.get(key)
        if j is not None:
            if cost < self.costs[j] - 1e-12:
                self.costs[j], self.orders[j] = cost, order
                self.h.changeColCost(self.n_art + j, cost)
            return False
        self.index[key] = len(self.robots)
        self.robots.append(robot)
        self.sets.append(key[1])
        self.orders.append(tuple(order))
        self.costs.append(float(cost))
        j = len(self.robots) - 1
        if j >= len(self.cover):
            self.cover = np.concatenate([self.cover, np.zeros_like(self.cover)])
        self.cover[j, list(order)] = True
        if self.ok is not None:  # generated at the current node, so allowed there
            self.ok = np.append(self.ok, True)
        rows = np.array([robot] + [self.N + s for s in sorted(order)], dtype=np.int32)
        self.h.addCol(float(cost), 0.0, self.inf, len(rows), rows, np.ones(len(rows)))
        return True

    def hints(self, pi: np.ndarray, per_robot: int) -> list[list[tuple[int, ...]]]:
        """Each robot's ``per_robot`` best allowed columns under the prizes ``pi`` (seeds for pricing)."""
        n = len(self.robots)
        out: list[list[tuple[int, ...]]] = [[] for _ in range(self.N)]
        if n == 0:
            return out
        width = max(len(o) for o in self.orders) or 1
        seq = np.full((n, width), self.M, dtype=np.int64)
        for j, o in enumerate(self.orders):
            seq[j, :len(o)] = o
        value = np.append(pi, 0.0)[seq].sum(axis=1) - np.asarray(self.costs)
        rob = np.asarray(self.robots)
        ok = self.ok if self.ok is not None and len(self.ok) == n else np.ones(n, dtype=bool)
        ok = ok & (seq[:, 0] < self.M)  # not the empty route
        order = np.lexsort((-value, rob))
        for j in order[ok[order]]:
            r = rob[j]
            if len(out[r]) < per_robot:
                out[r].append(self.orders[j])
        return out

    def raise_artificials(self, used: np.ndarray, factor: float = 10.0) -> None:
        """Raise the cost of the artificials of the rows ``used`` (a boolean mask over rows)."""
        idx = np.flatnonzero(used).astype(np.int32)
        self.art_costs[idx] *= factor
        self.h.changeColsCost(len(idx), idx, self.art_costs[idx])

    def apply(self, decisions) -> None:
        """Fix to 0 the route columns a node's decisions exclude; free the others."""
        n = len(self.robots)
        if n == 0:
            return
        ok = self.allowed(*decision_masks(decisions, self.N, self.M))
        self.ok = ok
        idx = (self.n_art + np.arange(n)).astype(np.int32)
        self.h.changeColsBounds(n, idx, np.zeros(n), np.where(ok, self.inf, 0.0))

    def allowed(self, forbidden: np.ndarray, required: np.ndarray) -> np.ndarray:
        """Which columns respect ``(N, M)`` masks of forbidden and required robot-sensor pairs."""
        n = len(self.robots)
        cover = self.cover[:n]
        rob = np.asarray(self.robots, dtype=np.int64)
        return ~(cover & forbidden[rob]).any(axis=1) & ~(required[rob] & ~cover).any(axis=1)

    def solve(self, time_left: float):
        """LP: ``(status, value, x routes, art, mu, pi)``."""
        h = self.h
        # HiGHS compares its limit with the run time accumulated over every run of this object
        h.setOptionValue("time_limit", float(h.getRunTime()) + max(float(time_left), 1e-3))
        h.run()
        status = h.modelStatusToString(h.getModelStatus())
        if status not in ("Optimal", "Time limit reached"):
            # a warm start gone bad (HiGHS ends with "Unknown" on some long sequences of added
            # columns): solve the same LP again from scratch, without the basis, once
            self.retries += 1
            h.clearSolver()
            h.setOptionValue("time_limit", float(h.getRunTime()) + max(float(time_left), 1e-3))
            h.run()
            status = h.modelStatusToString(h.getModelStatus())
        sol = h.getSolution()
        x = np.asarray(sol.col_value, dtype=float)
        y = np.asarray(sol.row_dual, dtype=float)
        value = float(h.getInfo().objective_function_value)
        return status, value, x[self.n_art:], x[: self.n_art], y[: self.N], y[self.N:]


class BranchPrice(SolverBase):
    """Branch-and-price over routes priced by the route oracle (module docstring)."""

    name = "branch-price"
    kind = "exact"
    deterministic = True
    needs_table = False
    defaults = {"columns": 8, "mip_every": 20, "mip_time_share": 0.2, "max_labels": MAX_LABELS,
                "artificial_cost": 3.0, "dive_time_share": 0.3}
    description = "exact branch-and-price over routes (column generation by the route oracle, HiGHS), no action table"

    def __init__(self, **options):
        super().__init__(**options)
        o = self.options
        if (int(o["columns"]) < 1 or int(o["mip_every"]) < 1 or not 0 < float(o["mip_time_share"]) <= 1
                or int(o["max_labels"]) < 1 or not float(o["artificial_cost"]) > 0
                or not 0 <= float(o["dive_time_share"]) <= 1):
            raise ValueError(f"solver {self.name!r}: columns, mip_every and max_labels must be >= 1, "
                             f"0 < mip_time_share <= 1, artificial_cost > 0, 0 <= dive_time_share <= 1")

    @classmethod
    def warmup(cls) -> None:
        from mes_bench.solvers._setpart import silence_highs_banner

        silence_highs_banner()

    def skip(self, problem: Problem) -> str | None:
        if problem.oracle is None:
            return "branch-price prices routes through the route oracle, and this problem has none"
        return None

    # -- the search --------------------------------------------------------------------------
    def solve(self, problem: Problem, *, seed: int, budget: Budget):
        reason = self.skip(problem)
        if reason is not None:  # called directly, not through the runner (which skips first)
            return make_solution(self, problem, "skipped", None, info={"reason": reason})
        deadline = Deadline(budget.time_limit_s)
        t0 = time.perf_counter()
        oracle = problem.oracle
        st0 = oracle.stats()
        N, M = problem.n_robots, problem.n_sensors
        clock = {"pricing_s": 0.0, "lp_s": 0.0, "mip_s": 0.0, "dive_s": 0.0}
        start = nearest_start(problem)
        inc_tours = start
        inc_cost = problem.tours_energy(start)
        master = _Master(N, M, art_cost=float(self.options["artificial_cost"]) * max(inc_cost, 1.0) / max(M, 1))
        for r in range(N):
            master.add(r, (), 0.0)
            if start[r]:
                master.add(r, start[r], oracle.tour_energy(r, start[r]))
        build_s = time.perf_counter() - t0
        counters = {"rounds": 0, "nodes": 0, "mips": 0, "dive_nodes": 0, "stopped_by": None}
        heap: list = [(-math.inf, 0, _Node(-math.inf, ()))]
        serial = 1
        trace: list[tuple[float, float, float]] = []  # (seconds, incumbent, global lower bound)
        root_lb = -math.inf

        def record(lower: float) -> None:
            if not trace or trace[-1][1] != inc_cost or trace[-1][2] != lower:
                trace.append((time.perf_counter() - t0, inc_cost, lower))

        stopped = False
        while heap:
            bound, _, node = heapq.heappop(heap)
            if bound >= inc_cost * (1 - TOL):
                continue  # cannot improve the incumbent
            if deadline.expired():
                heapq.heappush(heap, (bound, 0, node))
                stopped = True
                break
            counters["nodes"] += 1
            done, lb, value, x, art = self._column_generation(problem, master, node.decisions, inc_cost, deadline,
                                                               clock, counters)
            lb = max(lb, node.bound)
            if node.depth == 0:
                root_lb = lb
            if not done:  # the time limit cut the node short: it stays open with the bound it proved
                heapq.heappush(heap, (lb, serial, _Node(lb, node.decisions, node.depth)))
                stopped = True
                break
            if lb < inc_cost * (1 - TOL):
                tours = self._integral(master, x, art, N)
                if tours is not None:
                    cost = problem.tours_energy(tours)
                    if cost < inc_cost:
                        inc_cost, inc_tours = cost, tours
                else:
                    if counters["nodes"] == 1 or counters["nodes"] % int(self.options["mip_every"]) == 0:
                        found = self._dive(problem, master, node.decisions, x, inc_cost, deadline, clock, counters)
                        if found is not None and found[0] < inc_cost:
                            inc_cost, inc_tours = found
                        found = self._restricted_mip(problem, master, inc_cost, deadline, clock, counters)
                        if found is not None and found[0] < inc_cost:
                            inc_cost, inc_tours = found
                    if lb < inc_cost * (1 - TOL):
                        r, s = self._branching(master, x, N, M)
                        for must in (True, False):
                            child = _Node(lb, node.decisions + ((r, s, must),), node.depth + 1)
                            heapq.heappush(heap, (lb, serial, child))
                            serial += 1
            record(min([inc_cost] + [b for b, _, _ in heap]))
        open_bounds = [b for b, _, _ in heap if b < inc_cost * (1 - TOL)]
        if stopped and open_bounds:
            lower = min(open_bounds)
            status = "time_limit"
            counters["stopped_by"] = counters["stopped_by"] or "time limit"
        else:
            lower = inc_cost
            status = "optimal"
        lower = min(lower, inc_cost) if math.isfinite(lower) else None
        record(lower if lower is not None else -math.inf)
        st = oracle.stats()
        gap = (inc_cost - lower) / inc_cost if lower is not None and inc_cost > 0 else None
        within = [t for t, inc, lb in trace if inc > 0 and math.isfinite(lb) and (inc - lb) / inc <= 0.01]
        info = {**counters, "columns": len(master.robots), "open_nodes": len(open_bounds), "lp_retries": master.retries,
                "proven_gap": gap, "root_lower_bound_j": root_lb if math.isfinite(root_lb) else None,
                "start_energy_j": problem.tours_energy(start),
                "time_to_1pct_s": within[0] if within else None,
                "gap_trace": [[round(t, 4), inc, lb if math.isfinite(lb) else None] for t, inc, lb in trace],
                "segments_planned": st["segments_planned"] - st0["segments_planned"],
                "share_of_possible_segments": st["share_of_possible"],
                "planning_s": st["planning_s"] - st0["planning_s"], **clock}
        return make_solution(self, problem, status, tours=inc_tours, lower_bound_j=lower, build_s=build_s,
                             solve_s=time.perf_counter() - t0 - build_s, info=info)

    def _column_generation(self, problem, master: _Master, decisions, inc_cost, deadline, clock, counters,
                           art_cap: float | None = None):
        """Column generation at one node: ``(done, lower bound, LP value, x, artificials)``.

        ``done`` is False when the time limit stopped it; the lower bound is then the best
        Lagrangian bound of the rounds that finished (``-inf`` if none did).
        """
        art_cap = BIG_CAP * max(inc_cost, 1.0) if art_cap is None else art_cap
        oracle = problem.oracle
        N, M = problem.n_robots, problem.n_sensors
        forbidden, required = decision_masks(decisions, N, M)
        master.apply(decisions)
        scale = max(inc_cost, 1.0)
        best_lb = -math.inf
        while True:
            if deadline.expired():
                return False, best_lb, math.nan, None, None
            t = time.perf_counter()
            status, value, x, art, mu, pi = master.solve(deadline.remaining())
            clock["lp_s"] += time.perf_counter() - t
            if status != "Optimal":
                if deadline.expired():
                    return False, best_lb, math.nan, None, None
                raise _LPFailure(f"branch-price: the restricted master LP ended with status {status!r} "
                                   f"({deadline.remaining():.1f} s left)")
            counters["rounds"] += 1
            # a route p of robot r has reduced cost c_p - mu_r - pi(p) = -(value_p + mu_r) (HiGHS' duals:
            # reduced costs c - A^T y), so it prices out when its value exceeds beat_r = -mu_r
            beat = -mu
            t = time.perf_counter()
            try:
                k = int(self.options["columns"])
                found = oracle.best_routes(np.arange(N), pi, k=k, forbidden=forbidden, required=required,
                                           min_value=beat + TOL * scale, deadline=deadline,
                                           max_labels=int(self.options["max_labels"]),
                                           hints=master.hints(pi, k + 2))
            except PricingTimeout:
                return False, best_lb, math.nan, None, None
            except LabelLimitError as exc:  # the memory budget of pricing: stop as on the clock, say why
                counters["stopped_by"] = f"label limit: {exc}"
                # a weaker but valid bound: each robot's best route value bounded without labelling
                upper = oracle.route_value_bounds(np.arange(N), pi, forbidden=forbidden)
                best_lb = max(best_lb, value + float(np.minimum(0.0, beat - upper).sum()))
                return False, best_lb, math.nan, None, None
            finally:
                clock["pricing_s"] += time.perf_counter() - t
            added = 0
            min_rc = np.zeros(N)
            for r, routes in enumerate(found):
                for route in routes:
                    min_rc[r] = min(min_rc[r], beat[r] - route.value)
                    added += master.add(r, tuple(route.seq), route.energy_j)
            # robots with no route above mu_r + tol have reduced costs of at least -tol
            lb = value + float(min_rc.sum()) - TOL * scale * int(np.sum(min_rc == 0))
            best_lb = max(best_lb, lb)
            if added == 0:
                used = art > 1e-9
                # converged with artificials: make them dearer, unless the bound already prunes the node
                if used.any() and best_lb < inc_cost * (1 - TOL) and master.art_costs[used].min() < art_cap:
                    master.raise_artificials(used & (master.art_costs < art_cap))
                    continue
                return True, max(best_lb, value - TOL * scale * N), value, x, art

    def _dive(self, problem, master: _Master, decisions, x, inc_cost, deadline, clock, counters):
        """Price-and-dive from a node's LP: a better incumbent, or ``None``.

        Fix the routes the LP flies at 1 and the one it flies most among the fractional ones
        (its robot flies exactly that set, no other robot visits it), price again, repeat until
        the LP is integral (a plan), its bound reaches the incumbent, or the dive's time share
        (``dive_time_share`` of what is left) ends. The dive only looks for plans: its nodes are
        not in the tree and prove nothing; the columns it generates stay in the master (every
        node may use them) and the artificials' costs are put back as they were.
        """
        share = float(self.options["dive_time_share"])
        if share <= 0:
            return None
        N, M = master.N, master.M
        left = deadline.remaining()
        sub = Deadline(None if math.isinf(left) else left * share)
        saved = master.art_costs.copy()
        fixed: set[int] = {r for r, _, must in decisions if must}
        d = list(decisions)
        found = None
        stopped_by = counters["stopped_by"]
        t = time.perf_counter()
        try:
            while True:
                used = [j for j in np.flatnonzero(x > 1e-9) if master.robots[j] not in fixed]
                if not used:
                    break
                used.sort(key=lambda j: (-x[j], j))
                # every route flown at 1, and the most flown fractional one
                pick = [j for j in used if x[j] > 1 - 1e-6] + [j for j in used if x[j] <= 1 - 1e-6][:1]
                taken: set[int] = set()
                for j in pick:
                    r, S = master.robots[j], master.sets[j]
                    if r in fixed or taken & S:
                        continue
                    fixed.add(r)
                    taken |= S
                    d += [(r, s, True) for s in sorted(S)] + [(r, s, False) for s in range(M) if s not in S]
                counters["dive_nodes"] += 1
                try:
                    # the artificials are not raised: a dive whose LP needs them (its fixings left a sensor
                    # no free robot covers cheaply) ends; raising them prices under duals that large, which
                    # on big_50x200 planned 80,000 segments in one dive
                    done, lb, _, x, art = self._column_generation(problem, master, tuple(d), inc_cost, sub, clock,
                                                                  counters, art_cap=master.art_cost)
                except _LPFailure:  # a dive is a heuristic: a numerically failed LP ends it, not the search
                    break
                if not done or lb >= inc_cost * (1 - TOL) or art.sum() > 1e-9:
                    break
                tours = self._integral(master, x, art, N)
                if tours is not None:
                    found = (problem.tours_energy(tours), tours)
                    break
        finally:
            idx = np.arange(len(saved), dtype=np.int32)
            master.art_costs[:] = saved
            master.h.changeColsCost(len(idx), idx, saved)
            clock["dive_s"] += time.perf_counter() - t
            counters["stopped_by"] = stopped_by  # a limit met inside the dive stopped the dive, not the search
        return found

    def _integral(self, master: _Master, x, art, N) -> list[tuple[int, ...]] | None:
        """The plan of an integral LP solution without artificials, else ``None``."""
        if art.sum() > 1e-9:
            return None
        used = np.flatnonzero(x > 1e-9)
        if np.any(np.abs(x[used] - 1.0) > 1e-6):
            return None
        tours: list = [None] * N
        for j in used:
            r = master.robots[j]
            if tours[r] is not None:
                return None
            tours[r] = master.orders[j]
        if any(t is None for t in tours):
            return None
        return tours

    def _branching(self, master: _Master, x, N, M) -> tuple[int, int]:
        y = np.zeros((N, M))
        for j in np.flatnonzero(x > 1e-9):
            r = master.robots[j]
            for s in master.sets[j]:
                y[r, s] += x[j]
        frac = np.abs(y - 0.5)
        frac[(y < 1e-6) | (y > 1 - 1e-6)] = np.inf
        k = int(np.argmin(frac))
        if not np.isfinite(frac.flat[k]):  # y integral but x not (same set twice): cannot happen with dedupe
            raise RuntimeError("branch-price: no fractional assignment to branch on")
        return divmod(k, M)

    def _restricted_mip(self, problem, master: _Master, inc_cost, deadline, clock, counters):
        """The master as a MIP over the generated columns: a better incumbent, or ``None``."""
        import highspy

        left = deadline.remaining() * float(self.options["mip_time_share"])
        if left < 0.05:
            return None
        t = time.perf_counter()
        n = len(master.robots)
        h = highspy.Highs()
        h.setOptionValue("output_flag", False)
        h.setOptionValue("time_limit", float(min(left, 3600.0)))
        h.setOptionValue("mip_rel_gap", 0.0)
        h.setOptionValue("objective_bound", float(inc_cost))
        N, M = master.N, master.M
        rows = N + M
        empty = np.array([], dtype=np.int32)
        h.addRows(rows, np.ones(rows), np.ones(rows), 0, empty, empty, np.array([], dtype=float))
        starts, index = [], []
        for j in range(n):
            starts.append(len(index))
            index.append(master.robots[j])
            index.extend(N + s for s in sorted(master.sets[j]))
        h.addCols(n, np.asarray(master.costs, dtype=float), np.zeros(n), np.ones(n), len(index),
                  np.asarray(starts, dtype=np.int32), np.asarray(index, dtype=np.int32), np.ones(len(index)))
        h.changeColsIntegrality(n, np.arange(n, dtype=np.int32),
                                np.array([highspy.HighsVarType.kInteger] * n))
        h.run()
        clock["mip_s"] += time.perf_counter() - t
        counters["mips"] += 1
        if h.getInfo().primal_solution_status != int(highspy.SolutionStatus.kSolutionStatusFeasible):
            return None
        x = np.asarray(h.getSolution().col_value)
        tours: list = [()] * N
        for j in np.flatnonzero(x > 0.5):
            tours[master.robots[j]] = master.orders[j]
        if not problem.tours_acceptable(tours):
            return None
        return problem.tours_energy(tours), tours
