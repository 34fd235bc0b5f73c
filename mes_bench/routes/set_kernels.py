"""Compiled paths of :class:`~mes_bench.routes.sets.SetCosts` over dense segment memos.

On a warm oracle most sets a search asks about need no planning: every segment bound and energy of
their orderings is in the oracle's memos. These kernels give the set's ordering bounds and its exact
least energy from the dense tables (:meth:`~mes_bench.routes.segments.SegmentMemo.dense`) in one call
for a batch of sets of one size, with the Python path's floating-point operations and tie rules, so
the values are the same bit for bit; a set that needs a value the memo does not hold is handed back
(``ok`` false) and goes the Python way, which plans it.

Sums follow numpy's ``sum`` along a row (:func:`row_sum`: pairwise in blocks of eight, as
``numpy.add.reduce`` over a contiguous axis), over the positions the Python path sums: ``k + 1``
segment bounds per ordering, and ``max(k, m_max) + 1`` energy positions (zeros past the tour) per
tour, as :meth:`~mes_bench.routes.RouteOracle.tour_energies` lays them out.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from mes_bench.routes.segments import dense_value, index_of, kind_of


@njit(cache=True, nogil=True)
def row_sum(v, n):  # pragma: no cover - compiled; tests/routes/test_sets.py checks it against numpy
    """``numpy.sum`` of ``v[:n]`` (a contiguous row): sequential below eight entries, else eight running
    sums over blocks of eight, combined pairwise, then the remainder added one by one."""
    if n < 8:
        r = 0.0
        for t in range(n):
            r += v[t]
        return r
    r0, r1, r2, r3, r4, r5, r6, r7 = v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7]
    t = 8
    while t < n - n % 8:
        r0 += v[t]
        r1 += v[t + 1]
        r2 += v[t + 2]
        r3 += v[t + 3]
        r4 += v[t + 4]
        r5 += v[t + 5]
        r6 += v[t + 6]
        r7 += v[t + 7]
        t += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while t < n:
        res += v[t]
        t += 1
    return res


@njit(cache=True, nogil=True)
def _nodes(sets, n, perm, k, H, NONE, out):  # pragma: no cover - compiled
    """The node codes of set ``n`` visited in order ``perm``: home, the sensors, home, none."""
    out[0] = H
    for t in range(k):
        out[1 + t] = sets[n, perm[t]]
    out[k + 1] = H
    out[k + 2] = NONE


@njit(cache=True, nogil=True)
def perm_bounds(robots, sets, perms, M, a0, k0, a1, k1, a2, k2, a3, k3, made, lb, ok):  # pragma: no cover
    """Each ordering's tour bound (``lb[n, p]``, the sum of its ``k + 1`` segment bounds) of each set of
    ``k`` sensors (``sets``, ``(B, k)``), from the bound memo's dense tables; ``ok[n]`` false where a bound
    is not held."""
    B, k = sets.shape
    H, NONE = M, M + 1
    nodes = np.empty(k + 3, dtype=np.int64)
    seg = np.empty(k + 1)
    for n in range(B):
        r = robots[n]
        ok[n] = True
        for p in range(perms.shape[0]):
            _nodes(sets, n, perms[p], k, H, NONE, nodes)
            for j in range(k + 1):
                t = kind_of(nodes[j], nodes[j + 1], nodes[j + 2], H)
                seg[j] = dense_value(t, index_of(t, r, nodes[j], nodes[j + 1], nodes[j + 2], M),
                                     a0, k0, a1, k1, a2, k2, a3, k3, made)
            v = row_sum(seg, k + 1)
            if np.isnan(v):
                ok[n] = False
                break
            lb[n, p] = v


@njit(cache=True, nogil=True)
def cheapest(robots, sets, lb, perms, M, m_max, chunk, a0, k0, a1, k1, a2, k2, a3, k3, made, energy, best,
             ok, counts):  # pragma: no cover - compiled
    """Each set's exact least energy (``energy[n]``) and its ordering (``best[n]``, an index into ``perms``)
    as :meth:`SetCosts._compute` finds them: orderings in increasing ``(bound, index)``, priced in rounds of
    ``chunk`` (doubling) of those whose bound is not above the best so far, until the next bound exceeds it;
    ties to the smaller index. ``ok[n]`` false where an energy needed is not in the memo.
    ``counts``: orderings priced and segment lookups of the sets settled (added to)."""
    B, k = sets.shape
    H, NONE = M, M + 1
    w = max(k, m_max) + 1
    nodes = np.empty(k + 3, dtype=np.int64)
    seg = np.zeros(w)
    P = perms.shape[0]
    for n in range(B):
        r = robots[n]
        order = np.argsort(lb[n], kind="mergesort")  # (bound, index), as the Python path's lexsort
        val, pi = np.inf, -1
        pos, c = 0, chunk
        priced = 0
        ok[n] = True
        while ok[n]:
            stop = min(P, pos + c)
            cut = val  # the round's filter: the best at its start
            for q in range(pos, stop):
                p = order[q]
                if not lb[n, p] <= cut:
                    continue
                _nodes(sets, n, perms[p], k, H, NONE, nodes)
                for j in range(k + 1):
                    t = kind_of(nodes[j], nodes[j + 1], nodes[j + 2], H)
                    seg[j] = dense_value(t, index_of(t, r, nodes[j], nodes[j + 1], nodes[j + 2], M),
                                         a0, k0, a1, k1, a2, k2, a3, k3, made)
                e = row_sum(seg, w)
                priced += 1
                if np.isnan(e):
                    ok[n] = False
                    break
                if e < val or (e == val and p < pi):
                    val, pi = e, p
            pos = stop
            c *= 2
            if pos >= P or not lb[n, order[pos]] <= val:
                break
        energy[n] = val
        best[n] = pi
        if ok[n]:  # a set handed back is priced again, and counted, by the Python path
            counts[0] += priced
            counts[1] += priced * (k + 1)


def warmup() -> None:
    """Compile (or load from numba's cache) both kernels on one set of one sensor, with the argument
    types :class:`~mes_bench.routes.sets.SetCosts` passes."""
    i64 = np.int64
    tables = [np.zeros(1), np.zeros(1, dtype=np.bool_)] * 4 + [np.zeros(4, dtype=np.bool_)]
    robots, sets, perms = np.zeros(1, dtype=i64), np.zeros((1, 1), dtype=i64), np.zeros((1, 1), dtype=i64)
    lb = np.zeros((1, 1))
    frozen = perms.copy()
    frozen.setflags(write=False)  # orders.permutations' cached tables are read-only, a row selection of one is not
    for table in (perms, frozen):
        perm_bounds(robots, sets, table, 1, *tables, lb, np.zeros(1, dtype=np.bool_))
        cheapest(robots, sets, lb, table, 1, 1, 2, *tables, np.zeros(1), np.zeros(1, dtype=i64),
                 np.zeros(1, dtype=np.bool_), np.zeros(2, dtype=i64))
