"""Energy-optimal speed profiles along a path by multi-phase optimal control (CasADi, Ipopt).

An independent check on the closed forms of :mod:`mes_bench.energy.piece` and
:mod:`mes_bench.energy.path`. The path is a sequence of pieces (lines and arcs) with
lengths ``L_i`` and speed bounds ``u_i``; piece ``i`` is phase ``i`` of the problem::

    minimise   sum_i integral_{phase i} (c1 a^2 + c2 v^2 + c3 v + c4) dt
    s.t.       0 <= v <= u_i and integral v dt = L_i on phase i (free duration T_i),
               v continuous across phases, v(0) = v0, v(end) = vf,
               sum_i T_i = duration_s            (only when a total duration is given).

**Discretisation.** Phase ``i`` is cut into ``N_i`` intervals at fixed fractions
``0 = s_0 < s_1 < ... < s_N = 1`` of its duration (interval ``k`` lasts
``dt_k = T_i (s_{k+1} - s_k)``), and the acceleration is constant on each interval, so
``v`` is piecewise linear between the node speeds ``v_k``. For that class every term
is an exact polynomial in the node speeds and ``dt_k``::

    integral a^2 = (v_{k+1} - v_k)^2 / dt_k,
    integral v   = dt_k (v_k + v_{k+1}) / 2,
    integral v^2 = dt_k (v_k^2 + v_k v_{k+1} + v_{k+1}^2) / 3,

and ``0 <= v <= u_i`` holds everywhere iff it holds at the nodes. The discrete problem
is the exact problem restricted to piecewise-linear speeds, so its optimum is an upper
bound on the true optimum (up to Ipopt's tolerances) and the gap is the interpolation
error, ``O(dt^2)``. The nodes are clustered towards both ends of
every phase (:func:`phase_grid`), where the boundary layers sit: starts and stops,
ramps to and from a speed bound, of width about ``1 / w`` (``w = sqrt(c2 / c1)``) or,
for a tight fixed duration, about the time left over cruising at the bounds.

With the default interval counts (:func:`default_intervals`: 100 to 1000 per phase)
the energy is above the closed forms by ``1e-7`` to ``7e-5`` relative on lines of
0.05..30 m (free and fixed time, at rest or moving at the ends, four coefficient sets;
``1.2e-4`` for a fixed duration only 2% above ``L / u``) and by ``3e-6`` to ``7e-5`` on
random line/arc paths; the error falls as ``1 / N^2``.

Zero-length pieces are dropped (they impose nothing, as in
:func:`mes_bench.energy.path.path_profile`); their boundary time repeats the previous one.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import numpy as np

from mes_bench.energy.model import EnergyModel
from mes_bench.energy.profile import SampledProfile

#: Intervals per phase for a phase short compared with its boundary layers.
DEFAULT_INTERVALS = 100
#: Upper limit of the default intervals per phase.
MAX_DEFAULT_INTERVALS = 1000
#: Weight of the cosine clustering in :func:`phase_grid` (0: uniform grid).
CLUSTERING = 0.9
#: Ipopt options: silent (no banner, no output, no timing table).
IPOPT_OPTIONS = {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes"}
#: Ipopt statuses accepted as converged.
CONVERGED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


def phase_grid(n: int, clustering: float = CLUSTERING) -> np.ndarray:
    """Node fractions ``0 = s_0 < ... < s_n = 1`` of a phase's duration.

    A blend ``(1 - beta) x + beta (1 - cos(pi x)) / 2`` of a uniform grid ``x`` and a
    cosine grid; ``beta = clustering`` in ``[0, 1)`` keeps every interval at least
    ``(1 - beta) / n`` of the phase while refining both ends.
    """
    if n < 1:
        raise ValueError(f"a phase needs at least one interval, got {n}")
    if not 0.0 <= clustering < 1.0:
        raise ValueError(f"clustering must be in [0, 1), got {clustering}")
    x = np.linspace(0.0, 1.0, n + 1)
    return (1.0 - clustering) * x + clustering * (1.0 - np.cos(np.pi * x)) / 2.0


def default_intervals(model: EnergyModel, durations_s, slack: float | None = None) -> list[int]:
    """Default intervals per phase, from guessed phase durations ``durations_s`` (s).

    ``DEFAULT_INTERVALS (w T_i / 10)^(1/4)`` for phases longer than ten boundary-layer
    widths ``1 / w`` (the clustered grid resolves the layers, so the growth is slow),
    times ``0.3 / slack`` when a fixed total duration leaves only the fraction
    ``slack < 0.3`` over travelling every piece at its bound (the ramps then last about
    that fraction of the time, and their switches to cruising fall inside the phase,
    where the clustering does not help); clipped to
    ``[DEFAULT_INTERVALS, MAX_DEFAULT_INTERVALS]``.
    """
    w = math.sqrt(model.c2 / model.c1)
    ratio = np.maximum(w * np.asarray(durations_s, dtype=float) / 10.0, 1.0) ** 0.25
    if slack is not None:
        ratio = ratio * max(0.3 / slack, 1.0)
    counts = np.clip(np.ceil(DEFAULT_INTERVALS * ratio), DEFAULT_INTERVALS, MAX_DEFAULT_INTERVALS)
    return [int(n) for n in counts]


def _trapezoid(model: EnergyModel, L: np.ndarray, u: np.ndarray, v0: float, vf: float,
               scale: float, ramp: float = 0.25):
    """Trapezoid start: junction speeds ``(P + 1,)``, cruise speeds and durations ``(P,)``.

    Phase ``i`` cruises at ``c_i = min(u_i, scale v_e)`` (``v_e = sqrt(c4 / c2)``, the
    constant speed of least energy per metre; ``scale u_i`` if ``c2 = 0`` or
    ``c4 = 0``), ramping linearly over the fraction ``ramp`` of the phase at each end from
    and to the junction speeds ``min(c_i, c_{i+1})`` (``v0``, ``vf`` at the path's ends);
    ``T_i`` makes the integral of the speed exactly ``L_i``. Every bound holds.
    """
    if model.c2 > 0 and model.c4 > 0:
        cruise = np.minimum(u, scale * math.sqrt(model.c4 / model.c2))
    else:
        cruise = u * min(scale, 1.0)
    junction = np.concatenate([[v0], np.minimum(cruise[:-1], cruise[1:]), [vf]])
    mean = ramp * (junction[:-1] + cruise) / 2 + (1 - 2 * ramp) * cruise + ramp * (cruise + junction[1:]) / 2
    return junction, cruise, L / mean, ramp


def _fixed_time_trapezoid(model: EnergyModel, L, u, v0, vf, duration_s: float):
    """A trapezoid start lasting exactly ``duration_s`` (s).

    Bisection on the cruise scale; if cruising at the bounds is still too slow, bisection
    on the ramp fraction with the cruise at the bounds (``duration_s > sum L_i / u_i``
    guarantees a solution).
    """
    top = max(1.0, float(np.max(u)) / math.sqrt(model.c4 / model.c2)) if model.c2 > 0 and model.c4 > 0 else 1.0
    fastest = _trapezoid(model, L, u, v0, vf, top)
    if fastest[2].sum() > duration_s:
        lo, hi = 0.0, 0.25  # ramp fractions: lo fast enough, hi too slow
        for _ in range(100):
            mid = (lo + hi) / 2
            if _trapezoid(model, L, u, v0, vf, top, mid)[2].sum() > duration_s:
                hi = mid
            else:
                lo = mid
        return _trapezoid(model, L, u, v0, vf, top, lo)
    lo, hi = 0.0, top  # cruise scales: lo too slow, hi fast enough
    for _ in range(100):
        mid = (lo + hi) / 2
        if _trapezoid(model, L, u, v0, vf, mid)[2].sum() > duration_s:
            lo = mid
        else:
            hi = mid
    return _trapezoid(model, L, u, v0, vf, hi)


def solve_path_casadi(model: EnergyModel, lengths: Sequence[float], bounds: Sequence[float], *,
                      duration_s: float | None = None, v0: float = 0.0, vf: float = 0.0,
                      intervals: int | Sequence[int] | None = None) -> SampledProfile:
    """Energy-optimal speed profile along consecutive pieces, by CasADi and Ipopt.

    Parameters
    ----------
    model
        The energy model (``c1..c4``; ``v_max`` is not used: each piece has its bound).
    lengths
        Piece lengths, m (``>= 0``; zero-length pieces are dropped).
    bounds
        Speed bound of each piece, m/s (``> 0``).
    duration_s
        Total duration, s; ``None`` for free time (every phase duration free).
    v0, vf
        Speeds at the start and at the end of the path, m/s.
    intervals
        Intervals per phase: one count for every phase, one per piece, or ``None`` for
        :func:`default_intervals`.

    Returns
    -------
    SampledProfile
        ``energy_j`` (J, the exact energy of the piecewise-linear optimum),
        ``duration_s`` (s), ``length_m`` (m); ``t`` (s) and ``v`` (m/s) at the grid
        nodes, ``a`` (m/s^2) at the nodes as the mean of the two adjacent intervals'
        constant accelerations (one-sided at the ends); ``boundaries`` the cumulative end
        time (s) of every piece; ``info`` with Ipopt's ``status``, ``iterations``,
        ``solve_s`` (wall time of the solve, s) and the ``intervals`` of each phase.

    Raises
    ------
    ValueError
        Inconsistent input (lengths, bounds, boundary speeds above their bounds, a total
        duration not above ``sum L_i / u_i``), free time with ``c4 = 0`` (no finite
        optimum: the energy decreases towards ``c3 L`` as the path is travelled ever
        slower), or Ipopt not converging.
    """
    lengths_all = np.asarray(lengths, dtype=float).reshape(-1)
    bounds_all = np.asarray(bounds, dtype=float).reshape(-1)
    v0, vf = float(v0), float(vf)
    if lengths_all.shape != bounds_all.shape:
        raise ValueError(f"lengths ({lengths_all.size}) and bounds ({bounds_all.size}) differ in length")
    if np.any(~np.isfinite(lengths_all)) or np.any(lengths_all < 0):
        raise ValueError(f"piece lengths must be finite and >= 0, got {lengths_all.tolist()}")
    if np.any(~np.isfinite(bounds_all)) or np.any(bounds_all <= 0):
        raise ValueError(f"speed bounds must be finite and > 0, got {bounds_all.tolist()}")
    if not (math.isfinite(v0) and math.isfinite(vf)) or v0 < 0 or vf < 0:
        raise ValueError(f"boundary speeds must be finite and >= 0, got v0={v0}, vf={vf}")
    if intervals is None:
        counts_all = None
    elif isinstance(intervals, (int, np.integer)):
        counts_all = [int(intervals)] * lengths_all.size
    else:
        counts_all = [int(n) for n in intervals]
        if len(counts_all) != lengths_all.size:
            raise ValueError(f"intervals has {len(counts_all)} entries for {lengths_all.size} pieces")
    if counts_all is not None and any(n < 1 for n in counts_all):
        raise ValueError(f"every phase needs at least one interval, got {counts_all}")
    keep = lengths_all > 0
    L, u = lengths_all[keep], bounds_all[keep]
    if L.size == 0:
        if v0 != vf or duration_s not in (None, 0.0):
            raise ValueError(f"a path of zero length takes no time and keeps its speed; got v0={v0}, vf={vf}, "
                             f"duration_s={duration_s}")
        return SampledProfile(0.0, 0.0, 0.0, np.zeros(1), np.full(1, v0), np.zeros(1), (0.0,) * lengths_all.size,
                              {"status": "empty path", "iterations": 0, "solve_s": 0.0, "intervals": []})
    if v0 > u[0] or vf > u[-1]:
        raise ValueError(f"boundary speeds v0={v0}, vf={vf} exceed the bounds {u[0]}, {u[-1]} of the end pieces")
    slack = None
    if duration_s is None:
        if model.c4 == 0.0:
            raise ValueError("free time with c4 = 0 has no finite optimum (energy -> c3 L as T -> inf)")
        start = _trapezoid(model, L, u, v0, vf, 1.0)
    else:
        duration_s = float(duration_s)
        fastest = float(np.sum(L / u))
        if not math.isfinite(duration_s) or duration_s <= fastest:
            raise ValueError(f"duration_s={duration_s} is infeasible: travelling every piece at its bound "
                             f"takes sum L_i / u_i = {fastest:.6g} s")
        slack = 1.0 - fastest / duration_s
        start = _fixed_time_trapezoid(model, L, u, v0, vf, duration_s)
    if counts_all is None:
        counts = default_intervals(model, start[2], slack)
    else:
        counts = [n for n, k in zip(counts_all, keep) if k]
    t, v, a, ends, info = _solve(model, L, u, duration_s, v0, vf, counts, start)
    # every input piece ends where the last kept piece up to it ends
    last_kept = np.cumsum(keep) - 1
    boundaries = tuple(float(ends[k]) if k >= 0 else 0.0 for k in last_kept)
    energy = _energy(model, t, v)
    return SampledProfile(energy, float(t[-1]), float(L.sum()), t, v, a, boundaries, info)


def _energy(model: EnergyModel, t: np.ndarray, v: np.ndarray) -> float:
    """Exact energy (J) of the piecewise-linear speed ``v`` (m/s) at times ``t`` (s)."""
    dt = np.diff(t)
    lo, hi = v[:-1], v[1:]
    return float(np.sum(model.c1 * (hi - lo) ** 2 / dt + model.c2 * dt * (lo * lo + lo * hi + hi * hi) / 3
                        + model.c3 * dt * (lo + hi) / 2 + model.c4 * dt))


def _solve(model: EnergyModel, L: np.ndarray, u: np.ndarray, duration_s: float | None, v0: float, vf: float,
           counts: list[int], start):
    """Build and solve the multi-phase NLP; node times, speeds, accelerations, phase ends, info."""
    import casadi as ca  # heavy: imported on the first solve only

    c1, c2, c3, c4 = model.c1, model.c2, model.c3, model.c4
    P = L.size
    grids = [phase_grid(n) for n in counts]
    first = np.concatenate([[0], np.cumsum(counts)])  # index of each phase's first node
    n_nodes = int(first[-1]) + 1
    junction, cruise, T0, ramp = start
    ub = np.empty(n_nodes)
    v_init = np.empty(n_nodes)
    for i in range(P):
        nodes = slice(int(first[i]), int(first[i + 1]) + 1)
        ub[nodes] = u[i]
        v_init[nodes] = np.interp(grids[i], [0.0, ramp, 1.0 - ramp, 1.0],
                                  [junction[i], cruise[i], cruise[i], junction[i + 1]])
    for i in range(1, P):  # a junction node belongs to both phases
        ub[first[i]] = min(u[i - 1], u[i])

    opti = ca.Opti()
    V = opti.variable(n_nodes)
    T = opti.variable(P)
    energy = c3 * float(L.sum())  # integral of c3 v is c3 L on every feasible profile
    for i in range(P):
        d = ca.DM(np.diff(grids[i]))
        Vi = V[int(first[i]):int(first[i + 1]) + 1]
        lo, hi = Vi[:-1], Vi[1:]
        energy = energy + c1 / T[i] * ca.sum1((hi - lo) ** 2 / d) + c4 * T[i]
        if c2 > 0:
            energy = energy + c2 * T[i] / 3 * ca.sum1(d * (lo ** 2 + lo * hi + hi ** 2))
        opti.subject_to(T[i] * ca.sum1(d * (lo + hi)) / 2 == L[i])
        opti.subject_to(T[i] >= 0.5 * L[i] / u[i])  # implied by the bounds; keeps 1 / T_i finite
    opti.subject_to(opti.bounded(0.0, V, ca.DM(ub)))
    opti.subject_to(V[0] == v0)
    opti.subject_to(V[n_nodes - 1] == vf)
    if duration_s is not None:
        opti.subject_to(ca.sum1(T) == duration_s)
    # scale the objective to order one: Ipopt's tolerances are then relative
    scale = float(c3 * L.sum() + c4 * T0.sum() + c2 * float(np.sum(L * cruise))) or 1.0
    opti.minimize(energy / scale)
    opti.set_initial(V, v_init)
    opti.set_initial(T, T0)
    opti.solver("ipopt", IPOPT_OPTIONS)
    tic = time.perf_counter()
    try:
        sol = opti.solve()
    except RuntimeError as exc:
        status = opti.stats().get("return_status", "unknown")
        raise ValueError(f"Ipopt did not converge ({status}) for lengths={L.tolist()}, bounds={u.tolist()}, "
                         f"v0={v0}, vf={vf}, duration_s={duration_s}, intervals={counts}") from exc
    solve_s = time.perf_counter() - tic
    stats = sol.stats()
    if stats["return_status"] not in CONVERGED:
        raise ValueError(f"Ipopt did not converge ({stats['return_status']}) for lengths={L.tolist()}, "
                         f"bounds={u.tolist()}, v0={v0}, vf={vf}, duration_s={duration_s}, intervals={counts}")
    v = np.asarray(sol.value(V), dtype=float).reshape(-1)
    Ts = np.asarray(sol.value(T), dtype=float).reshape(-1)
    ends = np.cumsum(Ts)
    starts = ends - Ts
    t = np.concatenate([[0.0]] + [starts[i] + Ts[i] * grids[i][1:] for i in range(P)])
    acc = np.diff(v) / np.diff(t)
    a = np.concatenate([[acc[0]], (acc[:-1] + acc[1:]) / 2, [acc[-1]]])
    info = {"status": stats["return_status"], "iterations": int(stats["iter_count"]), "solve_s": solve_s,
            "intervals": list(counts)}
    return t, v, a, ends, info
