"""Sensor-set energies through the route oracle: :class:`SetCosts`, one per oracle
(:attr:`mes_bench.routes.RouteOracle.set_costs`).

:class:`SetCosts` is the oracle-side replacement of the pruned table: the least energy of a
robot's tour through a sensor set (its cheapest ordering), exact, memoised by ``(robot,
sorted tuple)``, planning as few segments as it can:

* every ordering of the set gets the admissible bound of its tour (the sum of the oracle's
  segment bounds, :meth:`~mes_bench.routes.RouteOracle.segment_bound`, memoised per
  triple; no planning);
* orderings are then priced exactly (:meth:`~mes_bench.routes.RouteOracle.tour_energies`,
  segments planned on first use) in increasing order of their bound, until the next bound
  exceeds the best energy found. The result is the exact least energy (no ordering whose
  bound exceeds it can be cheaper), summed segment by segment as the action table sums it,
  so it equals the pruned table's entry bit for bit; ties go to the lexicographically
  smallest ordering, as in :func:`mes_bench.routes.orders.enumerate_orders`.
* sets of more than :data:`ENUMERATE_MAX` sensors go to the oracle's Held-Karp DP
  (:meth:`~mes_bench.routes.RouteOracle.cheapest_orders`, every segment of the set planned).

Work is batched: all sets asked for at once share one bound computation and one planner
batch per round of exact pricing. Where the oracle's segment memos are dense, the sets whose
segments are all held are bounded and priced in compiled code
(:mod:`~mes_bench.routes.set_kernels`, the same values bit for bit); the rest go this way. Two cheaper bounds serve as filters before any planning:
:meth:`SetCosts.ordering_bound` (the least ordering bound above, ``lbd``) and
:meth:`SetCosts.pool_bounds` (``lbp``, heading-free: the cheapest ordering under the
oracle's pair bounds ``E_line(|p - q|)``, for every subset of a pool at once by a DP over
subsets; table lookups only). Both are admissible: ``lbp <= lbd <= energy``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from mes_bench.routes import set_kernels
from mes_bench.routes.segments import warmup as segments_warmup
from mes_bench.routes.orders import ENUMERATE_MAX, permutations
from mes_bench.tours import sequence_triples


_POOL: dict[tuple[int, int], tuple] = {}


def pool_layout(p: int, K: int):
    """Masks of a ``p``-sensor pool by popcount (up to ``K``) and their popcounts."""
    key = (p, K)
    if key not in _POOL:
        masks = np.arange(1 << p)
        pop = np.array([m.bit_count() for m in range(1 << p)])
        layers = [masks[pop == c] for c in range(min(p, K) + 1)]
        _POOL[key] = (pop, layers)
    return _POOL[key]


@njit(cache=True, nogil=True)
def _pool_dp(D, h, K, out):  # pragma: no cover - compiled; tests/solvers/test_coalition_br.py checks it
    """:meth:`SetCosts.pool_bounds`'s DP over subsets, compiled (profiled at 50 x 200: a third of
    coalition-br's time went to the numpy form of the same recursion, which built the
    ``(pools, subsets, last, prev)`` candidates of every popcount layer).

    ``G[m, t]``: the cheapest path home -> ... -> ``t`` through exactly the subset ``m``
    (``t`` in ``m``) under the pair bounds; ``out[b, m] = min_t G[m, t] + h[b, t]`` for
    ``1 <= |m| <= K``, ``inf`` beyond, ``0`` for the empty set. Each candidate
    ``G[m - t, prev] + D[prev, t]`` is the numpy form's sum, and a minimum does not depend on
    the order it is taken in: the same numbers, bit for bit.
    """
    B, p = h.shape
    n = 1 << p
    G = np.empty((n, p))
    for b in range(B):
        for t in range(p):
            G[1 << t, t] = h[b, t]
        for m in range(1, n):
            c = _popcount(m)
            if c > K:
                out[b, m] = np.inf
                continue
            if c >= 2:  # over the set bits only
                x = m
                while x:
                    low = x & -x
                    x ^= low
                    t = _lowest(low)
                    pm = m ^ low
                    best = np.inf
                    y = pm
                    while y:
                        lq = y & -y
                        y ^= lq
                        q = _lowest(lq)
                        v = G[pm, q] + D[b, q, t]
                        if v < best:
                            best = v
                    G[m, t] = best
            lb = np.inf
            x = m
            while x:
                low = x & -x
                x ^= low
                t = _lowest(low)
                v = G[m, t] + h[b, t]
                if v < lb:
                    lb = v
            out[b, m] = lb
        out[b, 0] = 0.0


#: Popcounts and lowest-bit positions of the bytes (the subset DP's bit loops).
_POP8 = np.array([bin(m).count("1") for m in range(256)], dtype=np.int64)
_LOW8 = np.array([(m & -m).bit_length() - 1 if m else 8 for m in range(256)], dtype=np.int64)


@njit(cache=True, nogil=True)
def _popcount(m):  # pragma: no cover - compiled
    c = 0
    while m:
        c += _POP8[m & 255]
        m >>= 8
    return c


@njit(cache=True, nogil=True)
def _lowest(bit):  # pragma: no cover - compiled
    """The position of the single set bit of ``bit``."""
    t = 0
    while not bit & 255:
        bit >>= 8
        t += 8
    return t + _LOW8[bit & 255]


def warmup_kernels() -> None:
    """Compile (or load from numba's cache) the pool-bound kernel and the dense set kernels
    (:mod:`~mes_bench.routes.set_kernels`) outside any timed solve."""
    out = np.zeros((1, 4))
    _pool_dp(np.zeros((1, 2, 2)), np.zeros((1, 2)), 2, out)
    set_kernels.warmup()
    segments_warmup()  # the memo's keys and dense reads, and the tours' triples, every solve's first lookups


class SetCosts:
    """Exact least tour energies of sensor sets through a route oracle (module docstring).

    Parameters
    ----------
    oracle
        The :class:`~mes_bench.routes.RouteOracle`.
    chunk
        Orderings priced exactly per set in the first round of a batch (doubling each round).
    """

    def __init__(self, oracle, chunk: int = 2):
        self.oracle = oracle
        self.N, self.M, self.K = oracle.n_robots, oracle.n_sensors, oracle.m_max
        self.chunk = int(chunk)
        self._exact: dict[tuple[int, tuple], tuple[float, tuple]] = {}
        self._lbd: dict[tuple[int, tuple], float] = {}
        self._perm_lb: dict[tuple[int, tuple], np.ndarray] = {}
        self._pairs = None
        self.counters = {"sets_exact": 0, "sets_bounded": 0, "orderings_priced": 0, "segment_bounds": 0,
                         "pool_bounds": 0}

    # -- bounds -----------------------------------------------------------------------------
    def pair_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(M, M)`` sensor-sensor and ``(N, M)`` home-sensor heading-free bounds, J."""
        if self._pairs is None:
            p_ss, p_hs = self.oracle.bounds.pairs()
            self._pairs = (np.where(np.isfinite(p_ss), p_ss, np.inf), p_hs)
        return self._pairs

    def _segment_bounds(self, robot, a, b, c) -> np.ndarray:
        """Segment bounds of trusted triples (1-D arrays): the oracle's, which memoises them."""
        before = self.oracle.bounds_computed
        out = self.oracle.trusted_segment_bounds(np.asarray(robot), np.asarray(a), np.asarray(b), np.asarray(c))
        self.counters["segment_bounds"] += self.oracle.bounds_computed - before
        return out

    def pool_bounds(self, pools: np.ndarray, robots: np.ndarray) -> np.ndarray:
        """Heading-free bound ``lbp`` of every subset of each pool, for one robot per pool.

        Parameters
        ----------
        pools
            ``(B, p)`` sensor indices (distinct within a row).
        robots
            ``(B,)`` robot of each pool.

        Returns
        -------
        numpy.ndarray
            ``(B, 2^p)``: entry ``m`` bounds the least tour energy of the subset whose bit
            ``t`` selects ``pools[:, t]``; ``inf`` beyond ``m_max`` sensors, 0 for the empty set.
            It is the cheapest ordering under the pair bounds (a DP over subsets and the
            last sensor), each segment ``p -> q`` bounded by ``E_line(|p - q|)``, plus the
            stops at the subset's sensors (v2 dwell).
        """
        pools = np.asarray(pools, dtype=np.int64)
        B, p = pools.shape
        out = np.full((B, 1 << p), np.inf)
        out[:, 0] = 0.0
        if B == 0 or p == 0:
            return out
        self.counters["pool_bounds"] += B
        p_ss, p_hs = self.pair_bounds()
        D = np.ascontiguousarray(p_ss[pools[:, :, None], pools[:, None, :]])   # (B, a, b') sensor a -> sensor b'
        h = np.ascontiguousarray(p_hs[np.asarray(robots, dtype=np.int64)[:, None], pools])  # (B, p) home <-> sensor
        _pool_dp(D, h, int(self.K), out)
        if self.oracle.dwell_j is not None:  # v2: each subset's tour also stops at each of its sensors
            stops = self.oracle.dwell_j[pools]  # (B, p)
            bits = (np.arange(1 << p)[:, None] >> np.arange(p)[None, :]) & 1  # (2^p, p)
            out += stops @ bits.T.astype(float)
        return out

    def _prepare(self, keys) -> None:
        """Ordering bounds of every key not yet bounded (one batch of segment bounds)."""
        todo = [key for key in dict.fromkeys(keys) if key not in self._lbd]
        if not todo:
            return
        M = self.M
        by_k: dict[int, list] = {}
        for key in todo:
            by_k.setdefault(len(key[1]), []).append(key)
        for k, group in by_k.items():
            if k == 0:
                for key in group:
                    self._lbd[key] = 0.0
                continue
            if k > ENUMERATE_MAX:
                for key in group:  # no ordering bound: the DP prices these
                    self._lbd[key] = -math.inf
                continue
            perms = permutations(k)
            sets = np.array([key[1] for key in group], dtype=np.int64)
            robots = np.array([key[0] for key in group], dtype=np.int64)
            dense = self.oracle.bound_memo.dense()
            if dense is not None:  # compiled, from the memo; the sets it misses go on below
                lb = np.empty((len(group), len(perms)))
                ok = np.empty(len(group), dtype=np.bool_)
                set_kernels.perm_bounds(robots, sets, perms, M, *dense, lb, ok)
                for n in np.flatnonzero(ok).tolist():
                    key = group[n]
                    self._perm_lb[key] = lb[n]
                    self._lbd[key] = float(lb[n].min())
                self.counters["sets_bounded"] += int(ok.sum())
                if ok.all():
                    continue
                group = [key for key, hit in zip(group, ok.tolist()) if not hit]
                sets, robots = sets[~ok], robots[~ok]
            seqs = sets[:, perms].reshape(-1, k)
            trip, valid = sequence_triples(seqs, M)          # (n k!, k + 1, 3); all valid (k >= 1)
            rob = np.repeat(robots, len(perms) * (k + 1))
            flat = trip.reshape(-1, 3)
            b = self._segment_bounds(rob, flat[:, 0], flat[:, 1], flat[:, 2]).reshape(len(group), len(perms), k + 1)
            lb = b.sum(axis=2)
            for n, key in enumerate(group):
                self._perm_lb[key] = lb[n]
                self._lbd[key] = float(lb[n].min())
            self.counters["sets_bounded"] += len(group)

    def ordering_bound(self, keys) -> np.ndarray:
        """``lbd`` of each ``(robot, sorted tuple)``: the least ordering bound (``-inf`` beyond enumeration)."""
        keys = list(keys)
        self._prepare(keys)
        return np.array([self._exact[k][0] if k in self._exact else self._lbd[k] for k in keys], dtype=float)

    # -- exact ------------------------------------------------------------------------------
    def known(self, key) -> bool:
        return key in self._exact

    def energy(self, keys) -> np.ndarray:
        """Exact least tour energy of each ``(robot, sorted tuple)`` (batched; memoised)."""
        keys = list(keys)
        todo = [key for key in dict.fromkeys(keys) if key not in self._exact]
        if todo:
            self._compute(todo)
        return np.array([self._exact[k][0] for k in keys], dtype=float)

    def energy_of(self, key) -> float:
        """:meth:`energy` of one key, as a float (no array for a key already priced)."""
        hit = self._exact.get(key)
        if hit is None:
            self._compute([key])
            hit = self._exact[key]
        return hit[0]

    def order(self, key) -> tuple[int, ...]:
        """The cheapest ordering of a key (computed if needed)."""
        if key not in self._exact:
            self._compute([key])
        return self._exact[key][1]

    def _cheapest_dense(self, small) -> list:
        """The exact energies of the sets whose orderings' segments are all in the oracle's dense memo
        (:func:`~mes_bench.routes.set_kernels.cheapest`, the same values as the loop of :meth:`_compute`);
        returns the others. Only where every set has at most ``m_max`` sensors: the loop then sums each
        tour over ``m_max + 1`` positions, as the kernel does."""
        dense = self.oracle.memo.dense()
        if dense is None or any(len(key[1]) > self.K for key in small):
            return small
        by_k: dict[int, list] = {}
        for key in small:
            by_k.setdefault(len(key[1]), []).append(key)
        rest = []
        counts = np.zeros(2, dtype=np.int64)
        for k, group in by_k.items():
            perms = permutations(k)
            sets = np.array([key[1] for key in group], dtype=np.int64)
            robots = np.array([key[0] for key in group], dtype=np.int64)
            lb = np.array([self._perm_lb[key] for key in group])
            energy, best = np.empty(len(group)), np.empty(len(group), dtype=np.int64)
            ok = np.empty(len(group), dtype=np.bool_)
            set_kernels.cheapest(robots, sets, lb, perms, self.M, self.K, self.chunk, *dense, energy, best, ok,
                                 counts)
            for n, key in enumerate(group):
                if ok[n]:
                    perm = perms[best[n]]
                    self._exact[key] = (float(energy[n]), tuple(int(key[1][t]) for t in perm))
                else:
                    rest.append(key)
            self.counters["sets_exact"] += int(ok.sum())
        self.counters["orderings_priced"] += int(counts[0])
        self.oracle.count_lookups(int(counts[1]))
        return rest

    def _compute(self, todo) -> None:
        oracle = self.oracle
        big = [key for key in todo if len(key[1]) > ENUMERATE_MAX]
        small = [key for key in todo if 0 < len(key[1]) <= ENUMERATE_MAX]
        for key in todo:
            if not key[1]:
                self._exact[key] = (0.0, ())
        if big:
            width = max(len(k[1]) for k in big)
            arr = np.full((len(big), width), -1, dtype=np.int64)
            for n, key in enumerate(big):
                arr[n, :len(key[1])] = key[1]
            e, o = oracle.cheapest_orders(np.array([k[0] for k in big], dtype=np.int64), arr)
            for n, key in enumerate(big):
                self._exact[key] = (float(e[n]), tuple(int(s) for s in o[n] if s >= 0))
            self.counters["sets_exact"] += len(big)
        if not small:
            return
        self._prepare(small)
        small = self._cheapest_dense(small)
        if not small:
            return
        # per key: orderings by (bound, index); price them in rounds until the next bound exceeds the best
        order = {key: np.lexsort((np.arange(len(self._perm_lb[key])), self._perm_lb[key])) for key in small}
        pos = dict.fromkeys(small, 0)
        best: dict = {key: (math.inf, -1) for key in small}
        open_ = list(small)
        chunk = self.chunk
        while open_:
            rows, seqs_list, owner, perm_idx = [], [], [], []
            for key in open_:
                lbs, idx = self._perm_lb[key], order[key]
                start = pos[key]
                stop = min(len(idx), start + chunk)
                take = idx[start:stop]
                take = take[lbs[take] <= best[key][0]]
                pos[key] = stop
                if len(take) == 0:
                    continue
                perms = permutations(len(key[1]))[take]
                s = np.asarray(key[1], dtype=np.int64)[perms]
                seqs_list.append(s)
                rows.append(np.full(len(take), key[0], dtype=np.int64))
                owner.extend([key] * len(take))
                perm_idx.extend(take.tolist())
            if seqs_list:
                width = max(s.shape[1] for s in seqs_list)
                seqs = np.full((sum(len(s) for s in seqs_list), width), -1, dtype=np.int64)
                at = 0
                for s in seqs_list:
                    seqs[at:at + len(s), :s.shape[1]] = s
                    at += len(s)
                e = oracle.trusted_tour_energies(np.concatenate(rows), seqs)
                self.counters["orderings_priced"] += len(e)
                for key, pi, val in zip(owner, perm_idx, e.tolist()):
                    if (val, pi) < best[key]:
                        best[key] = (val, pi)
            still = []
            for key in open_:
                lbs, idx = self._perm_lb[key], order[key]
                if pos[key] < len(idx) and lbs[idx[pos[key]]] <= best[key][0]:
                    still.append(key)
                else:
                    val, pi = best[key]
                    perm = permutations(len(key[1]))[pi]
                    self._exact[key] = (float(val), tuple(int(key[1][t]) for t in perm))
                    self.counters["sets_exact"] += 1
            open_ = still
            chunk *= 2
