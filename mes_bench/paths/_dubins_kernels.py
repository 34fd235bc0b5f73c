"""Compiled (numba) Dubins words and lengths: the formulas and guards of
:mod:`mes_bench.paths.dubins` in scalar code.

The numpy forms there (``_words``, ``_dubins_words_numpy``, ``_dubins_length_numpy``) stay
as the reference (``tests/paths/test_dubins.py`` compares the two). The continuous planner
and the segment bounds call these on many small batches, where a dozen numpy passes per
call cost more than the arithmetic (about half of a three-segment planner call: 250 us
against 13 us here). A separate module so that importing the planners does not load numba.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from mes_bench.paths.geometry import TWO_PI

_JIT = {"cache": True, "error_model": "numpy", "nogil": True}
_ALL = 0   # dubins_words: angles mod 2 pi, within 1e-10 of a full turn counted as 0
_GUARD = 1  # dubins_length: angles mod 2 pi shifted by -1e-6 (round-off only shortens)


@njit(**_JIT)
def _wrap(x, kind):
    if kind == _ALL:
        r = x % TWO_PI
        return 0.0 if r > TWO_PI - 1e-10 else r
    return (x + 1e-6) % TWO_PI - 1e-6


@njit(**_JIT)
def _six(d, alpha, beta, kind, out, test):
    """``out[k] = (first, middle, last)`` and ``test[k]`` of each word (as :func:`_words`)."""
    sa, sb, ca, cb = math.sin(alpha), math.sin(beta), math.cos(alpha), math.cos(beta)
    cab = math.cos(alpha - beta)
    # LSL
    p2 = 2 + d * d - 2 * cab + 2 * d * (sa - sb)
    t1 = math.atan2(cb - ca, d + sa - sb)
    out[0, 0], out[0, 1], out[0, 2], test[0] = _wrap(t1 - alpha, kind), math.sqrt(max(p2, 0.0)), _wrap(beta - t1, kind), p2
    # RSR
    p2 = 2 + d * d - 2 * cab + 2 * d * (sb - sa)
    t1 = math.atan2(ca - cb, d - sa + sb)
    out[1, 0], out[1, 1], out[1, 2], test[1] = _wrap(alpha - t1, kind), math.sqrt(max(p2, 0.0)), _wrap(t1 - beta, kind), p2
    # LSR
    p2 = -2 + d * d + 2 * cab + 2 * d * (sa + sb)
    p = math.sqrt(max(p2, 0.0))
    t0 = math.atan2(-ca - cb, d + sa + sb) - math.atan2(-2.0, p)
    out[2, 0], out[2, 1], out[2, 2], test[2] = _wrap(t0 - alpha, kind), p, _wrap(t0 - beta, kind), p2
    # RSL
    p2 = -2 + d * d + 2 * cab - 2 * d * (sa + sb)
    p = math.sqrt(max(p2, 0.0))
    t0 = math.atan2(ca + cb, d - sa - sb) - math.atan2(2.0, p)
    out[3, 0], out[3, 1], out[3, 2], test[3] = _wrap(alpha - t0, kind), p, _wrap(beta - t0, kind), p2
    # RLR
    c = (6 - d * d + 2 * cab + 2 * d * (sa - sb)) / 8
    p = _wrap(TWO_PI - math.acos(min(max(c, -1.0), 1.0)), kind)
    t = _wrap(alpha - math.atan2(ca - cb, d - sa + sb) + p / 2, kind)
    out[4, 0], out[4, 1], out[4, 2], test[4] = t, p, _wrap(alpha - beta - t + p, kind), c
    # LRL
    c = (6 - d * d + 2 * cab + 2 * d * (sb - sa)) / 8
    p = _wrap(TWO_PI - math.acos(min(max(c, -1.0), 1.0)), kind)
    t = _wrap(-alpha - math.atan2(ca - cb, d + sa - sb) + p / 2, kind)
    out[5, 0], out[5, 1], out[5, 2], test[5] = t, p, _wrap(beta - alpha - t + p, kind), c


@njit(**_JIT)
def words_kernel(sx, sy, sth, gx, gy, gth, radius):
    n = sx.shape[0]
    out = np.full((n, 6, 3), np.nan)
    row = np.empty((6, 3))
    test = np.empty(6)
    for i in range(n):
        dx, dy = gx[i] - sx[i], gy[i] - sy[i]
        d = math.hypot(dx, dy) / radius[i]
        phi = math.atan2(dy, dx) if d > 0 else 0.0
        alpha, beta = _wrap(sth[i] - phi, _ALL), _wrap(gth[i] - phi, _ALL)
        _six(d, alpha, beta, _ALL, row, test)
        for k in range(6):
            if (test[k] >= -1e-12) if k < 4 else (abs(test[k]) <= 1):
                out[i, k, 0], out[i, k, 1], out[i, k, 2] = row[k, 0], row[k, 1], row[k, 2]
    return out


@njit(**_JIT)
def length_kernel(sx, sy, sth, gx, gy, gth, radius):
    n = sx.shape[0]
    out = np.empty(n)
    row = np.empty((6, 3))
    test = np.empty(6)
    tiny, exists = 1e-6, 1e-9
    for i in range(n):
        dx, dy = gx[i] - sx[i], gy[i] - sy[i]
        d = math.hypot(dx, dy) / radius
        phi = math.atan2(dy, dx) if d > 0 else 0.0
        alpha, beta = (sth[i] - phi) % TWO_PI, (gth[i] - phi) % TWO_PI
        _six(d, alpha, beta, _GUARD, row, test)
        best = math.inf
        for k in range(6):
            first, middle, last = row[k, 0], row[k, 1], row[k, 2]
            if k == 0 and middle < tiny:
                length = _wrap(beta - alpha, _GUARD) + middle
            elif k == 1 and middle < tiny:
                length = _wrap(alpha - beta, _GUARD) + middle
            else:
                length = first + middle + last
            ok = (test[k] >= -exists) if k < 4 else (abs(test[k]) <= 1 + exists)
            if ok and length < best:
                best = length
        out[i] = max(best, 0.0) * radius
    return out

