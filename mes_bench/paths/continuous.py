"""The continuous planner: Dubins-like words over a set of radii, junction speeds optimised.

Between two poses (both at rest) the planner considers the six Dubins words
``LSL, RSR, LSR, RSL, RLR, LRL`` (arcs ``L``/``R`` of one radius per word, straight
``S``), for every radius in a set ``R_min <= R_1 < ... < R_K``, and prices each
candidate with the energy-optimal velocity profile along it: lines bounded by
``v_max``, arcs by ``min(v_max, sqrt(a_lat R))`` (:func:`~mes_bench.energy.path.arc_speed_bound`),
junction speeds optimised (:mod:`mes_bench.energy.path`). The cheapest candidate wins.
Larger radii trade length for speed on the arcs; the default set
``geomspace(R_min, max(R_min, 2 v_max^2 / a_lat), 5)`` spans the radii at which the
arc bound stops binding.

Work is kept small by bounds, exactly (no candidate that could win is dropped):

1. every candidate gets the lower bound ``E_line(total length)``, the closed-form
   rest-to-rest optimum with bound ``v_max`` (a relaxation: arcs only lower bounds);
2. per segment, the ``probe`` candidates with the smallest lower bound are priced by a
   coarse junction-speed grid (a feasible profile: an upper bound); any candidate whose
   lower bound is below the best upper bound is priced too;
3. the candidates whose grid price is within ``refine_margin`` of the segment's best are
   refined by projected Newton; the cheapest refined candidate is the answer.

Tolerance, as documented for comparisons with the lattice planner: the optimum is over
this family of paths (one radius per word, at most three pieces), not over all
curvature-bounded paths; Tokekar et al. show energy-optimal paths may mix radii, so a
finer search could find a cheaper path. We promise the continuous planner is never more
than :data:`LATTICE_TOLERANCE` (1%) above the lattice planner
(:mod:`mes_bench.paths.lattice`, default resolution); measured on 30 random segments of
2-10 m with random headings (default model), it was 0.04% to 4.2% *below* the lattice
every time (the lattice is restricted to its headings and speed levels). The goal
heading is honoured exactly.
"""

from __future__ import annotations

import math

import numpy as np

from mes_bench.energy.analytic import line_energy
from mes_bench.energy.model import EnergyModel
from mes_bench.energy.path import arc_speed_bound, path_free_time, path_profile
from mes_bench.paths.geometry import TWO_PI, Arc, Line, PathPlan, Pose

WORDS = ("LSL", "RSR", "LSR", "RSL", "RLR", "LRL")
#: Documented tolerance against the lattice planner (module docstring).
LATTICE_TOLERANCE = 0.01


def _mod2pi(x):
    out = np.mod(x, TWO_PI)
    return np.where(out > TWO_PI - 1e-10, 0.0, out)


def dubins_words(starts: np.ndarray, goals: np.ndarray, radius: float) -> np.ndarray:
    """Normalised piece lengths ``(n, 6, 3)`` of the six words (``nan`` where a word does not exist).

    For arcs the entry is the turning angle (rad), for the straight piece its length
    divided by ``radius``; multiply by ``radius`` for metres. Formulas of Shkel and
    Lumelsky (2001), in the form of A. Walker's ``dubins`` library.
    """
    dx = goals[:, 0] - starts[:, 0]
    dy = goals[:, 1] - starts[:, 1]
    d = np.hypot(dx, dy) / radius
    phi = np.arctan2(dy, dx)
    a = _mod2pi(starts[:, 2] - phi)
    b = _mod2pi(goals[:, 2] - phi)
    sa, sb, ca, cb = np.sin(a), np.sin(b), np.cos(a), np.cos(b)
    cab = np.cos(a - b)
    out = np.full((len(d), 6, 3), np.nan)
    with np.errstate(invalid="ignore"):
        # LSL
        p2 = 2 + d * d - 2 * cab + 2 * d * (sa - sb)
        t1 = np.arctan2(cb - ca, d + sa - sb)
        ok = p2 >= -1e-12
        out[ok, 0] = np.column_stack([_mod2pi(t1 - a), np.sqrt(np.maximum(p2, 0)), _mod2pi(b - t1)])[ok]
        # RSR
        p2 = 2 + d * d - 2 * cab + 2 * d * (sb - sa)
        t1 = np.arctan2(ca - cb, d - sa + sb)
        ok = p2 >= -1e-12
        out[ok, 1] = np.column_stack([_mod2pi(a - t1), np.sqrt(np.maximum(p2, 0)), _mod2pi(t1 - b)])[ok]
        # LSR
        p2 = -2 + d * d + 2 * cab + 2 * d * (sa + sb)
        ok = p2 >= -1e-12
        p = np.sqrt(np.maximum(p2, 0))
        t0 = np.arctan2(-ca - cb, d + sa + sb) - np.arctan2(-2.0, p)
        out[ok, 2] = np.column_stack([_mod2pi(t0 - a), p, _mod2pi(t0 - b)])[ok]
        # RSL
        p2 = -2 + d * d + 2 * cab - 2 * d * (sa + sb)
        ok = p2 >= -1e-12
        p = np.sqrt(np.maximum(p2, 0))
        t0 = np.arctan2(ca + cb, d - sa - sb) - np.arctan2(2.0, p)
        out[ok, 3] = np.column_stack([_mod2pi(a - t0), p, _mod2pi(b - t0)])[ok]
        # RLR
        tmp = (6 - d * d + 2 * cab + 2 * d * (sa - sb)) / 8
        ok = np.abs(tmp) <= 1
        p = _mod2pi(TWO_PI - np.arccos(np.clip(tmp, -1, 1)))
        ph = np.arctan2(ca - cb, d - sa + sb)
        t = _mod2pi(a - ph + _mod2pi(p / 2))
        q = _mod2pi(a - b - t + p)
        out[ok, 4] = np.column_stack([t, p, q])[ok]
        # LRL
        tmp = (6 - d * d + 2 * cab + 2 * d * (sb - sa)) / 8
        ok = np.abs(tmp) <= 1
        p = _mod2pi(TWO_PI - np.arccos(np.clip(tmp, -1, 1)))
        ph = np.arctan2(ca - cb, d + sa - sb)
        t = _mod2pi(-a - ph + p / 2)
        q = _mod2pi(b - a - t + p)
        out[ok, 5] = np.column_stack([t, p, q])[ok]
    return out


def word_pieces(start: Pose, word: str, radius: float, params) -> list:
    """The ``Line``/``Arc`` pieces of one word from ``start`` (``params``: normalised lengths)."""
    pieces = []
    pose = Pose(*map(float, start))
    for letter, value in zip(word, params):
        length = float(value) * radius
        if length <= 1e-12:
            continue
        if letter == "S":
            piece = Line(pose, length)
        else:
            piece = Arc(pose, radius, float(value) if letter == "L" else -float(value))
        pieces.append(piece)
        pose = piece.end
    return pieces


class ContinuousPlanner:
    """Dubins-like words over several radii, priced by the optimal velocity profile.

    Parameters
    ----------
    energy
        Energy model.
    min_turn_radius, max_lateral_accel
        Turning model (m, m/s^2).
    radii
        Radii to try (m, each ``>= min_turn_radius``); default: five, geometrically
        spaced from ``min_turn_radius`` to ``2 v_max^2 / max_lateral_accel``.
    engine
        ``"analytic"`` (default) or ``"casadi"``: the path is always chosen with the
        closed forms; with ``"casadi"`` the chosen path's energy is then recomputed by
        the CasADi optimal-control engine.
    grid, probe, refine_margin
        Junction-speed grid levels, candidates probed per segment, and the relative
        margin within which grid-priced candidates are refined (module docstring).
    """

    name = "continuous"
    version = "1"

    def __init__(self, energy: EnergyModel, min_turn_radius: float, max_lateral_accel: float, *,
                 radii=None, engine: str = "analytic", grid: int = 5, probe: int = 3,
                 refine_margin: float = 0.01):
        if not (min_turn_radius > 0 and math.isfinite(min_turn_radius)):
            raise ValueError(f"min_turn_radius must be positive and finite, got {min_turn_radius!r}")
        if not (max_lateral_accel > 0 and math.isfinite(max_lateral_accel)):
            raise ValueError(f"max_lateral_accel must be positive and finite, got {max_lateral_accel!r}")
        if engine not in ("analytic", "casadi"):
            raise ValueError(f"unknown energy engine {engine!r}; known: analytic, casadi")
        self.energy = energy
        self.min_turn_radius = float(min_turn_radius)
        self.max_lateral_accel = float(max_lateral_accel)
        if radii is None:
            top = max(self.min_turn_radius, 2 * energy.v_max ** 2 / self.max_lateral_accel)
            radii = np.geomspace(self.min_turn_radius, top, 5) if top > self.min_turn_radius else [top]
        radii = np.unique(np.asarray(radii, dtype=float))
        if np.any(radii < self.min_turn_radius * (1 - 1e-12)):
            raise ValueError(f"radii must be >= min_turn_radius {self.min_turn_radius}")
        self.radii = radii
        self.engine = engine
        self.grid, self.probe, self.refine_margin = int(grid), int(probe), float(refine_margin)

    def cache_key(self) -> dict:
        return {"planner": self.name, "version": self.version, "radii": self.radii.tolist(),
                "a_lat": self.max_lateral_accel, "energy": self.energy.as_dict(), "engine": self.engine,
                "grid": self.grid, "probe": self.probe, "margin": self.refine_margin}

    # -- candidates ------------------------------------------------------------------------
    def _candidates(self, starts: np.ndarray, goals: np.ndarray):
        """Piece lengths and bounds of every (segment, radius, word): ``(n, C, 3)`` each."""
        n = len(starts)
        Ls, Us = [], []
        vmax = self.energy.v_max
        for R in self.radii:
            w = dubins_words(starts, goals, R) * R  # (n, 6, 3) metres
            u_arc = float(arc_speed_bound(R, vmax, self.max_lateral_accel))
            bounds = np.array([[vmax if c == "S" else u_arc for c in word] for word in WORDS])
            Ls.append(w)
            Us.append(np.broadcast_to(bounds, (n, 6, 3)))
        return np.concatenate(Ls, axis=1), np.concatenate(Us, axis=1)

    def _choose(self, starts: np.ndarray, goals: np.ndarray):
        """Index of the best candidate per segment, its energy and duration."""
        n = len(starts)
        L, U = self._candidates(starts, goals)
        C = L.shape[1]
        exists = np.all(np.isfinite(L), axis=2)
        total = np.where(exists, np.nansum(L, axis=2), np.inf)
        lb = np.full((n, C), np.inf)
        lb[exists] = line_energy(self.energy, total[exists])[0]
        price = np.full((n, C), np.inf)  # grid (upper-bound) prices
        order = np.argsort(lb, axis=1, kind="stable")
        probe = order[:, : self.probe]
        rows = np.repeat(np.arange(n), probe.shape[1])
        self._price(L, U, rows, probe.reshape(-1), price)
        while True:  # price every candidate whose lower bound beats the best upper bound
            best_ub = price.min(axis=1)
            todo = np.isfinite(lb) & ~np.isfinite(price) & (lb < best_ub[:, None])
            if not todo.any():
                break
            r, c = np.nonzero(todo)
            self._price(L, U, r, c, price)
        best_grid = price.min(axis=1)
        if not np.all(np.isfinite(best_grid)):
            bad = int(np.flatnonzero(~np.isfinite(best_grid))[0])
            raise ValueError(f"no feasible path from {starts[bad].tolist()} to {goals[bad].tolist()}")
        near = price <= best_grid[:, None] * (1 + self.refine_margin)
        r, c = np.nonzero(near)
        res = path_free_time(self.energy, L[r, c], U[r, c], grid=self.grid)
        refined = np.full((n, C), np.inf)
        dur = np.full((n, C), np.inf)
        refined[r, c] = res["energy"]
        dur[r, c] = res["duration"]
        best = np.argmin(refined, axis=1)
        idx = np.arange(n)
        return best, refined[idx, best], dur[idx, best], L[idx, best], U[idx, best]

    def _price(self, L, U, rows, cols, price) -> None:
        ok = np.all(np.isfinite(L[rows, cols]), axis=1)
        rows, cols = rows[ok], cols[ok]
        if len(rows):
            res = path_free_time(self.energy, L[rows, cols], U[rows, cols], grid=self.grid, newton_iters=0)
            price[rows, cols] = res["energy"]

    # -- public API --------------------------------------------------------------------------
    def batch(self, starts, goals) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Energy (J), length (m) and duration (s) of the best path for each segment."""
        starts = np.asarray(starts, dtype=float).reshape(-1, 3)
        goals = np.asarray(goals, dtype=float).reshape(-1, 3)
        if len(starts) == 0:
            return np.zeros(0), np.zeros(0), np.zeros(0)
        _, energy, duration, L, U = self._choose(starts, goals)
        length = L.sum(axis=1)
        self._engine_energies(L, U, energy, duration)
        return energy, length, duration

    def _engine_energies(self, L, U, energy, duration) -> None:
        """With the ``casadi`` engine, recompute the chosen paths' energies and durations in place."""
        if self.engine == "casadi":
            from mes_bench.energy.casadi_engine import solve_path_casadi

            for i in range(len(L)):
                keep = L[i] > 1e-12
                prof = solve_path_casadi(self.energy, L[i][keep].tolist(), U[i][keep].tolist())
                energy[i], duration[i] = prof.energy_j, prof.duration_s

    def plan_many(self, starts, goals) -> list[PathPlan]:
        """The best path of each segment, its geometry and energy without the profile (``None``).

        One batched search for all segments (as :meth:`batch`, whose energies and durations
        these are) instead of one search per :meth:`plan` call: for drawing many tours.
        """
        starts = np.asarray(starts, dtype=float).reshape(-1, 3)
        goals = np.asarray(goals, dtype=float).reshape(-1, 3)
        same = (np.hypot(*(goals[:, :2] - starts[:, :2]).T) < 1e-12) & (
            np.abs(np.remainder(goals[:, 2] - starts[:, 2] + math.pi, TWO_PI) - math.pi) < 1e-12)
        out: list[PathPlan | None] = [None] * len(starts)
        for i in np.flatnonzero(same):
            out[i] = self.plan(Pose(*starts[i]), Pose(*goals[i]))
        todo = np.flatnonzero(~same)
        if len(todo):
            best, energy, duration, L, U = self._choose(starts[todo], goals[todo])
            self._engine_energies(L, U, energy, duration)
            for j, i in enumerate(todo):
                k = int(best[j])
                radius = float(self.radii[k // len(WORDS)])
                start = Pose(*map(float, starts[i]))
                pieces = word_pieces(start, WORDS[k % len(WORDS)], radius, L[j] / radius)
                out[i] = PathPlan(start, Pose(*map(float, goals[i])), tuple(pieces), float(energy[j]),
                                  float(duration[j]), None)
        return out

    def plan(self, start: Pose, goal: Pose) -> PathPlan:
        """The best path between two poses, with its geometry and velocity profile."""
        start, goal = Pose(*map(float, start)), Pose(*map(float, goal))
        if math.hypot(goal.x - start.x, goal.y - start.y) < 1e-12 and abs(
                math.remainder(goal.theta - start.theta, TWO_PI)) < 1e-12:
            return PathPlan(start, goal, (), 0.0, 0.0, path_profile(self.energy, [0.0], [self.energy.v_max]))
        best, energy, duration, L, U = self._choose(np.array([start]), np.array([goal]))
        k = int(best[0])
        radius = float(self.radii[k // len(WORDS)])
        word = WORDS[k % len(WORDS)]
        pieces = word_pieces(start, word, radius, L[0] / radius)
        keep = L[0] > 1e-12
        if self.engine == "casadi":
            from mes_bench.energy.casadi_engine import solve_path_casadi

            profile = solve_path_casadi(self.energy, L[0][keep].tolist(), U[0][keep].tolist())
        else:
            profile = path_profile(self.energy, L[0][keep], U[0][keep], grid=self.grid)
        return PathPlan(start, goal, tuple(pieces), float(profile.energy_j), float(profile.duration_s), profile)
