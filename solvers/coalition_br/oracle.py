"""coalition-br's oracle pricer: the best re-split of robot pairs through the route oracle."""

from __future__ import annotations

import functools
import weakref
from contextlib import contextmanager

import numpy as np

from mes_bench.problem import Problem
from mes_bench.routes.budgets import Penalty
from mes_bench.routes.orders import permutations, sets_per_call
from mes_bench.routes.sets import SetCosts, pool_layout
from mes_bench.solvers.coalition_br import oracle_kernel as kern
from mes_bench.solvers.coalition_br.common import GAIN_TOL, Stopped, objects
from mes_bench.solvers.coalition_br.store import SetStore

#: Sets priced per call of the exact set costs in the oracle pricer (the clock is checked between calls).
ENERGY_SLICE = 64
#: DP steps (pools x subsets x last x previous sensor) of the pool bounds per call, the clock checked
#: between calls: about 20 ms.
POOL_CHUNK_WORK = 1 << 24
#: :meth:`OraclePricer.quick_plan` orders sets of up to this many sensors by the least lower bound over
#: every ordering (720 orderings of 7 segment bounds at 6), larger ones by insertion.
QUICK_ENUMERATE = 6

#: Candidate splits kept per pair between the calls of one search (:mod:`.oracle_kernel`; doubled where a
#: search needs more).
KEPT_SPLITS = 64
#: Splits a pair may ask for in its first round of requests, doubled every round it stays pending. Chosen
#: on uniform_27x80 and clustered_27x80 (quota 1, 2, 4, 8 or all: 1 the fastest or within 5%), held out
#: on ring_27x80 (1 the fastest) and long_14x80 (within 17% of the fastest, 8); plans do not depend on it.
REQUEST_QUOTA = 1
#: Requests (sets the store does not hold) gathered before the kernel hands them over.
REQUEST_ROWS = 4096
#: The compiled store of each route oracle's set costs (:class:`~.store.SetStore`), shared by every solve on
#: it as the set costs are: a function of the instance and the planner alone; a cold cell has its own.
_STORES: "weakref.WeakKeyDictionary[SetCosts, SetStore]" = weakref.WeakKeyDictionary()


@functools.lru_cache(maxsize=1 << 18)
def split_of(pool: tuple, m: int) -> tuple[tuple, tuple]:
    """The two sides of ``pool`` (a sorted tuple) under bit mask ``m``: bit ``t`` sends ``pool[t]`` to
    the first side (cached: a solve examines the same pools' splits many times)."""
    return (tuple(s for t, s in enumerate(pool) if (m >> t) & 1),
            tuple(s for t, s in enumerate(pool) if not (m >> t) & 1))


class OraclePricer:
    """Best re-split of robot pairs through the route oracle (sensor sets as sorted tuples).

    ``level = "exact"``: a split's cost is the sum of the two sets' exact least tour
    energies (:class:`~mes_bench.routes.sets.SetCosts`). Every split of a pool is first
    bounded, all at once, by the heading-free pool bound (``lbp``, no planning); only splits
    whose bound is below the pair's current cost can improve, and they are examined in
    increasing order of that bound, each first against the sum of the two sets' ordering
    bounds (``lbd``) and then exactly, until the next bound exceeds the best split found.
    The result is the exact best split, the same (bit for bit, ties included: the first
    cheapest in the order of :class:`TablePricer`) as over the pruned table. This level runs
    compiled (:mod:`~mes_bench.solvers.coalition_br.oracle_kernel`) over a store of the set
    costs (:class:`~mes_bench.solvers.coalition_br.store.SetStore`); the sets it does not hold
    are priced by :class:`~mes_bench.routes.sets.SetCosts` in batches between kernel calls.

    ``level = "bounds"``: the split's cost is its ``lbp`` (the presolve phase; nothing planned).

    Battery budgets (v2): every cost, exact or bound, is penalised over its robot's budget
    (:class:`~mes_bench.routes.budgets.Penalty`: increasing in the energy, so penalised bounds
    still bound penalised costs and the search stays the exact best split of the penalised costs).
    """

    def __init__(self, problem: Problem, costs: SetCosts | None = None):
        self.problem = problem
        self.K, self.M, self.N = problem.m_max, problem.n_sensors, problem.n_robots
        self.costs_ = costs or problem.oracle.set_costs
        self.penalty = Penalty.of(problem)
        self.level = "exact"
        self.deadline = None  # set by the solve: checked between rounds of exact pricing
        self._start = dict(self.costs_.counters)  # the shared memo's counters: this solve's share only
        self.store = _STORES.get(self.costs_)
        if self.store is None:
            self.store = _STORES[self.costs_] = SetStore(self.K)
        self.counters = {"pairs_priced": 0, "splits_bounded": 0, "splits_candidate": 0, "splits_checked": 0,
                         "splits_priced": 0, "set_requests": 0}
        self._kernel_counters = np.zeros(len(kern.COUNTERS), dtype=np.int64)
        self._kept = KEPT_SPLITS
        self.quota = REQUEST_QUOTA
        p_ss, p_hs = self.costs_.pair_bounds()
        dwell = problem.oracle.dwell_j
        budget = np.full(self.N, np.inf) if self.penalty is None else np.asarray(self.penalty.budget, dtype=float)
        self._fixed = (np.ascontiguousarray(p_ss, dtype=float), np.ascontiguousarray(p_hs, dtype=float),
                       np.zeros(1) if dwell is None else np.ascontiguousarray(dwell, dtype=float), dwell is not None,
                       budget, 0.0 if self.penalty is None else self.penalty.charge,
                       0.0 if self.penalty is None else self.penalty.weight)

    @contextmanager
    def on_bounds(self):
        """Within the block, splits are priced at ``level = "bounds"`` (the presolve phase); the
        exact level again after it, whatever happened inside."""
        previous, self.level = self.level, "bounds"
        try:
            yield self
        finally:
            self.level = previous

    def _pen(self, values, robots):
        """``values`` (energies or their bounds) of tours of ``robots``, penalised over the budgets."""
        return values if self.penalty is None else self.penalty(values, robots)

    def from_sets(self, sets) -> np.ndarray:
        return objects([tuple(sorted(int(s) for s in t)) for t in sets])

    def to_sets(self, rep) -> list[tuple[int, ...]]:
        return [tuple(t) for t in rep]

    def costs(self, sets, robots) -> np.ndarray:
        keys = [(int(r), t) for r, t in zip(robots, sets)]
        if self.level == "exact":
            return self._pen(self.costs_.energy(keys), np.asarray(robots, dtype=np.int64))
        out = np.zeros(len(keys))
        by_p: dict[int, list[int]] = {}
        for n, (_, t) in enumerate(keys):
            by_p.setdefault(len(t), []).append(n)
        for p, rows in by_p.items():
            if p == 0:
                continue
            pools = np.array([keys[n][1] for n in rows], dtype=np.int64)
            rob = np.array([keys[n][0] for n in rows])
            lb = self.costs_.pool_bounds(pools, rob)
            out[rows] = self._pen(lb[:, -1], rob)
        return out

    def start_costs(self, sets, robots) -> np.ndarray:
        """:meth:`costs` of a run's start plan, exact, in slices with the clock checked before each
        (:class:`Stopped` once it has run out: the cheapest orderings of a cold oracle's sets of 8 take
        50-600 ms each, so no grace past the clock is given). A slice holds :data:`ENERGY_SLICE` sets of
        at most 4 sensors (:func:`~mes_bench.routes.orders.sets_per_call`)."""
        keys = [(int(r), t) for r, t in zip(robots, sets)]
        step = sets_per_call(max([len(t) for _, t in keys] + [0]), ENERGY_SLICE)
        out = np.zeros(len(keys))
        for a in range(0, len(keys), step):
            if self.deadline is not None and self.deadline.expired():
                raise Stopped
            out[a:a + step] = self.costs_.energy(keys[a:a + step])
        return self._pen(out, np.asarray(robots, dtype=np.int64))

    def orders(self, sets) -> list[tuple[int, ...]]:
        return [self.costs_.order((r, t)) for r, t in enumerate(sets)]

    def quick_plan(self, sets) -> tuple[list[tuple[int, ...]], np.ndarray]:
        """``(tours, energies)`` of the sets for a run whose clock ran out before they were all priced:
        each set in its cheapest order where that is known; else, up to :data:`QUICK_ENUMERATE` sensors,
        the order with the least lower bound (:meth:`~mes_bench.routes.RouteOracle.trusted_tour_lower_bounds`:
        planned segments where the memo holds them, segment bounds elsewhere; nothing planned), beyond
        that its insertion order on the pair bounds (:func:`~mes_bench.solvers._ruin.insertion_order`).
        Each is priced as it is: ``m_max + 1`` segments a tour, where the cheapest ordering of a set of 8
        plans thousands."""
        from mes_bench.solvers._ruin import insertion_order

        oracle = self.problem.oracle
        D, H = self.costs_.pair_bounds()
        tours: list[tuple[int, ...] | None] = [None] * len(sets)
        by_k: dict[int, list[int]] = {}
        for r, t in enumerate(sets):
            t = tuple(t)
            if not t:
                tours[r] = ()
            elif self.costs_.known((r, t)):
                tours[r] = tuple(self.costs_.order((r, t)))
            elif len(t) <= QUICK_ENUMERATE:
                by_k.setdefault(len(t), []).append(r)
            else:
                tours[r] = tuple(insertion_order(D, H, r, t))
        for k, rows in by_k.items():
            perms = permutations(k)
            base = np.array([sets[r] for r in rows], dtype=np.int64)               # (B, k)
            seqs = base[:, perms].reshape(-1, k)                                    # (B k!, k)
            robot = np.repeat(np.array(rows, dtype=np.int64), len(perms))
            lb, _ = oracle.trusted_tour_lower_bounds(robot, seqs)
            best = lb.reshape(len(rows), len(perms)).argmin(axis=1)
            for b, r in enumerate(rows):
                tours[r] = tuple(int(x) for x in base[b, perms[best[b]]])
        return tours, self._pen(self.problem.tour_energies(tours), np.arange(len(sets)))

    def is_nash(self, sets, penalty: float) -> bool:
        """No robot gains more than ``1e-9`` (relative) by a lone deviation under the marginal utility.

        Robot ``i``'s best deviation is its best route under prizes ``+C`` on its own sensors
        (nobody else visits them) and ``-C`` on the others' (exactly one other robot does):
        :meth:`~mes_bench.routes.RouteOracle.best_routes`, exact.
        """
        N, M = self.N, self.M
        prizes = np.full((N, M), -float(penalty))
        for r, t in enumerate(sets):
            prizes[r, list(t)] = float(penalty)
        own = self.costs_.energy([(r, t) for r, t in enumerate(sets)])
        u = np.array([penalty * len(t) for t in sets]) - own
        best = self.problem.oracle.best_routes(np.arange(N), prizes, k=1)
        top = np.array([routes[0].value for routes in best])
        return bool(np.all(top <= u + 1e-9 * np.maximum(1.0, np.abs(u))))

    def stats(self) -> dict:
        own = dict(self.counters)
        for name, v in zip(kern.COUNTERS, self._kernel_counters.tolist()):
            own[name] += v
        return {**own, **{k: v - self._start.get(k, 0) for k, v in self.costs_.counters.items()}}

    #: :meth:`descend` serves the exact level (:class:`~mes_bench.solvers.coalition_br.run.Run` asks)
    compiled = True

    def price(self, I, J, sets, cost):
        """Gain and best split ``(set_i, set_j)`` of each pair (see the class docstring): no gain and the
        pair's own sets where no split is cheaper."""
        if self.level != "exact":
            return self._price(I, J, sets, cost)
        I, J = np.asarray(I, dtype=np.int64), np.asarray(J, dtype=np.int64)
        gain, mask = np.zeros(len(I)), np.zeros(len(I), dtype=np.int64)
        self.descend(I, J, sets, np.asarray(cost, dtype=float), gain, mask, np.ones(len(I), dtype=bool), 0, 0)
        split_a, split_b = objects(list(sets[I])), objects(list(sets[J]))
        for k in np.flatnonzero(gain > 0).tolist():
            split_a[k], split_b[k] = split_of(tuple(sorted(sets[I[k]] + sets[J[k]])), int(mask[k]))
        return gain, split_a, split_b

    def matrix(self, sets) -> tuple[np.ndarray, np.ndarray]:
        """The sets as the kernels hold them: ``(N, m_max)`` sorted sensors, ``-1`` padded, and their sizes."""
        S = np.full((len(sets), self.K), -1, dtype=np.int64)
        cnt = np.array([len(t) for t in sets], dtype=np.int64)
        for r, t in enumerate(sets):
            S[r, :len(t)] = t
        return S, cnt

    def descend(self, I, J, sets, cost, gain, mask, dirty, moves_left, chunk, logs=None) -> tuple[int, int]:
        """At most ``chunk`` moves of the exact pair descent, in place (:func:`~.oracle_kernel.oracle_descend`
        with the requests answered in between); returns ``(moves, code)``: ``CONVERGED``, ``MOVES_SPENT`` or
        ``CHUNK_SPENT``.

        ``gain`` and ``mask`` hold each pair's gain and best split (a mask over its pool), valid where
        ``dirty`` is false; ``sets`` and ``cost`` (penalised) are updated move by move, so a
        :class:`Stopped` raised while sets are priced (the clock is checked before each batch, and
        between pool-bound chunks of about :data:`POOL_CHUNK_WORK` steps) leaves the plan reached.
        ``logs``: four arrays of at least ``chunk`` entries for the moves (robots and new costs).
        """
        S, cnt = self.matrix(sets)
        P = len(I)
        if logs is None:
            logs = [np.empty(max(1, chunk), dtype=np.int64), np.empty(max(1, chunk), dtype=np.int64),
                    np.empty(max(1, chunk)), np.empty(max(1, chunk))]
        cmask = np.empty((P, self._kept), dtype=np.int64)
        ctot = np.empty((P, self._kept))
        cn = np.full(P, -1, dtype=np.int64)
        ctrunc = np.full(P, np.inf)
        cq = np.zeros(P, dtype=np.int64)
        rkeys = np.empty((REQUEST_ROWS, 2 * (self.K + 1)), dtype=np.int64)
        rbest = np.empty(REQUEST_ROWS)
        rn = np.zeros(1, dtype=np.int64)
        st = self.store
        moves = 0
        while True:
            rn[0] = 0
            n, code = kern.oracle_descend(
                I, J, S, cnt, cost, gain, mask, dirty, cmask, ctot, cn, ctrunc, cq, st.keys, st.lbd, st.energy,
                *self._fixed, self.K, GAIN_TOL, moves_left - moves, chunk - moves, POOL_CHUNK_WORK, self.quota,
                rkeys, rbest, rn, logs[0][moves:], logs[1][moves:], logs[2][moves:], logs[3][moves:],
                self._kernel_counters)
            for r in {int(x) for x in logs[0][moves:moves + n]} | {int(x) for x in logs[1][moves:moves + n]}:
                sets[r] = tuple(int(s) for s in S[r, :cnt[r]])
            moves += n
            if code == kern.REQUESTS:
                try:
                    self._answer(rkeys[:rn[0]], rbest[:rn[0]])
                except Stopped:
                    raise Stopped(moves) from None  # the moves made so far: the caller traces them
            elif code == kern.WORK_SPENT:
                if self.deadline is not None and self.deadline.expired():
                    raise Stopped(moves)
            elif code == kern.OVERFLOW:  # a search needs more kept splits: widen, and bound the dirty pairs again
                self._kept *= 2
                cmask = np.empty((P, self._kept), dtype=np.int64)
                ctot = np.empty((P, self._kept))
                cn[:] = -1
            else:
                return moves, code

    def _answer(self, rows, best) -> None:
        """Settle the requested splits as the Python search did and store what was learnt: both sides'
        ordering bounds (the exact energy where known), then the exact energies of the splits whose
        penalised bounds are not above the pair's best cost, in slices of :data:`ENERGY_SLICE` sets with
        the clock checked before each (a cold oracle plans segments here)."""
        if self.deadline is not None and self.deadline.expired():
            raise Stopped
        sc, W = self.costs_, self.K + 1
        rows = rows.tolist()
        keys = {}
        for row in rows:
            for at in (0, W):
                keys.setdefault((row[at], tuple(s for s in row[at + 1:at + W] if s >= 0)), row[at:at + W])
        self.counters["set_requests"] += len(keys)
        order = list(keys)
        lbd = dict(zip(order, sc.ordering_bound(order).tolist()))
        sides = [((row[0], tuple(s for s in row[1:W] if s >= 0)), (row[W], tuple(s for s in row[W + 1:] if s >= 0)))
                 for row in rows]
        pen = self._pen(np.array([[lbd[a], lbd[b]] for a, b in sides]), np.array([[a[0], b[0]] for a, b in sides]))
        live = pen.sum(axis=1) <= best
        need = list(dict.fromkeys(k for (a, b), ok in zip(sides, live.tolist()) if ok for k in (a, b)
                                  if not sc.known(k)))
        for at in range(0, len(need), ENERGY_SLICE):
            if at and self.deadline is not None and self.deadline.expired():
                raise Stopped
            sc.energy(need[at:at + ENERGY_SLICE])
        energy = np.array([sc.energy_of(k) if sc.known(k) else np.nan for k in order])
        self.store.put(np.array([keys[k] for k in order], dtype=np.int64),
                       np.where(np.isnan(energy), [lbd[k] for k in order], energy), energy)

    def _price(self, I, J, sets, cost):
        n = len(I)
        gain = np.zeros(n)
        split_a, split_b = objects(list(sets[I])), objects(list(sets[J]))
        if n == 0:
            return gain, split_a, split_b
        self.counters["pairs_priced"] += n
        pools = [tuple(sorted(sets[i] + sets[j])) for i, j in zip(I, J)]
        by_p: dict[int, list[int]] = {}
        for k, pool in enumerate(pools):
            by_p.setdefault(len(pool), []).append(k)
        for p, rows in by_p.items():
            if p == 0:
                continue
            rows = np.array(rows)
            P = np.array([pools[k] for k in rows], dtype=np.int64)
            lbi, lbj = self._pool_bounds(P, I[rows]), self._pool_bounds(P, J[rows])
            if self.penalty is not None:
                lbi, lbj = self._pen(lbi, I[rows][:, None]), self._pen(lbj, J[rows][:, None])
            pop, _ = pool_layout(p, self.K)
            full = (1 << p) - 1
            masks = np.flatnonzero((pop <= self.K) & (p - pop <= self.K))
            tot = lbi[:, masks] + lbj[:, full ^ masks]                     # (B, splits)
            self.counters["splits_bounded"] += tot.size
            best = np.argmin(tot, axis=1)
            c = tot[np.arange(len(rows)), best]
            gain[rows] = cost[I[rows]] + cost[J[rows]] - c
            for b, k in enumerate(rows):
                split_a[k], split_b[k] = split_of(pools[k], int(masks[best[b]]))
        return gain, split_a, split_b

    def _pool_bounds(self, P, robots) -> np.ndarray:
        """:meth:`SetCosts.pool_bounds` of the pools ``P`` in chunks of about :data:`POOL_CHUNK_WORK` DP
        steps, the clock checked before each (a pool of 16 sensors, ``m_max`` 8, costs about 15 ms: the
        first pricing of every pair at 200 sensors took 3.2 s at a 2.5 s limit in one call)."""
        B, p = P.shape
        step = max(1, POOL_CHUNK_WORK // max(1, (1 << p) * p * p))
        out = np.empty((B, 1 << p))
        for a in range(0, B, step):
            if self.deadline is not None and self.deadline.expired():
                raise Stopped
            out[a:a + step] = self.costs_.pool_bounds(P[a:a + step], robots[a:a + step])
        return out
