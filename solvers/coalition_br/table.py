"""coalition-br's table pricer: the best re-split of many robot pairs at once over the pruned
action table, and its compiled pair pricing and descent."""

from __future__ import annotations

import numpy as np
from numba import njit

from mes_bench.problem import Problem
from mes_bench.routes.budgets import Penalty
from mes_bench.solvers.coalition_br.common import next_move

#: Most sensors of table mode (sensor sets as 64-bit masks).
TABLE_MAX_SENSORS = 62


class TablePricer:
    """Best re-split of many robot pairs at once over the pruned table (sensor sets as int64 bitmasks, M <= 62).

    Every pool (the union of a pair's two sets, at most ``2 K`` sensors) is split in all
    ``2^(2K)`` ways at once: subsets are bit patterns over the pool's sensors, mapped to
    set ids by a direct lookup table (``M <= 22``) or binary search over the sorted masks
    of the pruned table's sets.
    """

    DENSE_BITS = 22  # up to 2^22 masks: a direct lookup table (16 MB of int32)

    def __init__(self, problem: Problem):
        pr = problem.pruned
        K, M = problem.m_max, problem.n_sensors
        set_masks = np.zeros(pr.n_sets, dtype=np.int64)
        for col in range(pr.set_seqs.shape[1]):
            s = pr.set_seqs[:, col]
            set_masks |= np.where(s >= 0, np.left_shift(np.int64(1), np.maximum(s, 0).astype(np.int64)), 0)
        self.pr, self.E, self.K, self.M = pr, pr.energy_j, K, M
        penalty = Penalty.of(problem)
        if penalty is not None:  # battery budgets: each set's cost penalised over its robot's budget
            self.E = penalty(pr.energy_j, np.arange(problem.n_robots)[:, None])
        width = 2 * K
        self.width = width
        patterns = ((np.arange(2 ** width)[:, None] >> np.arange(width)) & 1).astype(np.int64)
        keep = patterns.sum(axis=1) <= K  # one side of a split holds at most K sensors
        self.patterns = patterns[keep]
        self.pop = self.patterns.sum(axis=1)
        self.pattern_value = self.patterns @ (np.int64(1) << np.arange(width, dtype=np.int64))  # bit t = slot t
        self.bit_positions = np.arange(min(M, 62), dtype=np.int64)
        if M <= self.DENSE_BITS:
            self.table = np.full(1 << M, -1, dtype=np.int32)
            self.table[set_masks] = np.arange(len(set_masks), dtype=np.int32)
        else:
            self.table = None
            self.order = np.argsort(set_masks)
            self.sorted = set_masks[self.order]

    # representation: a set is an int64 bitmask; the plan's sets are an int64 array
    def from_sets(self, sets: list[tuple[int, ...]]) -> np.ndarray:
        return np.array([sum(1 << s for s in t) for t in sets], dtype=np.int64)

    def to_sets(self, rep: np.ndarray) -> list[tuple[int, ...]]:
        return [tuple(s for s in range(self.M) if (int(m) >> s) & 1) for m in rep]

    def ids(self, masks: np.ndarray):
        if self.table is not None:
            sid = self.table[masks]
            return sid, sid >= 0
        idx = np.clip(np.searchsorted(self.sorted, masks), 0, len(self.sorted) - 1)
        return self.order[idx], self.sorted[idx] == masks

    def costs(self, masks: np.ndarray, robots: np.ndarray) -> np.ndarray:
        sid, ok = self.ids(masks)
        assert ok.all()
        return self.E[robots, sid].astype(float)

    def tours(self, masks: np.ndarray) -> np.ndarray:
        """Table rows of each robot's cheapest ordering of its set."""
        sid, _ = self.ids(masks)
        return self.pr.best_action[np.arange(len(masks)), sid]

    def price(self, I, J, masks, cost):
        """Gain and best split ``(mask_i, mask_j)`` of each pair ``(I[k], J[k])``.

        Splits are bit patterns over the pool's sensors in increasing order (bit ``t`` puts
        the ``t``-th smallest sensor of the pool with robot ``i``); the first cheapest wins.
        Compiled (:func:`table_price`); :meth:`price_numpy` is the same rule in numpy.
        """
        n = len(I)
        gain, a, b = np.empty(n), np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
        table_price(np.asarray(I, dtype=np.int64), np.asarray(J, dtype=np.int64), masks, np.asarray(cost, float),
                     *self.lookup(), self.K, self.M, gain, a, b)
        return gain, a, b

    def lookup(self) -> tuple:
        """``(E, is_dense, dense, sorted, order)``: the kernels' view of the set ids and energies."""
        if self.table is not None:
            return self.E, True, self.table, np.zeros(1, dtype=np.int64), np.zeros(1, dtype=np.int64)
        return self.E, False, np.zeros(1, dtype=np.int32), self.sorted, np.asarray(self.order, dtype=np.int64)


@njit(cache=True, nogil=True)
def _table_id(mask, is_dense, dense, srt, order):  # pragma: no cover - compiled
    if is_dense:
        return dense[mask]
    lo, hi = 0, len(srt)
    while lo < hi:
        mid = (lo + hi) // 2
        if srt[mid] < mask:
            lo = mid + 1
        else:
            hi = mid
    if lo < len(srt) and srt[lo] == mask:
        return order[lo]
    return -1


@njit(cache=True, nogil=True)
def _price_one(i, j, masks, cost, E, is_dense, dense, srt, order, K, M, pos):  # pragma: no cover - compiled
    """Gain and robot ``i``'s side of the best split of the pair ``(i, j)`` (see :func:`table_price`)."""
    pool = masks[i] | masks[j]
    cnt = 0
    for s in range(min(M, 62)):
        if (pool >> s) & 1:
            pos[cnt] = s
            cnt += 1
    best = np.inf
    ba = np.int64(0)
    for pat in range(1 << cnt):
        pop = 0
        sub = np.int64(0)
        for t in range(cnt):
            if (pat >> t) & 1:
                pop += 1
                sub |= np.int64(1) << pos[t]
        if pop > K or cnt - pop > K:
            continue
        ida = _table_id(sub, is_dense, dense, srt, order)
        if ida < 0:
            continue
        idb = _table_id(pool ^ sub, is_dense, dense, srt, order)
        if idb < 0:
            continue
        v = E[i, ida] + E[j, idb]
        if v < best:
            best = v
            ba = sub
    return cost[i] + cost[j] - best, ba


@njit(cache=True, nogil=True)
def table_price(I, J, masks, cost, E, is_dense, dense, srt, order, K, M, gain, out_a, out_b):  # pragma: no cover
    """:meth:`TablePricer.price`, compiled: patterns in increasing order, the first cheapest split wins;
    no valid split gives gain ``-inf`` with the pattern 0 (everything to ``J``), as the numpy form's argmin."""
    pos = np.empty(64, dtype=np.int64)
    for k in range(len(I)):
        g, ba = _price_one(I[k], J[k], masks, cost, E, is_dense, dense, srt, order, K, M, pos)
        gain[k] = g
        out_a[k] = ba
        out_b[k] = (masks[I[k]] | masks[J[k]]) ^ ba


@njit(cache=True, nogil=True)
def table_descend(I, J, masks, cost, gain, out_a, out_b, E, is_dense, dense, srt, order, K, M, tol, moves_left,
                   chunk, log_i, log_j, log_ci, log_cj):  # pragma: no cover - compiled
    """At most ``chunk`` moves of :meth:`Run._descend` over the table, in place; returns ``(moves, status)``.

    ``status``: 0 no pair gains (converged), 1 ``moves_left`` spent, 2 the chunk spent with a
    move pending (the caller checks its clock and calls again). Move ``n`` is logged as the
    pair ``(log_i[n], log_j[n])`` and the two robots' new costs, so the caller rebuilds the
    trace with its own sums.
    """
    pos = np.empty(64, dtype=np.int64)
    P = len(I)
    n = 0
    while P > 0:
        k, code = next_move(gain, cost, tol, n, moves_left, chunk)
        if code >= 0:
            return n, code
        i, j = I[k], J[k]
        masks[i], masks[j] = out_a[k], out_b[k]
        cost[i] = E[i, _table_id(masks[i], is_dense, dense, srt, order)]
        cost[j] = E[j, _table_id(masks[j], is_dense, dense, srt, order)]
        log_i[n], log_j[n], log_ci[n], log_cj[n] = i, j, cost[i], cost[j]
        n += 1
        for q in range(P):
            if I[q] == i or I[q] == j or J[q] == i or J[q] == j:
                g, ba = _price_one(I[q], J[q], masks, cost, E, is_dense, dense, srt, order, K, M, pos)
                gain[q] = g
                out_a[q] = ba
                out_b[q] = (masks[I[q]] | masks[J[q]]) ^ ba
    return n, 0
