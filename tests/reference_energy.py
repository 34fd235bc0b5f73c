"""The numpy formulation of the energy closed forms, kept as the independent reference of the
compiled kernels (:mod:`mes_bench.energy._kernels`, the one implementation the package runs).

Vectorised numpy, written apart from the kernels: the tests compare the two to round-off
(``tests/energy/test_energy.py``, ``tests/energy/test_piece.py``, ``tests/energy/test_profile.py``).
"""

from __future__ import annotations

import numpy as np

from mes_bench.energy.analytic import _Solution  # the container only: every formula below is numpy

_SMALL = 1e-2
_TOL = 1e-9


def _piecewise(x, series, exact) -> np.ndarray:
    """``series(x)`` where ``|x| < _SMALL``, ``exact(x)`` elsewhere (vectorised)."""
    x = np.asarray(x, dtype=float)
    out = np.empty_like(x)
    small = np.abs(x) < _SMALL
    out[small] = series(x[small])
    with np.errstate(over="ignore", invalid="ignore"):
        out[~small] = exact(x[~small])
    return out


def sinhc(x):
    """``sinh(x) / x``."""
    return _piecewise(x, lambda x: 1 + x**2 / 6 + x**4 / 120 + x**6 / 5040, lambda x: np.sinh(x) / x)


def coshc2(x):
    """``(cosh(x) - 1) / x^2``."""
    return _piecewise(x, lambda x: 0.5 + x**2 / 24 + x**4 / 720 + x**6 / 40320,
                      lambda x: (np.cosh(x) - 1.0) / x**2)


def sinhc3(x):
    """``(sinh(x) - x) / x^3``."""
    return _piecewise(x, lambda x: 1 / 6 + x**2 / 120 + x**4 / 5040 + x**6 / 362880,
                      lambda x: (np.sinh(x) - x) / x**3)


def basis(w: float, t):
    """``S1(t) = sinh(w t)/w``, ``C1(t) = (cosh(w t) - 1)/w^2``, ``D1(t) = (sinh(w t) - w t)/w^3``."""
    t = np.asarray(t, dtype=float)
    x = w * t
    return t * sinhc(x), t**2 * coshc2(x), t**3 * sinhc3(x)


def acosh1p_over_sqrt2y(y):
    """``arccosh(1 + y) / sqrt(2 y)`` for ``y >= 0`` (1 at 0)."""
    return _piecewise(y, lambda y: 1 - y / 12 + 3 * y**2 / 160 - 5 * y**3 / 896,
                      lambda y: np.arccosh(1 + y) / np.sqrt(2 * y))


def artanh_over_x(x):
    """``artanh(x) / x`` (1 at 0)."""
    return _piecewise(x, lambda x: 1 + x**2 / 3 + x**4 / 5 + x**6 / 7, lambda x: np.arctanh(x) / x)


def anchored_eval(w: float, v0, B, C, t):
    """Speed and acceleration of ``v0 + B S1(t) + C C1(t)`` (vectorised)."""
    S1, C1, _ = basis(w, t)
    return v0 + B * S1 + C * C1, B * (1 + w * w * C1) + C * S1


def symmetric_eval(w: float, K, P, Q, T, t):
    """Speed and acceleration of ``K + P cosh(x)/cosh h + Q sinh(x)/sinh h``, ``x = w (t - T/2)``."""
    t = np.asarray(t, dtype=float)
    h = w * np.asarray(T, dtype=float) / 2
    x = w * (t - np.asarray(T, dtype=float) / 2)
    ax = np.abs(x)
    e = np.exp(ax - h)  # cosh(x)/cosh(h) etc. without overflow
    ep, em = 1 + np.exp(-2 * ax), 1 - np.exp(-2 * ax)
    hp, hm = 1 + np.exp(-2 * h), 1 - np.exp(-2 * h)
    sgn = np.sign(x)
    v = K + P * e * ep / hp + Q * sgn * e * em / hm
    a = w * (P * sgn * e * em / hp + Q * e * ep / hm)
    return v, a


def _phi(h) -> np.ndarray:
    """``(h - tanh h) / h^3`` (1/3 at 0)."""
    return _piecewise(h, lambda h: 1 / 3 - 2 * h**2 / 15 + 17 * h**4 / 315 - 62 * h**6 / 2835,
                      lambda h: (h - np.tanh(h)) / h**3)


def _g(h) -> np.ndarray:
    """``h coth h - 1``."""
    return _piecewise(h, lambda h: h**2 / 3 - h**4 / 45 + 2 * h**6 / 945,
                      lambda h: h / np.tanh(h) - 1.0)


def _g_prime(h) -> np.ndarray:
    """Derivative of :func:`_g`: ``coth h - h / sinh^2 h``."""
    return _piecewise(h, lambda h: 2 * h / 3 - 4 * h**3 / 45 + 12 * h**5 / 945,
                      lambda h: 1.0 / np.tanh(h) - h / np.sinh(h) ** 2)


def _G(h) -> np.ndarray:
    """``(h coth h - 1) / h^2`` (1/3 at 0)."""
    return _piecewise(h, lambda h: 1 / 3 - h**2 / 45 + 2 * h**4 / 945,
                      lambda h: (h / np.tanh(h) - 1.0) / h**2)


def _beta(h) -> np.ndarray:
    """``(h cosh h - sinh h) / (h (cosh h - 1))`` = mean speed / peak speed (2/3 at 0)."""
    return _piecewise(h, lambda h: (1 / 3 + h**2 / 30 + h**4 / 840) / (1 / 2 + h**2 / 24 + h**4 / 720),
                      lambda h: (h - np.tanh(h)) / (h * (1.0 - 1.0 / np.cosh(h))))


def fixed_time_energy(model, length_m, duration_s) -> np.ndarray:
    """Energy of the unconstrained optimal profile for a fixed duration (bound ignored)."""
    L = np.asarray(length_m, dtype=float)
    T = np.asarray(duration_s, dtype=float)
    w = np.sqrt(model.c2 / model.c1)
    with np.errstate(divide="ignore", invalid="ignore"):
        acc = np.where(L > 0, 4 * model.c1 * L ** 2 / (T ** 3 * _phi(w * T / 2)), 0.0)
    return acc + model.c3 * L + model.c4 * T


def _solve_h(q: np.ndarray) -> np.ndarray:
    """Root of ``h coth h - 1 = q`` for ``q >= 0`` (vectorised monotone Newton)."""
    q = np.asarray(q, dtype=float)
    # Start right of the root: g(q + 1) >= q since coth >= 1; for small q,
    # g(1.5 sqrt(3 q)) ~ 2.25 q >= q. Newton on an increasing convex function then
    # decreases monotonically to the root, every step positive and, g' being concave on
    # h > 0, at most the one before (the error at least halves: the trapezoid under a
    # concave g' bounds g from below). A step <= 0, or one no smaller than the last, means
    # rounding noise has been reached. That stop matters for
    # 0.01 <= h <~ 0.3 (q ~ 1e-4 to 0.03), where h coth h - 1 loses digits to cancellation
    # and the relative test alone never held: those roots ran all 100 steps (a 2-cycle of
    # +-1e-12 relative), 80% of the time of a line_energy call over a grid of lengths.
    h = np.where(q >= 1.0, q + 1.0, 1.5 * np.sqrt(3.0 * q))
    h = np.maximum(h, 0.0)
    active = q > 0
    last = np.full(q.shape, np.inf)
    for _ in range(100):
        if not active.any():
            break
        ha = h[active]
        step = (_g(ha) - q[active]) / _g_prime(ha)
        h_new = ha - step
        h[active] = h_new
        done = (np.abs(step) <= 1e-14 * np.maximum(h_new, 1e-300)) | (step <= 0) | (step >= last[active])
        last[active] = step
        idx = np.flatnonzero(active)
        active[idx[done]] = False
    return np.where(q > 0, h, 0.0)


def _free_time(model, L: np.ndarray) -> _Solution:
    c1, c2, c3, c4, vmax = model.c1, model.c2, model.c3, model.c4, model.v_max
    L = np.asarray(L, dtype=float)
    if np.any(~np.isfinite(L)) or np.any(L < 0):
        raise ValueError("path lengths must be finite and >= 0")
    if c4 == 0.0:
        # Energy decreases monotonically with T towards c3 L: report the infimum.
        inf = np.where(L > 0, np.inf, 0.0)
        return _Solution(c3 * L, inf, np.zeros_like(L), np.zeros(L.shape, bool), inf / 2, L)
    w = np.sqrt(c2 / c1)

    # Unconstrained free-time optimum.
    q = c2 * L / (2.0 * np.sqrt(c1 * c4))
    h = _solve_h(q)
    rho = 2.0 * L * np.sqrt(c1 / c4)
    T = np.sqrt(rho / _G(h))
    peak = np.divide(L, T * _beta(w * T / 2), out=np.zeros_like(L), where=T > 0)
    energy = fixed_time_energy(model, L, T)

    # Bound: active iff L exceeds the ramp distance Lr (only possible if v_max < v*).
    x = vmax * np.sqrt(c2 / c4)  # v_max / v*
    bound = np.zeros(L.shape, dtype=bool)
    ramp_s, ramp_m = T / 2, L.copy()
    if x < 1.0:
        t1 = 2.0 * vmax * np.sqrt(c1 / c4) * float(artanh_over_x(np.array(x)))
        h1 = w * t1
        Lr = 2.0 * vmax * t1 * float(_beta(np.array(h1)))
        bound = L > Lr
        if bound.any():
            Lb = L[bound]
            cruise_t = (Lb - Lr) / vmax
            e_ramps = float(fixed_time_energy(model, Lr, 2.0 * t1))
            energy = energy.copy()
            T = T.copy()
            peak = peak.copy()
            energy[bound] = e_ramps + (c2 * vmax ** 2 + c3 * vmax + c4) * cruise_t
            T[bound] = 2.0 * t1 + cruise_t
            peak[bound] = vmax
            ramp_s = np.where(bound, t1, ramp_s)
            ramp_m = np.where(bound, Lr, ramp_m)
    energy = np.where(L > 0, energy, 0.0)
    T = np.where(L > 0, T, 0.0)
    return _Solution(energy, T, peak, bound, ramp_s, ramp_m)


def line_energy(model, length_m) -> tuple[np.ndarray, np.ndarray]:
    """Minimum energy (J) and its duration (s) for rest-to-rest travel of each length.

    Vectorised over ``length_m``; free final time; speed bounded by ``model.v_max``.
    """
    sol = _free_time(model, np.atleast_1d(np.asarray(length_m, dtype=float)))
    return sol.energy_j, sol.duration_s


def _extremal(model, L, v0, vf, T):
    """Coefficients, energy, Hamiltonian, a(0), a(T) of the fixed-T unconstrained extremal.

    Vectorised; returns a dict of arrays. ``form`` is 0 (anchored) or 1 (symmetric).
    """
    c1, c2, c3, c4 = model.c1, model.c2, model.c3, model.c4
    w = np.sqrt(c2 / c1)
    L, v0, vf, T = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (L, v0, vf, T)))
    h = w * T / 2
    sym = h > 1.0
    out = {k: np.zeros(L.shape) for k in ("p0", "p1", "p2", "E", "H", "a0", "aT", "K")}
    out["form"] = sym.astype(np.int8)
    # anchored: v = v0 + B S1 + C C1
    a = ~sym
    if a.any():
        S1, C1, D1 = basis(w, T[a])
        rhs1 = vf[a] - v0[a]
        rhs2 = L[a] - v0[a] * T[a]
        det = S1 * D1 - C1 * C1
        B = (rhs1 * D1 - C1 * rhs2) / det
        C = (S1 * rhs2 - C1 * rhs1) / det
        aT = B * (1 + w * w * C1) + C * S1
        K_c2 = c2 * v0[a] - c1 * C  # c2 K, finite as w -> 0
        out["p0"][a], out["p1"][a], out["p2"][a] = v0[a], B, C
        out["a0"][a], out["aT"][a] = B, aT
        out["E"][a] = c1 * (vf[a] * aT - v0[a] * B) + K_c2 * L[a] + c3 * L[a] + c4 * T[a]
        out["H"][a] = c4 - c1 * B * B + c2 * v0[a] ** 2 - 2 * K_c2 * v0[a]
        out["K"][a] = np.nan  # not needed in this basis (and infinite as w -> 0)
    if sym.any():
        hs = h[sym]
        Tsym = T[sym]
        psi = np.tanh(hs) / hs
        m = (v0[sym] + vf[sym]) / 2
        Q = (vf[sym] - v0[sym]) / 2
        K = (L[sym] / Tsym - m * psi) / (1 - psi)
        P = m - K
        th = np.tanh(hs)
        a0 = w * (-P * th + Q / th)
        aT = w * (P * th + Q / th)
        out["p0"][sym], out["p1"][sym], out["p2"][sym] = K, P, Q
        out["a0"][sym], out["aT"][sym], out["K"][sym] = a0, aT, K
        out["E"][sym] = c1 * (vf[sym] * aT - v0[sym] * a0) + c2 * K * L[sym] + c3 * L[sym] + c4 * Tsym
        out["H"][sym] = c4 - c1 * a0 * a0 + c2 * v0[sym] * (v0[sym] - 2 * K)
    out.update(L=L, v0=v0, vf=vf, T=T, w=w)
    return out


def _extremal_range(ex) -> tuple[np.ndarray, np.ndarray]:
    """Minimum and maximum speed of each extremal over ``[0, T]``."""
    w = ex["w"]
    v0, vf, T = ex["v0"], ex["vf"], ex["T"]
    vmin, vmax = np.minimum(v0, vf), np.maximum(v0, vf)
    n = v0.shape
    tstar = np.full(n, np.nan)
    anch = ex["form"] == 0
    with np.errstate(divide="ignore", invalid="ignore"):
        # anchored: a(t) = B cosh(wt) + C sinh(wt)/w = 0  ->  tanh(wt)/w = -B/C
        B, C = ex["p1"], ex["p2"]
        r = np.where(C != 0, -B / C, np.nan)
        x = w * r
        ok = anch & np.isfinite(r) & (np.abs(x) < 1) & (r > 0)
        tstar[ok] = r[ok] * artanh_over_x(np.abs(x[ok]))
        # symmetric: P sinh(x)/cosh h + Q cosh(x)/sinh h = 0 -> tanh x = -(Q/P) / tanh h
        P, Q = ex["p1"], ex["p2"]
        h = w * T / 2
        y = np.where(P != 0, -(Q / P) / np.tanh(h), np.nan)
        ok2 = (~anch) & np.isfinite(y) & (np.abs(y) < 1)
        tstar[ok2] = T[ok2] / 2 + np.arctanh(y[ok2]) / w
    inside = np.isfinite(tstar) & (tstar > 0) & (tstar < T)
    if inside.any():
        idx = np.flatnonzero(inside)
        vs = _extremal_speed(ex, idx, tstar[idx])
        vmin[idx] = np.minimum(vmin[idx], vs)
        vmax[idx] = np.maximum(vmax[idx], vs)
    return vmin, vmax


def _extremal_speed(ex, idx, t) -> np.ndarray:
    """Speed of extremals ``idx`` at times ``t``."""
    w = ex["w"]
    p0, p1, p2, T = ex["p0"][idx], ex["p1"][idx], ex["p2"][idx], ex["T"][idx]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        va, _ = anchored_eval(w, p0, p1, p2, t)
        vs, _ = symmetric_eval(w, p0, p1, p2, T, t)
    return np.where(ex["form"][idx] == 0, va, vs)


def _ramp(model, v_start, u, h):
    """Ramp between ``v_start`` and the bound ``u`` with Hamiltonian ``h``.

    Returns ``(tau, distance, energy, Cr, ok)``; ``ok`` is False where no ramp exists
    (``Cr >= 0``).
    """
    c1, c2, c3, c4 = model.c1, model.c2, model.c3, model.c4
    w = np.sqrt(c2 / c1)
    v_start, u, h = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (v_start, u, h)))
    Cr = (c2 * u * u - c4 + h) / (2 * c1 * u)
    ok = (Cr < 0) & (v_start <= u * (1 + _TOL))
    q = np.where(ok, np.maximum(u - v_start, 0.0) / np.where(ok, -Cr, 1.0), 0.0)
    y = w * w * q
    with np.errstate(over="ignore", invalid="ignore"):
        tau = np.sqrt(2 * q) * acosh1p_over_sqrt2y(y)
        S1, C1, D1 = basis(w, tau)
        dist = u * tau + Cr * D1
        K_c2 = c2 * u - c1 * Cr
        energy = c1 * v_start * Cr * S1 + K_c2 * dist + c3 * dist + c4 * tau
    return tau, dist, energy, Cr, ok
