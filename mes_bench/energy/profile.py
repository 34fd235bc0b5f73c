"""Velocity profiles as sequences of phases, and the basis functions of the extremals.

On a phase where the speed bound is not active, the Euler-Lagrange equation of
``c1 a^2 + c2 v^2 + c3 v + c4`` is ``v'' = w^2 (v - K)`` with ``w = sqrt(c2 / c1)``,
so ``v`` is ``K + P cosh(w t) + Q sinh(w t)``. Two parametrisations keep that
well conditioned for every ``w`` (including ``c2 = 0``, where ``v`` is a parabola):

* *anchored* at ``t = 0``, for short phases (``w T <= 2``):
  ``v(t) = v0 + B S1(t) + C C1(t)`` with ``S1 = sinh(w t) / w``,
  ``C1 = (cosh(w t) - 1) / w^2``; ``v'(t) = B cosh(w t) + C S1(t)``;
* *symmetric* about ``T / 2``, for long phases:
  ``v(t) = K + P cosh(w (t - T/2)) / cosh h + Q sinh(w (t - T/2)) / sinh h``, ``h = w T / 2``;
* a *ramp* ending (``a = 0``) at speed ``u``: ``v(t) = u + Cr C1(t - tau)``.

A cruise phase holds ``v = u``. A :class:`Profile` concatenates phases and can be
sampled (``t``, ``v``, ``a``) or integrated numerically, which the tests use to check
every closed-form energy. The closed forms themselves are the compiled kernels'
(:mod:`mes_bench.energy._kernels`); the functions here are their vectorised entry points.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

def _kernels():
    """The compiled kernels, where every closed form is written once (imported on first use: numba)."""
    from mes_bench.energy import _kernels

    return _kernels


def _flat(x) -> tuple[np.ndarray, tuple]:
    x = np.asarray(x, dtype=float)
    return np.ascontiguousarray(x.reshape(-1)), x.shape


def series(name: str, x) -> np.ndarray:
    """The series-guarded function ``name`` (one of :data:`mes_bench.energy._kernels.SERIES`) of
    each entry of ``x``, shaped like ``x``: a power series where ``|x| < 1e-2``, the exact
    expression elsewhere."""
    k = _kernels()
    flat, shape = _flat(x)
    return k.series(k.SERIES.index(name), flat).reshape(shape)


def sinhc(x):
    """``sinh(x) / x``."""
    return series("sinhc", x)


def coshc2(x):
    """``(cosh(x) - 1) / x^2``."""
    return series("coshc2", x)


def sinhc3(x):
    """``(sinh(x) - x) / x^3``."""
    return series("sinhc3", x)


def basis(w: float, t):
    """``S1(t) = sinh(w t)/w``, ``C1(t) = (cosh(w t) - 1)/w^2``, ``D1(t) = (sinh(w t) - w t)/w^3``."""
    flat, shape = _flat(t)
    return tuple(x.reshape(shape) for x in _kernels().bases(float(w), flat))


def acosh1p_over_sqrt2y(y):
    """``arccosh(1 + y) / sqrt(2 y)`` for ``y >= 0`` (1 at 0)."""
    return series("acosh1p_over_sqrt2y", y)


def artanh_over_x(x):
    """``artanh(x) / x`` (1 at 0)."""
    return series("artanh_over_x", x)


def anchored_eval(w: float, v0, B, C, t):
    """Speed and acceleration of ``v0 + B S1(t) + C C1(t)`` (vectorised)."""
    S1, C1, _ = basis(w, t)
    return v0 + B * S1 + C * C1, B * (1 + w * w * C1) + C * S1


def symmetric_eval(w: float, K, P, Q, T, t):
    """Speed and acceleration of ``K + P cosh(x)/cosh h + Q sinh(x)/sinh h``, ``x = w (t - T/2)``."""
    arrs = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (K, P, Q, T, t)))
    shape = arrs[0].shape
    flat = [np.ascontiguousarray(a.reshape(-1)) for a in arrs]
    v, a = _kernels().symmetric_evals(float(w), *flat)
    return v.reshape(shape), a.reshape(shape)


# -- phases -----------------------------------------------------------------------------


@dataclass(frozen=True)
class Phase:
    """One phase of a profile. ``kind`` is ``anchored``, ``symmetric``, ``ramp`` or ``cruise``.

    ``params`` hold the coefficients of the parametrisation named by ``kind`` (module
    docstring); ``duration`` is in seconds, ``distance`` in metres.
    """

    kind: str
    w: float
    duration: float
    distance: float
    params: tuple

    def evaluate(self, t) -> tuple[np.ndarray, np.ndarray]:
        """Speed and acceleration at local times ``t`` in ``[0, duration]``."""
        t = np.asarray(t, dtype=float)
        w = self.w
        if self.kind == "cruise":
            (u,) = self.params
            return np.full_like(t, u), np.zeros_like(t)
        if self.kind == "anchored":
            v0, B, C = self.params
            return anchored_eval(w, v0, B, C, t)
        if self.kind == "ramp":
            u, Cr, tau, reverse = self.params
            s = (self.duration - t) if reverse else t
            S1, C1, _ = basis(w, s - tau)
            a = Cr * S1
            return u + Cr * C1, (-a if reverse else a)
        if self.kind == "symmetric":
            K, P, Q, T = self.params
            return symmetric_eval(w, K, P, Q, T, t)
        raise ValueError(f"unknown phase kind {self.kind!r}")


@dataclass(frozen=True)
class Profile:
    """An energy-optimal velocity profile: consecutive phases, with its energy and duration.

    Attributes
    ----------
    energy_j, duration_s, length_m
        Totals over all phases.
    phases
        The phases, in order.
    boundaries
        Piece boundaries in time (for multi-piece paths: where each line or arc ends).
    """

    energy_j: float
    duration_s: float
    length_m: float
    phases: tuple[Phase, ...] = field(repr=False)
    boundaries: tuple[float, ...] = ()

    @property
    def peak_speed(self) -> float:
        _, v, _ = self.sample(2001)
        return float(v.max()) if len(v) else 0.0

    def sample(self, n: int = 200) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Times (s), speeds (m/s) and accelerations (m/s^2) at ``n`` evenly spaced times."""
        if not np.isfinite(self.duration_s):
            raise ValueError("the optimum is not attained (c4 = 0): no finite profile to sample")
        t = np.linspace(0.0, self.duration_s, n)
        v, a = np.zeros(n), np.zeros(n)
        start = 0.0
        for k, ph in enumerate(self.phases):
            end = start + ph.duration
            last = k == len(self.phases) - 1
            sel = (t >= start) if last else ((t >= start) & (t < end))
            if sel.any():
                v[sel], a[sel] = ph.evaluate(np.clip(t[sel] - start, 0.0, ph.duration))
            start = end
        return t, v, a

    def integrate(self, model, n: int = 20001) -> tuple[float, float]:
        """Numerical ``(energy, distance)`` of the sampled profile (a check on the closed form)."""
        t, v, a = self.sample(n)
        return float(np.trapezoid(model.power_w(v, a), t)), float(np.trapezoid(v, t))


@dataclass(frozen=True)
class SampledProfile:
    """A profile known at sample times only (numerical engines: CasADi, cvxpy).

    ``t``, ``v`` and ``a`` are the solver's own grid; :meth:`sample` interpolates them
    linearly onto ``n`` evenly spaced times. ``info`` holds solver statistics.
    """

    energy_j: float
    duration_s: float
    length_m: float
    t: np.ndarray = field(repr=False)
    v: np.ndarray = field(repr=False)
    a: np.ndarray = field(repr=False)
    boundaries: tuple[float, ...] = ()
    info: dict = field(default_factory=dict, repr=False)

    @property
    def peak_speed(self) -> float:
        return float(np.max(self.v)) if len(self.v) else 0.0

    def sample(self, n: int = 200) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = np.linspace(0.0, self.duration_s, n)
        return t, np.interp(t, self.t, self.v), np.interp(t, self.t, self.a)

    def integrate(self, model, n: int = 20001) -> tuple[float, float]:
        t, v, a = self.sample(n)
        return float(np.trapezoid(model.power_w(v, a), t)), float(np.trapezoid(v, t))
