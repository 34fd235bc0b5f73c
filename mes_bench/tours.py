"""Tours: the paper's heading rule turning a sensor sequence into rest-to-rest segments.

A tour of robot ``i`` visiting sensors ``s_1..s_k`` is ``k + 1`` segments
``home -> s_1 -> ... -> s_k -> home``; the robot stops at each sensor. Headings
(Papatheodorou et al., Sec. "Path construction"):

* at home, at the start: the robot's initial heading ``theta_i``;
* at ``s_j``: the direction from ``s_j`` to ``s_{j+1}``, or to home after the last;
* back home: the heading it had at ``s_k``, so the last segment is a straight line.

A segment is therefore fixed by a *triple* of nodes ``(a, b, c)``: it goes from ``a``
(with the heading toward ``b``, or ``theta_i`` if ``a`` is home) to ``b`` (with the
heading toward ``c``; the heading of ``a -> b`` if ``b`` is home). Node codes: sensors
``0..M-1``, :data:`HOME` ``= M``, :data:`NONE` ``= M + 1`` (``c`` of a segment ending
home). Triples not involving home are the same for every robot, which is what lets
action tables compute each distinct segment once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from mes_bench.paths.geometry import Pose


def home_code(n_sensors: int) -> int:
    return n_sensors


def none_code(n_sensors: int) -> int:
    return n_sensors + 1


def sequence_triples(seqs: np.ndarray, n_sensors: int) -> tuple[np.ndarray, np.ndarray]:
    """Segment triples of every sequence.

    Parameters
    ----------
    seqs
        ``(n, m_max)`` sensor indices, padded with ``-1`` after the last sensor.

    Returns
    -------
    triples
        ``(n, m_max + 1, 3)`` int array of ``(a, b, c)`` node codes.
    valid
        ``(n, m_max + 1)`` bool; segment ``j`` exists iff ``j <= k`` (``k`` sensors),
        except that the empty sequence has no segment at all.
    """
    seqs = np.ascontiguousarray(seqs, dtype=np.int64)
    n, m_max = seqs.shape
    triples = np.empty((n, m_max + 1, 3), dtype=np.int64)
    valid = np.empty((n, m_max + 1), dtype=np.bool_)
    _sequence_triples(seqs, home_code(n_sensors), none_code(n_sensors), triples, valid)
    return triples, valid


@njit(cache=True, nogil=True)
def _sequence_triples(seqs, H, NONE, triples, valid):  # pragma: no cover - compiled; tests/test_tours.py checks it
    """:func:`sequence_triples` row by row: nodes ``home, s_1..s_k, home, none, ...`` (a ``-1`` anywhere is
    ``none``, ``k`` counts the sensors), segment ``j`` the nodes ``j, j + 1, j + 2`` where ``j <= k`` and
    ``k > 0``, all ``none`` elsewhere (integers only: the numpy form's values exactly)."""
    n, m = seqs.shape
    nodes = np.empty(m + 3, dtype=np.int64)
    for r in range(n):
        k = 0
        nodes[0] = H
        for t in range(m):
            s = seqs[r, t]
            if s >= 0:
                k += 1
                nodes[1 + t] = s
            else:
                nodes[1 + t] = NONE
        nodes[m + 1] = NONE
        nodes[m + 2] = NONE
        nodes[k + 1] = H
        for j in range(m + 1):
            ok = j <= k and k > 0
            valid[r, j] = ok
            if ok:
                triples[r, j, 0], triples[r, j, 1], triples[r, j, 2] = nodes[j], nodes[j + 1], nodes[j + 2]
            else:
                triples[r, j, 0] = triples[r, j, 1] = triples[r, j, 2] = NONE


def triple_poses(triples: np.ndarray, home: np.ndarray, sensor_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start and goal poses ``(n, 3)`` of segment triples ``(n, 3)`` for one robot.

    ``home`` is the robot's start pose ``(x, y, theta)``.
    """
    M = len(sensor_xy)
    H = home_code(M)
    pos = np.vstack([sensor_xy, home[None, :2], [[np.nan, np.nan]]])  # index M+1: NONE
    a, b, c = triples[:, 0], triples[:, 1], triples[:, 2]
    pa, pb, pc = pos[a], pos[b], pos[c]
    th_ab = np.arctan2(pb[:, 1] - pa[:, 1], pb[:, 0] - pa[:, 0])
    th_bc = np.arctan2(pc[:, 1] - pb[:, 1], pc[:, 0] - pb[:, 0])
    start_th = np.where(a == H, home[2], th_ab)
    goal_th = np.where(b == H, th_ab, th_bc)
    starts = np.column_stack([pa, start_th])
    goals = np.column_stack([pb, goal_th])
    return starts, goals


def check_tour(tour, n_sensors: int, m_max: int, who: str = "a tour") -> tuple[int, ...]:
    """One robot's tour (sensor indices) as a tuple of ints; ``ValueError`` naming ``who`` unless it
    visits at most ``m_max`` distinct sensors in ``[0, n_sensors)``."""
    t = tuple(int(s) for s in tour)
    if len(t) > m_max:
        raise ValueError(f"{who}: {len(t)} sensors exceed m_max {m_max}")
    if len(set(t)) != len(t) or any(s < 0 or s >= n_sensors for s in t):
        raise ValueError(f"{who}: a tour visits distinct sensors in [0, {n_sensors}), got {list(t)}")
    return t


def route_indices(instance, robot_id: str, route: list[str], source: str = "") -> tuple[int, tuple[int, ...]]:
    """``(robot index, sensor indices)`` of a route given by ids; ``ValueError`` naming the field
    (``--robot`` or ``--route``), the instance (``source``, else its name) and what is wrong: an
    unknown robot or sensor, a sensor twice, more sensors than ``m_max``."""
    where = source or instance.name
    if robot_id not in instance.robot_ids:
        raise ValueError(f"--robot: no robot {robot_id!r} in {where} (robots: {', '.join(instance.robot_ids)})")
    unknown = [s for s in route if s not in instance.sensor_ids]
    if unknown:
        raise ValueError(f"--route: unknown sensor(s) {', '.join(unknown)} (sensors: {', '.join(instance.sensor_ids)})")
    if len(set(route)) != len(route):
        raise ValueError(f"--route: a tour visits each sensor at most once, got {','.join(route)}")
    if len(route) > instance.m_max:
        raise ValueError(f"--route: {len(route)} sensors exceed m_max = {instance.m_max} of {where}")
    index = {sid: j for j, sid in enumerate(instance.sensor_ids)}
    return instance.robot_ids.index(robot_id), tuple(index[s] for s in route)


def tour_segments(home: Pose | np.ndarray, sensor_xy: np.ndarray, sequence: list[int]) -> list[tuple[Pose, Pose]]:
    """The ``(start, goal)`` poses of each segment of one tour (empty for no sensors)."""
    seq = list(sequence)
    if not seq:
        return []
    if len(set(seq)) != len(seq):
        raise ValueError(f"a tour visits each sensor at most once, got {seq}")
    M = len(sensor_xy)
    arr = np.array([seq], dtype=np.int64)
    triples, valid = sequence_triples(arr, M)
    starts, goals = triple_poses(triples[0][valid[0]], np.asarray(home, dtype=float), sensor_xy)
    return [(Pose(*map(float, s)), Pose(*map(float, g))) for s, g in zip(starts, goals)]


def tour_plans(instance, robot_index: int, sequence: list[int], planner) -> list:
    """The planned segments (``PathPlan``) of one robot's tour."""
    return [planner.plan(s, g) for s, g in tour_segments(instance.robot_poses()[robot_index],
                                                            instance.sensor_xy(), sequence)]


def all_tour_plans(instance, sequences: dict[int, list[int]], planner) -> dict[int, list]:
    """The planned segments of several robots' tours (robot index -> sensor indices).

    Uses the planner's batched ``plan_many`` where it has one (one search for every segment;
    the plans then carry no velocity profile), else :func:`tour_plans` per robot.
    """
    if not hasattr(planner, "plan_many"):
        return {i: tour_plans(instance, i, seq, planner) for i, seq in sequences.items()}
    poses, sxy = instance.robot_poses(), instance.sensor_xy()
    segs = {i: tour_segments(poses[i], sxy, seq) for i, seq in sequences.items()}
    flat = [sg for i in segs for sg in segs[i]]
    if not flat:
        return {i: [] for i in segs}
    plans = planner.plan_many(np.array([s for s, _ in flat], dtype=float), np.array([g for _, g in flat], dtype=float))
    out, k = {}, 0
    for i in segs:
        out[i] = plans[k:k + len(segs[i])]
        k += len(segs[i])
    return out


def plan_tours(instance, routes: dict[str, list[str]], planner) -> dict[str, list]:
    """Robot id -> the planned segments of its tour, for ``routes`` (robot id -> sensor ids;
    robots without sensors are left out), through :func:`all_tour_plans`."""
    index = {s.id: j for j, s in enumerate(instance.sensors)}
    seqs = {i: [index[s] for s in routes.get(r.id, [])] for i, r in enumerate(instance.robots)}
    plans = all_tour_plans(instance, {i: q for i, q in seqs.items() if q}, planner)
    return {instance.robots[i].id: p for i, p in plans.items()}


@dataclass(frozen=True, eq=False)
class DrawnSegment:
    """A planned segment as a run stores it for drawing: its polyline and energy."""

    xy: np.ndarray
    energy_j: float

    def points(self) -> np.ndarray:
        return self.xy


def tours_to_json(tours: dict[str, list]) -> dict:
    """Planned tours (robot id -> segments with ``points()`` and ``energy_j``) as JSON-ready lists."""
    return {rid: [{"energy_j": float(p.energy_j), "xy": np.round(np.asarray(p.points(), dtype=float), 4).tolist()}
                  for p in plans] for rid, plans in tours.items()}


def tours_from_json(data: dict) -> dict[str, list[DrawnSegment]]:
    """The inverse of :func:`tours_to_json`."""
    return {rid: [DrawnSegment(np.asarray(p["xy"], dtype=float).reshape(-1, 2), float(p["energy_j"])) for p in plans]
            for rid, plans in data.items()}
