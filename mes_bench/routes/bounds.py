"""Admissible lower bounds on segment energies, costing microseconds.

Two bounds, both built from ``E_line(L)``, the free-time rest-to-rest optimum of a
straight path of length ``L`` with the speed bound ``v_max``
(:func:`mes_bench.energy.analytic.line_energy`):

* the **segment bound** ``E_line(D)`` of one segment, ``D`` the shortest length of any
  path the planner may return between the segment's two poses: the Dubins distance
  with radius ``min_turn_radius`` (forward motion, curvature at most
  ``1 / min_turn_radius``, start and goal headings honoured) for planners that honour
  the goal heading (``continuous``, ``lattice``); the turn-then-line length to the
  goal point for ``turn-line`` (which ignores the goal heading and drives exactly that
  path); the Euclidean distance for any other planner;
* the **pair bound** ``E_line(|p - q|)`` of any segment from node ``p`` to sensor ``q``,
  whatever the headings (tabulated once for every pair: sensors x sensors and homes x
  sensors), used by the completion bound of :mod:`mes_bench.routes.pricing`.

Why they are admissible (never above the planner's energy):

1. *Length.* Every path a planner returns is a forward path with curvature at most
   ``1 / min_turn_radius`` from the start pose to the goal pose (``continuous``: Dubins
   words with radii ``>= min_turn_radius``; ``lattice``: lines and arcs with radius
   ``>= min_turn_radius``), so its length is at least the Dubins distance ``D``, which is
   at least the Euclidean distance. :func:`dubins_length` is guarded so that round-off
   can only shorten it.
2. *Energy along a path.* The planner's energy is that of a velocity profile along the
   path, rest to rest, with speed at most ``v_max`` everywhere (arcs only lower the
   bound). Forget the geometry: the profile is then a feasible rest-to-rest motion of
   the path's length ``L`` under ``0 <= v <= v_max``, so its energy is at least the
   optimum of that problem, ``E_line(L)``.
3. *Monotone in length.* ``E_line`` does not decrease with ``L``: scaling a feasible
   profile of length ``L' >= L`` by ``L / L'`` (same duration) gives a feasible profile of
   length ``L`` whose every term ``c1 a^2, c2 v^2, c3 v`` is no larger and ``c4`` the same.
   So ``E_line(L) >= E_line(D) >= E_line(|p - q|)``.

For speed, ``E_line`` of many lengths is read from a geometric grid of lengths, at the
largest grid length not above ``L`` (admissible by 3., at most ``GRID_STEP`` = 0.05%
below). Both bounds are multiplied by ``1 - slack`` against floating-point round-off
(``slack = 1e-9``); with the CasADi engine, whose energies are numerical optimal-control
solutions with a relative error of about ``1e-4``, ``slack = 1e-3``.
``tests/routes/test_bounds.py`` checks admissibility on thousands of random poses for
``continuous`` and ``turn-line`` and on a sample for ``lattice``.
"""

from __future__ import annotations

import numpy as np

from mes_bench.energy.analytic import line_energy_only

MODES = ("auto", "dubins", "turn-line", "euclid")
#: Relative slack against round-off, and for numerically solved energies.
SLACK = 1e-9
CASADI_SLACK = 1e-3
#: Line-energy lookup (:meth:`SegmentBounds.line`): relative grid step and shortest grid length, m.
GRID_STEP = 5e-4
GRID_MIN_M = 1e-3


def resolve_mode(planner, mode: str = "auto") -> str:
    """The length bound for ``planner``: ``mode`` itself, or the one the planner declares
    (``length_bound``, :class:`mes_bench.paths.Planner`) when ``"auto"``; a planner that
    declares none gets the Euclidean bound, which holds for any path."""
    if mode not in MODES:
        raise ValueError(f"unknown bound {mode!r}; known: {', '.join(MODES)}")
    if mode != "auto":
        return mode
    declared = getattr(planner, "length_bound", "euclid")
    if declared not in MODES[1:]:
        raise ValueError(f"planner {getattr(planner, 'name', '?')!r} declares an unknown length bound "
                         f"{declared!r}; known: {', '.join(MODES[1:])}")
    return declared


def resolve_slack(planner) -> float:
    try:
        key = planner.cache_key()
    except Exception:  # noqa: BLE001 - a planner without a usable cache key is priced as analytic
        key = {}
    return CASADI_SLACK if key.get("engine") == "casadi" else SLACK


def dubins_length(x, y, theta, goal, radius):
    """The guarded Dubins distance (:func:`mes_bench.paths.dubins.dubins_length`), imported on first use."""
    from mes_bench.paths.dubins import dubins_length as impl

    return impl(x, y, theta, goal, radius)


def _turn_line_lengths(starts: np.ndarray, goals: np.ndarray, radius: float) -> np.ndarray:
    from mes_bench.paths.turn_line import _cs_lengths  # the turn-line planner's own path length

    return _cs_lengths(starts, goals, radius)[2]


class SegmentBounds:
    """Segment and pair lower bounds for one instance (module docstring).

    Parameters
    ----------
    model
        The energy model the planner prices with.
    homes, sensor_xy
        ``(N, 3)`` robot start poses and ``(M, 2)`` sensor positions.
    radius
        Smallest turning radius, m.
    mode
        ``"dubins"``, ``"turn-line"`` or ``"euclid"`` (see :func:`resolve_mode`).
    slack
        Relative safety factor: bounds are multiplied by ``1 - slack``.
    """

    def __init__(self, model, homes: np.ndarray, sensor_xy: np.ndarray, radius: float, mode: str,
                 slack: float = SLACK):
        if mode not in MODES[1:]:
            raise ValueError(f"unknown bound {mode!r}; known: {', '.join(MODES[1:])}")
        self.model = model
        self.homes = np.asarray(homes, dtype=float)
        self.sensor_xy = np.asarray(sensor_xy, dtype=float)
        self.radius = float(radius)
        self.mode = mode
        self.scale = 1.0 - float(slack)
        self._pairs: tuple[np.ndarray, np.ndarray] | None = None
        self._table: tuple[np.ndarray, np.ndarray] | None = None

    def line(self, length_m) -> np.ndarray:
        """A lower bound on ``E_line(L) (1 - slack)``, J (vectorised).

        Lengths are looked up on a geometric grid (ratio ``1 + GRID_STEP``): the energy at
        the largest grid length ``<= L``, admissible because ``E_line`` increases with
        ``L`` (module docstring) and at most about ``GRID_STEP`` relative below
        ``E_line(L)``; lengths beyond the grid are computed directly. One rule for all
        lengths keeps the bounds ordered like the lengths (pair bounds below segment
        bounds).
        """
        L = np.asarray(length_m, dtype=float)
        if L.size == 0:
            return np.zeros(L.shape)
        flat = L.reshape(-1)
        grid, energy = self._grid()
        i = np.searchsorted(grid, flat, side="right") - 1
        out = energy[np.maximum(i, 0)]
        beyond = flat > grid[-1]
        if beyond.any():
            out[beyond] = line_energy_only(self.model, flat[beyond]) * self.scale
        return out.reshape(L.shape)

    def _grid(self) -> tuple[np.ndarray, np.ndarray]:
        if self._table is None:
            pts = np.vstack([self.homes[:, :2], self.sensor_xy])
            span = float(np.hypot(*(pts.max(axis=0) - pts.min(axis=0)))) + 8 * np.pi * self.radius
            n = int(np.ceil(np.log(span / GRID_MIN_M) / np.log1p(GRID_STEP))) + 1
            grid = np.concatenate([[0.0], GRID_MIN_M * np.exp(np.arange(n) * np.log1p(GRID_STEP))])
            self._table = (grid, line_energy_only(self.model, grid) * self.scale)
        return self._table

    def lengths(self, starts: np.ndarray, goals: np.ndarray) -> np.ndarray:
        """The length bound (m) of each segment ``starts[i] -> goals[i]``."""
        if len(starts) == 0:
            return np.zeros(0)
        if self.mode == "dubins":
            return dubins_length(starts[:, 0], starts[:, 1], starts[:, 2],
                                 (goals[:, 0], goals[:, 1], goals[:, 2]), self.radius)
        if self.mode == "turn-line":
            return _turn_line_lengths(starts, goals, self.radius)
        return np.hypot(goals[:, 0] - starts[:, 0], goals[:, 1] - starts[:, 1])

    def warmup(self) -> None:
        """Load (or compile) the kernels behind :meth:`segments` with a throwaway pair of poses."""
        self.segments(np.array([[0.0, 0.0, 0.0]]), np.array([[1.0, 0.5, 0.3]]))

    def segments(self, starts: np.ndarray, goals: np.ndarray) -> np.ndarray:
        """Segment bounds (J) for pose arrays ``(n, 3)``."""
        return self.line(self.lengths(starts, goals))

    def pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """Heading-free pair bounds: ``(M, M)`` sensor to sensor and ``(N, M)`` home to sensor, J.

        The diagonal of the sensor matrix is ``inf`` (no segment joins a sensor to itself).
        """
        if self._pairs is None:
            xy = self.sensor_xy
            d_ss = np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1])
            d_hs = np.hypot(self.homes[:, None, 0] - xy[None, :, 0], self.homes[:, None, 1] - xy[None, :, 1])
            p_ss = self.line(d_ss)
            np.fill_diagonal(p_ss, np.inf)
            self._pairs = (p_ss, self.line(d_hs))
        return self._pairs
