"""The cheapest ordering of a sensor set: vectorised enumeration, or Held-Karp with the heading rule.

A tour's energy depends on the order of its sensors through every segment's *three*
nodes (the heading at a sensor points to the next one), so the dynamic programme over
orderings keeps the last **two** nodes in its state. Backward, for a set ``F`` of
``k`` sensors::

    J(S, a, b) = least energy of the rest of the tour, standing at b (arrived from a,
                 the segment a -> b not yet paid), having visited S (b in S)
    J(F, a, b) = E(a, b, H) + E(b, H, none)
    J(S, a, b) = min over n not in S of  E(a, b, n) + J(S + {n}, b, n)
    answer     = min over b of  J({b}, H, b)

``a`` is home only at ``S = {b}``. This is exact (every ordering is one path through the
states and each state's value is the least over its completions) and costs
``O(2^k k^3)`` with every segment energy of the set planned first, in one batch. For
``k <= ENUMERATE_MAX`` all ``k!`` orderings are priced at once instead (one vectorised
tour-energy lookup); ``tests/routes/test_orders.py`` checks that both agree.

Ties: enumeration returns the lexicographically smallest ordering (of sensor indices)
among those of least energy; the DP picks, step by step, the smallest next sensor
among the exact minimisers of its backward values, which is the same ordering unless
two orderings' energies differ only by round-off.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from mes_bench.tours import home_code, none_code

#: Largest set priced by enumerating its orderings (6! = 720 per set).
ENUMERATE_MAX = 6
#: Largest set the DP accepts (2^16 subsets x 17 x 16 states per set).
DP_MAX = 16
#: Work per DP chunk: sets x subsets x states (float64 entries).
_DP_CHUNK = 1 << 22


_PERMS: dict[int, np.ndarray] = {}


def permutations(k: int) -> np.ndarray:
    """Every ordering of ``range(k)``, ``(k!, k)`` in lexicographic order (cached, read-only)."""
    if k not in _PERMS:
        perms = np.array(list(itertools.permutations(range(k))), dtype=np.int64).reshape(math.factorial(k), k)
        perms.flags.writeable = False
        _PERMS[k] = perms
    return _PERMS[k]


def sets_per_call(width: int, at_four: int) -> int:
    """Sets of up to ``width`` sensors to order per call of a sliced caller that checks its clock between
    calls: ``at_four`` sets of at most 4 sensors, a quarter as many per sensor beyond (one set of 7 or
    more; a cold oracle's cheapest orderings of a set of 8 take 50-600 ms)."""
    return max(1, int(at_four) >> 2 * max(0, int(width) - 4))


def enumerate_orders(oracle, robot: np.ndarray, sets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cheapest orderings of equal-size sorted sets ``(n, k)`` by pricing all ``k!`` orderings."""
    n, k = sets.shape
    perms = permutations(k)
    seqs = sets[:, perms].reshape(-1, k)  # (n k!, k), each set's orderings in lexicographic order
    energy = oracle._tour_energies(np.repeat(robot, len(perms)), seqs).reshape(n, len(perms))
    best = np.argmin(energy, axis=1)  # first minimum: lexicographically smallest
    return energy[np.arange(n), best], sets[np.arange(n)[:, None], perms[best]]


def dp_orders(oracle, robot: np.ndarray, sets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cheapest orderings of equal-size sorted sets ``(n, k)`` by the Held-Karp DP (module docstring)."""
    n, k = sets.shape
    if k > DP_MAX:
        raise ValueError(f"cheapest_order handles sets of at most {DP_MAX} sensors, got {k}")
    per_set = (1 << k) * (k + 1) * k * max(k, 1)
    chunk = max(1, _DP_CHUNK // per_set)
    orders = np.empty_like(sets)
    for lo in range(0, n, chunk):
        orders[lo:lo + chunk] = _dp_chunk(oracle, robot[lo:lo + chunk], sets[lo:lo + chunk])
    return oracle._tour_energies(robot, orders), orders


def _dp_chunk(oracle, robot: np.ndarray, sets: np.ndarray) -> np.ndarray:
    n, k = sets.shape
    M = oracle.n_sensors
    H, NONE = home_code(M), none_code(M)
    loc = np.arange(k)
    # node codes of local nodes 0..k-1 (the set's sensors) and k (home)
    code = np.concatenate([sets, np.full((n, 1), H)], axis=1)  # (n, k + 1)
    # segment energies E3[s, a, b, c] (a in 0..k, b, c in 0..k-1) and end costs
    A, B, C = np.meshgrid(np.arange(k + 1), loc, loc, indexing="ij")
    ok3 = (A != B) & (B != C) & (A != C)
    ia, ib, ic = A[ok3], B[ok3], C[ok3]
    A2, B2 = np.meshgrid(np.arange(k + 1), loc, indexing="ij")
    ok2 = A2 != B2
    ja, jb = A2[ok2], B2[ok2]
    rows = np.arange(n)[:, None]
    trip_a = np.concatenate([code[:, ia], code[:, ja], code[:, jb]], axis=1)
    trip_b = np.concatenate([code[:, ib], code[:, jb], np.full((n, len(jb)), H)], axis=1)
    trip_c = np.concatenate([code[:, ic], np.full((n, len(ja)), H), np.full((n, len(jb)), NONE)], axis=1)
    e = oracle._energy(np.broadcast_to(robot[:, None], trip_a.shape).reshape(-1), trip_a.reshape(-1),
                       trip_b.reshape(-1), trip_c.reshape(-1)).reshape(trip_a.shape)
    n3, n2 = len(ia), len(ja)
    E3 = np.full((n, k + 1, k, k), np.inf)
    E3[:, ia, ib, ic] = e[:, :n3]
    end = np.full((n, k + 1, k), np.inf)
    end[:, ja, jb] = e[:, n3:n3 + n2] + e[:, n3 + n2:]
    full = (1 << k) - 1
    J = np.full((n, 1 << k, k + 1, k), np.inf)
    J[:, full] = end
    masks = np.arange(1 << k)
    pop = np.array([m.bit_count() for m in range(1 << k)])
    bits = 1 << loc
    for c in range(k - 1, 0, -1):
        ms = masks[pop == c]
        nxt = ms[:, None] | bits[None, :]  # (mc, k): add n
        inside = (ms[:, None] & bits[None, :]) != 0
        # J[s, next(m, n), b, n] for every (m, b, n)
        Jn = J[:, nxt[:, None, :], loc[None, :, None], loc[None, None, :]]  # (n, mc, b, n)
        Jn = np.where(inside[None, :, None, :], np.inf, Jn)
        cand = E3[:, None, :, :, :] + Jn[:, :, None, :, :]  # (n, mc, a, b, n)
        J[:, ms] = cand.min(axis=4)
    # forward: the smallest minimiser at every step
    first = J[:, bits, k, loc]  # (n, k): J({b}, H, b)
    b = np.argmin(first, axis=1)
    a = np.full(n, k)
    m = bits[b]
    order = np.empty((n, k), dtype=np.int64)
    order[:, 0] = b
    for step in range(1, k):
        nxt = m[:, None] | bits[None, :]
        val = E3[rows, a[:, None], b[:, None], loc[None, :]] + J[rows, nxt, b[:, None], loc[None, :]]
        val = np.where((m[:, None] & bits[None, :]) != 0, np.inf, val)
        nn = np.argmin(val, axis=1)
        order[:, step] = nn
        a, b, m = b, nn, m | bits[nn]
    return sets[rows, order]


def cheapest_orders(oracle, robot, sets, method: str = "auto") -> tuple[np.ndarray, np.ndarray]:
    """Cheapest ordering of each set, see :meth:`mes_bench.routes.RouteOracle.cheapest_orders`."""
    if method not in ("auto", "enumerate", "dp"):
        raise ValueError(f"unknown method {method!r}; known: auto, enumerate, dp")
    sets = np.asarray(sets)
    if sets.ndim != 2:
        raise ValueError(f"sets must be a 2-D array (n, m) padded with -1, got shape {sets.shape}")
    if sets.size and not np.issubdtype(sets.dtype, np.integer):
        raise ValueError(f"sets must hold integer sensor indices, got dtype {sets.dtype}")
    M = oracle.n_sensors
    sets = sets.astype(np.int64)
    if sets.size and (sets.max() >= M or sets.min() < -1):
        raise ValueError(f"set entries must be sensor indices in [0, {M}) or -1 (padding)")
    n, width = sets.shape
    robot = np.broadcast_to(np.asarray(robot), (n,))
    if n and (not np.issubdtype(robot.dtype, np.integer) or robot.min() < 0 or robot.max() >= oracle.n_robots):
        raise ValueError(f"robot indices must be integers in [0, {oracle.n_robots})")
    robot = robot.astype(np.int64)
    keyed = np.sort(np.where(sets >= 0, sets, M), axis=1)  # members first, ascending; padding last
    if width > 1 and np.any((keyed[:, 1:] == keyed[:, :-1]) & (keyed[:, 1:] < M)):
        row = int(np.flatnonzero(((keyed[:, 1:] == keyed[:, :-1]) & (keyed[:, 1:] < M)).any(axis=1))[0])
        raise ValueError(f"set {row} lists a sensor twice: {sets[row].tolist()}")
    sizes = (keyed < M).sum(axis=1)
    energy = np.zeros(n)
    orders = np.full((n, width), -1, dtype=np.int64)
    for k in np.unique(sizes):
        k = int(k)
        rows = np.flatnonzero(sizes == k)
        if k == 0:
            continue
        members = keyed[rows, :k]
        use_dp = method == "dp" or (method == "auto" and k > ENUMERATE_MAX)
        e, o = (dp_orders if use_dp else enumerate_orders)(oracle, robot[rows], members)
        energy[rows] = e
        orders[rows, :k] = o
    return energy, orders
