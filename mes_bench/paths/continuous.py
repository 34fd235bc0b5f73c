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

from mes_bench.energy.analytic import line_energy_only
from mes_bench.energy.engines import DEFAULT_ENGINE, SEGMENT_ENGINES, get_engine, solve
from mes_bench.energy.model import EnergyModel
from mes_bench.energy.path import arc_speed_bound, path_free_time, path_profile
from mes_bench.paths.dubins import WORDS, dubins_words, word_pieces
from mes_bench.paths.geometry import TWO_PI, PathPlan, Pose
#: Documented tolerance against the lattice planner (module docstring).
LATTICE_TOLERANCE = 0.01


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
        One of :data:`engines` (``"analytic"``, the default, or ``"casadi"``): the path
        is always chosen with the closed forms; with another engine the chosen path's
        energy is then recomputed by it (:func:`mes_bench.energy.engines.solve`).
    grid, probe, refine_margin
        Junction-speed grid levels, candidates probed per segment, and the relative
        margin within which grid-priced candidates are refined (module docstring).
    """

    name = "continuous"
    version = "1"
    #: Energy engines it prices segments with: those of the engine table that can.
    engines = SEGMENT_ENGINES
    #: The shortest path it may return between two poses is at least this long
    #: (:mod:`mes_bench.routes.bounds`): what the route oracle's admissible bounds use.
    length_bound = "dubins"
    #: Seconds per planned segment (``segment_s``) by engine: 25 us and 17 ms measured in a batch of
    #: random segments on the README's machine (2026-12-24), with margin.
    SEGMENT_S = {"analytic": 1e-4, "casadi": 5e-2}

    def __init__(self, energy: EnergyModel, min_turn_radius: float, max_lateral_accel: float, *,
                 radii=None, engine: str = DEFAULT_ENGINE, grid: int = 5, probe: int = 3,
                 refine_margin: float = 0.01):
        if not (min_turn_radius > 0 and math.isfinite(min_turn_radius)):
            raise ValueError(f"min_turn_radius must be positive and finite, got {min_turn_radius!r}")
        if not (max_lateral_accel > 0 and math.isfinite(max_lateral_accel)):
            raise ValueError(f"max_lateral_accel must be positive and finite, got {max_lateral_accel!r}")
        get_engine(engine)  # a clear error for an unknown name
        if engine not in self.engines:
            raise ValueError(f"the {engine} energy engine cannot price a planner's segments; use one of "
                             f"{', '.join(self.engines)}")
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
        self.segment_s = self.SEGMENT_S.get(engine, max(self.SEGMENT_S.values()))
        self.grid, self.probe, self.refine_margin = int(grid), int(probe), float(refine_margin)

    def warmup(self) -> None:
        """Load (or compile) the compiled kernels with one throwaway segment, outside any timed solve;
        nothing is memoised or counted."""
        self.batch(np.array([[0.0, 0.0, 0.0]]), np.array([[1.0, 0.5, 0.3]]))

    def cache_key(self) -> dict:
        return {"planner": self.name, "version": self.version, "radii": self.radii.tolist(),
                "a_lat": self.max_lateral_accel, "energy": self.energy.as_dict(), "engine": self.engine,
                "grid": self.grid, "probe": self.probe, "margin": self.refine_margin}

    # -- candidates ------------------------------------------------------------------------
    def _candidates(self, starts: np.ndarray, goals: np.ndarray):
        """Piece lengths and bounds of every (segment, radius, word): ``(n, C, 3)`` each, radius-major."""
        n, K = len(starts), len(self.radii)
        vmax = self.energy.v_max
        radius = np.repeat(self.radii, n)  # every segment at every radius, in one call
        L = dubins_words(np.tile(starts, (K, 1)), np.tile(goals, (K, 1)), radius) * radius[:, None, None]
        L = L.reshape(K, n, len(WORDS), 3).transpose(1, 0, 2, 3).reshape(n, K * len(WORDS), 3)
        u_arc = arc_speed_bound(self.radii, vmax, self.max_lateral_accel)
        bounds = np.array([[[vmax if c == "S" else ua for c in word] for word in WORDS] for ua in u_arc])
        return L, np.broadcast_to(bounds.reshape(1, K * len(WORDS), 3), L.shape)

    def _choose(self, starts: np.ndarray, goals: np.ndarray):
        """Index of the best candidate per segment, its energy and duration."""
        n = len(starts)
        L, U = self._candidates(starts, goals)
        C = L.shape[1]
        exists = np.all(np.isfinite(L), axis=2)
        total = np.where(exists, np.nansum(L, axis=2), np.inf)
        lb = np.full((n, C), np.inf)
        lb[exists] = line_energy_only(self.energy, total[exists])
        price = np.full((n, C), np.inf)  # grid (upper-bound) prices
        speeds = np.full((n, C, L.shape[2] - 1), np.nan)  # and the grid's junction speeds, Newton's start
        order = np.argsort(lb, axis=1, kind="stable")
        probe = order[:, : self.probe]
        rows = np.repeat(np.arange(n), probe.shape[1])
        self._price(L, U, rows, probe.reshape(-1), price, speeds)
        while True:  # price every candidate whose lower bound beats the best upper bound
            best_ub = price.min(axis=1)
            todo = np.isfinite(lb) & ~np.isfinite(price) & (lb < best_ub[:, None])
            if not todo.any():
                break
            r, c = np.nonzero(todo)
            self._price(L, U, r, c, price, speeds)
        best_grid = price.min(axis=1)
        if not np.all(np.isfinite(best_grid)):
            bad = int(np.flatnonzero(~np.isfinite(best_grid))[0])
            raise ValueError(f"no feasible path from {starts[bad].tolist()} to {goals[bad].tolist()}")
        near = price <= best_grid[:, None] * (1 + self.refine_margin)
        r, c = np.nonzero(near)
        res = path_free_time(self.energy, L[r, c], U[r, c], grid=self.grid, start=speeds[r, c], with_pieces=False)
        refined = np.full((n, C), np.inf)
        dur = np.full((n, C), np.inf)
        refined[r, c] = res["energy"]
        dur[r, c] = res["duration"]
        best = np.argmin(refined, axis=1)
        idx = np.arange(n)
        return best, refined[idx, best], dur[idx, best], L[idx, best], U[idx, best]

    def _price(self, L, U, rows, cols, price, speeds) -> None:
        ok = np.all(np.isfinite(L[rows, cols]), axis=1)
        rows, cols = rows[ok], cols[ok]
        if len(rows):
            res = path_free_time(self.energy, L[rows, cols], U[rows, cols], grid=self.grid, newton_iters=0,
                                 with_pieces=False)
            price[rows, cols] = res["energy"]
            speeds[rows, cols] = res["speeds"]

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
        """With an engine other than ``analytic``, recompute the chosen paths' energies and durations in place."""
        if self.engine != "analytic":
            for i in range(len(L)):
                keep = L[i] > 1e-12
                prof = solve(self.energy, L[i][keep], U[i][keep], engine=self.engine)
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
        if self.engine != "analytic":
            profile = solve(self.energy, L[0][keep], U[0][keep], engine=self.engine)
        else:
            profile = path_profile(self.energy, L[0][keep], U[0][keep], grid=self.grid)
        return PathPlan(start, goal, tuple(pieces), float(profile.energy_j), float(profile.duration_s), profile)
