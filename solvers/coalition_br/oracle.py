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
from mes_bench.solvers.coalition_br.common import Stopped, objects

#: Sets priced per call of the exact set costs in the oracle pricer (the clock is checked between calls).
ENERGY_SLICE = 64
#: DP steps (pools x subsets x last x previous sensor) of the pool bounds per call, the clock checked
#: between calls: about 20 ms.
POOL_CHUNK_WORK = 1 << 24
#: :meth:`OraclePricer.quick_plan` orders sets of up to this many sensors by the least lower bound over
#: every ordering (720 orderings of 7 segment bounds at 6), larger ones by insertion.
QUICK_ENUMERATE = 6

#: The exact best re-split of a pair, memoised per route oracle (its :class:`SetCosts`) like the set
#: energies it is computed from: ``(i, j, set_i, set_j) -> (gain, set_i', set_j')``. It is a function of
#: the instance and the planner alone, so every solve on one oracle shares it; a cold cell has its own.
_PAIR_MEMOS: "weakref.WeakKeyDictionary[SetCosts, dict]" = weakref.WeakKeyDictionary()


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
    cheapest in the order of :class:`TablePricer`) as over the pruned table.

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
        self._pair_memo: dict = _PAIR_MEMOS.setdefault(self.costs_, {})
        self.counters = {"pairs_memo": 0, "pairs_priced": 0, "splits_bounded": 0, "splits_candidate": 0, "splits_checked": 0,
                         "splits_priced": 0}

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
        return {**self.counters, **{k: v - self._start.get(k, 0) for k, v in self.costs_.counters.items()}}

    def price(self, I, J, sets, cost):
        """Gain and best split ``(set_i, set_j)`` of each pair (see the class docstring).

        At the exact level the answer of a pair is a function of its two robots and their
        two sets alone (``cost`` holds their exact energies), so it is memoised by
        ``(i, j, set_i, set_j)`` per route oracle (:data:`_PAIR_MEMOS`): restarts, kicks and later
        solves on the same oracle revisit pair states.
        """
        if self.level != "exact":
            return self._price(I, J, sets, cost)
        n = len(I)
        keys = [(int(i), int(j), sets[i], sets[j]) for i, j in zip(I, J)]
        memo = self._pair_memo
        miss = np.array([k for k in range(n) if keys[k] not in memo], dtype=np.int64)
        self.counters["pairs_memo"] += n - len(miss)
        if len(miss):
            g, a, b = self._price(np.asarray(I)[miss], np.asarray(J)[miss], sets, cost)
            for q, k in enumerate(miss.tolist()):
                memo[keys[k]] = (float(g[q]), a[q], b[q])
        gain = np.array([memo[key][0] for key in keys]) if n else np.zeros(0)
        return gain, objects([memo[key][1] for key in keys]), objects([memo[key][2] for key in keys])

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
        work = []  # exact level: (k, candidate masks by bound, their bounds)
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
            if self.level == "bounds":
                best = np.argmin(tot, axis=1)
                c = tot[np.arange(len(rows)), best]
                gain[rows] = cost[I[rows]] + cost[J[rows]] - c
                for b, k in enumerate(rows):
                    split_a[k], split_b[k] = split_of(pools[k], int(masks[best[b]]))
                continue
            cur = cost[I[rows]] + cost[J[rows]]
            for b, k in enumerate(rows):
                sel = np.flatnonzero(tot[b] < cur[b])
                if len(sel):
                    by = sel[np.lexsort((sel, tot[b, sel]))]
                    work.append((int(k), masks[by], tot[b, by]))
        if work:
            self._exact_splits(work, pools, I, J, cost, gain, split_a, split_b)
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

    def _exact_splits(self, work, pools, I, J, cost, gain, split_a, split_b) -> None:
        """The exact best split of each pair in ``work``, in rounds of batched bounds and energies."""
        sc = self.costs_
        best_val = {k: float(cost[I[k]] + cost[J[k]]) for k, _, _ in work}
        best_mask: dict[int, int | None] = {k: None for k, _, _ in work}
        pos = {k: 0 for k, _, _ in work}
        self.counters["splits_candidate"] += sum(len(m) for _, m, _ in work)

        def sides(k, m):
            a, b = split_of(pools[k], m)
            return (int(I[k]), a), (int(J[k]), b)

        open_ = list(work)
        chunk = 1
        while open_:
            if self.deadline is not None and self.deadline.expired():
                raise Stopped  # a cold oracle plans segments here: the clock is checked per round
            batch = []  # (k, mask, key_a, key_b)
            for k, masks, tots in open_:
                start = pos[k]
                stop = min(len(masks), start + chunk)
                for q in range(start, stop):
                    if tots[q] > best_val[k]:
                        stop = q
                        break
                    batch.append((k, int(masks[q]), *sides(k, int(masks[q]))))
                pos[k] = stop
            if batch:
                keys = [x for _, _, ka, kb in batch for x in (ka, kb)]
                lbd = self._pen(sc.ordering_bound(keys), np.array([r for r, _ in keys])).reshape(-1, 2).sum(axis=1)
                self.counters["splits_checked"] += len(batch)
                live = [q for q, (k, _, _, _) in enumerate(batch) if lbd[q] <= best_val[k]]
                need = [x for q in live for x in batch[q][2:]]
                # a cold oracle plans segments here: in slices, the clock checked between them
                for at in range(0, len(need), ENERGY_SLICE):
                    if at and self.deadline is not None and self.deadline.expired():
                        raise Stopped
                    sc.energy(need[at:at + ENERGY_SLICE])
                cost_of = None  # budgets: each live split's cost, its two sides penalised at once
                if self.penalty is not None:
                    both = self.penalty(np.array([sc.energy_of(x) for x in need], dtype=float),
                                        np.array([r for r, _ in need], dtype=np.int64))
                    cost_of = dict(zip(live, (both[0::2] + both[1::2]).tolist()))
                for q, (k, m, ka, kb) in enumerate(batch):
                    if lbd[q] > best_val[k]:
                        continue
                    self.counters["splits_priced"] += 1
                    val = sc.energy_of(ka) + sc.energy_of(kb) if cost_of is None else cost_of[q]
                    bm = best_mask[k]
                    if val < best_val[k] or (val == best_val[k] and bm is not None and m < bm):
                        best_val[k], best_mask[k] = val, m
            still = []
            for item in open_:
                k, masks, tots = item
                if pos[k] < len(masks) and tots[pos[k]] <= best_val[k]:
                    still.append(item)
            open_ = still
            chunk *= 2
        for k, _, _ in work:
            m = best_mask[k]
            if m is None:
                continue
            (_, a), (_, b) = sides(k, m)
            gain[k] = float(cost[I[k]] + cost[J[k]]) - best_val[k]
            split_a[k], split_b[k] = a, b
