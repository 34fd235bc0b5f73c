"""Energy-optimal profiles along paths of several primitives (lines and arcs).

A path is a list of pieces with lengths ``L_i`` and speed bounds ``u_i`` (a line's bound
is ``v_max``, an arc's a function of its radius, :func:`arc_speed_bound`), travelled
from rest to rest with free total time. Because the total time is free and the cost is
additive, fixing the junction speeds ``v_1..v_{P-1}`` splits the problem into
independent free-time pieces (:func:`mes_bench.energy.piece.piece_free_time`); what is
left is a small bounded optimisation over the junction speeds,
``0 <= v_j <= min(u_j, u_{j+1})`` (Tokekar et al. 2014 solve it by dynamic programming
over discretised junction speeds). Here:

1. a coarse dynamic programme over ``grid`` speed levels per junction gives a start;
2. projected Newton iterations refine it, with the exact gradient
   ``dE/dv_j = 2 c1 (a_left(end) - a_right(start))`` (the costate of ``v``) and a
   finite-difference Hessian, and a backtracking step that never increases the energy.

At an interior optimum the acceleration is continuous across the junction; at a
bound the junction speed stays there while the gradient pushes against it.

Consecutive pieces with the same bound are merged and zero-length pieces dropped
first (both exact). The functions take many paths at once, which is how the continuous
planner prices thousands of candidate paths; each path is solved on its own, in
compiled code (:mod:`mes_bench.energy._kernels`).
"""

from __future__ import annotations


import numpy as np

from mes_bench.energy.model import EnergyModel
from mes_bench.energy.piece import _kernels, piece_profile
from mes_bench.energy.profile import Profile


def arc_speed_bound(radius_m, v_max: float, max_lateral_accel: float):
    """Speed bound on an arc: ``min(v_max, sqrt(a_lat R))`` (lateral-acceleration limit)."""
    return np.minimum(v_max, np.sqrt(max_lateral_accel * np.asarray(radius_m, dtype=float)))


def path_free_time(model: EnergyModel, lengths, bounds, *, grid: int = 5, newton_iters: int = 8,
                   start=None, with_pieces: bool = True) -> dict:
    """Minimum energy of rest-to-rest travel along each path, free total time.

    Each path is compacted, started by the grid programme and refined by projected
    Newton (module docstring) on its own, in compiled code
    (:func:`mes_bench.energy._kernels.paths`).

    Parameters
    ----------
    lengths, bounds
        ``(n, P)`` piece lengths (m, zero allowed) and speed bounds (m/s).
    grid
        Speed levels per junction in the starting dynamic programme.
    newton_iters
        Projected Newton iterations after it (0: the grid solution).
    start
        Optional ``(n, P - 1)`` junction speeds to start Newton from instead of the grid
        programme: the ``speeds`` of an earlier call on the same paths (a row of ``nan``
        means "use the grid programme"). Starting from a grid call's own ``speeds`` gives
        exactly what one call with ``newton_iters`` would.
    with_pieces
        Whether to build ``pieces`` (a Python list per path; callers that need only the
        energies skip it).

    Returns
    -------
    dict
        ``energy`` ``(n,)`` J, ``duration`` ``(n,)`` s, ``speeds`` ``(n, P - 1)`` the
        junction speeds (m/s) of the compacted pieces (``nan`` beyond them), and
        ``pieces``: per path the list of ``(length, bound, v_in, v_out)`` of the
        compacted pieces.
    """
    lengths = np.atleast_2d(np.asarray(lengths, dtype=float))
    bounds = np.atleast_2d(np.asarray(bounds, dtype=float))
    if lengths.shape != bounds.shape:
        raise ValueError(f"lengths {lengths.shape} and bounds {bounds.shape} differ in shape")
    if np.any(~np.isfinite(lengths)) or np.any(lengths < 0) or np.any(~(bounds > 0)):
        raise ValueError("piece lengths must be finite and >= 0, bounds > 0")
    n, P = lengths.shape
    if start is None:
        start = np.full((n, max(P - 1, 1)), np.nan)
    start = np.ascontiguousarray(start, dtype=float).reshape(n, -1)
    energy, duration, L, u, counts, v = _kernels().paths(
        model.c1, model.c2, model.c3, model.c4, np.ascontiguousarray(lengths), np.ascontiguousarray(bounds),
        np.linspace(0.0, 1.0, int(grid)), int(newton_iters), start, ~np.isnan(start[:, 0]))
    out = {"energy": energy, "duration": duration, "speeds": v}
    if with_pieces:
        pieces = []
        for i, P in enumerate(counts.tolist()):
            s = [0.0, *v[i, :P - 1].tolist(), 0.0] if P > 1 else [0.0, 0.0]
            pieces.append([(float(L[i, j]), float(u[i, j]), s[j], s[j + 1]) for j in range(P)])
        out["pieces"] = pieces
    return out


def path_profile(model: EnergyModel, lengths, bounds, **kw) -> Profile:
    """The optimal profile along one path (phases of every piece, in order)."""
    r = path_free_time(model, np.asarray(lengths, dtype=float)[None, :],
                       np.asarray(bounds, dtype=float)[None, :], **kw)
    phases, boundaries = [], []
    t = 0.0
    total_L = 0.0
    for L, u, v0, vf in r["pieces"][0]:
        prof = piece_profile(model, L, v0, vf, u)
        phases.extend(prof.phases)
        t += prof.duration_s
        total_L += L
        boundaries.append(t)
    return Profile(float(r["energy"][0]), float(r["duration"][0]), total_L, tuple(phases), tuple(boundaries))
