"""Closed-form energy-optimal velocity profiles (Tokekar et al. 2014).

Problem, for one path of length ``L`` travelled from rest to rest with free final
time ``T``::

    minimise  E = integral_0^T (c1 a^2 + c2 v^2 + c3 v + c4) dt
    s.t.      integral_0^T v dt = L,  v(0) = v(T) = 0,  0 <= v <= v_max.

Notation: ``w = sqrt(c2 / c1)``, ``h = w T / 2``, ``v* = sqrt(c4 / c2)``.

* Fixed ``T``, bound inactive: ``v(t) = A (cosh h - cosh(w (t - T/2)))`` and
  ``E(T) = c1 w^3 L^2 / (2 (h - tanh h)) + c3 L + c4 T``, written here as
  ``4 c1 L^2 / (T^3 phi(h)) + c3 L + c4 T`` with ``phi(h) = (h - tanh h) / h^3`` so
  that ``c2 = 0`` (``w = 0``, parabolic profile) is the continuous limit.
* Free ``T``, bound inactive: ``dE/dT = 0`` reduces to ``h coth h - 1 = q`` with
  ``q = c2 L / (2 sqrt(c1 c4))``; ``g(h) = h coth h - 1`` is increasing and convex, so
  Newton's method from a point right of the root converges monotonically. Then
  ``T = sqrt(rho / G(h))`` with ``rho = 2 L sqrt(c1 / c4)`` and ``G(h) = g(h) / h^2``,
  which stays finite as ``c2 -> 0``. At the optimum ``a(0) = sqrt(c4 / c1)``.
* Free ``T``, bound active: accelerate, cruise at ``v_max``, decelerate. The ramps
  are the two halves of a fixed-time unconstrained profile of duration ``2 t1``
  peaking at ``v_max`` with ``a(0) = sqrt(c4 / c1)``, which gives
  ``tanh(h1 / 2) = v_max / v*`` (``h1 = w t1``), ramp distance
  ``Lr = 2 v_max t1 beta(h1)`` with ``beta(h) = (h cosh h - sinh h) / (h (cosh h - 1))``,
  and the bound is active exactly when ``L > Lr``. Then
  ``E = E_fixed(Lr, 2 t1) + (c2 v_max^2 + c3 v_max + c4) (L - Lr) / v_max``.

Every function takes numpy arrays of lengths and is vectorised; small-argument series
replace the expressions that lose precision (``h - tanh h`` and friends).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mes_bench.energy.model import EnergyModel
from mes_bench.energy.profile import _piecewise, artanh_over_x  # series below 1e-2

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


def fixed_time_energy(model: EnergyModel, length_m, duration_s) -> np.ndarray:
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


@dataclass(frozen=True)
class _Solution:
    energy_j: np.ndarray
    duration_s: np.ndarray
    peak_speed: np.ndarray
    bound_active: np.ndarray
    ramp_s: np.ndarray  # duration of each ramp (bound active) or T/2
    ramp_m: np.ndarray  # length covered by both ramps together


def _free_time(model: EnergyModel, L: np.ndarray) -> _Solution:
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


def line_energy(model: EnergyModel, length_m) -> tuple[np.ndarray, np.ndarray]:
    """Minimum energy (J) and its duration (s) for rest-to-rest travel of each length.

    Vectorised over ``length_m``; free final time; speed bounded by ``model.v_max``.
    """
    sol = _free_time(model, np.atleast_1d(np.asarray(length_m, dtype=float)))
    return sol.energy_j, sol.duration_s


def line_energy_only(model: EnergyModel, length_m) -> np.ndarray:
    """``line_energy(model, length_m)[0]`` in compiled code (1-D; for many small batches).

    The same formulas, cut-offs and Newton stops as :func:`_free_time`; the two agree to
    round-off (``tests/energy/test_energy.py``). Lengths must be finite and ``>= 0``.
    """
    from mes_bench.energy import _kernels

    L = np.ascontiguousarray(np.asarray(length_m, dtype=float).reshape(-1))
    if L.size and not (np.all(np.isfinite(L)) and L.min() >= 0):
        raise ValueError("path lengths must be finite and >= 0")
    m = model
    return _kernels.line_energies(float(m.c1), float(m.c2), float(m.c3), float(m.c4), float(m.v_max), L)


def _unconstrained_shape(h: float, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Normalised fixed-time profile: speed / peak and d(speed/peak)/d(tau) for tau in [0, 1].

    The profile is ``(cosh h - cosh x) / (cosh h - 1)`` with ``x = h (2 tau - 1)``; a
    parabola ``1 - (2 tau - 1)^2`` in the limit ``h -> 0``.
    """
    s = 2 * tau - 1
    if h < 1e-3:
        return 1 - s ** 2, -4 * s
    x = h * s
    ax = np.abs(x)
    # cosh(x)/cosh(h) and sinh(x)/cosh(h) without overflow
    ratio_c = np.exp(ax - h) * (1 + np.exp(-2 * ax)) / (1 + np.exp(-2 * h))
    ratio_s = np.sign(x) * np.exp(ax - h) * (1 - np.exp(-2 * ax)) / (1 + np.exp(-2 * h))
    denom = 1 - 1 / np.cosh(h) if h < 700 else 1.0
    shape = (1 - ratio_c) / denom
    dshape = -(2 * h) * ratio_s / denom
    return shape, dshape


@dataclass(frozen=True)
class LineProfile:
    """An energy-optimal rest-to-rest velocity profile on one path.

    Attributes
    ----------
    length_m, energy_j, duration_s
        Path length, energy under the profile and its duration.
    peak_speed
        Largest speed reached (m/s); equals ``v_max`` when the bound is active.
    bound_active
        Whether the profile cruises at ``v_max``.
    """

    model: EnergyModel
    length_m: float
    energy_j: float
    duration_s: float
    peak_speed: float
    bound_active: bool
    ramp_s: float
    ramp_m: float

    def sample(self, n: int = 200) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Times ``t`` (s), speeds ``v`` (m/s) and accelerations ``a`` (m/s^2) at ``n`` points."""
        if not np.isfinite(self.duration_s):
            raise ValueError("the optimum is not attained (c4 = 0): no finite profile to sample")
        T = self.duration_s
        t = np.linspace(0.0, T, n)
        if self.length_m == 0:
            return t, np.zeros(n), np.zeros(n)
        w = np.sqrt(self.model.c2 / self.model.c1)
        t1 = self.ramp_s
        h = float(w * t1)
        v = np.empty(n)
        a = np.empty(n)
        if not self.bound_active:
            shape, dshape = _unconstrained_shape(h, t / T)
            return t, self.peak_speed * shape, self.peak_speed * dshape / T
        vmax = self.model.v_max
        up = t < t1
        down = t > T - t1
        mid = ~(up | down)
        # ramp-up is the first half of a profile of duration 2 t1, ramp-down the second
        s_up, ds_up = _unconstrained_shape(h, t[up] / (2 * t1))
        s_dn, ds_dn = _unconstrained_shape(h, (t[down] - (T - 2 * t1)) / (2 * t1))
        v[up], a[up] = vmax * s_up, vmax * ds_up / (2 * t1)
        v[down], a[down] = vmax * s_dn, vmax * ds_dn / (2 * t1)
        v[mid], a[mid] = vmax, 0.0
        return t, v, a


def line_profile(model: EnergyModel, length_m: float) -> LineProfile:
    """Energy-optimal free-time rest-to-rest profile for one path length."""
    L = float(length_m)
    s = _free_time(model, np.array([L]))
    return LineProfile(model, L, float(s.energy_j[0]), float(s.duration_s[0]),
                       float(s.peak_speed[0]), bool(s.bound_active[0]),
                       float(s.ramp_s[0]), float(s.ramp_m[0]))
