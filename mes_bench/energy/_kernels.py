"""Compiled kernels of the free-time closed forms and the junction-speed optimisation (numba).

What runs here: the free-time optimum of one primitive (:mod:`mes_bench.energy.piece`:
the bound-active ramps and cruise; otherwise the root of the Hamiltonian ``H(T) = 0``
by an Illinois iteration in ``log T``, bracketed around the rest-to-rest optimum, whose
duration is a Newton root of ``h coth h - 1 = q``; for pieces whose free extremal would
reverse, a 24-point grid and 30 golden-section steps over fixed-time extremals), and the
junction speeds of a path (:mod:`mes_bench.energy.path`: a dynamic programme over
``grid`` levels per junction, then projected Newton with the exact gradient and a
finite-difference Hessian). :func:`pieces` and :func:`paths` are the entry points
(:func:`mes_bench.energy.piece.piece_free_time` and
:func:`mes_bench.energy.path.path_free_time` wrap them).

Why compiled: those are 1-D iterations per piece and small iterations per path. Over
numpy arrays every iteration paid for masks, fancy indexing and temporaries over the
active entries, and a batch ran as long as its slowest entry (profiling the continuous
planner showed those loops taking nearly all of its time, and a call with one segment
as long as one with hundreds). Here each piece and each path iterates on its own, in
scalar code, with the same series cut-offs, iteration caps and stopping tests as the
numpy formulation they replace (``tests/reference_continuous.py`` keeps that code's
results: the planner's energies agree to round-off). Per path, as opposed to per batch:
Newton stops when its own path has converged, and a singular Newton system falls back
to the diagonal step for that path only. Work that gave the same numbers twice is done
once: a piece's rest-to-rest duration and ramps (functions of its length, or of one end
speed) are shared by the transitions that use them, and the grid programme's transitions
price the path it chooses.

Every closed form is written here once. The numpy modules (:mod:`~mes_bench.energy.profile`,
:mod:`~mes_bench.energy.analytic`, :mod:`~mes_bench.energy.piece`) call the array entry points at
the end of this file; an independent numpy formulation, kept with the tests
(``tests/reference_energy.py``), checks them to round-off.

Compiled with ``cache=True``: the first call in a fresh environment compiles the kernels
and writes the machine code next to this file (or to ``NUMBA_CACHE_DIR``); later
processes load it (``benchmarks/test_bench_energy.py`` times both).
``error_model="numpy"``: division by zero gives ``inf`` or ``nan``, as in numpy, instead
of raising.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_JIT = {"cache": True, "error_model": "numpy", "nogil": True}

#: Series cut-off (as :data:`mes_bench.energy.profile._SMALL`) and feasibility tolerance (``piece._TOL``).
SMALL = 1e-2
TOL = 1e-9
#: Step (relative to the largest junction bound, at least 1 m/s) below which Newton has converged.
NEWTON_TOL = 1e-9
_LOG4 = math.log(4.0)
#: Grid of the no-reverse search over ``log T`` (24 points).
_FRAC = np.linspace(0.0, 1.0, 24)


@njit(**_JIT)
def _argmin(x):
    """``np.argmin``: the first minimum, or the first ``nan``."""
    k = 0
    for i in range(1, len(x)):
        if math.isnan(x[k]):
            return k
        if x[i] < x[k] or math.isnan(x[i]):
            k = i
    return k


# -- series-guarded functions (profile.py, analytic.py) -------------------------------------


@njit(**_JIT)
def _nmin(a, b):
    """``np.minimum``: ``nan`` if either is ``nan``."""
    if math.isnan(a) or math.isnan(b):
        return math.nan
    return a if a < b else b


@njit(**_JIT)
def _nmax(a, b):
    """``np.maximum``: ``nan`` if either is ``nan``."""
    if math.isnan(a) or math.isnan(b):
        return math.nan
    return a if a > b else b


@njit(**_JIT)
def sinhc(x):
    if abs(x) < SMALL:
        return 1 + x * x / 6 + x ** 4.0 / 120 + x ** 6.0 / 5040
    return math.sinh(x) / x


@njit(**_JIT)
def coshc2(x):
    if abs(x) < SMALL:
        return 0.5 + x * x / 24 + x ** 4.0 / 720 + x ** 6.0 / 40320
    return (math.cosh(x) - 1.0) / (x * x)


@njit(**_JIT)
def sinhc3(x):
    if abs(x) < SMALL:
        return 1 / 6 + x * x / 120 + x ** 4.0 / 5040 + x ** 6.0 / 362880
    return (math.sinh(x) - x) / (x * x * x)


@njit(**_JIT)
def acosh1p_over_sqrt2y(y):
    if abs(y) < SMALL:
        return 1 - y / 12 + 3 * (y * y) / 160 - 5 * y ** 3.0 / 896
    return math.acosh(1 + y) / math.sqrt(2 * y)


@njit(**_JIT)
def artanh_over_x(x):
    if abs(x) < SMALL:
        return 1 + x * x / 3 + x ** 4.0 / 5 + x ** 6.0 / 7
    return math.atanh(x) / x


@njit(**_JIT)
def _sinh(x):
    """``sinh(x)`` from one ``expm1`` (as accurate as libm's ``sinh``, which costs about three times more)."""
    if abs(x) > 20.0:
        return math.sinh(x)
    em = math.expm1(x)
    return 0.5 * (em + em / (em + 1.0))


@njit(**_JIT)
def basis(w, t):
    """``S1 = sinh(w t) / w``, ``C1 = (cosh(w t) - 1) / w^2``, ``D1 = (sinh(w t) - w t) / w^3``.

    :func:`sinhc`, :func:`coshc2` and :func:`sinhc3` with ``sinh`` evaluated once.
    """
    x = w * t
    if abs(x) < SMALL:
        return t * sinhc(x), (t * t) * coshc2(x), (t * t * t) * sinhc3(x)
    sh = _sinh(x)
    return t * (sh / x), (t * t) * ((math.cosh(x) - 1.0) / (x * x)), (t * t * t) * ((sh - x) / (x * x * x))


@njit(**_JIT)
def _g(h):
    if abs(h) < SMALL:
        return h * h / 3 - h ** 4.0 / 45 + 2 * h ** 6.0 / 945
    return h / math.tanh(h) - 1.0


@njit(**_JIT)
def _g_prime(h):
    if abs(h) < SMALL:
        return 2 * h / 3 - 4 * h ** 3.0 / 45 + 12 * h ** 5.0 / 945
    s = _sinh(h)
    return 1.0 / math.tanh(h) - h / (s * s)


@njit(**_JIT)
def _G(h):
    if abs(h) < SMALL:
        return 1 / 3 - h * h / 45 + 2 * h ** 4.0 / 945
    return (h / math.tanh(h) - 1.0) / (h * h)


@njit(**_JIT)
def solve_h(q):
    """Root of ``h coth h - 1 = q`` (as ``analytic._solve_h``: monotone Newton, at most 100 steps,
    stopped at rounding noise: a step <= 0 or no smaller than the last)."""
    if not q > 0:
        return 0.0
    h = q + 1.0 if q >= 1.0 else 1.5 * math.sqrt(3.0 * q)
    h = max(h, 0.0)
    last = math.inf
    for _ in range(100):
        step = (_g(h) - q) / _g_prime(h)
        h = h - step
        if abs(step) <= 1e-14 * max(h, 1e-300) or step <= 0 or step >= last:
            break
        last = step
    return h


@njit(**_JIT)
def rest_to_rest_T(c1, c2, c4, L):
    """Free-time duration of the unconstrained rest-to-rest extremal: ``sqrt(rho / G(h))`` (:mod:`~mes_bench.energy.analytic`)."""
    q = c2 * L / (2.0 * math.sqrt(c1 * c4))
    rho = 2.0 * L * math.sqrt(c1 / c4)
    return math.sqrt(rho / _G(solve_h(q)))


# -- one primitive (piece.py) -----------------------------------------------------------------


@njit(**_JIT)
def _phi(h):
    """``(h - tanh h) / h^3`` (1/3 at 0), as ``analytic._phi``."""
    if abs(h) < SMALL:
        return 1 / 3 - 2 * h * h / 15 + 17 * h ** 4.0 / 315 - 62 * h ** 6.0 / 2835
    return (h - math.tanh(h)) / (h * h * h)


@njit(**_JIT)
def _beta(h):
    """Mean speed / peak speed of the unconstrained extremal (2/3 at 0), as ``analytic._beta``."""
    if abs(h) < SMALL:
        return (1 / 3 + h * h / 30 + h ** 4.0 / 840) / (1 / 2 + h * h / 24 + h ** 4.0 / 720)
    return (h - math.tanh(h)) / (h * (1.0 - 1.0 / math.cosh(h)))


@njit(**_JIT)
def _fixed_time_energy(c1, c2, c3, c4, w, L, T):
    acc = 4 * c1 * L * L / (T ** 3.0 * _phi(w * T / 2)) if L > 0 else 0.0
    return acc + c3 * L + c4 * T


@njit(**_JIT)
def line_energies(c1, c2, c3, c4, vmax, lengths):
    """Free-time rest-to-rest energy of each length: the first array of :func:`line_solutions`
    (one call per batch, the planner's and the segment bounds' hot path)."""
    return line_solutions(c1, c2, c3, c4, vmax, lengths)[0]


@njit(**_JIT)
def extremal(c1, c2, c3, c4, w, L, v0, vf, T):
    """``(form, p0, p1, p2, E, H, a0, aT)`` of the fixed-``T`` unconstrained extremal (``piece._extremal``)."""
    h = w * T / 2
    if not h > 1.0:  # anchored: v = v0 + B S1 + C C1
        S1, C1, D1 = basis(w, T)
        rhs1 = vf - v0
        rhs2 = L - v0 * T
        det = S1 * D1 - C1 * C1
        B = (rhs1 * D1 - C1 * rhs2) / det
        C = (S1 * rhs2 - C1 * rhs1) / det
        aT = B * (1 + w * w * C1) + C * S1
        K_c2 = c2 * v0 - c1 * C
        E = c1 * (vf * aT - v0 * B) + K_c2 * L + c3 * L + c4 * T
        H = c4 - c1 * B * B + c2 * (v0 * v0) - 2 * K_c2 * v0
        return 0, v0, B, C, E, H, B, aT
    th = math.tanh(h)
    psi = th / h
    m = (v0 + vf) / 2
    Q = (vf - v0) / 2
    K = (L / T - m * psi) / (1 - psi)
    P = m - K
    a0 = w * (-P * th + Q / th)
    aT = w * (P * th + Q / th)
    E = c1 * (vf * aT - v0 * a0) + c2 * K * L + c3 * L + c4 * T
    H = c4 - c1 * a0 * a0 + c2 * v0 * (v0 - 2 * K)
    return 1, K, P, Q, E, H, a0, aT


@njit(**_JIT)
def extremal_H(c1, c2, c4, w, L, v0, vf, T):
    """The Hamiltonian ``dE/dT`` of :func:`extremal` alone (the same operations, nothing else)."""
    h = w * T / 2
    if not h > 1.0:
        S1, C1, D1 = basis(w, T)
        rhs1 = vf - v0
        rhs2 = L - v0 * T
        det = S1 * D1 - C1 * C1
        B = (rhs1 * D1 - C1 * rhs2) / det
        C = (S1 * rhs2 - C1 * rhs1) / det
        K_c2 = c2 * v0 - c1 * C
        return c4 - c1 * B * B + c2 * (v0 * v0) - 2 * K_c2 * v0
    th = math.tanh(h)
    psi = th / h
    m = (v0 + vf) / 2
    Q = (vf - v0) / 2
    K = (L / T - m * psi) / (1 - psi)
    P = m - K
    a0 = w * (-P * th + Q / th)
    return c4 - c1 * a0 * a0 + c2 * v0 * (v0 - 2 * K)


@njit(**_JIT)
def _symmetric_va(w, K, P, Q, T, t):
    """Speed and acceleration of ``K + P cosh(x)/cosh h + Q sinh(x)/sinh h``, ``x = w (t - T/2)``
    (ratios of hyperbolic functions without overflow)."""
    h = w * T / 2
    x = w * (t - T / 2)
    ax = abs(x)
    e = math.exp(ax - h)
    ep, em = 1 + math.exp(-2 * ax), 1 - math.exp(-2 * ax)
    hp, hm = 1 + math.exp(-2 * h), 1 - math.exp(-2 * h)
    sgn = 1.0 if x > 0 else (-1.0 if x < 0 else (0.0 if x == 0 else x))
    return K + P * e * ep / hp + Q * sgn * e * em / hm, w * (P * sgn * e * em / hp + Q * e * ep / hm)


@njit(**_JIT)
def _symmetric_speed(w, K, P, Q, T, t):
    return _symmetric_va(w, K, P, Q, T, t)[0]


@njit(**_JIT)
def extremal_range(w, form, p0, p1, p2, v0, vf, T):
    """Minimum and maximum speed of an extremal over ``[0, T]`` (``piece._extremal_range``)."""
    vmin, vmax = _nmin(v0, vf), _nmax(v0, vf)
    tstar = math.nan
    if form == 0:
        r = -p1 / p2 if p2 != 0 else math.nan
        x = w * r
        if math.isfinite(r) and abs(x) < 1 and r > 0:
            tstar = r * artanh_over_x(abs(x))
    else:
        h = w * T / 2
        y = -(p2 / p1) / math.tanh(h) if p1 != 0 else math.nan
        if math.isfinite(y) and abs(y) < 1:
            tstar = T / 2 + math.atanh(y) / w
    if math.isfinite(tstar) and tstar > 0 and tstar < T:
        if form == 0:
            S1, C1, _ = basis(w, tstar)
            vs = p0 + p1 * S1 + p2 * C1
        else:
            vs = _symmetric_speed(w, p0, p1, p2, T, tstar)
        vmin = _nmin(vmin, vs)
        vmax = _nmax(vmax, vs)
    return vmin, vmax


@njit(**_JIT)
def ramp(c1, c2, c3, c4, w, v_start, u, h):
    """``(tau, distance, energy, Cr, ok, S1(tau))`` of the ramp between ``v_start`` and ``u`` (``piece._ramp``)."""
    Cr = (c2 * u * u - c4 + h) / (2 * c1 * u)
    ok = (Cr < 0) and (v_start <= u * (1 + TOL))
    q = max(u - v_start, 0.0) / -Cr if ok else 0.0
    y = w * w * q
    tau = math.sqrt(2 * q) * acosh1p_over_sqrt2y(y)
    S1, C1, D1 = basis(w, tau)
    dist = u * tau + Cr * D1
    K_c2 = c2 * u - c1 * Cr
    energy = c1 * v_start * Cr * S1 + K_c2 * dist + c3 * dist + c4 * tau
    return tau, dist, energy, Cr, ok, S1


@njit(**_JIT)
def free_unconstrained_T(c1, c2, c3, c4, w, L, v0, vf, T_rest):
    """Root of ``H(T) = dE/dT = 0`` by Illinois in ``log T``; ``T_rest`` is :func:`rest_to_rest_T` of ``L``.

    ``H`` rises from ``-inf`` (``T -> 0``) to ``c4`` (``T -> inf``). The bracket starts
    around a guess (the rest-to-rest optimum, or the coasting time ``2 L / (v0 + vf)`` if
    shorter), widens by factors of 4 until it holds the sign change, and Illinois steps
    (at most 60) stop when a step or the bracket is below ``1e-12``.
    """
    T0 = T_rest
    if v0 + vf > 0:
        T0 = _nmin(T0, 2 * L / (v0 + vf))
    lo, hi = math.log(T0) - 1.0, math.log(T0) + 1.0
    Hlo = extremal_H(c1, c2, c4, w, L, v0, vf, math.exp(lo))
    Hhi = extremal_H(c1, c2, c4, w, L, v0, vf, math.exp(hi))
    for _ in range(40):  # widen until the bracket holds the sign change
        bad_lo, bad_hi = not Hlo <= 0, not Hhi >= 0
        if not (bad_lo or bad_hi):
            break
        if bad_lo:
            lo -= _LOG4
            Hlo = extremal_H(c1, c2, c4, w, L, v0, vf, math.exp(lo))
        if bad_hi:
            hi += _LOG4
            Hhi = extremal_H(c1, c2, c4, w, L, v0, vf, math.exp(hi))
    x = (lo + hi) / 2
    side = 0
    for _ in range(60):
        if math.isfinite(Hlo) and math.isfinite(Hhi) and Hhi != Hlo:
            xa = (lo * Hhi - hi * Hlo) / (Hhi - Hlo)
        else:
            xa = (lo + hi) / 2
        xa = _nmin(_nmax(xa, _nmin(lo, hi)), _nmax(lo, hi))
        Hx = extremal_H(c1, c2, c4, w, L, v0, vf, math.exp(xa))
        if Hx > 0:  # Illinois: halve the retained end's value when the same side is kept twice
            if side == 1:
                Hlo = Hlo / 2
            hi, Hhi = xa, Hx
            side = 1
        else:
            if side == -1:
                Hhi = Hhi / 2
            lo, Hlo = xa, Hx
            side = -1
        moved = abs(xa - x)
        x = xa
        if not (moved > 1e-12 and abs(hi - lo) > 1e-12):
            break
    return math.exp(x)


@njit(**_JIT)
def _inside_energy(c1, c2, c3, c4, w, L, v0, vf, u, logT, above):
    """Extremal energy at ``exp(logT)``, ``inf`` where it leaves ``[0, u]``.

    An energy ``>= above`` is returned unchecked (the caller only needs to know it is no
    better than ``above``; pass ``nan`` to always check).
    """
    T = math.exp(logT)
    form, p0, p1, p2, E, H, a0, aT = extremal(c1, c2, c3, c4, w, L, v0, vf, T)
    if E >= above:
        return E
    vmin, vmax = extremal_range(w, form, p0, p1, p2, v0, vf, T)
    if vmin >= -TOL and vmax <= u * (1 + 1e-9):
        return E
    return math.inf


@njit(**_JIT)
def no_reverse_extremal(c1, c2, c3, c4, w, L, v0, vf, u, T_free):
    """Best fixed-time extremal in ``[0, u]`` for a piece whose free-time extremal reverses: ``(T, E)``."""
    lo = math.log(L / u * (1 + 1e-6))
    hi = math.log(T_free)
    n = len(_FRAC)
    logT = np.empty(n)
    for k in range(n):
        logT[k] = lo + (hi - lo) * _FRAC[k]
    best, best_E = 0, math.nan
    for k in range(n):  # the grid's first minimum (np.argmin: or its first nan)
        E = _inside_energy(c1, c2, c3, c4, w, L, v0, vf, u, logT[k], best_E)
        if k == 0 or E < best_E or (math.isnan(E) and not math.isnan(best_E)):
            best, best_E = k, E
        if math.isnan(best_E):
            break
    a = logT[max(best - 1, 0)]
    b = logT[min(best + 1, n - 1)]
    g = (math.sqrt(5) - 1) / 2
    c, d = b - g * (b - a), a + g * (b - a)
    fc = _inside_energy(c1, c2, c3, c4, w, L, v0, vf, u, c, math.nan)
    fd = _inside_energy(c1, c2, c3, c4, w, L, v0, vf, u, d, math.nan)
    for _ in range(30):
        if fc < fd:
            b = d
            c, d = b - g * (b - a), c
            fnew = _inside_energy(c1, c2, c3, c4, w, L, v0, vf, u, c, math.nan)
            fc, fd = fnew, fc
        else:
            a = c
            c, d = d, a + g * (b - a)
            fnew = _inside_energy(c1, c2, c3, c4, w, L, v0, vf, u, d, math.nan)
            fc, fd = fd, fnew
    x = c if fc < fd else d
    Ex = _nmin(fc, fd)
    if best_E < Ex:  # (the grid's best was checked: no later point beat it unchecked)
        T, E = math.exp(logT[best]), best_E
    else:
        T, E = math.exp(x), Ex
    return (T if math.isfinite(E) else math.inf), E


@njit(**_JIT)
def _piece(c1, c2, c3, c4, w, L, v0, vf, u, T_rest, r0, rf):
    """:func:`piece` given the ramps ``r0 = ramp(v0, u, 0)`` and ``rf = ramp(vf, u, 0)``.

    Returns :func:`piece`'s tuple and ``T_rest`` (computed if it was ``nan`` and needed),
    for the caller to keep.
    """
    feasible = v0 <= u * (1 + TOL) and vf <= u * (1 + TOL)
    if not feasible:
        return math.inf, math.inf, False, False, 0.0, 0.0, T_rest
    if L <= 0:  # a zero-length piece is only consistent with equal boundary speeds
        if abs(v0 - vf) <= TOL * max(1.0, u):
            return 0.0, 0.0, False, False, 0.0, 0.0, T_rest
        return math.inf, math.inf, False, False, 0.0, 0.0, T_rest
    if c4 == 0.0:  # no time cost: energy decreases towards c3 L as the piece is crawled ever slower
        return c3 * L, math.inf, False, False, 0.0, 0.0, T_rest
    t0, d0, e0, Cr0, ok0, S_up = r0
    tf, df, ef, Crf, okf, S_dn = rf
    under = math.sqrt(c2 / c4) * u < 1.0 if c2 > 0 else True
    if under and ok0 and okf and d0 + df <= L:  # the bound is active: ramp, cruise, ramp
        cruise = (L - d0 - df) / u
        energy = e0 + ef + (c2 * (u * u) + c3 * u + c4) * cruise
        return energy, t0 + tf + cruise, True, False, -Cr0 * S_up, Crf * S_dn, T_rest
    if not T_rest == T_rest:
        T_rest = rest_to_rest_T(c1, c2, c4, L)
    T = free_unconstrained_T(c1, c2, c3, c4, w, L, v0, vf, T_rest)
    form, p0, p1, p2, E, H, a0, aT = extremal(c1, c2, c3, c4, w, L, v0, vf, T)
    vmin, vmax = extremal_range(w, form, p0, p1, p2, v0, vf, T)
    if vmax <= u * (1 + 1e-7):
        if vmin >= -TOL:
            return E, T, False, False, a0, aT, T_rest
        if vmin < -TOL:  # it would reverse: the best extremal that stays in [0, u]
            Tj, Ej = no_reverse_extremal(c1, c2, c3, c4, w, L, v0, vf, u, T)
            a0j = aTj = 0.0
            if math.isfinite(Tj):  # the accelerations of that fixed-time extremal
                form, p0, p1, p2, E, H, a0j, aTj = extremal(c1, c2, c3, c4, w, L, v0, vf, Tj)
            return Ej, Tj, False, True, a0j, aTj, T_rest
    return math.inf, math.inf, False, False, 0.0, 0.0, T_rest


@njit(**_JIT)
def piece(c1, c2, c3, c4, L, v0, vf, u, T_rest):
    """Free-time optimum on one primitive (``piece.piece_free_time``, one entry).

    ``T_rest`` is :func:`rest_to_rest_T` of ``L`` (``nan``: computed here when needed;
    callers pricing one piece at many speeds pass it once). Returns ``(energy, duration,
    bound, fixed, a0, aT)``.
    """
    w = math.sqrt(c2 / c1)
    r = _piece(c1, c2, c3, c4, w, L, v0, vf, u, T_rest, ramp(c1, c2, c3, c4, w, v0, u, 0.0),
               ramp(c1, c2, c3, c4, w, vf, u, 0.0))
    return r[0], r[1], r[2], r[3], r[4], r[5]


@njit(**_JIT)
def pieces(c1, c2, c3, c4, L, v0, vf, u):
    """:func:`piece` over arrays (broadcast already): ``energy, duration, bound, fixed, a0, aT``."""
    n = len(L)
    energy, duration = np.empty(n), np.empty(n)
    a0, aT = np.empty(n), np.empty(n)
    bound, fixed = np.zeros(n, dtype=np.bool_), np.zeros(n, dtype=np.bool_)
    for i in range(n):
        energy[i], duration[i], bound[i], fixed[i], a0[i], aT[i] = piece(c1, c2, c3, c4, L[i], v0[i], vf[i], u[i],
                                                                          math.nan)
    return energy, duration, bound, fixed, a0, aT


# -- paths of several pieces (path.py) --------------------------------------------------------


@njit(**_JIT)
def _sum(x):
    """``x.sum()`` in numpy's order for short rows: ``x[0] + (x[1] + ... + x[-1])``."""
    rest = 0.0
    for i in range(1, len(x)):
        rest += x[i]
    return x[0] + rest


@njit(**_JIT)
def _gradient(c1, aT, a0, g):
    """``dE/dv_j = 2 c1 (a_left(end) - a_right(start))`` at every junction ``j < len(g)``."""
    for j in range(len(g)):
        g[j] = 2 * c1 * (aT[j] - a0[j + 1])


@njit(**_JIT)
def _copy(src, dst):
    """``dst[:] = src`` by a loop (slice assignment would compile numba's shape-error machinery)."""
    for i in range(len(src)):
        dst[i] = src[i]


@njit(**_JIT)
def _store_ramp(R, i, k, r):
    R[i, k, 0], R[i, k, 1], R[i, k, 2], R[i, k, 3], R[i, k, 4], R[i, k, 5] = r[0], r[1], r[2], r[3], 1.0 if r[4] else 0.0, r[5]


@njit(**_JIT)
def _load_ramp(R, i, k):
    return R[i, k, 0], R[i, k, 1], R[i, k, 2], R[i, k, 3], R[i, k, 4] > 0.5, R[i, k, 5]


@njit(**_JIT)
def _dp_start(c, w, L, u, T_rest, lev):
    """Best junction speeds on a grid of ``len(lev)`` levels per junction (fractions of its bound).

    Returns the speeds and the energy and duration of the path at them (its pieces are
    among the transitions priced here, so they are not priced again).
    """
    P = len(L)
    G = len(lev)
    J = P - 1
    V = np.empty((J, G))
    for j in range(J):
        b = min(u[j], u[j + 1])
        for k in range(G):
            V[j, k] = b * lev[k]
    # the ramps of every piece from and to every level it can start or end at (each is
    # used by up to G transitions; at rest at the ends of the path)
    R_in, R_out = np.empty((P, G, 6)), np.empty((P, G, 6))
    for i in range(P):
        for k in range(G):
            _store_ramp(R_in, i, k, ramp(c[0], c[1], c[2], c[3], w, V[i - 1, k] if i > 0 else 0.0, u[i], 0.0))
            _store_ramp(R_out, i, k, ramp(c[0], c[1], c[2], c[3], w, V[i, k] if i < J else 0.0, u[i], 0.0))
    # every transition's energy and duration: (first piece) G, (middle pieces) G x G each, (last) G
    n_mid = (P - 2) * G * G
    E = np.empty(2 * G + n_mid)
    D = np.empty(2 * G + n_mid)
    for t in range(len(E)):
        if t < G:
            i, k, k2, v_in, v_out = 0, 0, t, 0.0, V[0, t]
        elif t < G + n_mid:
            m = t - G
            i = 1 + m // (G * G)
            k, k2 = (m % (G * G)) // G, m % G
            v_in, v_out = V[i - 1, k], V[i, k2]
        else:
            k = t - G - n_mid
            i, k2, v_in, v_out = P - 1, 0, V[J - 1, k], 0.0
        r = _piece(c[0], c[1], c[2], c[3], w, L[i], v_in, v_out, u[i], T_rest[i], _load_ramp(R_in, i, k),
                   _load_ramp(R_out, i, k2))
        E[t], D[t], T_rest[i] = r[0], r[1], r[6]
    cost = np.empty(G)
    for k in range(G):
        cost[k] = E[k]
    back = np.zeros((max(J - 1, 1), G), dtype=np.int64)
    tot = np.empty(G)
    new = np.empty(G)
    for i in range(1, P - 1):
        base = G + (i - 1) * G * G
        for k2 in range(G):
            for k in range(G):
                tot[k] = cost[k] + E[base + k * G + k2]
            arg = _argmin(tot)
            back[i - 1, k2] = arg
            new[k2] = tot[arg]
        _copy(new, cost)
    for k in range(G):
        tot[k] = cost[k] + E[G + n_mid + k]
    idx = np.empty(J, dtype=np.int64)
    idx[J - 1] = _argmin(tot)
    for j in range(J - 2, -1, -1):
        idx[j] = back[j, idx[j + 1]]
    v = np.empty(J)
    for j in range(J):
        v[j] = V[j, idx[j]]
    # the chosen path's pieces, summed as the evaluation at v sums them
    Ep, Dp = np.empty(P), np.empty(P)
    Ep[0], Dp[0] = E[idx[0]], D[idx[0]]
    for i in range(1, P - 1):
        t = G + (i - 1) * G * G + idx[i - 1] * G + idx[i]
        Ep[i], Dp[i] = E[t], D[t]
    Ep[P - 1], Dp[P - 1] = E[G + n_mid + idx[J - 1]], D[G + n_mid + idx[J - 1]]
    return v, _sum(Ep), _sum(Dp)


@njit(**_JIT)
def _solve_small(A, b):
    """``A x = b`` by Gaussian elimination with partial pivoting; ``ok`` False if a pivot is exactly 0."""
    n = len(b)
    M = np.empty((n, n))
    x = np.empty(n)
    for i in range(n):
        x[i] = b[i]
        for j in range(n):
            M[i, j] = A[i, j]
    for k in range(n):
        p = k
        for i in range(k + 1, n):
            if abs(M[i, k]) > abs(M[p, k]):
                p = i
        if M[p, k] == 0.0:
            return x, False
        if p != k:
            for j in range(n):
                M[k, j], M[p, j] = M[p, j], M[k, j]
            x[k], x[p] = x[p], x[k]
        r = 1.0 / M[k, k]
        for i in range(k + 1, n):
            f = M[i, k] * r
            for j in range(k + 1, n):
                M[i, j] -= f * M[k, j]
            x[i] -= f * x[k]
    for k in range(n - 1, -1, -1):
        s = x[k]
        for j in range(k + 1, n):
            s -= M[k, j] * x[j]
        x[k] = s / M[k, k]
    return x, True


@njit(**_JIT)
def _evaluate(c, w, L, u, T_rest, s, lo, hi, E, a0, aT, dur):
    """Pieces ``lo .. hi - 1`` of a path at junction speeds ``s`` (``s[0] = s[P] = 0``), into the arrays."""
    for i in range(lo, hi):
        E[i], dur[i], _, _, a0[i], aT[i], T_rest[i] = _piece(c[0], c[1], c[2], c[3], w, L[i], s[i], s[i + 1], u[i],
                                                             T_rest[i],
                                                  ramp(c[0], c[1], c[2], c[3], w, s[i], u[i], 0.0),
                                                  ramp(c[0], c[1], c[2], c[3], w, s[i + 1], u[i], 0.0))


@njit(**_JIT)
def _newton(c, w, L, u, T_rest, v, iters):
    """Projected Newton on one path's junction speeds, in place (:mod:`mes_bench.energy.path`).

    Returns the energy and duration of the path at the final speeds.
    """
    P = len(L)
    J = P - 1
    hi = np.empty(J)
    hi_max = 1.0
    for j in range(J):
        hi[j] = min(u[j], u[j + 1])
        hi_max = max(hi_max, hi[j])
    s = np.zeros(P + 1)
    for j in range(J):
        s[j + 1] = v[j]
    E_p, a0, aT, dur = np.empty(P), np.empty(P), np.empty(P), np.empty(P)
    Ep2, a02, aT2, dur2 = np.empty(P), np.empty(P), np.empty(P), np.empty(P)
    g, gp, gf, diag, dvec, v_new = np.empty(J), np.empty(J), np.empty(J), np.empty(J), np.empty(J), np.empty(J)
    H, Hs, Hf = np.empty((J, J)), np.empty((J, J)), np.empty((J, J))
    free = np.empty(J, dtype=np.bool_)
    _evaluate(c, w, L, u, T_rest, s, 0, P, E_p, a0, aT, dur)
    E = _sum(E_p)
    _gradient(c[0], aT, a0, g)
    for _ in range(iters):
        # finite-difference Hessian from gradients: moving v_j changes pieces j and j + 1 only
        for j in range(J):
            d = 1e-5 * max(hi[j], 1e-3)
            step = d if v[j] + d <= hi[j] else -d
            _copy(a0, a02)
            _copy(aT, aT2)
            s[j + 1] = v[j] + step
            _evaluate(c, w, L, u, T_rest, s, j, j + 2, Ep2, a02, aT2, dur2)
            s[j + 1] = v[j]
            _gradient(c[0], aT2, a02, gp)
            for i in range(J):
                H[i, j] = (gp[i] - g[i]) / step
        for i in range(J):
            for j in range(J):
                Hs[i, j] = (H[i, j] + H[j, i]) / 2
        # active set: at a bound with the gradient pushing outward
        for j in range(J):
            free[j] = not ((v[j] <= 0 and g[j] > 0) or (v[j] >= hi[j] and g[j] < 0))
        for i in range(J):
            gf[i] = g[i] if free[i] else 0.0
            diag[i] = max(abs(Hs[i, i]), 1e-9)
            for j in range(J):
                Hf[i, j] = Hs[i, j] if (free[i] and free[j]) else 0.0
            if not free[i]:
                Hf[i, i] += 1.0
        x, ok = _solve_small(Hf, gf)
        finite, slope, any_g = True, 0.0, False
        for j in range(J):
            dvec[j] = -x[j] if ok else -gf[j] / diag[j]  # singular: the diagonal step
            finite = finite and math.isfinite(dvec[j])
            slope += dvec[j] * gf[j]
            any_g = any_g or gf[j] != 0
        if not finite or (slope >= 0 and any_g):  # not a descent direction: the diagonal step
            for j in range(J):
                dvec[j] = -gf[j] / diag[j]
        # backtracking: accept the first step length that does not increase the energy
        alpha = 1.0
        _copy(v, v_new)
        for _ in range(8):
            for j in range(J):
                s[j + 1] = min(max(v[j] + alpha * dvec[j], 0.0), hi[j])
            _evaluate(c, w, L, u, T_rest, s, 0, P, Ep2, a02, aT2, dur2)
            Et = _sum(Ep2)
            if Et <= E + 1e-12 * abs(E):
                for j in range(J):
                    v_new[j] = s[j + 1]
                E = Et
                _copy(Ep2, E_p)
                _copy(a02, a0)
                _copy(aT2, aT)
                _copy(dur2, dur)
                _gradient(c[0], aT, a0, g)
                break
            alpha = alpha / 4
        moved = 0.0
        for j in range(J):
            moved = max(moved, abs(v_new[j] - v[j]))
            v[j] = v_new[j]
            s[j + 1] = v[j]
        if moved <= NEWTON_TOL * hi_max:  # (also when no step was accepted: the state would repeat)
            break
    return E, _sum(dur)


@njit(**_JIT)
def paths(c1, c2, c3, c4, lengths, bounds, lev, newton_iters, start, has_start):
    """Rest-to-rest free-time optimum of each path (``path.path_free_time``).

    Rows with ``has_start`` begin Newton at ``start`` (junction speeds of the compacted
    pieces, as returned) instead of the grid programme. Returns ``energy (n,)``,
    ``duration (n,)``, the compacted pieces ``L, u (n, P)`` (zero beyond ``count``),
    their ``count (n,)`` and junction speeds ``v (n, P - 1)`` (``nan`` beyond
    ``count - 1``).
    """
    n, Pmax = lengths.shape
    w = math.sqrt(c2 / c1)
    c = np.empty(4)
    c[0], c[1], c[2], c[3] = c1, c2, c3, c4
    energy, duration = np.zeros(n), np.zeros(n)
    Lc, uc = np.zeros((n, Pmax)), np.zeros((n, Pmax))
    counts = np.zeros(n, dtype=np.int64)
    speeds = np.full((n, max(Pmax - 1, 1)), np.nan)
    T_rest = np.empty(Pmax)
    for r in range(n):
        P = 0  # drop zero-length pieces, merge neighbours with equal bounds
        for k in range(Pmax):
            if lengths[r, k] <= 0:
                continue
            if P > 0 and bounds[r, k] == uc[r, P - 1]:
                Lc[r, P - 1] += lengths[r, k]
            else:
                Lc[r, P], uc[r, P] = lengths[r, k], bounds[r, k]
                P += 1
        counts[r] = P
        if P == 0:
            continue
        L, u = Lc[r, :P], uc[r, :P]
        if P == 1:
            energy[r], duration[r], _, _, _, _ = piece(c1, c2, c3, c4, L[0], 0.0, 0.0, u[0], math.nan)
            continue
        if c4 == 0.0:  # no time cost: c3 L, the infimum, whatever the junction speeds
            energy[r], duration[r] = c3 * _sum(L), math.inf
            for j in range(P - 1):
                speeds[r, j] = 0.0
            continue
        for i in range(P):  # rest_to_rest_T of each piece, computed on first need and kept
            T_rest[i] = math.nan
        T_r = T_rest[:P]
        if has_start[r]:
            v = np.empty(P - 1)
            for j in range(P - 1):
                v[j] = start[r, j]
            if newton_iters > 0:
                E, T = _newton(c, w, L, u, T_r, v, newton_iters)
            else:
                s, E_p, a0, aT, dur = np.zeros(P + 1), np.empty(P), np.empty(P), np.empty(P), np.empty(P)
                for j in range(P - 1):
                    s[j + 1] = v[j]
                _evaluate(c, w, L, u, T_r, s, 0, P, E_p, a0, aT, dur)
                E, T = _sum(E_p), _sum(dur)
        else:
            v, E, T = _dp_start(c, w, L, u, T_r, lev)
            if newton_iters > 0:
                E, T = _newton(c, w, L, u, T_r, v, newton_iters)
        energy[r], duration[r] = E, T
        for j in range(P - 1):
            speeds[r, j] = v[j]
    return energy, duration, Lc, uc, counts, speeds


# -- array entry points of the numpy modules (profile.py, analytic.py, piece.py) -------------------
#: The one-argument series-guarded functions, in the order of :func:`series`' ``kind``.
SERIES = ("sinhc", "coshc2", "sinhc3", "acosh1p_over_sqrt2y", "artanh_over_x", "phi", "g", "g_prime", "G", "beta")


@njit(**_JIT)
def _series_one(kind, x):
    if kind == 0:
        return sinhc(x)
    if kind == 1:
        return coshc2(x)
    if kind == 2:
        return sinhc3(x)
    if kind == 3:
        return acosh1p_over_sqrt2y(x)
    if kind == 4:
        return artanh_over_x(x)
    if kind == 5:
        return _phi(x)
    if kind == 6:
        return _g(x)
    if kind == 7:
        return _g_prime(x)
    if kind == 8:
        return _G(x)
    return _beta(x)


@njit(**_JIT)
def series(kind, x):
    """``SERIES[kind]`` of each entry of the 1-D array ``x``."""
    out = np.empty(x.shape[0])
    for i in range(x.shape[0]):
        out[i] = _series_one(kind, x[i])
    return out


@njit(**_JIT)
def bases(w, t):
    """:func:`basis` of each entry of ``t``: ``(S1, C1, D1)`` arrays."""
    n = t.shape[0]
    S1, C1, D1 = np.empty(n), np.empty(n), np.empty(n)
    for i in range(n):
        S1[i], C1[i], D1[i] = basis(w, t[i])
    return S1, C1, D1


@njit(**_JIT)
def symmetric_evals(w, K, P, Q, T, t):
    """Speed and acceleration arrays of the symmetric parametrisation (1-D arrays, broadcast by the caller)."""
    n = t.shape[0]
    v, a = np.empty(n), np.empty(n)
    for i in range(n):
        v[i], a[i] = _symmetric_va(w, K[i], P[i], Q[i], T[i], t[i])
    return v, a


@njit(**_JIT)
def fixed_time_energies(c1, c2, c3, c4, w, L, T):
    """Energy of the unconstrained fixed-time rest-to-rest optimum of each ``(L, T)``."""
    out = np.empty(L.shape[0])
    for i in range(L.shape[0]):
        out[i] = _fixed_time_energy(c1, c2, c3, c4, w, L[i], T[i])
    return out


@njit(**_JIT)
def solve_hs(q):
    """:func:`solve_h` of each entry of ``q``."""
    out = np.empty(q.shape[0])
    for i in range(q.shape[0]):
        out[i] = solve_h(q[i])
    return out


@njit(**_JIT)
def line_solutions(c1, c2, c3, c4, vmax, lengths):
    """The free-time rest-to-rest optimum of each length: ``(energy, duration, peak speed, bound
    active, ramp duration, ramp length)`` arrays (:func:`line_energies` is the first of them;
    with ``c4 = 0`` the infimum ``c3 L``, approached as ``T -> inf``)."""
    n = lengths.shape[0]
    E, T, peak, ramp_s, ramp_m = np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    bound = np.zeros(n, dtype=np.bool_)
    w = math.sqrt(c2 / c1)
    x = vmax * math.sqrt(c2 / c4) if c4 > 0 else math.inf
    Lr = math.inf
    e_ramps = 0.0
    t1 = 0.0
    if c4 > 0 and x < 1.0:
        t1 = 2.0 * vmax * math.sqrt(c1 / c4) * artanh_over_x(x)
        Lr = 2.0 * vmax * t1 * _beta(w * t1)
        e_ramps = _fixed_time_energy(c1, c2, c3, c4, w, Lr, 2.0 * t1)
    cruise = c2 * vmax * vmax + c3 * vmax + c4
    for i in range(n):
        L = lengths[i]
        if c4 == 0.0:
            E[i], T[i], peak[i] = c3 * L, (math.inf if L > 0 else 0.0), 0.0
            ramp_s[i], ramp_m[i] = (math.inf if L > 0 else 0.0), L
        elif not L > 0:
            E[i], T[i], peak[i], ramp_s[i], ramp_m[i] = 0.0, 0.0, 0.0, 0.0, L
        elif L > Lr:
            cruise_t = (L - Lr) / vmax
            E[i], T[i], peak[i] = e_ramps + cruise * cruise_t, 2.0 * t1 + cruise_t, vmax
            bound[i], ramp_s[i], ramp_m[i] = True, t1, Lr
        else:
            Ti = rest_to_rest_T(c1, c2, c4, L)
            E[i], T[i] = _fixed_time_energy(c1, c2, c3, c4, w, L, Ti), Ti
            peak[i] = L / (Ti * _beta(w * Ti / 2)) if Ti > 0 else 0.0
            ramp_s[i], ramp_m[i] = Ti / 2, L
    return E, T, peak, bound, ramp_s, ramp_m


@njit(**_JIT)
def extremals(c1, c2, c3, c4, w, L, v0, vf, T):
    """:func:`extremal` of each entry: ``(form, p0, p1, p2, E, H, a0, aT)`` arrays."""
    n = L.shape[0]
    form = np.empty(n, dtype=np.int8)
    p0, p1, p2, E, H, a0, aT = (np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n),
                                np.empty(n))
    for i in range(n):
        f, p0[i], p1[i], p2[i], E[i], H[i], a0[i], aT[i] = extremal(c1, c2, c3, c4, w, L[i], v0[i], vf[i], T[i])
        form[i] = f
    return form, p0, p1, p2, E, H, a0, aT


@njit(**_JIT)
def extremal_ranges(w, form, p0, p1, p2, v0, vf, T):
    """:func:`extremal_range` of each entry: ``(vmin, vmax)`` arrays."""
    n = T.shape[0]
    lo, hi = np.empty(n), np.empty(n)
    for i in range(n):
        lo[i], hi[i] = extremal_range(w, form[i], p0[i], p1[i], p2[i], v0[i], vf[i], T[i])
    return lo, hi


@njit(**_JIT)
def ramps(c1, c2, c3, c4, w, v_start, u, h):
    """:func:`ramp` of each entry: ``(tau, distance, energy, Cr, ok)`` arrays."""
    n = u.shape[0]
    tau, dist, energy, Cr = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    ok = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        tau[i], dist[i], energy[i], Cr[i], ok[i], _ = ramp(c1, c2, c3, c4, w, v_start[i], u[i], h[i])
    return tau, dist, energy, Cr, ok
