"""coalition-br's oracle pair search and pair descent, compiled over a :class:`~.store.SetStore`.

:func:`oracle_descend` is :meth:`~mes_bench.solvers.coalition_br.run.Run._descend` in oracle mode: the
exact best re-split of every pair whose robots changed, then the best move, until no pair gains. A pair's
search is the one the :class:`~mes_bench.solvers.coalition_br.oracle.OraclePricer` docstring gives: every
split of the pool bounded by the heading-free pool bound (the compiled subset DP of
:meth:`~mes_bench.routes.sets.SetCosts.pool_bounds`); the splits below the pair's current cost in
increasing order of that bound (ties by mask), each first against the two sides' ordering bounds and then
exactly, until the next bound exceeds the best split found; the first cheapest split (the smallest mask
among the cheapest) wins if it is strictly cheaper than the current one. The result depends only on the
exact energies, so the order of the work does not change it.

Where the search meets a split it cannot settle from the store (a side it does not hold, or one held
without its exact energy), it records the split as a request with the pair's best cost so far, leaves
the pair pending and goes on with its other candidates and the other pairs; the kernel returns once every
dirty pair was searched, the caller has :class:`~mes_bench.routes.sets.SetCosts` answer the requests
(both sides' ordering bounds, then the exact energies of the splits whose bounds are not above that best
cost, all in one batch: one planner call for many sets), and calls again, which settles them. A pending
pair asks for at most ``quota`` splits in its first round (in bound order, bound not above its best so
far) and twice as many each round it stays pending: the first answers usually lower its best enough to
settle the rest. Asking for every such split at once priced 25 times as many sets as one split a round
(a random start of ``big_50x200``, ``benchmarks/test_bench_local.py::test_pair_pricing_big``: 29,660 set
requests and 378 ms against 1,212 and 17.5 ms). Each dirty pair's candidate splits are kept between calls
(``cmask``, ``ctot``): the pool bound DP runs once per pair state.

Battery budgets: every energy and bound is penalised as :class:`~mes_bench.routes.budgets.Penalty`
penalises it (``budget`` holds ``inf`` where a robot has none), with the same floating-point operations.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from mes_bench.routes.budgets import penalised
from mes_bench.routes.sets import _pool_dp
from mes_bench.solvers.coalition_br.common import next_move
from mes_bench.solvers.coalition_br.store import find

#: :func:`oracle_descend`'s return codes.
CONVERGED, MOVES_SPENT, CHUNK_SPENT, REQUESTS, WORK_SPENT, OVERFLOW = 0, 1, 2, 3, 4, 5
#: Pair-search counters (``counters`` of :func:`oracle_descend`), in this order.
COUNTERS = ("pairs_priced", "splits_bounded", "splits_candidate", "splits_checked", "splits_priced")


@njit(cache=True, nogil=True)
def _pool(S, cnt, i, j, pool):  # pragma: no cover - compiled
    """Merge robot ``i``'s and ``j``'s sorted sets into ``pool``; returns its size and the mask of ``i``'s side."""
    a = b = p = 0
    mine = np.int64(0)
    while a < cnt[i] or b < cnt[j]:
        if b >= cnt[j] or (a < cnt[i] and S[i, a] < S[j, b]):
            pool[p] = S[i, a]
            mine |= np.int64(1) << p
            a += 1
        else:
            pool[p] = S[j, b]
            b += 1
        p += 1
    return p, mine


@njit(cache=True, nogil=True)
def _side(pool, p, m, want, out):  # pragma: no cover - compiled
    """The sensors of ``pool`` whose bit in ``m`` is ``want`` into ``out`` (increasing); returns how many."""
    n = 0
    for t in range(p):
        if ((m >> t) & 1) == want:
            out[n] = pool[t]
            n += 1
    return n


@njit(cache=True, nogil=True)
def _bounds(r, pool, p, K, p_ss, p_hs, dwell, has_dwell, b, charge, weight):  # pragma: no cover - compiled
    """Robot ``r``'s penalised heading-free bound of every subset of the pool (``SetCosts.pool_bounds``)."""
    D = np.empty((1, p, p))
    h = np.empty((1, p))
    for x in range(p):
        h[0, x] = p_hs[r, pool[x]]
        for y in range(p):
            D[0, x, y] = p_ss[pool[x], pool[y]]
    out = np.empty((1, 1 << p))
    _pool_dp(D, h, K, out)
    lb = out[0]
    if has_dwell or b < np.inf:  # stops and budgets; neither leaves the bounds as they are
        for m in range(1 << p):
            v = lb[m]
            if has_dwell and m:
                for t in range(p):
                    if (m >> t) & 1:
                        v += dwell[pool[t]]
            lb[m] = penalised(v, b, charge, weight)
    return lb


@njit(cache=True, nogil=True)
def _candidates(q, i, j, pool, p, cur, K, p_ss, p_hs, dwell, has_dwell, budget, charge, weight, cmask, ctot, cn,
                ctrunc, cq, quota, counters):  # pragma: no cover - compiled
    """Pair ``q``'s splits whose bound is below ``cur``, by (bound, mask), the first ``C`` kept; returns the work."""
    lbi = _bounds(i, pool, p, K, p_ss, p_hs, dwell, has_dwell, budget[i], charge, weight)
    lbj = _bounds(j, pool, p, K, p_ss, p_hs, dwell, has_dwell, budget[j], charge, weight)
    full = (np.int64(1) << p) - 1
    tm = np.empty(1 << p, dtype=np.int64)
    tt = np.empty(1 << p)
    c = 0
    bounded = 0
    for m in range(1 << p):
        pop = 0
        x = m
        while x:
            pop += x & 1
            x >>= 1
        if pop > K or p - pop > K:
            continue
        bounded += 1
        t = lbi[m] + lbj[full ^ m]
        if t < cur:
            tm[c] = m
            tt[c] = t
            c += 1
    order = np.argsort(tt[:c], kind="mergesort")  # stable: ties stay in increasing mask order
    C = cmask.shape[1]
    keep = min(c, C)
    for n in range(keep):
        cmask[q, n] = tm[order[n]]
        ctot[q, n] = tt[order[n]]
    cn[q] = keep
    cq[q] = quota
    ctrunc[q] = tt[order[C]] if c > C else np.inf
    counters[1] += bounded
    counters[2] += c
    return 2 * (1 << p) * p * p


@njit(cache=True, nogil=True)
def _request(i, sa, na, j, sb, nb, best, rkeys, rbest, rn):  # pragma: no cover - compiled
    """Record the split ``(i: sa[:na], j: sb[:nb])`` with the pair's best cost so far (dropped when full)."""
    at = rn[0]
    if at >= rkeys.shape[0]:
        return
    W = rkeys.shape[1] // 2
    rkeys[at, 0] = i
    rkeys[at, W] = j
    for t in range(W - 1):
        rkeys[at, 1 + t] = sa[t] if t < na else -1
        rkeys[at, W + 1 + t] = sb[t] if t < nb else -1
    rbest[at] = best
    rn[0] = at + 1


@njit(cache=True, nogil=True)
def _search(q, i, j, pool, p, mine, cur, cmask, ctot, cn, ctrunc, cq, skeys, slbd, senergy, budget, charge, weight,
            rkeys, rbest, rn, sa, sb, gain, bmask, counters):  # pragma: no cover - compiled
    """Pair ``q``'s exact best split over its candidates: 0 done (``gain``, ``bmask`` set), 1 pending, 2 the kept
    candidates ran out before the search ended (:data:`OVERFLOW`)."""
    bi, bj = budget[i], budget[j]
    best = cur
    bm = np.int64(-1)
    pending = False
    checked = priced = asked = 0
    for c in range(cn[q]):
        t = ctot[q, c]
        if t > best:
            break
        if asked >= cq[q]:  # the pair's requests for this round are spent: the answers may lower its best
            break
        m = cmask[q, c]
        na = _side(pool, p, m, 1, sa)
        nb = _side(pool, p, m, 0, sb)
        ka = find(skeys, i, sa, na)
        kb = find(skeys, j, sb, nb)
        if ka < 0 or kb < 0:
            pending = True
            asked += 1
            _request(i, sa, na, j, sb, nb, best, rkeys, rbest, rn)
            continue
        ea, eb = senergy[ka], senergy[kb]
        la = penalised(ea if not np.isnan(ea) else slbd[ka], bi, charge, weight)
        lb = penalised(eb if not np.isnan(eb) else slbd[kb], bj, charge, weight)
        checked += 1
        if la + lb > best:
            continue
        if np.isnan(ea) or np.isnan(eb):
            pending = True
            asked += 1
            _request(i, sa, na, j, sb, nb, best, rkeys, rbest, rn)
            continue
        priced += 1
        val = penalised(ea, bi, charge, weight) + penalised(eb, bj, charge, weight)
        if val < best or (val == best and bm >= 0 and m < bm):
            best, bm = val, m
    if pending:
        cq[q] *= 2
        return 1
    if cn[q] == cmask.shape[1] and ctrunc[q] <= best:
        return 2
    counters[0] += 1
    counters[3] += checked
    counters[4] += priced
    if bm >= 0:
        gain[q] = cur - best
        bmask[q] = bm
    else:
        gain[q] = 0.0
        bmask[q] = mine
    return 0


@njit(cache=True, nogil=True)
def oracle_descend(I, J, S, cnt, cost, gain, bmask, dirty, cmask, ctot, cn, ctrunc, cq, skeys, slbd, senergy,
                   p_ss, p_hs, dwell, has_dwell, budget, charge, weight, K, tol, moves_left, chunk,
                   work_cap, quota, rkeys, rbest, rn, log_i, log_j, log_ci, log_cj, counters):  # pragma: no cover
    """Search every dirty pair, then move, as :meth:`Run._descend`; returns ``(moves, code)``.

    ``S`` (``(N, K)``, sorted, ``-1`` padded) and ``cnt`` are the sets, ``cost`` their penalised energies,
    ``gain``/``bmask`` each pair's gain and best split (a mask over its pool, bit ``t`` for robot ``I``'s
    side), ``dirty`` the pairs to search (``cn = -1``: candidates not computed). Codes: :data:`CONVERGED` no
    pair gains; :data:`MOVES_SPENT` ``moves_left`` spent; :data:`CHUNK_SPENT` ``chunk`` moves made with one
    pending (the caller checks its clock); :data:`REQUESTS` pairs wait on the splits in ``rkeys[:rn[0]]`` (robot
    ``I``'s key, then robot ``J``'s, each in the store's layout) with their best costs ``rbest``;
    :data:`WORK_SPENT` about ``work_cap`` DP steps done (the caller checks its clock); :data:`OVERFLOW` a
    pair needs more kept candidates (the caller widens ``cmask``). Every move is logged as in
    :func:`~mes_bench.solvers.coalition_br.table.table_descend`.
    """
    P = len(I)
    pool = np.empty(2 * K, dtype=np.int64)
    sa = np.empty(K, dtype=np.int64)
    sb = np.empty(K, dtype=np.int64)
    n = 0
    while True:
        work = 0
        pending = False
        for q in range(P):
            if not dirty[q]:
                continue
            i, j = I[q], J[q]
            p, mine = _pool(S, cnt, i, j, pool)
            cur = cost[i] + cost[j]
            if cn[q] < 0:
                if work >= work_cap:
                    return n, WORK_SPENT
                work += _candidates(q, i, j, pool, p, cur, K, p_ss, p_hs, dwell, has_dwell, budget, charge, weight,
                                    cmask, ctot, cn, ctrunc, cq, quota, counters)
            st = _search(q, i, j, pool, p, mine, cur, cmask, ctot, cn, ctrunc, cq, skeys, slbd, senergy, budget,
                         charge, weight, rkeys, rbest, rn, sa, sb, gain, bmask, counters)
            if st == 2:
                return n, OVERFLOW
            if st == 1:
                pending = True
            else:
                dirty[q] = False
            if rn[0] >= rkeys.shape[0]:
                return n, REQUESTS
        if pending:
            return n, REQUESTS
        if P == 0:
            return n, CONVERGED
        k, code = next_move(gain, cost, tol, n, moves_left, chunk)
        if code >= 0:  # CONVERGED, MOVES_SPENT or CHUNK_SPENT
            return n, code
        i, j = I[k], J[k]
        p, _ = _pool(S, cnt, i, j, pool)
        cnt[i] = _side(pool, p, bmask[k], 1, sa)
        cnt[j] = _side(pool, p, bmask[k], 0, sb)
        for t in range(K):
            S[i, t] = sa[t] if t < cnt[i] else -1
            S[j, t] = sb[t] if t < cnt[j] else -1
        ki = find(skeys, i, sa, cnt[i])
        kj = find(skeys, j, sb, cnt[j])
        cost[i] = penalised(senergy[ki], budget[i], charge, weight)
        cost[j] = penalised(senergy[kj], budget[j], charge, weight)
        log_i[n], log_j[n], log_ci[n], log_cj[n] = i, j, cost[i], cost[j]
        n += 1
        for q in range(P):
            if I[q] == i or I[q] == j or J[q] == i or J[q] == j:
                dirty[q] = True
                cn[q] = -1


def warmup() -> None:
    """Compile (or load from numba's cache) :func:`oracle_descend` on a two-robot, one-sensor case, with the
    argument types the pricer passes."""
    from mes_bench.solvers.coalition_br.store import SetStore

    store = SetStore(1, capacity=8)
    store.put(np.array([[0, 0], [1, -1], [0, -1], [1, 0]]), np.zeros(4), np.array([1.0, 0.0, 0.0, 2.0]))
    i64 = np.int64
    logs = [np.empty(2, dtype=i64), np.empty(2, dtype=i64), np.empty(2), np.empty(2)]
    oracle_descend(np.zeros(1, dtype=i64), np.ones(1, dtype=i64), np.array([[0], [-1]], dtype=i64),
                   np.array([1, 0], dtype=i64), np.array([1.0, 0.0]), np.zeros(1), np.zeros(1, dtype=i64),
                   np.ones(1, dtype=bool), np.empty((1, 4), dtype=i64), np.empty((1, 4)), np.full(1, -1, dtype=i64),
                   np.full(1, np.inf), np.zeros(1, dtype=i64), store.keys, store.lbd, store.energy, np.zeros((1, 1)), np.zeros((2, 1)),
                   np.zeros(1), False, np.full(2, np.inf), 0.0, 0.0, 1, 1e-9, 1, 1, 1 << 20, 1,
                   np.empty((4, 4), dtype=i64), np.empty(4), np.zeros(1, dtype=i64),
                   logs[0][0:], logs[1][0:], logs[2][0:], logs[3][0:], np.zeros(len(COUNTERS), dtype=i64))
