"""Random instances: uniform positions in a square, seeded, with a minimum separation."""

from __future__ import annotations

import math
import numbers

import numpy as np

from mes_bench.errors import InputError, Issue
from mes_bench.instance import (
    COMM_RANGE_MAX_M,
    COORD_LIMIT_M,
    MAX_ROBOTS,
    MAX_SENSORS,
    SCHEMA_VERSION,
    Instance,
    parse_instance,
)

#: Positions are rounded to this grid (m) so the JSON reads well.
GRID_M = 1e-3


def default_side(n_robots: int, n_sensors: int) -> float:
    """Square side (m) that keeps the point density constant: ``5 sqrt(N + M)``."""
    return 5.0 * math.sqrt(n_robots + n_sensors)


def min_separation(side: float, n_points: int) -> float:
    """Smallest distance (m) kept between any two generated points: ``0.5 side / sqrt(N + M)``."""
    return 0.5 * side / math.sqrt(n_points)


def min_side(n_points: int) -> float:
    """Smallest square side (m) for ``n_points``: the one whose separation is the 1 mm grid."""
    return 2.0 * GRID_M * math.sqrt(n_points)


def _is_int(value) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def check_arguments(n_robots: int, n_sensors: int, m_max: int, side: float | None,
                    comm_range: float | None, seed: int | None = None) -> list[Issue]:
    """Every problem with :func:`generate_instance`'s arguments, before any work.

    The loader's limits apply (at most :data:`~mes_bench.instance.MAX_ROBOTS` robots and
    :data:`~mes_bench.instance.MAX_SENSORS` sensors, coordinates up to
    :data:`~mes_bench.instance.COORD_LIMIT_M`, ``comm_range`` up to
    :data:`~mes_bench.instance.COMM_RANGE_MAX_M`), the seed is an integer >= 0, and the
    square must hold the points: ``side >= 2 mm sqrt(N + M)`` (:func:`min_side`), so that
    the separation is at least the 1 mm grid the positions are rounded to. Rejection
    sampling then places every point within a few tries.
    """
    issues = []
    valid = {}
    for flag, value, limit in (("--robots", n_robots, MAX_ROBOTS), ("--sensors", n_sensors, MAX_SENSORS),
                               ("--m-max", m_max, MAX_SENSORS)):
        if not _is_int(value):
            issues.append(Issue(flag, f"must be an integer, got {value!r}"))
        elif value < 1:
            issues.append(Issue(flag, f"must be >= 1, got {value}"))
        elif value > limit:
            issues.append(Issue(flag, f"must be at most {limit:,} (the loader's limit), got {value:,}"))
        else:
            valid[flag] = value
    counts_ok = len(valid) == 3
    if "--m-max" in valid and "--sensors" in valid and m_max > n_sensors:
        issues.append(Issue("--m-max", f"m_max {m_max} exceeds the number of sensors ({n_sensors})"))
    if counts_ok and n_robots * m_max < n_sensors:
        issues.append(Issue("--m-max", f"infeasible: {n_robots} robots x m_max {m_max} < {n_sensors} sensors"))
    if side is not None:
        if isinstance(side, bool) or not isinstance(side, numbers.Real) or not (side > 0 and math.isfinite(side)):
            issues.append(Issue("--side", f"must be a positive number of metres, got {side}"))
        elif side > COORD_LIMIT_M:
            issues.append(Issue("--side", f"must be at most {COORD_LIMIT_M:,.0f} m (coordinates are bounded), "
                                          f"got {side:g}"))
        elif counts_ok and side < min_side(n_robots + n_sensors):
            total = n_robots + n_sensors
            issues.append(Issue("--side", f"{side:g} m is too small for {total:,} points: they are kept "
                                          f"0.5 side / sqrt(N + M) apart on a {GRID_M * 1e3:g} mm grid, which "
                                          f"needs a side of at least {min_side(total):.4g} m"))
    if comm_range is not None:
        if (isinstance(comm_range, bool) or not isinstance(comm_range, numbers.Real)
                or not (comm_range > 0 and math.isfinite(comm_range))):
            issues.append(Issue("--comm-range", f"must be a positive number of metres, got {comm_range}"))
        elif comm_range > COMM_RANGE_MAX_M:
            issues.append(Issue("--comm-range", f"must be at most {COMM_RANGE_MAX_M:,.0f} m, got {comm_range:g}"))
    if seed is not None and (not _is_int(seed) or seed < 0):
        issues.append(Issue("--seed", f"must be an integer >= 0, got {seed!r}"))
    return issues


def _place_points(rng: np.random.Generator, total: int, side: float, min_sep: float,
                  max_tries: int) -> tuple[np.ndarray, int]:
    """Sequential rejection sampling; returns the points and the number of candidates drawn.

    Candidate ``k`` is the ``k``-th pair of ``rng.uniform(0, side)`` draws rounded to 1 mm;
    it is kept when ``hypot`` to every kept point is ``>= min_sep``. Candidates are drawn
    in blocks and kept points are looked up in a grid of ``min_sep`` cells (only the 3 x 3
    neighbouring cells can hold a point that close), so a candidate costs O(1) instead of
    O(kept). The decisions are those of the all-pairs test: distances are computed with
    ``math.hypot`` and, within 1e-9 relative of ``min_sep``, again with ``numpy.hypot``.
    """
    xs: list[float] = []
    ys: list[float] = []
    cells: dict[int, list[int]] = {}
    inv = 1.0 / (min_sep * (1 + 1e-9))  # cells a little wider than min_sep: round-off cannot skip one
    stride = int(side * inv) + 3
    around = [gx * stride + gy for gx in (-1, 0, 1) for gy in (-1, 0, 1)]
    near, hypot = 1e-9 * min_sep, math.hypot
    tries, limit = 0, max_tries * total
    while len(xs) < total:
        size = min(max(2 * (total - len(xs)), 256), 1 << 16)
        for px, py in np.round(rng.uniform(0.0, side, size=(size, 2)), 3).tolist():
            tries += 1
            if tries > limit:
                return np.column_stack([xs, ys]).reshape(-1, 2), tries
            cell = (int(px * inv) + 1) * stride + int(py * inv) + 1
            ok = True
            for offset in around:
                for k in cells.get(cell + offset, ()):
                    dx, dy = xs[k] - px, ys[k] - py
                    d = hypot(dx, dy)
                    if abs(d - min_sep) <= near:  # too near the threshold: numpy's hypot decides
                        d = float(np.hypot(np.array([dx]), np.array([dy]))[0])
                    if d < min_sep:
                        ok = False
                        break
                if not ok:
                    break
            if ok:
                cells.setdefault(cell, []).append(len(xs))
                xs.append(px)
                ys.append(py)
                if len(xs) == total:
                    break
    return np.column_stack([xs, ys]), tries


def generate_instance(n_robots: int, n_sensors: int, m_max: int, seed: int, *, side: float | None = None,
                      comm_range: float | None = None, name: str | None = None,
                      max_tries: int = 10_000) -> Instance:
    """A random valid instance.

    Robots and sensors are placed uniformly in ``[0, side]^2`` (rejection sampling
    keeps every pair at least ``0.5 side / sqrt(N + M)`` apart); headings are uniform
    in ``(-pi, pi]``. Coordinates are rounded to 1 mm and headings to 1e-4 rad so the
    JSON reads well; the result is validated like any instance file. The arguments are
    checked first (:func:`check_arguments`), so an impossible request fails at once.
    """
    issues = check_arguments(n_robots, n_sensors, m_max, side, comm_range, seed)
    if issues:
        raise InputError("generate arguments", issues)
    side = float(side) if side is not None else default_side(n_robots, n_sensors)
    total = n_robots + n_sensors
    min_sep = min_separation(side, total)
    pts, tries = _place_points(np.random.default_rng(seed), total, side, min_sep, max_tries)
    if len(pts) < total:
        raise InputError("generate arguments", [Issue("--side", f"cannot place {total} points "
                                                       f"{min_sep:.3g} m apart in a {side:g} m square")])
    rng = np.random.default_rng(seed)
    rng.uniform(0.0, side, size=(tries, 2))  # the candidates used, so the headings follow them in the stream
    theta = np.round(rng.uniform(-math.pi, math.pi, size=n_robots), 4)
    extra = {} if comm_range is None else {"comm_range": float(comm_range)}
    return points_instance(name or f"random_{n_robots}x{n_sensors}_m{m_max}_s{seed}", pts[:n_robots], theta,
                           pts[n_robots:], m_max, source="generated instance", **extra)


def points_instance(name: str, robot_xy: np.ndarray, theta: np.ndarray, sensor_xy: np.ndarray, m_max: int, *,
                    source: str, **fields) -> Instance:
    """A validated instance of robots ``A1..AN`` at ``robot_xy`` with headings ``theta`` and sensors
    ``T1..TM`` at ``sensor_xy`` (``fields``: further instance fields, as ``energy``, ``comm_range`` or
    ``schema_version``; ``sensor_fields``: one dict of further fields per sensor, as v2 ``data_mb``)."""
    per_sensor = fields.pop("sensor_fields", None) or [{}] * len(sensor_xy)
    data = {
        "schema_version": SCHEMA_VERSION, "name": name,
        "robots": [{"id": f"A{i + 1}", "x": float(x), "y": float(y), "theta": float(t)}
                   for i, ((x, y), t) in enumerate(zip(robot_xy, theta))],
        "sensors": [{"id": f"T{j + 1}", "x": float(x), "y": float(y), **extra}
                    for j, ((x, y), extra) in enumerate(zip(sensor_xy, per_sensor))],
        "m_max": m_max, **fields,
    }
    return parse_instance(data, source=source)
