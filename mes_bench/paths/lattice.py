"""The paper's pose-velocity lattice planner: lines and arcs between lattice vertices, A*.

The seed paper (section "Energy efficient path computation") discretises the pose
``(x, y, theta)`` and the speed ``v`` of the robot in a region, connects vertices by
straight-line or circular-arc primitives whose optimal velocity profile between the two
speed levels is feasible, weights every edge by that profile's energy and searches the
graph with A*. This module builds that graph for one rest-to-rest segment.

Vertices
--------
The lattice is anchored in the **start frame** (origin at the start position, x axis
along the start heading), so the start pose is a vertex exactly. A vertex is

* a position ``(i, j) * grid_m`` on a square grid covering the bounding box of start and
  goal grown by ``region_margin_m`` on every side;
* a heading from a set of ``n_headings`` **Pythagorean angles** relative to the start
  heading: the angles whose cosine and sine are both rational, ``(a/c, b/c)`` for a
  primitive Pythagorean triple ``a^2 + b^2 = c^2`` with ``c`` up to a bound, in all four
  quadrants (``n_headings`` = 4, 12, 20, 28, 36, 44, ..., :func:`heading_counts`: 4 axis
  headings and 8 per triple; 20 gives 0, 22.6, 36.9, 53.1, 67.4 degrees and their
  rotations by 90 degrees);
* a speed level ``v_max * s / n_speeds``, ``s = 0 .. n_speeds``.

Primitives (edges between vertices)
-----------------------------------
Why Pythagorean headings: every primitive then joins two grid points **exactly**.

* *Lines* along a heading with direction ``(a, b) / c`` end on the grid every ``c``
  cells; a line may have **any** such length that ends inside the region, so a goal
  straight ahead is reached by one line.
* *Arcs*: an arc from heading ``theta_a`` to ``theta_b`` has its chord along the
  bisector ``(theta_a + theta_b) / 2``. Writing each heading as ``theta = 2 arg z`` with
  a Gaussian integer ``z``, the bisector is ``arg(z_a z_b)``: an integer direction, so
  every chord that is an integer multiple of the reduced ``z_a z_b`` ends on a grid
  point, with radius ``chord / (2 sin(|sweep| / 2))``. Arcs are kept when the radius is
  at least ``min_turn_radius``, the chord at most ``arc_chord_max_m`` (the
  neighbourhood radius) and the sweep at most pi in magnitude.

Every edge connects speed levels ``v_in -> v_out`` that do not exceed the primitive's
speed bound (``v_max`` on a line, ``arc_speed_bound(R)`` on an arc) and is weighted by
:func:`mes_bench.energy.piece.piece_free_time` (free time on the piece: the total time
is free and the cost is additive, so fixing the vertex speeds splits the optimum into
independent pieces). Edge energies of all speed-level pairs are computed at once,
vectorised, and cached on the planner per primitive geometry ``(length, bound)``.

Goal
----
The goal is one extra vertex (at rest) reached from lattice vertices by an **exact
connection** that ends at the goal position with the goal heading:

* *line then arc*: straight along the vertex heading, then the unique arc tangent to
  it that ends at the goal with the goal heading (the junction is where the vertex ray
  meets the goal's chord line, a 2 x 2 linear solve);
* *arc then line*: the unique arc from the vertex that ends on the goal's backward ray
  with the goal heading, then straight into the goal;
* *straight*: when the vertex heading equals the goal heading (to ``1e-9`` rad) and the
  goal lies on the vertex ray (to ``1e-9`` m), one line.

Connections need radius ``>= min_turn_radius``, sweep ``<= pi``, a junction inside the
region, and pass the junction at a speed level (the best one is kept). Their energies
cannot be tabulated (continuous lengths), so they are evaluated lazily: a connection is
queued with the lower bound below and priced, in batches, only when that bound reaches
the front of the queue (a lazy A*: exact because the bound never exceeds the price).

Heuristic (admissible and consistent)
-------------------------------------
Let ``kappa = min over 0 < v <= v_max of (c2 v + c4 / v)`` (``2 sqrt(c2 c4)`` if
``v* = sqrt(c4 / c2) <= v_max``, else ``c2 v_max + c4 / v_max``) and
``f(v) = c2 v^2 - kappa v + c4``, which is ``>= 0`` on ``[0, v_max]``. The integrand is
``c1 a^2 + f(v) + (c3 + kappa) v`` and, by ``x^2 + y^2 >= 2 x y``,
``c1 a^2 + f(v) >= 2 sqrt(c1 f(v)) |dv/dt|``. So any motion of length ``L`` from speed
``v_1`` to ``v_2`` costs at least ``(c3 + kappa) L + |Phi(v_1) - Phi(v_2)|`` with
``Phi(v) = integral_0^v 2 sqrt(c1 f(s)) ds`` (the least energy, beyond
``(c3 + kappa) L``, of slowing from ``v`` to rest; tabulated at the speed levels by
adaptive quadrature). The heuristic of a vertex with pose ``p`` and speed ``v`` is

    h = (c3 + kappa) D(p) + Phi(v),

where ``D(p)`` is the **Dubins distance** from ``p`` to the goal pose with radius
``min_turn_radius`` (:func:`~mes_bench.paths.dubins.dubins_length`; at least the Euclidean distance). Every
edge is a forward path with curvature ``<= 1 / min_turn_radius``, so an edge of length
``L`` from pose ``p`` to ``q`` followed by a shortest path from ``q`` is such a path
from ``p`` to the goal: ``D(p) <= L + D(q)``. Hence, for an edge from ``(p, v_1)`` to
``(q, v_2)``, ``h(p, v_1) - h(q, v_2) <= (c3 + kappa) L + Phi(v_1) - Phi(v_2) <=
E(edge)``: ``h`` is **consistent**, and with ``h(goal) = 0`` **admissible**, so A*
returns the cheapest path of the graph (the tests compare it with plain Dijkstra).
``D`` and ``Phi`` are scaled by ``1 - 1e-9`` against round-off. The lower bound
``(c3 + kappa) (L_1 + L_2) + Phi(v)`` is the queue key of a goal connection.

What is approximated, precisely
-------------------------------
* The path is restricted to the lattice (grid positions, Pythagorean headings, chords
  up to ``arc_chord_max_m``, vertices inside the region) plus one exact goal
  connection; the pieces may bulge outside the region, the vertices may not.
* Vertex speeds, and the junction speed of the goal connection, are restricted to the
  speed levels; each piece's profile between them is the exact free-time optimum. So
  the energy is that of a feasible profile on the returned path: an **upper bound** on
  the path's own optimum (the straight segment start -> goal is one edge rest to rest,
  hence exactly :func:`mes_bench.energy.analytic.line_profile`).
* Nothing is approximated geometrically: the pieces start at the start pose, are
  continuous in position and heading (floating-point round-off, ``< 1e-9`` m and rad on
  any segment of a few hundred metres) and end at the goal position with the goal
  heading to the same round-off (``1e-9`` rad when the straight connection is used).

Work
----
Bounded by the region: ``n_states = cells * n_headings * (n_speeds + 1)`` with
``cells = (W / grid_m + 1) (H / grid_m + 1)`` for a region ``W x H`` (refused above
``max_states``); each vertex is expanded at most once and relaxes at most
``P_k * (n_speeds + 1)`` edges, ``P_k`` the arcs of its heading (51 to 80 at the
defaults, 1,216 in all) plus one line per grid point on its ray, and queues at most
three goal connections. At the defaults (``grid_m`` 0.25 m, 20 headings, 4 speed
levels, chords up to 3 m, margin 2 m) an 8 m straight segment has 83,300 states,
expands 158 and relaxes 47,000 edges; a 90-degree turn over 6 m expands 491; a U-turn
into the lane 3 m to the left expands 265; arriving reversed 8 m ahead expands 11,106
and relaxes 2.0 million edges (15 m ahead: 30,598 and 5.3 million). :class:`LatticeSearch`
reports these counts for every search (``benchmarks/test_bench_planners.py`` times them).
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np
from scipy.integrate import quad

from mes_bench.energy.model import EnergyModel
from mes_bench.energy.path import arc_speed_bound
from mes_bench.energy.piece import piece_free_time, piece_profile
from mes_bench.energy.profile import Profile
from mes_bench.paths.dubins import dubins_length
from mes_bench.paths.geometry import TWO_PI, Arc, Line, PathPlan, Pose, wrap_angle

#: Angle (rad) and distance (m) below which the goal counts as straight ahead of a vertex.
STRAIGHT_TOL = 1e-9
#: Goal connections priced together when the cheapest one reaches the front of the queue.
_BATCH = 64
#: Largest hypotenuse searched for Pythagorean triples (bounds ``n_headings``).
_MAX_HYPOTENUSE = 2000


# -- headings -------------------------------------------------------------------------------


def _triples(c_max: int) -> list[tuple[int, int, int]]:
    """Primitive Pythagorean triples ``(a, b, c)`` with ``c <= c_max`` (Euclid's formula)."""
    out = []
    m = 2
    while m * m + 1 <= c_max:
        for n in range(1, m):
            c = m * m + n * n
            if c <= c_max and (m - n) % 2 == 1 and math.gcd(m, n) == 1:
                out.append((m * m - n * n, 2 * m * n, c))
        m += 1
    return sorted(out, key=lambda t: (t[2], t[0]))


def heading_counts(limit: int = 100) -> list[int]:
    """The valid ``n_headings`` up to ``limit``: ``4 + 8 t`` for ``t`` triples of smallest hypotenuse."""
    hyps = sorted({c for _, _, c in _triples(_MAX_HYPOTENUSE)})
    counts = [4]
    for c in hyps:
        n = 4 + 8 * len(_triples(c))
        if n > limit:
            break
        counts.append(n)
    return counts


def _reduce(x: int, y: int) -> tuple[int, int]:
    g = math.gcd(x, y)
    return x // g, y // g


@dataclass(frozen=True)
class _Headings:
    """Heading set: integer directions ``(K, 2)``, hypotenuses, half-angle Gaussian integers, angles."""

    direction: np.ndarray
    hypotenuse: np.ndarray
    half: np.ndarray
    theta: np.ndarray

    @classmethod
    def build(cls, n_headings: int) -> "_Headings":
        valid = heading_counts(max(n_headings, 4))
        if n_headings not in valid:
            raise ValueError(f"n_headings must be one of {valid} (Pythagorean heading sets), got {n_headings}")
        n_triples = (n_headings - 4) // 8
        quadrant = [(1, 0, 1)]
        for a, b, c in _triples(_MAX_HYPOTENUSE)[:n_triples]:
            quadrant += [(a, b, c), (b, a, c)]
        dirs = []
        for x, y, c in quadrant:
            for _ in range(4):
                dirs.append((x, y, c))
                x, y = -y, x
        dirs.sort(key=lambda d: math.atan2(d[1], d[0]) % TWO_PI)
        direction = np.array([(x, y) for x, y, _ in dirs], dtype=np.int64)
        hyp = np.array([c for *_, c in dirs], dtype=np.int64)
        # z = (c + x) + i y has arg z = theta / 2 (half-angle formula); theta = pi: z = i
        half = np.array([(0, 1) if (x, y) == (-c, 0) else _reduce(c + x, y) for x, y, c in dirs], dtype=np.int64)
        theta = np.arctan2(direction[:, 1], direction[:, 0]) % TWO_PI
        return cls(direction, hyp, half, theta)

    def __len__(self) -> int:
        return len(self.theta)


# -- primitives -------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Primitives:
    """Primitives of one heading, translated to the origin: integer end offsets and geometry.

    ``kind`` is 0 for a line, 1 for an arc; ``sweep`` (rad, signed) and ``radius`` (m)
    are 0 for lines.
    """

    di: np.ndarray
    dj: np.ndarray
    end_heading: np.ndarray
    kind: np.ndarray
    length: np.ndarray
    bound: np.ndarray
    sweep: np.ndarray
    radius: np.ndarray

    @classmethod
    def concat(cls, parts: list["_Primitives"]) -> "_Primitives":
        return cls(*(np.concatenate([getattr(p, f) for p in parts]) for f in cls.__dataclass_fields__))


def _arc_primitives(hd: _Headings, k: int, grid_m: float, r_min: float, chord_max: float, bound_of) -> _Primitives:
    """All arcs from heading ``k`` at the origin that end on a grid point (module docstring)."""
    da, za = hd.direction[k], hd.half[k]
    rows = []
    for b in range(len(hd)):
        if b == k:
            continue
        db, zb = hd.direction[b], hd.half[b]
        cross = int(da[0] * db[1] - da[1] * db[0])
        sweep_left = float((hd.theta[b] - hd.theta[k]) % TWO_PI)
        cx, cy = _reduce(int(za[0] * zb[0] - za[1] * zb[1]), int(za[0] * zb[1] + za[1] * zb[0]))
        mid = hd.theta[k] + sweep_left / 2
        sign = 1 if cx * math.cos(mid) + cy * math.sin(mid) > 0 else -1
        turns = []
        if cross >= 0:  # left turn of at most pi (exactly pi when db = -da)
            turns.append((sign, sweep_left if cross > 0 else math.pi))
        if cross <= 0:  # right turn of at most pi
            turns.append((-sign, sweep_left - TWO_PI if cross < 0 else -math.pi))
        base = math.hypot(cx, cy) * grid_m
        for side, sweep in turns:
            for mult in range(1, int(chord_max / base + 1e-9) + 1):
                radius = mult * base / (2 * math.sin(abs(sweep) / 2))
                if radius >= r_min * (1 - 1e-12):
                    rows.append((side * mult * cx, side * mult * cy, b, radius * abs(sweep), sweep, radius))
    r = np.array(rows, dtype=float).reshape(-1, 6)
    radius = r[:, 5]
    return _Primitives(r[:, 0].astype(np.int64), r[:, 1].astype(np.int64), r[:, 2].astype(np.int64),
                       np.ones(len(r), dtype=np.int8), r[:, 3], bound_of(radius), r[:, 4], radius)


def _line_primitives(hd: _Headings, k: int, grid_m: float, n_max: int, v_max: float) -> _Primitives:
    """Lines from heading ``k`` at the origin to the first ``n_max`` grid points on its ray."""
    n = np.arange(1, n_max + 1, dtype=np.int64)
    z = np.zeros(n_max)
    return _Primitives(n * hd.direction[k, 0], n * hd.direction[k, 1], np.full(n_max, k, dtype=np.int64),
                       np.zeros(n_max, dtype=np.int8), n * hd.hypotenuse[k] * grid_m, np.full(n_max, v_max), z, z)


# -- heuristic ------------------------------------------------------------------------------


def lower_bound_terms(model: EnergyModel, speeds: np.ndarray) -> tuple[float, np.ndarray]:
    """``(c3 + kappa, Phi(speeds))`` of the admissible heuristic (module docstring).

    Parameters
    ----------
    model
        The energy model.
    speeds
        Speeds (m/s) in ``[0, v_max]``.

    Returns
    -------
    tuple
        The energy per metre ``c3 + kappa`` (J/m) and ``Phi`` at ``speeds`` (J), scaled
        by ``1 - 1e-9``.
    """
    c1, c2, c4, vmax = model.c1, model.c2, model.c4, model.v_max
    if c2 > 0 and math.sqrt(c4 / c2) <= vmax:
        kappa = 2 * math.sqrt(c2 * c4)
    else:
        kappa = c2 * vmax + c4 / vmax

    def integrand(s):
        return 2 * math.sqrt(c1 * max(c2 * s * s - kappa * s + c4, 0.0))

    phi = np.array([quad(integrand, 0.0, float(v), epsabs=1e-13, epsrel=1e-12, limit=200)[0] if v > 0 else 0.0
                    for v in np.asarray(speeds, dtype=float)])
    return model.c3 + kappa, phi * (1 - 1e-9)


# -- search result ------------------------------------------------------------------------------


@dataclass(frozen=True)
class PieceRun:
    """One piece of the result with the speeds it is entered and left at.

    Attributes
    ----------
    piece
        The :class:`~mes_bench.paths.geometry.Line` or :class:`~mes_bench.paths.geometry.Arc`.
    v_in, v_out
        Entry and exit speeds (m/s, speed levels).
    bound
        The piece's speed bound (m/s).
    energy_j
        Energy of its free-time profile between ``v_in`` and ``v_out`` (J).
    """

    piece: Line | Arc
    v_in: float
    v_out: float
    bound: float
    energy_j: float


@dataclass(frozen=True)
class LatticeSearch:
    """Outcome of one A* (or Dijkstra) search on the lattice.

    Attributes
    ----------
    energy_j
        Energy of the cheapest path of the graph (J).
    runs
        Its pieces with their speeds, in order.
    n_states
        Lattice vertices in the region (positions x headings x speed levels).
    expanded
        Vertices expanded.
    relaxed
        Edges relaxed (primitive x target speed pairs with a finite energy).
    priced
        Goal connections whose energy was computed.
    """

    energy_j: float
    runs: tuple[PieceRun, ...]
    n_states: int
    expanded: int
    relaxed: int
    priced: int


# -- the planner ------------------------------------------------------------------------------


class LatticePlanner:
    """Pose-velocity lattice with line and arc primitives, searched with A* (module docstring).

    Parameters
    ----------
    energy
        The energy model (constants and ``v_max``); ``c4`` must be positive.
    min_turn_radius
        Smallest arc radius, m.
    max_lateral_accel
        Lateral-acceleration limit, m/s^2: speed bound ``min(v_max, sqrt(a_lat R))`` on an arc.
    grid_m
        Grid spacing, m (default 0.25).
    n_headings
        Number of headings, one of :func:`heading_counts` (default 20).
    n_speeds
        Positive speed levels, evenly spaced up to ``v_max`` (default 4; level 0 is added).
    arc_chord_max_m
        Neighbourhood radius: longest arc chord, m (default 3.0). Lines may have any length.
    region_margin_m
        The region is the bounding box of start and goal grown by this, m (default 2.0).
    max_states
        Largest lattice (vertices) a search may build; a larger region raises
        ``ValueError`` (default 5,000,000: about 200 MB of search arrays).
    """

    name = "lattice"
    version = "1"
    #: Energy engines it prices segments with (it is built on the closed forms).
    engines = ("analytic",)
    #: The shortest path it may return between two poses is at least this long
    #: (:mod:`mes_bench.routes.bounds`): what the route oracle's admissible bounds use.
    length_bound = "dubins"
    #: Seconds per planned segment: 0.34 s measured on random segments of ``r10x20_m3`` on the README's
    #: machine (2026-12-24), with margin.
    segment_s = 1.0

    def __init__(self, energy: EnergyModel, min_turn_radius: float, max_lateral_accel: float, *,
                 grid_m: float = 0.25, n_headings: int = 20, n_speeds: int = 4, arc_chord_max_m: float = 3.0,
                 region_margin_m: float = 2.0, max_states: int = 5_000_000):
        for label, value in (("min_turn_radius", min_turn_radius), ("max_lateral_accel", max_lateral_accel),
                             ("grid_m", grid_m), ("arc_chord_max_m", arc_chord_max_m)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{label} must be a positive finite number, got {value!r}")
        if not (isinstance(region_margin_m, (int, float)) and math.isfinite(region_margin_m) and region_margin_m >= 0):
            raise ValueError(f"region_margin_m must be a finite number >= 0, got {region_margin_m!r}")
        for label, value in (("n_speeds", n_speeds), ("max_states", max_states)):
            if not (isinstance(value, int) and value >= 1):
                raise ValueError(f"{label} must be an integer >= 1, got {value!r}")
        if energy.c4 == 0.0:
            raise ValueError("the lattice planner needs c4 > 0: with c4 = 0 the free-time energy has no finite "
                             "optimum (it decreases towards c3 L as the motion is slowed without bound)")
        self.energy = energy
        self.min_turn_radius = float(min_turn_radius)
        self.max_lateral_accel = float(max_lateral_accel)
        self.grid_m = float(grid_m)
        self.n_headings = int(n_headings)
        self.n_speeds = n_speeds
        self.arc_chord_max_m = float(arc_chord_max_m)
        self.region_margin_m = float(region_margin_m)
        self.max_states = max_states
        self.headings = _Headings.build(self.n_headings)
        self.speeds = energy.v_max * np.arange(n_speeds + 1) / n_speeds
        self._coef, self._phi = lower_bound_terms(energy, self.speeds)
        self._arcs = [_arc_primitives(self.headings, k, self.grid_m, self.min_turn_radius, self.arc_chord_max_m,
                                      self._arc_bound) for k in range(len(self.headings))]
        self._energy_cache: dict[tuple[float, float], np.ndarray] = {}

    def warmup(self) -> None:
        """Load (or compile) the compiled kernels with one throwaway segment, outside any timed solve;
        nothing is memoised or counted."""
        self.batch(np.array([[0.0, 0.0, 0.0]]), np.array([[1.0, 0.5, 0.3]]))

    def cache_key(self) -> dict:
        """Everything the results depend on."""
        return {"planner": self.name, "version": self.version, "energy": self.energy.as_dict(),
                "min_turn_radius": self.min_turn_radius, "max_lateral_accel": self.max_lateral_accel,
                "grid_m": self.grid_m, "n_headings": self.n_headings, "n_speeds": self.n_speeds,
                "arc_chord_max_m": self.arc_chord_max_m, "region_margin_m": self.region_margin_m}

    def _arc_bound(self, radius_m):
        """Speed bound (m/s) on arcs of radius ``radius_m``."""
        return arc_speed_bound(radius_m, self.energy.v_max, self.max_lateral_accel)

    # -- edge energies ----------------------------------------------------------------------

    def edge_energies(self, length: np.ndarray, bound: np.ndarray) -> np.ndarray:
        """Energies ``(n, S + 1, S + 1)`` of primitives for every pair of speed levels (cached).

        Parameters
        ----------
        length, bound
            ``(n,)`` primitive lengths (m) and speed bounds (m/s).

        Returns
        -------
        numpy.ndarray
            ``E[p, s_in, s_out]`` in J, ``inf`` where a level exceeds the bound.
        """
        S1 = len(self.speeds)
        keys = [(round(float(L), 12), round(float(u), 12)) for L, u in zip(length, bound)]
        missing = sorted({k for k in keys if k not in self._energy_cache})
        if missing:
            L = np.repeat([k[0] for k in missing], S1 * S1)
            u = np.repeat([k[1] for k in missing], S1 * S1)
            vin = np.tile(np.repeat(self.speeds, S1), len(missing))
            vout = np.tile(np.tile(self.speeds, S1), len(missing))
            E = piece_free_time(self.energy, L, vin, vout, u)["energy"].reshape(len(missing), S1, S1)
            self._energy_cache.update(zip(missing, E))
        if not keys:
            return np.zeros((0, S1, S1))
        return np.stack([self._energy_cache[k] for k in keys])

    # -- search ------------------------------------------------------------------------------

    def search(self, start: Pose, goal: Pose, *, heuristic: bool = True) -> LatticeSearch:
        """Cheapest lattice path from ``start`` to ``goal``, both at rest.

        Parameters
        ----------
        start, goal
            Poses (m, m, rad).
        heuristic
            ``True``: A* with the admissible heuristic; ``False``: plain Dijkstra on the
            same graph (goal connections priced as soon as their vertex is expanded).

        Returns
        -------
        LatticeSearch
            The cheapest path's energy and pieces (with their speeds) and the work done.

        Raises
        ------
        ValueError
            If the goal pose equals the start pose, the lattice would exceed
            ``max_states``, or no lattice path reaches the goal.
        """
        start, goal = Pose(*map(float, start)), Pose(*map(float, goal))
        cs, sn = math.cos(start.theta), math.sin(start.theta)
        dx, dy = goal.x - start.x, goal.y - start.y
        gx, gy = cs * dx + sn * dy, -sn * dx + cs * dy
        gth = float(wrap_angle(goal.theta - start.theta))
        if math.hypot(gx, gy) <= STRAIGHT_TOL and abs(gth) <= STRAIGHT_TOL:
            raise ValueError(f"goal {goal} equals start {start}: nothing to plan")
        step, hd, S1 = self.grid_m, self.headings, len(self.speeds)
        K = len(hd)
        margin = self.region_margin_m
        i0, i1 = math.floor((min(0.0, gx) - margin) / step), math.ceil((max(0.0, gx) + margin) / step)
        j0, j1 = math.floor((min(0.0, gy) - margin) / step), math.ceil((max(0.0, gy) + margin) / step)
        nx, ny = i1 - i0 + 1, j1 - j0 + 1
        n_cells = nx * ny
        n_states = n_cells * K * S1
        if n_states > self.max_states:
            raise ValueError(f"the lattice for {start} -> {goal} would have {n_states} states (> max_states "
                             f"{self.max_states}); use a coarser grid_m, fewer headings or speed levels")
        tables = self._tables(nx, ny)

        # per-cell positions (start frame) and the heuristic
        ci, cj = np.divmod(np.arange(n_cells), ny)
        px, py = (ci + i0) * step, (cj + j0) * step
        conn = _goal_connections(px, py, hd.theta, (gx, gy, gth), (i0 * step, i1 * step, j0 * step, j1 * step),
                                 self.min_turn_radius, self.energy.v_max, self._arc_bound)
        if heuristic:  # per (cell, heading) pose; scaled against round-off of the closed forms
            h_pose = self._coef * (1 - 1e-9) * dubins_length(px[:, None], py[:, None], hd.theta[None, :],
                                                               (gx, gy, gth), self.min_turn_radius).reshape(-1)
            phi = self._phi
        else:
            h_pose, phi = np.zeros(n_cells * K), np.zeros(S1)

        g = np.full(n_states, np.inf)
        closed = np.zeros(n_states, dtype=bool)
        parent = np.full(n_states, -1, dtype=np.int64)
        via = np.full(n_states, -1, dtype=np.int64)  # primitive index in the parent's heading table
        cell0 = (0 - i0) * ny + (0 - j0)
        s0 = (cell0 * K + 0) * S1 + 0
        g[s0] = 0.0
        heap: list[tuple[float, int]] = [(float(h_pose[cell0 * K]), s0)]
        cand: list[tuple[float, int, int]] = []  # (lower bound, state, connection type)
        best = math.inf
        best_from: tuple[int, int, int] | None = None  # (state, type, junction level)
        expanded = relaxed = priced = 0
        levels = np.arange(S1)
        while heap or cand:
            if cand and (not heap or cand[0][0] < heap[0][0]) and cand[0][0] < best:
                batch = [heapq.heappop(cand) for _ in range(min(_BATCH, len(cand)))]
                cost, junction = self._price(batch, conn, K)
                priced += len(batch)
                for (_, st, typ), c, m in zip(batch, cost, junction):
                    if g[st] + c < best:
                        best, best_from = g[st] + c, (st, typ, int(m))
                continue
            if not heap or heap[0][0] >= best:
                break
            _, st = heapq.heappop(heap)
            if closed[st]:
                continue
            closed[st] = True
            expanded += 1
            g0 = g[st]
            cell, rest = divmod(st, K * S1)
            k, s = divmod(rest, S1)
            # goal connections of this vertex, queued with their lower bound
            pose = cell * K + k
            for typ in range(3):
                if conn["ok"][typ, pose] and self.speeds[s] <= conn["first_bound"][typ, pose] * (1 + 1e-12):
                    key = g0 + ((self._coef * conn["length"][typ, pose] + self._phi[s]) if heuristic else 0.0)
                    heapq.heappush(cand, (key, st, typ))
            # lattice edges (an unsigned view tests 0 <= i < n in one comparison)
            tb = tables[k]
            a, b = divmod(cell, ny)
            ok = np.flatnonzero(((a + tb.prims.di).view(np.uint64) < nx) & ((b + tb.prims.dj).view(np.uint64) < ny))
            if not len(ok):
                continue
            cost = g0 + tb.by_speed[s][ok]
            target = (cell * K * S1 + tb.shift[ok])[:, None] + levels
            better = (cost < g[target]) & ~closed[target]
            rows, cols = np.nonzero(better)
            relaxed += int(np.isfinite(cost).sum())
            if not len(rows):
                continue
            t, c = target[rows, cols], cost[rows, cols]
            g[t], parent[t], via[t] = c, st, ok[rows]
            f = c + h_pose[t // S1] + phi[cols]
            for fi, ti in zip(f.tolist(), t.tolist()):
                heapq.heappush(heap, (fi, ti))
        if best_from is None:
            raise ValueError(f"no lattice path from {start} to {goal} within the region (margin "
                             f"{self.region_margin_m} m); a larger region_margin_m or finer lattice may reach it")
        runs = self._reconstruct(start, best_from, parent, via, tables, conn, px, py, gth, K, S1)
        return LatticeSearch(float(best), runs, n_states, expanded, relaxed, priced)

    def _tables(self, nx: int, ny: int) -> list:
        """Per heading: arcs and the lines that fit the region, with their edge energies."""
        hd = self.headings
        K, S1 = len(hd), len(self.speeds)
        out = []
        for k in range(len(hd)):
            dx, dy = abs(int(hd.direction[k, 0])), abs(int(hd.direction[k, 1]))
            n_max = min((nx - 1) // dx if dx else nx, (ny - 1) // dy if dy else ny)
            prims = _Primitives.concat([self._arcs[k], _line_primitives(hd, k, self.grid_m, n_max,
                                                                        self.energy.v_max)])
            energy = self.edge_energies(prims.length, prims.bound)
            shift = ((prims.di * ny + prims.dj) * K + prims.end_heading) * S1
            out.append(_Table(prims, energy, np.ascontiguousarray(energy.transpose(1, 0, 2)), shift))
        return out

    def _price(self, batch, conn, K):
        """Energies (J) and best junction levels of a batch of queued goal connections."""
        S1 = len(self.speeds)
        n = len(batch)
        L1, u1, L2, u2, vin = (np.empty(n) for _ in range(5))
        for r, (_, st, typ) in enumerate(batch):
            cell, rest = divmod(st, K * S1)
            pose = cell * K + rest // S1
            L1[r], u1[r] = conn["first_length"][typ, pose], conn["first_bound"][typ, pose]
            L2[r], u2[r] = conn["second_length"][typ, pose], conn["second_bound"][typ, pose]
            vin[r] = self.speeds[rest % S1]
        vm = np.tile(self.speeds, n)
        first = piece_free_time(self.energy, np.repeat(L1, S1), np.repeat(vin, S1), vm, np.repeat(u1, S1))
        second = piece_free_time(self.energy, np.repeat(L2, S1), vm, 0.0, np.repeat(u2, S1))
        total = (first["energy"] + second["energy"]).reshape(n, S1)
        m = np.argmin(total, axis=1)
        return total[np.arange(n), m], m

    def _reconstruct(self, start, best_from, parent, via, tables, conn, px, py, gth, K, S1):
        """The pieces of the cheapest path, in the world frame, with their speeds."""
        hd = self.headings
        cs, sn = math.cos(start.theta), math.sin(start.theta)

        def world(x, y, th):  # start frame -> world, heading wrapped to (-pi, pi]
            x, y = float(x), float(y)
            return Pose(start.x + cs * x - sn * y, start.y + sn * x + cs * y, float(wrap_angle(start.theta + th)))

        # the goal connection, then the lattice edges back to the start
        st, typ, m = best_from
        cell, rest = divmod(st, K * S1)
        k, s = divmod(rest, S1)
        c = {key: float(conn[key][typ, cell * K + k]) for key in conn}
        v0, vm = float(self.speeds[s]), float(self.speeds[m])
        p = world(px[cell], py[cell], hd.theta[k])
        if typ == 0:  # straight
            tail = [(Line(p, c["first_length"]), c["first_bound"], v0, 0.0)]
        elif typ == 1:  # line then arc
            tail = [(Line(p, c["first_length"]), c["first_bound"], v0, vm),
                    (Arc(world(c["jx"], c["jy"], hd.theta[k]), c["radius"], c["sweep"]), c["second_bound"], vm, 0.0)]
        else:  # arc then line
            tail = [(Arc(p, c["radius"], c["sweep"]), c["first_bound"], v0, vm),
                    (Line(world(c["jx"], c["jy"], gth), c["second_length"]), c["second_bound"], vm, 0.0)]
        runs = [PieceRun(piece, a, b, u, float(piece_free_time(self.energy, piece.length, a, b, u)["energy"][0]))
                for piece, u, a, b in tail if piece.length > 0]
        child = st
        while parent[child] >= 0:
            par = int(parent[child])
            cell, rest = divmod(par, K * S1)
            k, s = divmod(rest, S1)
            tb, q, s_out = tables[k], int(via[child]), child % S1
            pr = tb.prims
            p = world(px[cell], py[cell], hd.theta[k])
            piece = Line(p, float(pr.length[q])) if pr.kind[q] == 0 else Arc(p, float(pr.radius[q]), float(pr.sweep[q]))
            runs.insert(0, PieceRun(piece, float(self.speeds[s]), float(self.speeds[s_out]), float(pr.bound[q]),
                                    float(tb.energy[q, s, s_out])))
            child = par
        return tuple(runs)

    # -- planner interface ----------------------------------------------------------------------

    def plan(self, start: Pose, goal: Pose) -> PathPlan:
        """The cheapest lattice path from ``start`` to ``goal`` with its velocity profile.

        ``energy_j`` is the search's path energy; the profile concatenates each edge's
        free-time optimum between its vertex speeds. Consecutive collinear lines (a
        straight run crossing several vertices) are reported as one
        :class:`~mes_bench.paths.geometry.Line`, with one profile boundary at its end.

        Raises
        ------
        ValueError
            As :meth:`search`.
        """
        start, goal = Pose(*map(float, start)), Pose(*map(float, goal))
        res = self.search(start, goal)
        pieces: list[Line | Arc] = []
        phases, boundaries = [], []
        t = 0.0
        for run in res.runs:
            prof = piece_profile(self.energy, run.piece.length, run.v_in, run.v_out, run.bound)
            phases.extend(prof.phases)
            t += prof.duration_s
            prev = pieces[-1] if pieces else None
            if (isinstance(run.piece, Line) and isinstance(prev, Line) and run.piece.start.theta == prev.start.theta
                    and math.hypot(prev.end.x - run.piece.start.x, prev.end.y - run.piece.start.y) <= STRAIGHT_TOL):
                pieces[-1], boundaries[-1] = Line(prev.start, prev.length + run.piece.length), t
            else:
                pieces.append(run.piece)
                boundaries.append(t)
        length = float(sum(p.length for p in pieces))
        profile = Profile(res.energy_j, t, length, tuple(phases), tuple(boundaries))
        return PathPlan(start, goal, tuple(pieces), res.energy_j, t, profile)

    def batch(self, starts: np.ndarray, goals: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Energy (J), length (m) and duration (s) of each segment ``starts[i] -> goals[i]`` (loops :meth:`plan`)."""
        starts = np.asarray(starts, dtype=float).reshape(-1, 3)
        goals = np.asarray(goals, dtype=float).reshape(-1, 3)
        if len(starts) != len(goals):
            raise ValueError(f"{len(starts)} starts but {len(goals)} goals")
        plans = [self.plan(Pose(*s), Pose(*g)) for s, g in zip(starts, goals)]
        return (np.array([p.energy_j for p in plans]), np.array([p.length_m for p in plans]),
                np.array([p.duration_s for p in plans]))


@dataclass(frozen=True)
class _Table:
    """A heading's primitives in one region, for the search.

    ``energy[p, s_in, s_out]`` (J) and its copy ``by_speed[s_in, p, s_out]``; ``shift``
    is each primitive's offset in state index (``cells x headings x speeds``, row major).
    """

    prims: _Primitives
    energy: np.ndarray
    by_speed: np.ndarray
    shift: np.ndarray


def _goal_connections(px, py, theta, goal, box, r_min, v_max, bound_of) -> dict:
    """Exact connections of every (cell, heading) pose to the goal, vectorised (start frame).

    Returns arrays ``(3, cells * K)`` for the types straight (0), line-then-arc (1) and
    arc-then-line (2): ``ok``, ``length`` (total), ``first_length``/``first_bound``,
    ``second_length``/``second_bound``, ``radius``, ``sweep`` and the junction ``jx, jy``.
    """
    gx, gy, gth = goal
    x0, x1, y0, y1 = box
    P = px[:, None] * np.ones_like(theta)[None, :]
    Q = py[:, None] * np.ones_like(theta)[None, :]
    th = np.broadcast_to(theta[None, :], P.shape)
    ux, uy = np.cos(th), np.sin(th)
    dx, dy = gx - P, gy - Q
    shape = (3,) + P.shape
    out = {key: np.zeros(shape) for key in ("length", "first_length", "first_bound", "second_length",
                                            "second_bound", "radius", "sweep", "jx", "jy")}
    out["ok"] = np.zeros(shape, dtype=bool)
    # straight
    along, across = ux * dx + uy * dy, ux * dy - uy * dx
    ok = (np.abs(wrap_angle(gth - th)) <= STRAIGHT_TOL) & (np.abs(across) <= STRAIGHT_TOL) & (along > STRAIGHT_TOL)
    out["ok"][0] = ok
    out["length"][0] = out["first_length"][0] = np.where(ok, along, 0.0)
    out["first_bound"][0] = out["second_bound"][0] = v_max
    # the two turning connections share the chord direction e = u(theta + sweep_left / 2)
    sweep_left = np.mod(gth - th, TWO_PI)
    det = np.sin(sweep_left / 2)  # u(theta) x e = e x u(gth) = sin(sweep_left / 2)
    ex, ey = np.cos(th + sweep_left / 2), np.sin(th + sweep_left / 2)
    usable = det > 1e-9
    safe = np.where(usable, det, 1.0)
    gux, guy = math.cos(gth), math.sin(gth)
    for typ in (1, 2):
        if typ == 1:  # p + s u + c e = g
            s = (dx * ey - dy * ex) / safe
            c = (ux * dy - uy * dx) / safe
            jx, jy = P + s * ux, Q + s * uy
        else:  # p + c e + s u_g = g
            c = (dx * guy - dy * gux) / safe
            s = (ex * dy - ey * dx) / safe
            jx, jy = P + c * ex, Q + c * ey
        sweep = np.where(c > 0, sweep_left, sweep_left - TWO_PI)
        radius = np.abs(c) / (2 * safe)
        arc_len = radius * np.abs(sweep)
        ok = (usable & (s >= 0) & (np.abs(sweep) <= math.pi + 1e-12) & (radius >= r_min * (1 - 1e-12))
              & (jx >= x0 - 1e-9) & (jx <= x1 + 1e-9) & (jy >= y0 - 1e-9) & (jy <= y1 + 1e-9))
        u_arc = bound_of(np.where(ok, radius, r_min))
        out["ok"][typ] = ok
        out["length"][typ] = np.where(ok, s + arc_len, 0.0)
        out["radius"][typ], out["sweep"][typ] = radius, sweep
        out["jx"][typ], out["jy"][typ] = jx, jy
        if typ == 1:
            out["first_length"][typ], out["first_bound"][typ] = s, v_max
            out["second_length"][typ], out["second_bound"][typ] = arc_len, u_arc
        else:
            out["first_length"][typ], out["first_bound"][typ] = arc_len, u_arc
            out["second_length"][typ], out["second_bound"][typ] = s, v_max
    return {key: value.reshape(3, -1) for key, value in out.items()}
