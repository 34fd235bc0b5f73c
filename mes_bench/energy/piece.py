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
from mes_bench.energy.profile import Phase, Profile, _kernels, basis

_TOL = 1e-9


# -- unconstrained extremal for a fixed duration ------------------------------------------


def _flat_all(*xs) -> tuple[list[np.ndarray], tuple]:
    arrs = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in xs))
    return [np.ascontiguousarray(a.reshape(-1)) for a in arrs], arrs[0].shape


def _extremal(model: EnergyModel, L, v0, vf, T):
    """Coefficients, energy, Hamiltonian, a(0), a(T) of the fixed-T unconstrained extremal.

    Vectorised (:func:`mes_bench.energy._kernels.extremal` per entry); returns a dict of arrays.
    ``form`` is 0 (anchored: ``p0, p1, p2 = v0, B, C``) or 1 (symmetric: ``K, P, Q``; ``K`` also
    under its own name, ``nan`` for anchored entries, where it is not needed and infinite as
    ``w -> 0``).
    """
    (L, v0, vf, T), shape = _flat_all(L, v0, vf, T)
    w = float(np.sqrt(model.c2 / model.c1))
    form, p0, p1, p2, E, H, a0, aT = _kernels().extremals(float(model.c1), float(model.c2), float(model.c3),
                                                          float(model.c4), w, L, v0, vf, T)
    out = {"form": form, "p0": p0, "p1": p1, "p2": p2, "E": E, "H": H, "a0": a0, "aT": aT,
           "K": np.where(form == 1, p0, np.nan), "L": L, "v0": v0, "vf": vf, "T": T}
    out = {k: v.reshape(shape) for k, v in out.items()}
    out["w"] = w
    return out


def _extremal_range(ex) -> tuple[np.ndarray, np.ndarray]:
    """Minimum and maximum speed of each extremal over ``[0, T]`` (:func:`mes_bench.energy._kernels.extremal_range`)."""
    cols = [np.ascontiguousarray(np.asarray(ex[k]).reshape(-1)) for k in ("form", "p0", "p1", "p2", "v0", "vf", "T")]
    cols[0] = cols[0].astype(np.int8)
    shape = np.shape(ex["T"])
    lo, hi = _kernels().extremal_ranges(float(ex["w"]), *cols)
    return lo.reshape(shape), hi.reshape(shape)


def _extremal_phase(ex, i: int) -> Phase:
    w = float(ex["w"])
    T = float(ex["T"][i])
    if ex["form"][i] == 0:
        return Phase("anchored", w, T, float(ex["L"][i]), (float(ex["p0"][i]), float(ex["p1"][i]), float(ex["p2"][i])))
    return Phase("symmetric", w, T, float(ex["L"][i]), (float(ex["p0"][i]), float(ex["p1"][i]), float(ex["p2"][i]), T))


# -- ramps ------------------------------------------------------------------------------


def _ramp(model: EnergyModel, v_start, u, h):
    """Ramp between ``v_start`` and the bound ``u`` with Hamiltonian ``h``
    (:func:`mes_bench.energy._kernels.ramp` per entry, broadcast together).

    Returns ``(tau, distance, energy, Cr, ok)``; ``ok`` is False where no ramp exists
    (``Cr >= 0``).
    """
    (v_start, u, h), shape = _flat_all(v_start, u, h)
    w = float(np.sqrt(model.c2 / model.c1))
    out = _kernels().ramps(float(model.c1), float(model.c2), float(model.c3), float(model.c4), w, v_start, u, h)
    return tuple(x.reshape(shape) for x in out)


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
