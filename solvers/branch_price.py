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

**Integer solutions.** The first incumbent comes from ``coalition-rr`` (ruin and recreate over
the heading-free bounds, then pair descent: :meth:`BranchPrice._start_plan`) on ``start_share``
of the time limit, or from the nearest-robot plan (:func:`nearest_start`; ``start = "nearest"``,
and the fallback), which is 20-25% above the optimum where coalition-rr's is within 0-2% on the
library. The restricted master is solved as a MIP over the generated columns (HiGHS) at the root
and then every ``mip_every`` nodes, improving the incumbent. Before each such MIP a price-and-dive
(:meth:`BranchPrice._dive`, option ``dive_time_share`` of the time left, 0 turns it off)
fixes the routes the node's LP flies at 1 and its most flown fractional one, prices again and
repeats until the LP is integral: a plan, and columns that fit together for the MIP.
``info["dive_s"]`` includes the dive's pricing and LP time, which are also in ``pricing_s``
and ``lp_s``.

**Subset-row cuts** (Jepsen, Petersen, Spoorendonk and Pisinger 2008) at the root: for a
triple ``S`` of sensors, ``sum_p floor(|p & S| / 2) x_p <= 1`` holds for every plan (two routes
that each visit two sensors of ``S`` would share one). After the root converges,
:meth:`BranchPrice._separate` finds the most violated triples of the LP solution, they join the
master as rows, and column generation runs again with their duals ``sigma_S <= 0`` in pricing
(a route visiting two or three sensors of ``S`` loses ``|sigma_S|``:
:class:`~mes_bench.routes.pricing.Cuts`, exact in the labelling because the penalty depends on
the visited set alone); rounds go on while they close the gap (``max_cuts``, 0 turns them off).
The cuts stay for the whole tree, and the MIPs over the columns get them too.

**Route enumeration** (Baldacci, Christofides and Mingozzi 2008). With the converged root's
duals, a plan costs at least the root LP's value plus the reduced costs of its routes, all
nonnegative; so a route of any plan cheaper than the incumbent has a reduced cost of at most the
root gap (incumbent minus root bound). :meth:`BranchPrice._enumerate` asks the oracle for every
such route (exact labelling with ``k`` one more than the budget left, so a robot's list is
complete when it is shorter); when they fit in ``enumerate_columns``, HiGHS solves the set
partitioning over them and its optimum is the optimum (``info["enumeration"]`` says ``closed``).
The labelling has ``enumerate_time_share`` of the time left; the MIP, the whole problem once the
routes are complete, has all of it, and stopped on the clock its bound is still a valid bound.
A failed enumeration is tried again once a better incumbent has shrunk the root gap to
:data:`ENUM_RETRY` of the last try's.

**Branching** on robot-sensor assignments ``y_rs = sum_{p of r visits s} x_p``: the most
fractional one (closest to 1/2; ties by index) gives a child where robot ``r`` must visit ``s``
(other robots may not) and one where it may not. Pricing enforces it through the oracle's
``required``/``forbidden`` sensors, the master by fixing the columns that violate it to 0.
When every ``y`` is integral each robot's columns in the LP share one sensor set, so the
LP solution is a plan. Nodes are taken best bound first; the search ends when no open node's
bound is below the incumbent (status ``optimal``) or on the time limit (status
``time_limit``, with the incumbent, ``lower_bound_j`` the smallest open bound, and the proven
gap in ``info``).

**Battery budgets** (v2 ``battery_j``). Pricing returns only routes within their robot's budget
(energy is a resource of the labelling: :mod:`mes_bench.routes.pricing`), so every column, the
enumeration's routes and every plan keep to them; the nearest start's tours over a budget are not
columns. Where that start breaks a budget the search has no incumbent at first: tolerances and the
artificials' cap then scale with the nearest plan's energy, and a node whose converged LP still
flies artificials at the cap is infeasible (``info["infeasible_nodes"]``). A search that ends with
every node infeasible proves status ``infeasible``; one stopped on the clock before any plan is
``no_solution``, with the bound it proved.

The action table is never built; ``--time-limit`` bounds the whole solve, segment planning
included (the deadline is checked between pricing calls, LPs and nodes). Pricing has a memory
budget (option ``max_labels``, the labels of one level of the oracle's search), which never ends
the solve: a search over it is split into halves of the robots, then one robot asks for its
single best route, then it is priced heuristically over a restricted candidate list with its
planning-free route value bound in the Lagrangian bound (:meth:`BranchPrice._price`). A node
whose last round was priced that way has a relaxed but valid bound; it is branched on like any
other, and only an integral LP under inexact pricing is left unresolved (its bound stays in the
final bound, ``info["stopped_by"]`` says so). ``info`` counts ``label_limit_hits``,
``heuristic_pricings`` and ``relaxed_nodes``.
"""

from __future__ import annotations

import heapq
import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from mes_bench.problem import Problem, nearest_sets
from mes_bench.routes import Cuts, LabelLimitError, PricingTimeout
from mes_bench.routes.orders import sets_per_call
from mes_bench.routes.pricing import MAX_LABELS
from mes_bench.solving.base import SolverBase, skip_reason
from mes_bench.solving.contract import Budget, make_solution
from mes_bench.solving.sizes import planning_bytes
from mes_bench.solving.stop import Deadline

#: Relative tolerance on reduced costs and bounds (of the incumbent's energy).
TOL = 1e-9
#: Largest artificial cost tried before a node is called infeasible (times the incumbent's energy;
#: beyond about this HiGHS' tolerances stop telling the artificials' costs from the routes').
BIG_CAP = 1e3
#: A failed enumeration is tried again once the root's gap has shrunk to this share of the last try's.
ENUM_RETRY = 0.7
#: The start's ruin stage (:meth:`BranchPrice._start_plan`): four fixed chains of 400 steps per sensor on
#: half of its time, not the filling chain of ``coalition-rr``'s defaults. With the filling chain the start
#: was better (0.68-0.92% above the best-known plan of clustered_67x200 against 1.78%) but the enumeration's
#: MIP then closed in 265 s in one of three 600 s runs and not at all in two, where with this start it
#: closes in 72 s (HiGHS's time on the enumerated routes varies widely with the columns; docs/branch-price.md).
#: Its recreate offers a sensor to every robot (``ruin_granular = 0``), as when this start was measured; the
#: granular recreate of ``coalition-rr``'s defaults was chosen on ``coalition-rr``'s runs, not on this start,
#: and so were its turn surcharges and its string removal: this start prices its steps on the bounds alone
#: and removes the seed's nearest sensors.
START_OPTIONS = {"ruin_chains": 4, "ruin_steps": 400, "ruin_share": 0.5, "ruin_fill": False, "ruin_t1": 0.008,
                 "ruin_runs": 1, "ruin_granular": 0, "ruin_costs": "bounds", "ruin_removal": "radial",
                 "ruin_recreate": "greedy"}
#: Bytes per unit of the label budget (a level's candidate extensions, the first count to reach
#: ``max_labels``, with their labels: robot, nodes, sums, pending arcs, bounds, the dominance
#: sort's keys): tracemalloc peaks of 350-355 B per candidate (6 x 40, m_max 8, random prizes,
#: 15,000-56,000 candidates a level), with a margin; and per enumerated route (its Route, tuple
#: and dict entry, the labelling pool's rows), not measured: a generous allowance.
LABEL_BYTES = 512
ROUTE_BYTES = 1024
#: Subset-row cuts: the least violation separated, the most added per round, and the tail-off
#: rule (a round that closes less than this share of the root gap left is the last).
CUT_MIN_VIOLATION = 0.05
CUTS_PER_ROUND = 100
CUT_TAIL = 0.02
#: Robots whose nearest-robot sets of at most 4 sensors are ordered per call by :func:`nearest_start`
#: (the clock checked between calls; :func:`~mes_bench.routes.orders.sets_per_call` beyond 4).
NEAREST_SLICE = 64
#: Robots labelled together by the enumeration (one planner batch per level for all of them).
ENUM_BATCH = 8


class _LPFailure(RuntimeError):
    """HiGHS ended a restricted master LP neither optimal nor on the clock."""


def nearest_start(problem: Problem, deadline: Deadline | None = None) -> list[tuple[int, ...]]:
    """A feasible plan fast: sensors to their nearest robot with room, each set in its cheapest order.

    Sensors are taken in order of their distance to the nearest robot (closest first) and
    given to the nearest robot with spare capacity (``m_max``); each robot then flies the
    exact cheapest ordering of its set (:meth:`~mes_bench.routes.RouteOracle.cheapest_orders`),
    in slices of robots with ``deadline`` checked before each (a cold oracle's cheapest orderings of
    34 sets of 8 took 0.5 s): once it has run out, the robots left fly their sets in insertion order
    on the pair bounds (:func:`~mes_bench.solvers._ruin.insertion_order`). Where the clock does not
    bind, the plan is the same as in one call.
    """
    from mes_bench.solvers._ruin import insertion_order

    oracle = problem.oracle
    sets = nearest_sets(problem)
    tours: list[tuple[int, ...]] = [()] * problem.n_robots
    busy = [r for r in range(problem.n_robots) if sets[r]]
    if not busy:
        return tours
    width = max(len(sets[r]) for r in busy)
    step = len(busy) if deadline is None else sets_per_call(width, NEAREST_SLICE)
    for a in range(0, len(busy), step):
        part = busy[a:a + step]
        if deadline is not None and deadline.expired():
            D, H = oracle.set_costs.pair_bounds()
            for r in busy[a:]:
                tours[r] = tuple(insertion_order(D, H, r, sets[r]))
            break
        arr = np.full((len(part), width), -1, dtype=np.int64)
        for i, r in enumerate(part):
            arr[i, :len(sets[r])] = sets[r]
        _, orders = oracle.cheapest_orders(np.array(part), arr)
        for i, r in enumerate(part):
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
class _CG:
    """What column generation at a node gives (:meth:`BranchPrice._column_generation`)."""

    done: bool                 # converged (False: the time limit cut it short)
    lower: float               # a valid lower bound on the node's optimum (-inf: none yet)
    value: float = math.nan    # the restricted master LP's value
    x: np.ndarray | None = None    # route columns' values
    art: np.ndarray | None = None  # artificials' values
    mu: np.ndarray | None = None   # robot rows' duals
    pi: np.ndarray | None = None   # sensor rows' duals
    exact: bool = True         # the last round priced every robot exactly
    cuts: Cuts | None = None   # the subset-row cuts under the LP's duals


@dataclass
class _Master:
    """The restricted master in HiGHS: rows robots then sensors, columns artificials then routes."""

    N: int
    M: int
    art_cost: float  # the artificials' starting cost (every row)
    ref: float = 1.0  # the nearest-robot plan's energy: the scale of tolerances while there is no incumbent
    stops: np.ndarray | None = None  # v2: each sensor's stop energy, added to its row's artificial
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
        if self.stops is not None:  # every plan pays a sensor's stop: its artificial prices the travel above it
            self.art_costs[self.N:] += self.stops
        self.cover = np.zeros((64, self.M), dtype=bool)  # column x sensor incidence (rows past the count unused)
        h.addCols(n, self.art_costs, np.zeros(n), np.full(n, self.inf), n, idx, idx, np.ones(n))
        self.n_art = n
        self.trios: list[tuple[int, int, int]] = []  # subset-row cuts, rows N + M + c
        self.trio_inc = np.zeros((self.M, 0), dtype=np.int8)  # sensor x cut incidence

    def scale(self, inc_cost: float) -> float:
        """The energy scale of tolerances and of the artificials' cap: the incumbent's, else :attr:`ref`."""
        return max(inc_cost, 1.0) if math.isfinite(inc_cost) else self.ref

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
        rows = [robot] + [self.N + s for s in sorted(order)]
        if self.trios and order:
            rows += [self.N + self.M + int(c) for c in np.flatnonzero(self.trio_inc[list(order)].sum(axis=0) >= 2)]
        rows = np.array(rows, dtype=np.int32)
        self.h.addCol(float(cost), 0.0, self.inf, len(rows), rows, np.ones(len(rows)))
        return True

    def add_cuts(self, trios) -> None:
        """Subset-row cuts ``sum_p floor(|p & S| / 2) x_p <= 1`` over the sensor triples ``trios``."""
        n = len(self.robots)
        cover = self.cover[:n]
        new = np.zeros((self.M, len(trios)), dtype=np.int8)
        for c, trio in enumerate(trios):
            cols = np.flatnonzero(cover[:, list(trio)].sum(axis=1) >= 2)
            idx = (self.n_art + cols).astype(np.int32)
            self.h.addRow(-self.inf, 1.0, len(idx), idx, np.ones(len(idx)))
            new[list(trio), c] = 1
        self.trios += [tuple(int(s) for s in t) for t in trios]
        self.trio_inc = np.concatenate([self.trio_inc, new], axis=1)

    def partition_mip(self, robots, sets, costs, time_limit_s: float, *, start=None, objective_bound=None):
        """Solve the set partitioning over the columns ``(robots, sets, costs)`` as a MIP in a new HiGHS
        model (rows robots then sensors, with this master's subset-row cuts): ``(highs, status, x)``,
        ``x`` the columns' values when HiGHS holds a feasible solution, else ``None``. ``start``:
        the columns of a known plan (HiGHS prunes against it from the first node)."""
        import highspy

        n = len(robots)
        h = highspy.Highs()
        h.setOptionValue("output_flag", False)
        h.setOptionValue("time_limit", float(min(max(time_limit_s, 1e-3), 1e6)))
        h.setOptionValue("mip_rel_gap", 0.0)
        if objective_bound is not None:
            h.setOptionValue("objective_bound", float(objective_bound))
        rows = self.N + self.M
        empty = np.array([], dtype=np.int32)
        h.addRows(rows, np.ones(rows), np.ones(rows), 0, empty, empty, np.array([], dtype=float))
        starts, index = [], []
        for r, S in zip(robots, sets):
            starts.append(len(index))
            index.append(int(r))
            index.extend(self.N + s for s in sorted(S))
        h.addCols(n, np.asarray(costs, dtype=float), np.zeros(n), np.ones(n), len(index),
                  np.asarray(starts, dtype=np.int32), np.asarray(index, dtype=np.int32), np.ones(len(index)))
        self.add_cut_rows(h, sets)
        h.changeColsIntegrality(n, np.arange(n, dtype=np.int32), np.array([highspy.HighsVarType.kInteger] * n))
        if start is not None:
            sol = highspy.HighsSolution()
            x0 = np.zeros(n)
            x0[list(start)] = 1.0
            sol.col_value = x0.tolist()
            h.setSolution(sol)
        h.run()
        status = h.modelStatusToString(h.getModelStatus())
        feasible = h.getInfo().primal_solution_status == int(highspy.SolutionStatus.kSolutionStatusFeasible)
        return h, status, (np.asarray(h.getSolution().col_value) if feasible else None)

    def add_cut_rows(self, h, sets) -> None:
        """The master's subset-row cuts as rows of another HiGHS model whose columns are the sensor ``sets``
        (valid inequalities: they tighten its LP, never cut off a plan)."""
        if not self.trios or not len(sets):
            return
        rows, cols = [], []
        for j, S in enumerate(sets):
            if len(S) >= 2:
                hit = np.flatnonzero(self.trio_inc[list(S)].sum(axis=0) >= 2)
                rows += hit.tolist()
                cols += [j] * len(hit)
        C = len(self.trios)
        rows, cols = np.asarray(rows, dtype=np.int64), np.asarray(cols, dtype=np.int32)
        order = np.argsort(rows, kind="stable")
        starts = np.searchsorted(rows[order], np.arange(C)).astype(np.int32)
        h.addRows(C, np.full(C, -self.inf), np.ones(C), len(cols), starts, cols[order], np.ones(len(cols)))

    def cuts(self, sigma: np.ndarray):
        """The cuts as pricing sees them under the LP's cut duals ``sigma`` (``None`` without cuts)."""
        if not self.trios:
            return None
        # duals of <= rows are <= 0 in a minimisation; HiGHS' roundoff can leave a few at +1e-12
        return Cuts(np.array(self.trios), np.minimum(sigma, 0.0), self.M)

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
        """LP: ``(status, value, x routes, art, mu, pi, sigma)`` (``sigma``: the cuts' duals)."""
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
        return status, value, x[self.n_art:], x[: self.n_art], y[: self.N], y[self.N:self.N + self.M], \
            y[self.N + self.M:]


def _by_halves(batches, label, counters: dict | None = None):
    """``(batch, label(batch))`` for each batch of robots, in order; a batch whose labelling exceeds
    the label budget is split into two halves, each labelled with the whole budget, and a single
    robot still over it gives ``(batch, None)``. ``counters["label_limit_hits"]`` counts the overruns."""
    todo = [b for b in batches if len(b)][::-1]
    while todo:
        batch = todo.pop()
        try:
            out = label(batch)
        except LabelLimitError:
            if counters is not None:
                counters["label_limit_hits"] += 1
            if len(batch) > 1:
                half = len(batch) // 2
                todo += [batch[half:], batch[:half]]
                continue
            out = None
        yield batch, out


class BranchPrice(SolverBase):
    """Branch-and-price over routes priced by the route oracle (module docstring)."""

    name = "branch-price"
    kind = "exact"
    deterministic = True
    needs_table = False
    honours_budgets = True
    defaults = {"columns": 8, "mip_every": 20, "mip_time_share": 0.2, "max_labels": MAX_LABELS,
                "artificial_cost": 3.0, "dive_time_share": 0.3, "start": "ruin", "start_share": 0.25,
                "enumerate_columns": 200_000, "enumerate_time_share": 0.25, "max_cuts": 1000}
    description = "exact branch-and-price over routes (column generation by the route oracle, HiGHS), no action table"

    def __init__(self, **options):
        super().__init__(**options)
        o = self.options
        if (int(o["columns"]) < 1 or int(o["mip_every"]) < 1 or not 0 < float(o["mip_time_share"]) <= 1
                or int(o["max_labels"]) < 1 or not float(o["artificial_cost"]) > 0
                or not 0 <= float(o["dive_time_share"]) <= 1 or o["start"] not in ("ruin", "nearest")
                or not 0 < float(o["start_share"]) <= 1 or int(o["enumerate_columns"]) < 0
                or not 0 < float(o["enumerate_time_share"]) <= 1 or int(o["max_cuts"]) < 0):
            raise ValueError(f"solver {self.name!r}: columns, mip_every and max_labels must be >= 1, "
                             f"0 < mip_time_share <= 1, artificial_cost > 0, 0 <= dive_time_share <= 1, "
                             f"start 'ruin' or 'nearest', 0 < start_share <= 1, enumerate_columns >= 0 "
                             f"(0: off), 0 < enumerate_time_share <= 1, max_cuts >= 0 (0: off)")

    def memory_bytes(self, sizes, *, table: bool = True) -> int:
        """Working memory beyond the oracle's memos: the planner's batches, one pricing level at the
        label budget (``max_labels`` labels and as many candidates), and the enumeration at its
        column budget (the routes, then HiGHS' MIP over them: ``MILP_PER_*`` of ``_setpart``)."""
        from mes_bench.solvers._setpart import MILP_PER_COLUMN, MILP_PER_NONZERO

        o = self.options
        # a level's labels and candidates are ordered sensor sequences of one robot, and the enumerated
        # routes sensor sets of one robot: neither can outnumber the instance's own
        labels = LABEL_BYTES * min(int(o["max_labels"]), sizes.n_robots * sizes.n_actions)
        enum = min(int(o["enumerate_columns"]), sizes.n_robots * sizes.n_sets) * (
            ROUTE_BYTES + MILP_PER_COLUMN + MILP_PER_NONZERO * (sizes.k + 1))
        return int(planning_bytes(sizes) + labels + enum)

    @classmethod
    def warmup(cls) -> None:
        from mes_bench.solvers._setpart import silence_highs_banner
        from mes_bench.solvers.coalition_br import CoalitionBR

        silence_highs_banner()
        CoalitionBR.warmup()  # the start plan's kernels

    def skip(self, problem: Problem) -> str | None:
        if problem.oracle is None:
            return "branch-price prices routes through the route oracle, and this problem has none"
        return None

    # -- the search --------------------------------------------------------------------------
    def solve(self, problem: Problem, *, seed: int, budget: Budget):
        reason = skip_reason(self, problem)
        if reason is not None:  # called directly, not through the runner (which skips first)
            return make_solution(self, problem, "skipped", None, info={"reason": reason})
        deadline = Deadline(budget.time_limit_s)
        t0 = time.perf_counter()
        oracle = problem.oracle
        st0 = oracle.stats()
        N, M = problem.n_robots, problem.n_sensors
        clock = {key: 0.0 for key in ("pricing_s", "lp_s", "mip_s", "dive_s", "start_s", "enumerate_s", "cuts_s")}
        nearest = nearest_start(problem, deadline)
        near_energies = problem.tour_energies(nearest)
        near_cost = float(near_energies.sum())  # = problem.tours_energy(nearest), without pricing the tours again
        fits = near_energies <= problem.batteries_j  # battery budgets (v2): the tours that may be columns
        # a nearest plan over some budget is no incumbent: the search starts without one (inc_cost inf)
        inc_tours, inc_cost = (nearest, near_cost) if fits.all() else (None, math.inf)
        trace: list[tuple[float, float, float]] = [(time.perf_counter() - t0, inc_cost, -math.inf)]
        t = time.perf_counter()
        found = self._start_plan(problem, seed, deadline)
        clock["start_s"] = time.perf_counter() - t
        if found is not None and found[0] < inc_cost:
            inc_cost, inc_tours = found
            trace.append((time.perf_counter() - t0, inc_cost, -math.inf))
        start_cost = inc_cost
        # the artificials' cost follows the nearest-robot plan whatever the start: the duals it caps
        # (module docstring) do not depend on how good the first incumbent is
        # with stops (v2) the artificials price the travel per sensor, above each sensor's own stop: a cap of
        # three times the mean stop and travel left every route worth its prizes and labels without end
        stops = None if oracle.dwell_j is None else oracle.dwell_j[:M]
        travel = near_cost - (0.0 if stops is None else float(stops.sum()))
        master = _Master(N, M, art_cost=float(self.options["artificial_cost"]) * max(travel, 1.0) / max(M, 1),
                         ref=max(near_cost, 1.0), stops=stops)
        for r in range(N):
            master.add(r, (), 0.0)
            if nearest[r] and fits[r]:
                master.add(r, nearest[r], float(near_energies[r]))
        # the start plan's routes join the master only once the root has converged: a good plan among
        # the first columns makes the first LPs sit at its degenerate vertex, whose duals (measured on
        # long_34x200, m_max 8) made the root's pricing run out of time where it converged without them
        late = [(r, t) for r, t in enumerate(inc_tours or ()) if t and t != nearest[r]]
        build_s = time.perf_counter() - t0
        counters = {"rounds": 0, "nodes": 0, "mips": 0, "dive_nodes": 0, "stopped_by": None, "label_limit_hits": 0,
                    "heuristic_pricings": 0, "relaxed_nodes": 0, "enumerations": 0, "enumerated_routes": 0,
                    "enumeration": None, "cuts": 0, "cut_rounds": 0, "infeasible_nodes": 0}
        heap: list = [(-math.inf, 0, _Node(-math.inf, ()))]
        serial = 1  # trace: (seconds, incumbent, global lower bound), from the nearest-robot plan on
        root_lb = -math.inf
        root = None          # the root's converged column generation (its duals serve the enumeration)
        enum_gap = math.inf  # the gap of the last enumeration that could not close the search
        enum_lower = -math.inf  # a bound proved by an enumeration's MIP stopped on the clock
        relaxed: list[float] = []  # bounds of nodes left unresolved (pricing inexact, LP integral)

        def record(lower: float) -> None:
            if not trace or trace[-1][1] != inc_cost or trace[-1][2] != lower:
                trace.append((time.perf_counter() - t0, inc_cost, lower))

        def enumerate_now() -> bool:
            """Close the search by enumeration (:meth:`_enumerate`) if the root gap shrank enough since the last try."""
            nonlocal inc_cost, inc_tours, enum_gap, enum_lower
            if root is None or not self.options["enumerate_columns"] or not math.isfinite(inc_cost):
                return False
            gap = inc_cost - (root.value - TOL * max(inc_cost, 1.0) * N)
            if not 0 < gap <= ENUM_RETRY * enum_gap:
                return False
            out = self._enumerate(problem, master, root, gap, inc_cost, inc_tours, deadline, clock, counters)
            if out.get("tours") is not None and out["cost"] < inc_cost:
                inc_cost, inc_tours = out["cost"], out["tours"]
            if out.get("lower") is not None:
                enum_lower = max(enum_lower, out["lower"])
            if out.get("closed"):
                return True
            enum_gap = gap
            return False

        stopped = closed = False
        while heap:
            bound, _, node = heapq.heappop(heap)
            if bound >= inc_cost * (1 - TOL) or bound >= enum_lower and enum_lower >= inc_cost * (1 - TOL):
                continue  # cannot improve the incumbent
            if deadline.expired():
                heapq.heappush(heap, (bound, 0, node))
                stopped = True
                break
            counters["nodes"] += 1
            cg = self._column_generation(problem, master, node.decisions, inc_cost, deadline, clock, counters)
            if node.depth == 0 and cg.done:
                for r, t in late:  # reduced costs >= 0 at the converged root: the LP stays as it is
                    master.add(r, t, oracle.tour_energy(r, t))
            if node.depth == 0 and cg.done and cg.exact and int(self.options["max_cuts"]) > 0:
                cg = self._cut_rounds(problem, master, cg, inc_cost, deadline, clock, counters)
            lb = max(cg.lower, node.bound)
            if cg.done and cg.exact and not math.isfinite(inc_cost) and cg.art.sum() > 1e-9:
                # no plan to prune against yet: a converged LP that still needs artificials at the cap
                # is infeasible (module docstring), what the bound would say against any incumbent
                counters["infeasible_nodes"] += 1
                if node.depth == 0:
                    root_lb = lb
                record(min([b for b, _, _ in heap] + relaxed + [math.inf]))
                continue
            if node.depth == 0:
                root_lb = lb
                root = cg if cg.done and cg.exact else None
            if not cg.done:  # the time limit cut the node short: it stays open with the bound it proved
                heapq.heappush(heap, (lb, serial, _Node(lb, node.decisions, node.depth)))
                stopped = True
                break
            if lb < inc_cost * (1 - TOL):
                tours = self._integral(master, cg.x, cg.art, N)
                if tours is not None:
                    cost = problem.tours_energy(tours)
                    if cost < inc_cost:
                        inc_cost, inc_tours = cost, tours
                    if not cg.exact and lb < inc_cost * (1 - TOL):
                        relaxed.append(lb)  # an integral LP that pricing could not prove: nothing to branch on
                else:
                    if counters["nodes"] == 1 or counters["nodes"] % int(self.options["mip_every"]) == 0:
                        found = self._dive(problem, master, node.decisions, cg.x, inc_cost, deadline, clock, counters)
                        if found is not None and found[0] < inc_cost:
                            inc_cost, inc_tours = found
                        found = self._restricted_mip(problem, master, inc_cost, deadline, clock, counters)
                        if found is not None and found[0] < inc_cost:
                            inc_cost, inc_tours = found
                    if enumerate_now():
                        closed = True
                        break
                    if lb < inc_cost * (1 - TOL):
                        r, s = self._branching(master, cg.x, N, M)
                        for must in (True, False):
                            child = _Node(lb, node.decisions + ((r, s, must),), node.depth + 1)
                            heapq.heappush(heap, (lb, serial, child))
                            serial += 1
            record(max(enum_lower, min([inc_cost] + [b for b, _, _ in heap] + relaxed)))
        open_bounds = [] if closed else [b for b, _, _ in heap if b < inc_cost * (1 - TOL)]
        open_bounds += [] if closed else [b for b in relaxed if b < inc_cost * (1 - TOL)]
        if open_bounds and enum_lower < inc_cost * (1 - TOL):
            lower = max(min(open_bounds), enum_lower)
            status = "time_limit" if inc_tours is not None else "no_solution"
            if not stopped:
                counters["stopped_by"] = "label limit: nodes left unresolved by heuristic pricing"
            counters["stopped_by"] = counters["stopped_by"] or "time limit"
        elif inc_tours is None:  # every node infeasible: no plan keeps to the budgets
            lower, status = math.inf, "infeasible"
        else:
            lower = inc_cost
            status = "optimal"
        lower = min(lower, inc_cost) if math.isfinite(lower) else None
        record(lower if lower is not None else -math.inf)
        st = oracle.stats()
        gap = (inc_cost - lower) / inc_cost if lower is not None and math.isfinite(inc_cost) and inc_cost > 0 else None
        within = [t for t, inc, lb in trace if inc > 0 and math.isfinite(lb) and (inc - lb) / inc <= 0.01]
        info = {**counters, "columns": len(master.robots), "open_nodes": len(open_bounds), "lp_retries": master.retries,
                "proven_gap": gap, "root_lower_bound_j": root_lb if math.isfinite(root_lb) else None,
                "start_energy_j": start_cost if math.isfinite(start_cost) else None, "nearest_start_energy_j": near_cost,
                "nearest_start_over_budget": int((~fits).sum()),
                "time_to_1pct_s": within[0] if within else None,
                "gap_trace": [[round(t, 4), inc if math.isfinite(inc) else None, lb if math.isfinite(lb) else None]
                              for t, inc, lb in trace],
                "segments_planned": st["segments_planned"] - st0["segments_planned"],
                "share_of_possible_segments": st["share_of_possible"],
                "planning_s": st["planning_s"] - st0["planning_s"], **clock}
        return make_solution(self, problem, status, tours=inc_tours, lower_bound_j=lower, build_s=build_s,
                             solve_s=time.perf_counter() - t0 - build_s, info=info)

    def _start_plan(self, problem, seed: int, deadline):
        """``(energy, tours)`` of the first incumbent from ruin and recreate plus pair descent, or ``None``.

        ``start = "ruin"``: ``coalition-rr`` (:mod:`mes_bench.solvers.coalition_br` with
        ``presolve = "ruin"``) on ``start_share`` of the time limit (unlimited: run to its end),
        seeded by the run's seed; ``"nearest"``: none (the nearest-robot plan stays the start).
        """
        if self.options["start"] != "ruin" or problem.n_sensors == 0:
            return None
        from mes_bench.solvers.coalition_br import CoalitionBR

        left = deadline.remaining()
        limit = None if math.isinf(left) else float(self.options["start_share"]) * left
        if limit is not None and limit < 1e-3:
            return None
        sol = CoalitionBR(presolve="ruin", restarts=0, actions="oracle", **START_OPTIONS).solve(
            problem, seed=seed, budget=Budget(time_limit_s=limit))
        if not sol.acceptable or sol.tours is None:
            return None
        tours = [tuple(int(s) for s in t) for t in sol.tours]
        return problem.tours_energy(tours), tours

    def _enumerate(self, problem, master: _Master, root: _CG, gap: float, inc_cost, inc_tours, deadline, clock,
                   counters) -> dict:
        """Every route that can be in a plan cheaper than the incumbent, then the exact MIP over them.

        With the root's duals ``(mu, pi)`` (exact pricing, converged: every reduced cost at least
        ``-tol``), any plan ``x`` costs ``sum mu + sum pi + sum of its routes' reduced costs``, and
        the first two terms are the root LP's value; so a route of a plan cheaper than the
        incumbent has a reduced cost of at most ``gap`` = incumbent - root bound (Baldacci,
        Christofides and Mingozzi 2008). The oracle enumerates, per robot, every route of value
        at least ``-mu_r - gap`` (exact labelling, ``k`` routes: complete when a robot has fewer);
        if the routes of every robot fit in ``enumerate_columns``, HiGHS solves the set
        partitioning over them (with the incumbent's routes and the root's subset-row cuts): its
        optimum is the optimum (``closed``), or, stopped on the clock, its bound is a valid bound.
        With cuts the same holds: their duals are ``<= 0`` and a plan's cut rows are at most 1, so
        a plan costs at least the LP's value plus its routes' reduced costs. Time: the labelling
        gets ``enumerate_time_share`` of what is left; the MIP, being the whole problem once the
        routes are complete, everything that is left.
        """
        N = problem.n_robots
        total = int(self.options["enumerate_columns"])
        left = deadline.remaining()
        sub = Deadline(None if math.isinf(left) else left * float(self.options["enumerate_time_share"]))
        counters["enumerations"] += 1
        t = time.perf_counter()
        out: dict = {}
        try:
            min_value = -root.mu - gap - TOL * max(inc_cost, 1.0)
            routes = self._enumerate_routes(problem.oracle, root.pi, min_value, total, sub, root.cuts)
            if isinstance(routes, str):
                counters["enumeration"] = routes
                return out
            counters["enumerated_routes"] = sum(len(rs) for rs in routes)
            cols: dict = {}
            for r, rs in enumerate(routes):
                for route in rs:
                    key = (r, frozenset(route.seq))
                    if key not in cols or route.energy_j < cols[key][0]:
                        cols[key] = (route.energy_j, tuple(route.seq))
            for r, tour in enumerate(inc_tours):  # feasible, whatever the tolerances
                key = (r, frozenset(tour))
                if key not in cols:
                    cols[key] = (problem.oracle.tour_energy(r, tour) if tour else 0.0, tuple(tour))
            keys = list(cols)
            where = {key: j for j, key in enumerate(keys)}
            # the routes are complete: this MIP is the whole problem, and it gets the whole time left
            h, status, x = master.partition_mip(
                [r for r, _ in keys], [S for _, S in keys], [cols[key][0] for key in keys], deadline.remaining(),
                start=[where[(r, frozenset(tour))] for r, tour in enumerate(inc_tours)])
            info = h.getInfo()
            if x is not None:
                tours: list = [()] * N
                for j in np.flatnonzero(x > 0.5):
                    tours[keys[j][0]] = cols[keys[j]][1]
                if problem.tours_acceptable(tours):
                    out["cost"], out["tours"] = problem.tours_energy(tours), tours
            if status == "Optimal" and "tours" in out:
                out["closed"] = True
                counters["enumeration"] = f"closed: {len(keys):,} routes, MIP optimal"
            else:
                bound = float(info.mip_dual_bound)
                if math.isfinite(bound):
                    out["lower"] = bound
                counters["enumeration"] = f"{len(keys):,} routes, MIP stopped ({status})"
            return out
        finally:
            clock["enumerate_s"] += time.perf_counter() - t

    def _enumerate_routes(self, oracle, pi, min_value, total: int, deadline, cuts=None):
        """Each robot's routes of value at least ``min_value[r]``, at most ``total`` in all, or why not.

        Robots go in batches of :data:`ENUM_BATCH` (a batch over the label limit is halved:
        :func:`_by_halves`), each robot asked for one route more than the budget has left: it
        returns fewer exactly when its enumeration is complete.
        """
        N = len(min_value)
        limit = int(self.options["max_labels"])
        routes: list = [[] for _ in range(N)]
        left = total

        def label(batch):  # reads ``left`` when called: after the batches before it
            return oracle.best_routes(batch, pi, k=left + 1, min_value=min_value[batch], deadline=deadline,
                                      max_labels=limit, cuts=cuts)

        try:
            for batch, out in _by_halves([np.arange(lo, min(lo + ENUM_BATCH, N)) for lo in range(0, N, ENUM_BATCH)],
                                         label):
                if out is None:
                    return f"robot {int(batch[0])}'s enumeration exceeds the label limit"
                for r, rs in zip(batch, out):
                    routes[r] = rs
                left -= sum(len(rs) for rs in out)
                if left < 0:
                    return f"more than enumerate_columns ({total:,}) routes within the gap"
        except PricingTimeout:
            return "the enumeration's time share ran out"
        return routes

    def _column_generation(self, problem, master: _Master, decisions, inc_cost, deadline, clock, counters,
                           art_cap: float | None = None) -> _CG:
        """Column generation at one node (:class:`_CG`).

        ``done`` is False when the time limit stopped it; the lower bound is then the best
        Lagrangian bound of the rounds that finished (``-inf`` if none did). ``exact`` is False
        when the last round priced some robot only heuristically (:meth:`_price`): the LP may
        then not be optimal over every route, and the bound holds the relaxed terms.
        """
        scale = master.scale(inc_cost)
        art_cap = BIG_CAP * scale if art_cap is None else art_cap
        oracle = problem.oracle
        N, M = problem.n_robots, problem.n_sensors
        forbidden, required = decision_masks(decisions, N, M)
        master.apply(decisions)
        best_lb = -math.inf
        while True:
            if deadline.expired():
                return _CG(False, best_lb)
            t = time.perf_counter()
            status, value, x, art, mu, pi, sigma = master.solve(deadline.remaining())
            clock["lp_s"] += time.perf_counter() - t
            if status != "Optimal":
                if deadline.expired():
                    return _CG(False, best_lb)
                raise _LPFailure(f"branch-price: the restricted master LP ended with status {status!r} "
                                   f"({deadline.remaining():.1f} s left)")
            counters["rounds"] += 1
            # a route p of robot r has reduced cost c_p - mu_r - pi(p) = -(value_p + mu_r) (HiGHS' duals:
            # reduced costs c - A^T y), so it prices out when its value exceeds beat_r = -mu_r
            beat = -mu
            t = time.perf_counter()
            try:
                cuts = master.cuts(sigma)
                found, upper = self._price(oracle, pi, beat + TOL * scale, forbidden, required, deadline,
                                           master.hints(pi, int(self.options["columns"]) + 2), counters, cuts)
            except PricingTimeout:
                return _CG(False, best_lb)
            finally:
                clock["pricing_s"] += time.perf_counter() - t
            added = 0
            min_rc = np.zeros(N)
            for r, routes in enumerate(found):
                for route in routes:
                    min_rc[r] = min(min_rc[r], beat[r] - route.value)
                    added += master.add(r, tuple(route.seq), route.energy_j)
            inexact = np.isfinite(upper)
            # robots with no route above mu_r + tol have reduced costs of at least -tol; a robot priced
            # only heuristically (its labelling over the label budget) has no route worth more than the
            # planning-free bound ``upper``: a weaker but valid term
            tol_terms = TOL * scale * int(np.sum((min_rc == 0) & ~inexact))
            min_rc[inexact] = np.minimum(min_rc[inexact], beat[inexact] - upper[inexact])
            lb = value + float(min_rc.sum()) - tol_terms
            best_lb = max(best_lb, lb)
            if added == 0:
                used = art > 1e-9
                # converged with artificials: make them dearer, unless the bound already prunes the node
                if used.any() and best_lb < inc_cost * (1 - TOL) and master.art_costs[used].min() < art_cap:
                    master.raise_artificials(used & (master.art_costs < art_cap))
                    continue
                if inexact.any():
                    counters["relaxed_nodes"] += 1
                    return _CG(True, best_lb, value, x, art, mu, pi, exact=False, cuts=cuts)
                return _CG(True, max(best_lb, value - TOL * scale * N), value, x, art, mu, pi, cuts=cuts)

    def _cut_rounds(self, problem, master: _Master, cg: _CG, inc_cost, deadline, clock, counters) -> _CG:
        """Subset-row cuts at the root: separate, add, price again, while they raise the bound.

        Rounds stop when no triple is violated by at least :data:`CUT_MIN_VIOLATION`, the cut
        budget ``max_cuts`` is spent, a round closes less than :data:`CUT_TAIL` of the gap left,
        the bound reaches the incumbent, or the clock or a pricing that is not exact ends them.
        Every bound proved on the way stays valid (cuts are valid inequalities).
        """
        limit = int(self.options["max_cuts"])
        t = time.perf_counter()
        try:
            while len(master.trios) < limit and cg.lower < inc_cost * (1 - TOL) and not deadline.expired():
                trios = self._separate(master, cg.x, limit - len(master.trios))
                if not trios:
                    break
                master.add_cuts(trios)
                counters["cut_rounds"] += 1
                new = self._column_generation(problem, master, (), inc_cost, deadline, clock, counters)
                if not new.done:
                    return replace(cg, lower=max(cg.lower, new.lower))
                gain = new.lower - cg.lower
                cg = replace(new, lower=max(cg.lower, new.lower))
                if not new.exact or gain < CUT_TAIL * (inc_cost - cg.lower + gain):
                    break
        finally:
            counters["cuts"] = len(master.trios)
            clock["cuts_s"] += time.perf_counter() - t
        return cg

    @staticmethod
    def _separate(master: _Master, x: np.ndarray, room: int) -> list[tuple[int, int, int]]:
        """The most violated subset-row cuts on sensor triples of the LP solution ``x`` (at most ``room``).

        A triple's left side is the flow of the columns that visit at least two of its sensors;
        candidates are the triples with two sensors joined in a fractional column and the third
        joined to one of them, scored exactly over the columns in use.
        """
        used = np.flatnonzero(x > 1e-6)
        frac = used[x[used] < 1 - 1e-6]
        if len(frac) < 2:
            return []
        M = master.M
        cover = master.cover[used].astype(np.float64)  # used columns x sensors
        w = x[used]
        W = (cover * w[:, None]).T @ cover  # pair flows: W[a, b] = flow of columns with a and b
        np.fill_diagonal(W, 0.0)
        fcover = master.cover[frac]
        pairs = set()
        for j in range(len(frac)):
            sensors = np.flatnonzero(fcover[j])
            for i, a in enumerate(sensors):
                for b in sensors[i + 1:]:
                    pairs.add((int(a), int(b)))
        have = set(master.trios)
        cand = set()
        nbr = [np.flatnonzero(W[a] > 1e-6) for a in range(M)]
        for a, b in pairs:
            for c in np.union1d(nbr[a], nbr[b]):
                c = int(c)
                if c != a and c != b:
                    trio = tuple(sorted((a, b, c)))
                    if trio not in have:
                        cand.add(trio)
        if not cand:
            return []
        trios = np.array(sorted(cand), dtype=np.int64)
        lhs = np.zeros(len(trios))
        step = max(1, (1 << 22) // max(len(used), 1))
        for lo in range(0, len(trios), step):
            t = trios[lo:lo + step]
            hits = cover[:, t[:, 0]] + cover[:, t[:, 1]] + cover[:, t[:, 2]]  # columns x triples
            lhs[lo:lo + step] = w @ (hits >= 2)
        viol = lhs - 1.0
        order = np.argsort(-viol, kind="stable")
        order = order[viol[order] >= CUT_MIN_VIOLATION][:min(room, CUTS_PER_ROUND)]
        return [tuple(int(s) for s in trios[i]) for i in order]

    def _price(self, oracle, pi, min_value, forbidden, required, deadline, hints, counters, cuts=None):
        """Every robot's best routes under the prizes ``pi``, within the label budget: ``(found, upper)``.

        All robots are labelled in one search (one planner batch per level); a search over the
        label budget (``max_labels``: one level's labels or candidate extensions) is split into
        two halves of the robots, each with the whole budget, down to one robot; one robot over
        the budget is labelled for its single best route, and if that too exceeds it, priced
        heuristically over a restricted candidate list (:meth:`_restricted`). ``upper[r]`` is
        ``inf`` where robot ``r`` was priced exactly, else the planning-free upper bound on its
        best route value (:meth:`~mes_bench.routes.RouteOracle.route_value_bounds`).
        """
        N = len(min_value)
        k, limit = int(self.options["columns"]), int(self.options["max_labels"])
        found: list = [[] for _ in range(N)]
        upper = np.full(N, math.inf)

        def label(batch):
            return oracle.best_routes(batch, pi, k=k, forbidden=forbidden[batch], required=required[batch],
                                      min_value=min_value[batch], deadline=deadline, max_labels=limit,
                                      hints=[hints[r] for r in batch], cuts=cuts)

        for batch, out in _by_halves([np.arange(N)], label, counters):
            if out is not None:
                for r, routes in zip(batch, out):
                    found[r] = routes
                continue
            r = int(batch[0])
            try:
                if k > 1:  # its one best route: dominance and the threshold both tighten
                    found[r] = oracle.best_routes(r, pi, k=1, forbidden=forbidden[r], required=required[r],
                                                  min_value=min_value[r], deadline=deadline, max_labels=limit,
                                                  hints=hints[r], cuts=cuts)
                    continue
            except LabelLimitError:
                counters["label_limit_hits"] += 1
            counters["heuristic_pricings"] += 1
            found[r] = self._restricted(oracle, r, pi, min_value[r], forbidden[r], required[r], deadline, limit,
                                        cuts)
            upper[r] = float(oracle.route_value_bounds([r], pi, forbidden=forbidden[r][None])[0])
        return found, upper

    @staticmethod
    def _restricted(oracle, r, pi, min_value, forbidden, required, deadline, limit, cuts=None):
        """Good routes of robot ``r`` (not proven best) over its most promising sensors.

        The candidate list: the required sensors and the allowed ones of highest prize less
        the planning-free bound of a one-sensor tour, ``2 m_max`` of them, halved while its
        labelling still exceeds the label budget (empty when even ``m_max`` do).
        """
        P_home = oracle.bounds.pairs()[1][r]
        score = np.where(forbidden, -np.inf, pi - 2.0 * P_home)
        score[required] = np.inf
        width = 2 * oracle.m_max
        while width >= max(oracle.m_max, 1):
            keep = np.argsort(-score, kind="stable")[:width]
            mask = np.ones(len(pi), dtype=bool)
            mask[keep[np.isfinite(score[keep]) | required[keep]]] = False
            try:
                return oracle.best_routes(r, pi, k=1, forbidden=mask | forbidden, required=required,
                                          min_value=min_value, deadline=deadline, max_labels=limit, cuts=cuts)
            except LabelLimitError:
                width //= 2
        return []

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
                    cg = self._column_generation(problem, master, tuple(d), inc_cost, sub, clock, counters,
                                                 art_cap=master.art_cost)
                except _LPFailure:  # a dive is a heuristic: a numerically failed LP ends it, not the search
                    break
                if not cg.done or cg.lower >= inc_cost * (1 - TOL) or cg.art.sum() > 1e-9:
                    break
                x, art = cg.x, cg.art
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
        left = deadline.remaining() * float(self.options["mip_time_share"])
        if left < 0.05:
            return None
        t = time.perf_counter()
        N = master.N
        _, _, x = master.partition_mip(master.robots, master.sets, master.costs, min(left, 3600.0),
                                       objective_bound=inc_cost if math.isfinite(inc_cost) else None)
        clock["mip_s"] += time.perf_counter() - t
        counters["mips"] += 1
        if x is None:
            return None
        tours: list = [()] * N
        for j in np.flatnonzero(x > 0.5):
            tours[master.robots[j]] = master.orders[j]
        if not problem.tours_acceptable(tours):
            return None
        return problem.tours_energy(tours), tours
