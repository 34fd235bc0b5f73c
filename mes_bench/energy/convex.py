"""Energy-optimal speed along a straight line as a convex QP in the sampled speeds (cvxpy).

An independent check on the closed forms of :mod:`mes_bench.energy.piece`. For a fixed
duration ``T`` the problem

    minimise  integral_0^T (c1 a^2 + c2 v^2 + c3 v + c4) dt
    s.t.      integral v dt = L,  v(0) = v0,  v(T) = vf,  0 <= v <= u

is convex in ``v``. **Discretisation:** ``n`` equal intervals of ``dt = T / n`` with
constant acceleration on each, so ``v`` is piecewise linear between the node speeds
``v_0..v_n`` and every term is exact for that class:
``integral a^2 = sum (v_{k+1} - v_k)^2 / dt``, ``integral v = dt sum (v_k + v_{k+1}) / 2``,
``integral v^2 = dt / 6 sum [(v_k + v_{k+1})^2 + v_k^2 + v_{k+1}^2]`` (a sum of
squares: the QP is convex), and ``0 <= v <= u`` at the nodes holds everywhere. The QP
optimum is therefore the true optimum restricted to piecewise-linear speeds: an upper
bound on it (up to the solver's tolerance), above it by the interpolation error
``O((w dt)^2)`` relative to the energy of the boundary layers (width ``1 / w``,
``w = sqrt(c2 / c1)``). :func:`default_n` takes ``n ~ 15 w T`` (400..3000), i.e.
``w dt <= 1 / 15`` below the cap, and more for a tight fixed duration. Measured against
the closed forms (lines of 0.05..30 m, four coefficient sets, rest to rest and moving
ends): the QP is above them by 1e-8..2e-5 relative with free time, 1e-9..1e-4 with a
fixed one (2e-4 for a duration only 2% above ``L / u``).

**Free time:** ``E_n(T)`` is minimised by a bounded 1-D search
(:func:`scipy.optimize.minimize_scalar`) with ``n`` fixed, so the objective is a smooth
function of ``T``; the QP is compiled once (``cp.Parameter`` weights) and re-solved.
The bracket is safe: below, the shortest ``T`` the grid can cover ``L`` in; above,
``(E_n(T_0) - c3 L) / c4`` for a feasible heuristic ``T_0``, since every ``E_n(T)`` is at
least ``c3 L + c4 T``.

The solver is CLARABEL, which ships with cvxpy.
"""

from __future__ import annotations

import math
import time

import numpy as np

from mes_bench.energy.model import EnergyModel
from mes_bench.energy.profile import SampledProfile

#: Intervals per boundary-layer width ``1 / w`` in :func:`default_n`.
INTERVALS_PER_LAYER = 15
#: Limits of :func:`default_n`.
MIN_N, MAX_N = 400, 3000
#: Absolute tolerance of the free-time search, relative to the shortest feasible duration.
XATOL = 1e-5


def default_n(model: EnergyModel, duration_s: float, slack_s: float = math.inf) -> int:
    """Intervals for a line of duration ``duration_s`` (s): ``clip(15 T / tau, 400, 3000)``.

    ``tau = min(1 / w, slack_s)`` is the width of the boundary layers: ``1 / w``, or for
    a tight fixed duration the time ``slack_s = T - L / u`` left over cruising at the
    bound (the ramps last about that long).
    """
    w = math.sqrt(model.c2 / model.c1)
    rate = max(w, 1.0 / slack_s)  # 1 / tau
    return int(np.clip(math.ceil(INTERVALS_PER_LAYER * rate * duration_s), MIN_N, MAX_N))


class _LineQP:
    """The fixed-``T`` QP on ``n`` intervals, compiled once and re-solved for any ``T``."""

    def __init__(self, model: EnergyModel, L: float, v0: float, vf: float, u: float, n: int):
        import cvxpy as cp  # heavy: imported on the first solve only

        self.model, self.L, self.v0, self.vf, self.u, self.n = model, L, v0, vf, u, n
        self.v = cp.Variable(n + 1)
        self.w_acc = cp.Parameter(nonneg=True)    # c1 / dt
        self.w_speed = cp.Parameter(nonneg=True)  # c2 dt / 6
        self.half_sum = cp.Parameter()            # L / dt: sum (v_k + v_{k+1}) / 2 must equal it
        v = self.v
        objective = self.w_acc * cp.sum_squares(cp.diff(v))
        if model.c2 > 0:
            objective = objective + self.w_speed * (cp.sum_squares(v[:-1] + v[1:]) + cp.sum_squares(v[:-1])
                                                    + cp.sum_squares(v[1:]))
        constraints = [v[0] == v0, v[n] == vf, v >= 0, v <= u,
                       (cp.sum(v) - (v[0] + v[n]) / 2) == self.half_sum]
        self.problem = cp.Problem(cp.Minimize(objective), constraints)
        self.solves = 0

    def min_duration(self) -> float:
        """Shortest ``T`` (s) for which the grid can cover ``L`` (every interior node at ``u``)."""
        u, n = self.u, self.n
        return self.L / (u - (2 * u - self.v0 - self.vf) / (2 * n))

    def max_duration(self) -> float:
        """Longest ``T`` (s) for which the grid can stay within ``L`` (stop within one interval at each end)."""
        return math.inf if self.v0 + self.vf == 0 else 2 * self.n * self.L / (self.v0 + self.vf)

    def solve(self, T: float) -> np.ndarray | None:
        """Node speeds (m/s) of the optimum for duration ``T`` (s); ``None`` if infeasible."""
        import cvxpy as cp  # heavy: imported on the first solve only

        dt = T / self.n
        self.w_acc.value = self.model.c1 / dt
        self.w_speed.value = self.model.c2 * dt / 6
        self.half_sum.value = self.L / dt
        self.problem.solve(solver=cp.CLARABEL)
        self.solves += 1
        if self.problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or self.v.value is None:
            return None
        return np.asarray(self.v.value, dtype=float)

    def energy(self, v: np.ndarray, T: float) -> float:
        """Exact energy (J) of the piecewise-linear speed ``v`` over duration ``T``."""
        m, dt = self.model, T / self.n
        lo, hi = v[:-1], v[1:]
        return float(np.sum(m.c1 * (hi - lo) ** 2 / dt + m.c2 * dt * (lo * lo + lo * hi + hi * hi) / 3
                            + m.c3 * dt * (lo + hi) / 2) + m.c4 * T)

    def energy_at(self, T: float) -> float:
        """Optimal energy (J) for duration ``T`` (s); raises ``ValueError`` if the QP fails."""
        v = self.solve(T)
        if v is None:
            raise ValueError(f"the QP is {self.problem.status} for L={self.L}, v0={self.v0}, vf={self.vf}, "
                             f"u={self.u}, T={T}, n={self.n}")
        return self.energy(v, T)


def line_qp(model: EnergyModel, L: float, *, duration_s: float | None = None, v0: float = 0.0,
            vf: float = 0.0, u: float | None = None, n: int | None = None) -> SampledProfile:
    """Energy-optimal speed along a straight line: convex QP (fixed time) or a 1-D search (free).

    Parameters
    ----------
    model
        The energy model.
    L
        Line length, m (``>= 0``).
    duration_s
        Fixed duration, s; ``None`` for free time.
    v0, vf
        Entry and exit speeds, m/s.
    u
        Speed bound, m/s; ``None`` for ``model.v_max``.
    n
        Intervals; ``None`` for :func:`default_n` of the duration (for free time, of a
        heuristic duration near the optimum), kept fixed during the free-time search.

    Returns
    -------
    SampledProfile
        ``t`` (s) and ``v`` (m/s) at the ``n + 1`` nodes, ``a`` (m/s^2) at the nodes
        (mean of the adjacent intervals' constant accelerations, one-sided at the ends),
        ``energy_j`` (J) the exact energy of that piecewise-linear profile,
        ``duration_s`` (s), ``length_m`` (m); ``info`` with ``solver``, ``status``,
        ``n``, ``solves`` (QPs solved) and ``solve_s`` (wall time, s).

    Raises
    ------
    ValueError
        Negative or non-finite inputs, boundary speeds above ``u``, a fixed duration
        ``T <= L / u`` (or outside what the grid can do: too short to ramp, or too long
        to stop within ``L`` in one interval at each end; raise ``n``), free time with
        ``c4 = 0`` (no finite optimum), a zero-length line asked to change speed, or a
        solver failure.
    """
    from scipy.optimize import minimize_scalar  # heavy: imported on the first solve only

    u = model.v_max if u is None else float(u)
    L, v0, vf = float(L), float(v0), float(vf)
    if not all(math.isfinite(x) for x in (L, v0, vf, u)) or L < 0 or v0 < 0 or vf < 0 or u <= 0:
        raise ValueError(f"need finite L >= 0, v0 >= 0, vf >= 0, u > 0; got L={L}, v0={v0}, vf={vf}, u={u}")
    if v0 > u or vf > u:
        raise ValueError(f"boundary speeds v0={v0}, vf={vf} exceed the bound u={u}")
    if duration_s is None and model.c4 == 0.0:
        raise ValueError("free time with c4 = 0 has no finite optimum (energy -> c3 L as T -> inf)")
    if duration_s is not None and not (math.isfinite(duration_s) and duration_s > L / u):
        raise ValueError(f"duration_s={duration_s} is infeasible: the line needs more than L / u = {L / u:.6g} s")
    if L == 0 and duration_s is None:
        if v0 != vf:
            raise ValueError(f"a zero-length line cannot change speed from v0={v0} to vf={vf}")
        return SampledProfile(0.0, 0.0, 0.0, np.zeros(1), np.full(1, v0), np.zeros(1), (0.0,),
                              {"solver": "none", "status": "empty line", "n": 0, "solves": 0, "solve_s": 0.0})
    if L == 0 and (v0 > 0 or vf > 0):
        raise ValueError(f"a zero-length line can last duration_s={duration_s} only at rest; got v0={v0}, vf={vf}")
    start = time.perf_counter()
    if duration_s is not None:
        T = float(duration_s)
        qp = _LineQP(model, L, v0, vf, u, default_n(model, T, T - L / u) if n is None else int(n))
        if not qp.min_duration() < T < qp.max_duration():
            raise ValueError(f"duration_s={T} is infeasible on {qp.n} intervals (the grid needs "
                             f"{qp.min_duration():.6g} < T < {qp.max_duration():.6g} s); raise n")
        v = qp.solve(T)
    else:
        # heuristic start: cruise at the speed of least energy per metre, ramps at the
        # free-time optimum's initial acceleration sqrt(c4 / c1)
        v_e = min(u, math.sqrt(model.c4 / model.c2)) if model.c2 > 0 else u
        T0 = L / v_e + 2 * (max(v_e - v0, 0.0) + max(v_e - vf, 0.0)) / math.sqrt(model.c4 / model.c1)
        qp = _LineQP(model, L, v0, vf, u, default_n(model, T0) if n is None else int(n))
        T_lo = qp.min_duration() * (1 + 1 / qp.n)
        T_max = qp.max_duration() * (1 - 1 / qp.n)
        T0 = min(max(T0, 2 * T_lo), (T_lo + T_max) / 2)
        # E_n(T) >= c3 L + c4 T, so no T beyond T_hi beats T0 (max(): rounding when E_n(T0) ~ c3 L + c4 T0)
        T_hi = max(T0, min((qp.energy_at(T0) - model.c3 * L) / model.c4, T_max))
        res = minimize_scalar(qp.energy_at, bounds=(T_lo, T_hi), method="bounded", options={"xatol": XATOL * T_lo})
        T = float(res.x)
        v = qp.solve(T)
    if v is None:
        raise ValueError(f"the QP is {qp.problem.status} for L={L}, v0={v0}, vf={vf}, u={u}, T={T}, n={qp.n}")
    solve_s = time.perf_counter() - start
    t = np.linspace(0.0, T, qp.n + 1)
    acc = np.diff(v) / (T / qp.n)
    a = np.concatenate([[acc[0]], (acc[:-1] + acc[1:]) / 2, [acc[-1]]])
    info = {"solver": "CLARABEL", "status": qp.problem.status, "n": qp.n, "solves": qp.solves, "solve_s": solve_s}
    return SampledProfile(qp.energy(v, T), T, L, t, v, a, (T,), info)
