"""Closed forms for one primitive (a line, or an arc under its speed bound).

The primitive has length ``L``, entry speed ``v0``, exit speed ``vf`` and speed bound
``u`` (``0 <= v <= u``). Notation as in :mod:`mes_bench.energy.analytic`:
``w = sqrt(c2/c1)``, ``v* = sqrt(c4/c2)``.

**Unconstrained extremal, fixed T.** ``v`` is fixed by ``v(0) = v0``, ``v(T) = vf`` and
``integral v = L``: a 2 x 2 linear system in the anchored or symmetric basis
(:mod:`mes_bench.energy.profile`). Integrating ``c1 a^2`` by parts gives
``E = c1 (vf a(T) - v0 a(0)) + c2 K L + c3 L + c4 T``. The Hamiltonian,
``H = c4 - c1 a(0)^2 + c2 v0 (v0 - 2 K)``, is constant along the extremal and equals
``dE/dT``.

**Free T, bound inactive.** The optimum has ``H = 0``: a 1-D root in ``T``
(``H -> -inf`` as ``T -> 0``, ``H -> c4 > 0`` as ``T -> inf``), found by an Illinois
(regula falsi) iteration in ``log T`` from a bracket around the rest-to-rest optimum,
widened by factors of 4 until it holds the sign change.

**Bound active** (only if ``u < v*``). Accelerate on a ramp that ends with ``a = 0``
at ``u``, cruise at ``u``, decelerate on the mirror ramp. A ramp with Hamiltonian
value ``h`` is ``v(t) = u + Cr C1(t - tau)`` with ``Cr = (c2 u^2 - c4 + h) / (2 c1 u)``,
and its duration follows from ``C1(tau) = (u - v_start) / (-Cr)``. Free time means
``h = 0`` (closed form); a fixed ``T`` is met by a 1-D root in ``h``. The bound is
active exactly when both ramps fit in ``L``.

**No reverse.** A very short piece entered and left fast has a free-time extremal that
dips below ``v = 0``; it then gets the best fixed-time profile that stays in
``[0, u]`` (a 1-D search over ``T``: a log-spaced grid, then golden-section search
between the best point's neighbours; profiles that touch ``v = 0`` or ``u`` mid-piece
are not searched).

Infeasible requests (``v0`` or ``vf`` above ``u``; a fixed ``T <= L / u``) give
``energy = inf``.
"""

from __future__ import annotations

import numpy as np

from mes_bench.energy.model import EnergyModel
from mes_bench.energy.profile import (Phase, Profile, acosh1p_over_sqrt2y, anchored_eval, artanh_over_x, basis,
                                      symmetric_eval)

_TOL = 1e-9


def _kernels():
    """The compiled kernels. Heavy (numba, and compiling or loading the kernels): imported on first use only."""
    from mes_bench.energy import _kernels

    return _kernels


# -- unconstrained extremal for a fixed duration ------------------------------------------


def _extremal(model: EnergyModel, L, v0, vf, T):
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


def _extremal_phase(ex, i: int) -> Phase:
    w = float(ex["w"])
    T = float(ex["T"][i])
    if ex["form"][i] == 0:
        return Phase("anchored", w, T, float(ex["L"][i]), (float(ex["p0"][i]), float(ex["p1"][i]), float(ex["p2"][i])))
    return Phase("symmetric", w, T, float(ex["L"][i]), (float(ex["p0"][i]), float(ex["p1"][i]), float(ex["p2"][i]), T))


# -- ramps ------------------------------------------------------------------------------


def _ramp(model: EnergyModel, v_start, u, h):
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


# -- public solvers -------------------------------------------------------------------------


def _as_arrays(*xs):
    """Broadcast to 1-D float arrays (copies, safe to modify)."""
    arrs = np.broadcast_arrays(*(np.atleast_1d(np.asarray(x, dtype=float)) for x in xs))
    return [np.array(a, dtype=float).reshape(-1) for a in arrs]


def _check(L, v0, vf, u):
    if np.any(~np.isfinite(L)) or np.any(L < 0):
        raise ValueError("lengths must be finite and >= 0")
    if np.any(v0 < 0) or np.any(vf < 0) or np.any(~np.isfinite(v0)) or np.any(~np.isfinite(vf)):
        raise ValueError("boundary speeds must be finite and >= 0")
    if np.any(~(u > 0)):
        raise ValueError("speed bounds must be > 0")


def piece_free_time(model: EnergyModel, L, v0, vf, u) -> dict:
    """Energy-optimal free-time profile on one primitive, vectorised.

    The iterations (module docstring) run per entry in compiled code
    (:func:`mes_bench.energy._kernels.piece`).

    Parameters
    ----------
    L, v0, vf, u
        Length (m), entry and exit speeds (m/s), speed bound (m/s); broadcast together.

    Returns
    -------
    dict
        ``energy`` (J, ``inf`` where infeasible), ``duration`` (s), ``bound`` (bool:
        cruises at ``u``), ``fixed`` (bool: the best fixed-time extremal of a piece whose
        free-time extremal would reverse), ``a0`` and ``aT`` (accelerations at the ends,
        m/s^2: the energy's sensitivities are ``dE/dv0 = -2 c1 a0`` and
        ``dE/dvf = 2 c1 aT``), and the inputs ``L, v0, vf, u`` that
        :func:`piece_profile` needs to rebuild the profile.
    """
    L, v0, vf, u = _as_arrays(L, v0, vf, u)
    _check(L, v0, vf, u)
    energy, duration, bound, fixed, a0, aT = _kernels().pieces(model.c1, model.c2, model.c3, model.c4, L, v0, vf, u)
    return {"energy": energy, "duration": duration, "bound": bound, "L": L, "v0": v0, "vf": vf, "u": u,
            "fixed": fixed, "a0": a0, "aT": aT}


def _ramp_end_accels(model: EnergyModel, Cr_up, tau_up, Cr_down, tau_down):
    """Accelerations at the start of the ramp-up and at the end of the ramp-down."""
    w = np.sqrt(model.c2 / model.c1)
    S_up, _, _ = basis(w, tau_up)
    S_dn, _, _ = basis(w, tau_down)
    return -Cr_up * S_up, Cr_down * S_dn


def piece_profile(model: EnergyModel, L: float, v0: float, vf: float, u: float,
                  duration_s: float | None = None) -> Profile:
    """The profile (phases) of one primitive: free time, or fixed ``duration_s``."""
    r = piece_free_time(model, L, v0, vf, u) if duration_s is None else None
    if r is None or r["fixed"][0]:
        r = piece_fixed_time(model, L, v0, vf, u, duration_s if r is None else r["duration"][0])
    E, T = float(r["energy"][0]), float(r["duration"][0])
    if not np.isfinite(E):
        raise ValueError(f"no feasible profile for L={L}, v0={v0}, vf={vf}, u={u}"
                         + ("" if duration_s is None else f", T={duration_s}"))
    w = float(np.sqrt(model.c2 / model.c1))
    if L == 0:
        return Profile(0.0, 0.0, 0.0, ())
    if not np.isfinite(T):
        return Profile(E, T, float(L), ())
    if bool(r["bound"][0]):
        h = float(r["h"][0]) if "h" in r else 0.0
        t0, d0, _, Cr0, _ = _ramp(model, v0, u, h)
        tf, df, _, Crf, _ = _ramp(model, vf, u, h)
        t0, d0, tf, df = float(t0), float(d0), float(tf), float(df)
        phases = []
        if t0 > 0:
            phases.append(Phase("ramp", w, t0, d0, (u, float(Cr0), t0, False)))
        cruise = (L - d0 - df) / u
        if cruise > 0:
            phases.append(Phase("cruise", w, cruise, L - d0 - df, (u,)))
        if tf > 0:
            phases.append(Phase("ramp", w, tf, df, (u, float(Crf), tf, True)))
        return Profile(E, T, float(L), tuple(phases))
    ex = _extremal(model, np.array([L]), np.array([v0]), np.array([vf]), np.array([T]))
    return Profile(E, T, float(L), (_extremal_phase(ex, 0),))


def piece_fixed_time(model: EnergyModel, L, v0, vf, u, T) -> dict:
    """Energy-optimal profile on one primitive for a fixed duration ``T``, vectorised.

    Unconstrained extremal if it stays within ``[0, u]``; otherwise ramps with a common
    Hamiltonian ``h`` and a cruise at ``u``, ``h`` found by bisection so the total time
    is ``T``. ``inf`` energy where infeasible (``T <= L / u``, boundary speeds above
    ``u``, or an extremal that would need ``v < 0``).
    """
    L, v0, vf, u, T = _as_arrays(L, v0, vf, u, T)
    _check(L, v0, vf, u)
    c2, c3, c4 = model.c2, model.c3, model.c4
    n = L.shape
    energy = np.full(n, np.inf)
    bound = np.zeros(n, dtype=bool)
    hval = np.zeros(n)
    feasible = (v0 <= u * (1 + _TOL)) & (vf <= u * (1 + _TOL)) & (T > 0) & ((L <= 0) | (T * u > L * (1 + 1e-12)))
    zero = feasible & (L <= 0)
    ex = _extremal(model, np.maximum(L, 1e-300), v0, vf, np.maximum(T, 1e-300))
    vmin, vmax = _extremal_range(ex)
    inside = feasible & ~zero & (vmin >= -_TOL) & (vmax <= u * (1 + 1e-9))
    energy[inside] = ex["E"][inside]
    a0, aT = np.zeros(n), np.zeros(n)
    a0[inside], aT[inside] = ex["a0"][inside], ex["aT"][inside]
    over = feasible & ~zero & (vmin >= -_TOL) & (vmax > u * (1 + 1e-9))
    if over.any():
        i = np.flatnonzero(over)
        hi = c4 - c2 * u[i] ** 2 - 1e-12 * (1 + c4)  # Cr < 0 needs h < c4 - c2 u^2
        lo = hi - 1.0
        def total_time(hh):
            t0, d0, _, _, ok0 = _ramp(model, v0[i], u[i], hh)
            tf, df, _, _, okf = _ramp(model, vf[i], u[i], hh)
            rem = L[i] - d0 - df
            return np.where(ok0 & okf & (rem >= 0), t0 + tf + rem / u[i], np.inf)
        for _ in range(200):  # as h -> -inf the ramps vanish and the time tends to L / u
            tl = total_time(lo)
            low_enough = tl <= T[i]
            if low_enough.all():
                break
            lo = np.where(low_enough, lo, lo - 2 * (hi - lo))
        for _ in range(64):
            mid = (lo + hi) / 2
            too_long = total_time(mid) > T[i]
            hi, lo = np.where(too_long, mid, hi), np.where(too_long, lo, mid)
        h = lo
        t0, d0, e0, Cr0, _ = _ramp(model, v0[i], u[i], h)
        tf, df, ef, Crf, _ = _ramp(model, vf[i], u[i], h)
        cruise = T[i] - t0 - tf
        energy[i] = e0 + ef + (c2 * u[i] ** 2 + c3 * u[i] + c4) * cruise
        bound[i] = True
        hval[i] = h
        a0[i], aT[i] = _ramp_end_accels(model, Cr0, t0, Crf, tf)
    energy[zero & (np.abs(v0 - vf) <= _TOL)] = 0.0
    return {"energy": energy, "duration": T, "bound": bound, "h": hval, "L": L, "v0": v0, "vf": vf, "u": u,
            "a0": a0, "aT": aT}
