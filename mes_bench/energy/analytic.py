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
replace the expressions that lose precision (``h - tanh h`` and friends). The formulas are
written once, in the compiled kernels (:mod:`mes_bench.energy._kernels`); the functions here are
their numpy entry points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mes_bench.energy.model import EnergyModel
from mes_bench.energy.profile import _flat, _kernels, series


def _phi(h) -> np.ndarray:
    """``(h - tanh h) / h^3`` (1/3 at 0)."""
    return series("phi", h)


def _g(h) -> np.ndarray:
    """``h coth h - 1``."""
    return series("g", h)


def _g_prime(h) -> np.ndarray:
    """Derivative of :func:`_g`: ``coth h - h / sinh^2 h``."""
    return series("g_prime", h)


def _G(h) -> np.ndarray:
    """``(h coth h - 1) / h^2`` (1/3 at 0)."""
    return series("G", h)


def _beta(h) -> np.ndarray:
    """``(h cosh h - sinh h) / (h (cosh h - 1))`` = mean speed / peak speed (2/3 at 0)."""
    return series("beta", h)


def fixed_time_energy(model: EnergyModel, length_m, duration_s) -> np.ndarray:
    """Energy of the unconstrained optimal profile for a fixed duration (bound ignored)."""
    L, T = np.broadcast_arrays(np.asarray(length_m, dtype=float), np.asarray(duration_s, dtype=float))
    shape = L.shape
    w = float(np.sqrt(model.c2 / model.c1))
    out = _kernels().fixed_time_energies(float(model.c1), float(model.c2), float(model.c3), float(model.c4), w,
                                         np.ascontiguousarray(L.reshape(-1)), np.ascontiguousarray(T.reshape(-1)))
    return out.reshape(shape)


def _solve_h(q) -> np.ndarray:
    """Root of ``h coth h - 1 = q`` for ``q >= 0`` (monotone Newton from the right of the root,
    stopped at rounding noise: :func:`mes_bench.energy._kernels.solve_h`); 0 where ``q <= 0``."""
    flat, shape = _flat(q)
    return _kernels().solve_hs(flat).reshape(shape)


@dataclass(frozen=True)
class _Solution:
    energy_j: np.ndarray
    duration_s: np.ndarray
    peak_speed: np.ndarray
    bound_active: np.ndarray
    ramp_s: np.ndarray  # duration of each ramp (bound active) or T/2
    ramp_m: np.ndarray  # length covered by both ramps together


def _free_time(model: EnergyModel, L: np.ndarray) -> _Solution:
    L = np.asarray(L, dtype=float)
    if np.any(~np.isfinite(L)) or np.any(L < 0):
        raise ValueError("path lengths must be finite and >= 0")
    flat = np.ascontiguousarray(L.reshape(-1))
    m = model
    out = _kernels().line_solutions(float(m.c1), float(m.c2), float(m.c3), float(m.c4), float(m.v_max), flat)
    return _Solution(*(x.reshape(L.shape) for x in out))


def line_energy(model: EnergyModel, length_m) -> tuple[np.ndarray, np.ndarray]:
    """Minimum energy (J) and its duration (s) for rest-to-rest travel of each length.

    Vectorised over ``length_m``; free final time; speed bounded by ``model.v_max``.
    """
    sol = _free_time(model, np.atleast_1d(np.asarray(length_m, dtype=float)))
    return sol.energy_j, sol.duration_s


def line_energy_only(model: EnergyModel, length_m) -> np.ndarray:
    """``line_energy(model, length_m)[0]`` (1-D), without the other arrays: the planner's and the
    segment bounds' many small batches. Lengths must be finite and ``>= 0``.
    """
    L = np.ascontiguousarray(np.asarray(length_m, dtype=float).reshape(-1))
    if L.size and not (np.all(np.isfinite(L)) and L.min() >= 0):
        raise ValueError("path lengths must be finite and >= 0")
    m = model
    return _kernels().line_energies(float(m.c1), float(m.c2), float(m.c3), float(m.c4), float(m.v_max), L)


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
