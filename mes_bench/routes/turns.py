"""Turn surcharges: what the heading rule adds to a segment's straight-line energy, tabulated per planner.

The pair bounds (:meth:`~mes_bench.routes.sets.SetCosts.pair_bounds`) price a segment ``i -> j``
at ``E_line(|i - j|)`` whatever the headings, so they rank plans by their straight lines alone.
But turning is a large and uneven share of a plan (4-9% at the library's instances' median
interior segment): two plans a bound search finds equal can differ by more than their gap to
the optimum. The surcharges restore it, cheaply:

* An **interior segment** ``(i, j, k)`` starts at ``i`` facing ``j`` and ends at ``j`` facing
  ``k`` (:mod:`mes_bench.tours`' heading rule). A planner that prices poses, not places (the
  ``continuous`` one: Dubins words and energy-optimal profiles), is invariant under rotations
  and translations of the plane and under mirroring, so that segment's energy is a function
  ``g(L, a)`` of its length ``L = |i - j|`` and the turn ``a`` in ``[0, pi]`` between the
  directions ``i -> j`` and ``j -> k``. Its **surcharge** is ``g(L, a) - g(L, 0)``, tabulated
  on a grid (:data:`GRID_L` lengths, geometric over the instance's pair distances, times
  :data:`GRID_A` turns) and read by bilinear interpolation (on the library: median relative
  error of ``E_line + surcharge`` against the planner's energies about 0.007%, 99th percentile
  0.04%, on 20,000 near-neighbour triples; the line alone is off by a median 4-9%).
* The **first segment** leaves home facing the robot's start heading, not the first sensor: its
  surcharge is the start turn's (the turn from the start heading to the direction home ->
  first sensor, read from the same table by the reversal symmetry of rest-to-rest profiles)
  plus the arrival turn's, an approximation. The last segment is straight.

A tour's **turn-aware cost** is then its pair bounds plus its surcharges: its sensors' turns and
the start turn. It is not a bound (the surcharges are interpolated, the first segment's is
approximate); it ranks plans as their energies do, which is what a search on it needs. The table
costs :data:`GRID_L` x :data:`GRID_A` planned segments (about 25 ms with the analytic engine), so
:func:`turn_table` builds it only where the planner predicts that to fit (``segment_s``).

Node codes: sensors ``0..M-1``, robot ``r``'s home ``M + r``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from numba import njit

#: Grid of the table: lengths (geometric from the shortest to the longest pair distance) and turns
#: (uniform over [0, pi], 7.5 degrees apart). 40 x 25 was as accurate as 64 x 73 to 0.01% at the
#: median on uniform_67x200 and heavy_27x80 (docstring).
GRID_L = 40
GRID_A = 25
#: Bytes per node pair (``(M + N)^2`` of them, homes among the nodes) the table's build holds at most
#: (:func:`table_bytes`): three float64 arrays (``theta``, ``dx``, whose array becomes ``row``, and ``dy``),
#: then, once ``dy`` is freed, a one-byte mask beside the two it keeps; 25 covers either.
TABLE_BUILD_BYTES = 25
#: ... and the planner's batch of the table's ``GRID_L x GRID_A`` segments, whatever the sizes (measured
#: about 1 MiB), with a margin.
TABLE_FIXED_BYTES = 4 * 1024 ** 2
#: Seconds per node pair of the table's geometry (directions, lengths as grid rows): measured 32-75 ns on
#: this project's 2-core machine at 300-3,000 nodes (0.25 s for the whole table of clustered_334x1000,
#: where the planner's estimate alone said 0.1 s), rounded up.
PAIR_S = 1e-7
#: Planners whose segment energy depends only on the two poses' relative position (the table's premise).
POSE_PLANNERS = ("continuous",)


@dataclass(frozen=True)
class TurnTable:
    """The surcharge table of one oracle and the node geometry its kernels read (module docstring)."""

    #: ``(GRID_L, GRID_A)`` surcharges, J
    table: np.ndarray
    #: ``(GRID_L,)`` the grid's lengths, m
    lengths: np.ndarray
    #: ``(M + N, M + N)`` each pair's length as a (fractional) grid row
    row: np.ndarray
    #: ``(M + N, M + N)`` the direction of ``i -> j``, rad
    theta: np.ndarray
    #: ``(N,)`` each robot's start heading, rad
    start: np.ndarray
    #: how many segments the table planned
    planned: int

    def kernel_args(self) -> tuple:
        """``(table, row, theta, start)``, what the compiled kernels take."""
        return self.table, self.row, self.theta, self.start


def no_turns() -> tuple:
    """Placeholder kernel arguments where a kernel runs without turns (never read)."""
    return np.zeros((2, 2)), np.zeros((1, 1)), np.zeros((1, 1)), np.zeros(1)


def predicted_s(oracle) -> float:
    """Seconds predicted for the table: the planner's for its segments (``segment_s`` a segment; ``inf``
    when it cannot say) and :data:`PAIR_S` a node pair for its geometry."""
    if getattr(oracle.planner, "name", None) not in POSE_PLANNERS:
        return math.inf
    per = getattr(oracle.planner, "segment_s", None)
    if not isinstance(per, (int, float)):
        return math.inf
    return GRID_L * GRID_A * float(per) + PAIR_S * (oracle.n_robots + oracle.n_sensors) ** 2


def table_bytes(n_robots: int, n_sensors: int) -> int:
    """The most memory :func:`turn_table` holds at once for an oracle of these sizes (its node-pair arrays)."""
    return int(TABLE_BUILD_BYTES * (n_robots + n_sensors) ** 2 + TABLE_FIXED_BYTES)


def turn_table(oracle) -> TurnTable:
    """The oracle's surcharge table (built on first use and kept with the oracle).

    Raises
    ------
    ValueError
        The planner is not one whose segments depend only on relative poses (:data:`POSE_PLANNERS`).
    """
    cached = getattr(oracle, "_turn_table", None)
    if cached is not None:
        return cached
    name = getattr(oracle.planner, "name", None)
    if name not in POSE_PLANNERS:
        raise ValueError(f"turn surcharges need a planner of {', '.join(POSE_PLANNERS)}; got {name!r}")
    M, N = oracle.n_sensors, oracle.n_robots
    xy = np.vstack([oracle.sensor_xy, oracle.homes[:, :2]]).astype(float)
    # three (M + N)^2 arrays at most (TABLE_BUILD_BYTES a pair): the distances become the rows in place
    dx = xy[None, :, 0] - xy[:, None, 0]
    dy = xy[None, :, 1] - xy[:, None, 1]
    theta = np.ascontiguousarray(np.arctan2(dy, dx))
    dist = np.hypot(dx, dy, out=dx)
    del dy
    positive = dist > 0
    lo = float(np.min(dist, where=positive, initial=np.inf)) if positive.any() else 1.0
    hi = max(float(dist.max()) if positive.any() else 1.0, lo) * 1.01
    del positive
    lengths = np.geomspace(lo, hi, GRID_L)  # hi > lo: the factor 1.01
    turns = np.linspace(0.0, math.pi, GRID_A)
    L, A = np.meshgrid(lengths, turns, indexing="ij")
    goals = np.column_stack([L.ravel(), np.zeros(L.size), A.ravel()])
    energy, _, _ = oracle.planner.batch(np.zeros((L.size, 3)), goals)
    g = np.asarray(energy, dtype=float).reshape(L.shape)
    table = np.ascontiguousarray(np.maximum(g - g[:, :1], 0.0))  # a turn never pays back
    step = math.log(lengths[1] / lengths[0])
    row = np.maximum(dist, lo, out=dist)
    np.log(row, out=row)
    row -= math.log(lo)
    row /= step
    row = np.ascontiguousarray(np.clip(row, 0.0, GRID_L - 1.0, out=row))
    out = TurnTable(table, lengths, row, theta, np.ascontiguousarray(oracle.homes[:, 2], dtype=float), int(L.size))
    oracle._turn_table = out
    return out


@njit(cache=True, nogil=True, inline="always")
def _read(table, x, a):  # pragma: no cover - compiled
    """Bilinear read of ``table`` at grid row ``x`` and turn ``a`` (rad, any sign or wrap)."""
    a = abs(a)
    while a > math.pi:
        a = abs(a - 2.0 * math.pi)
    y = a * ((table.shape[1] - 1) / math.pi)
    i = min(int(x), table.shape[0] - 2)
    j = min(int(y), table.shape[1] - 2)
    fx = x - i
    fy = y - j
    return ((table[i, j] * (1.0 - fx) + table[i + 1, j] * fx) * (1.0 - fy)
            + (table[i, j + 1] * (1.0 - fx) + table[i + 1, j + 1] * fx) * fy)


@njit(cache=True, nogil=True, inline="always")
def turn(table, row, theta, i, j, k):  # pragma: no cover - compiled
    """Surcharge of the segment ``i -> j`` that ends facing ``k`` (node codes)."""
    return _read(table, row[i, j], theta[j, k] - theta[i, j])


@njit(cache=True, nogil=True, inline="always")
def start_turn(table, row, theta, start, M, r, s):  # pragma: no cover - compiled
    """Surcharge of robot ``r`` leaving home facing its start heading for sensor ``s``."""
    return _read(table, row[M + r, s], theta[M + r, s] - start[r])


@njit(cache=True, nogil=True)
def tour_surcharge(table, row, theta, start, M, r, tour, n):  # pragma: no cover - compiled
    """The surcharges of robot ``r``'s tour of ``n`` sensors ``tour[:n]``: its start turn and each sensor's turn."""
    if n == 0:
        return 0.0
    h = M + r
    c = start_turn(table, row, theta, start, M, r, tour[0])
    prev = h
    for q in range(n):
        nxt = tour[q + 1] if q + 1 < n else h
        c += turn(table, row, theta, prev, tour[q], nxt)
        prev = tour[q]
    return c
