"""The simple segment planner: turn on a minimum-radius arc toward the goal, then go straight.

From the start pose the robot turns left or right on a circle of radius
``min_turn_radius`` until it faces the goal point, then drives a straight line to
it; of the two turning directions the shorter path is kept (a goal inside one
turning circle is reached by turning the other way). This is the Dubins "CS" path to
a point: it honours the start heading and the no-reverse rule, but **not the goal
heading**: the robot arrives with the heading of its straight piece. The velocity
profile is the closed-form energy optimum over the whole path from rest to rest,
bounded by ``v_max`` on arc and line alike. The full planner (issue "Energy-optimal
paths") replaces this behind the same interface.
"""

from __future__ import annotations

import math

import numpy as np

from mes_bench.energy.analytic import line_energy, line_profile
from mes_bench.energy.model import EnergyModel
from mes_bench.paths.geometry import TWO_PI, Arc, Line, PathPlan, Pose


def _cs_lengths(starts: np.ndarray, goals: np.ndarray, radius: float):
    """Arc sweep (signed) and line length of the shorter CS path, vectorised.

    ``starts`` is ``(n, 3)`` (x, y, theta); ``goals`` is ``(n, >=2)`` (x, y, ...).
    """
    x, y, th = starts[:, 0], starts[:, 1], starts[:, 2]
    px, py = goals[:, 0], goals[:, 1]
    best_len = np.full(len(x), np.inf)
    best_sweep = np.zeros(len(x))
    best_line = np.zeros(len(x))
    for side in (1.0, -1.0):  # +1: left (counter-clockwise), -1: right
        cx = x - side * radius * np.sin(th)
        cy = y + side * radius * np.cos(th)
        d = np.hypot(px - cx, py - cy)
        ok = d >= radius * (1 - 1e-12)
        line = np.sqrt(np.maximum(d ** 2 - radius ** 2, 0.0))
        alpha = np.arctan2(py - cy, px - cx)
        acos = np.arccos(np.clip(radius / np.maximum(d, 1e-300), -1.0, 1.0))
        phi_t = alpha - side * acos          # tangent point angle on the circle
        phi0 = th - side * math.pi / 2       # start angle on the circle
        sweep = np.mod(side * (phi_t - phi0), TWO_PI)
        sweep = np.where(sweep > TWO_PI - 1e-9, 0.0, sweep)
        total = np.where(ok, radius * sweep + line, np.inf)
        better = total < best_len
        best_len = np.where(better, total, best_len)
        best_sweep = np.where(better, side * sweep, best_sweep)
        best_line = np.where(better, line, best_line)
    return best_sweep, best_line, best_len


class TurnLinePlanner:
    """Minimum-radius turn, then a straight line; closed-form optimal velocity profile.

    Parameters
    ----------
    energy
        The energy model (constants and ``v_max``).
    min_turn_radius
        Radius of the turning arc, metres.
    """

    name = "turn-line"
    version = "1"
    #: Energy engines it prices segments with (it is built on the closed forms).
    engines = ("analytic",)
    #: The shortest path it may return between two poses is at least this long
    #: (:mod:`mes_bench.routes.bounds`): what the route oracle's admissible bounds use.
    length_bound = "turn-line"
    #: Seconds per planned segment: under 1 us measured in a batch on the README's machine (2026-12-24).
    segment_s = 1e-5

    def __init__(self, energy: EnergyModel, min_turn_radius: float):
        if not (min_turn_radius > 0 and math.isfinite(min_turn_radius)):
            raise ValueError(f"min_turn_radius must be a positive finite number, got {min_turn_radius!r}")
        self.energy = energy
        self.radius = float(min_turn_radius)

    def warmup(self) -> None:
        """Load (or compile) the compiled kernels with one throwaway segment, outside any timed solve;
        nothing is memoised or counted."""
        self.batch(np.array([[0.0, 0.0, 0.0]]), np.array([[1.0, 0.5, 0.3]]))

    def cache_key(self) -> dict:
        return {"planner": self.name, "version": self.version, "radius": self.radius,
                "energy": self.energy.as_dict()}

    def batch(self, starts: np.ndarray, goals: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Energy (J), length (m) and duration (s) of each segment ``starts[i] -> goals[i]``."""
        starts = np.asarray(starts, dtype=float).reshape(-1, 3)
        goals = np.asarray(goals, dtype=float).reshape(-1, 3)
        _, _, length = _cs_lengths(starts, goals, self.radius)
        if not np.all(np.isfinite(length)):
            raise ValueError("no turn-then-line path for some segment (goal on the start point?)")
        energy, duration = line_energy(self.energy, length)
        return energy, length, duration

    def plan(self, start: Pose, goal: Pose) -> PathPlan:
        """The path from ``start`` to the point of ``goal`` (its heading is not honoured)."""
        start, goal = Pose(*map(float, start)), Pose(*map(float, goal))
        if math.hypot(goal.x - start.x, goal.y - start.y) < 1e-12:
            raise ValueError(f"goal {goal} coincides with start {start}")
        sweep, line, _ = _cs_lengths(np.array([start]), np.array([goal]), self.radius)
        pieces: list = []
        pose = start
        if abs(sweep[0]) > 0:
            arc = Arc(pose, self.radius, float(sweep[0]))
            pieces.append(arc)
            pose = arc.end
            # point the line exactly at the goal (removes round-off of the arc end)
            pose = Pose(pose.x, pose.y, math.atan2(goal.y - pose.y, goal.x - pose.x))
        if line[0] > 0:
            pieces.append(Line(pose, float(line[0])))
        total = float(sum(p.length for p in pieces))
        profile = line_profile(self.energy, total)
        return PathPlan(start, goal, tuple(pieces), profile.energy_j, profile.duration_s, profile)
