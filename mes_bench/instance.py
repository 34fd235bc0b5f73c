"""Instance formats v1 and v2: JSON, validated with pydantic, SI units.

An instance file looks like::

    {
      "schema_version": 1,
      "name": "case1",
      "robots":  [{"id": "A1", "x": 0.0, "y": 0.0, "theta": 1.5708}, ...],
      "sensors": [{"id": "T1", "x": 4.0, "y": 9.0}, ...],
      "m_max": 2,
      "energy":  {"c1": 0.355, "c2": 0.501, "c3": 2.66, "c4": 5.03, "v_max": 1.2},
      "vehicle": {"min_turn_radius": 0.5},
      "comm_range": 15.0
    }

Rules (each violation is reported with file, field path and reason, all at once):

* unknown keys are errors, at every level; duplicate keys inside one JSON object too;
* numbers must be finite (no NaN, Infinity); integers are accepted where a float is
  expected, never the other way round, and strings are never coerced to numbers;
* ``theta`` is in radians, ``|theta| <= 2 pi`` (a guard against degrees);
* ids are non-empty strings without whitespace, ``,`` or ``-`` (``-`` joins sensor ids
  in action names, ``,`` separates them on the command line); robot ids are unique,
  sensor ids are unique; ids and the name hold no control characters and no lone
  surrogates (they must be writable as UTF-8 text);
* no two sensors closer than :data:`SAME_POINT_M`, and no sensor that close to a robot's
  start (the heading rule is undefined on a zero-length segment);
* ``1 <= m_max <= len(sensors)`` and ``len(robots) * m_max >= len(sensors)`` (else no
  plan can visit every sensor).

Every numeric field has a documented range (also in the JSON Schema):

==============================  ===================  ==========
field                           range                unit
==============================  ===================  ==========
``robots[].x, y``, sensors too  ``[-1e6, 1e6]``      m
``robots[].theta``              ``[-2 pi, 2 pi]``    rad
``energy.c1``                   ``[1e-6, 1e6]``      J s^3/m^2
``energy.c2``                   ``[0, 1e6]``         J s/m^2
``energy.c3``                   ``[0, 1e6]``         J/m
``energy.c4``                   ``[1e-6, 1e6]``      W
``energy.v_max``                ``[1e-3, 100]``      m/s
``vehicle.min_turn_radius``     ``[1e-3, 1e3]``      m
``vehicle.max_lateral_accel``   ``[1e-3, 1e3]``      m/s^2
``comm_range``                  ``(0, 1e7]``         m
``m_max``                       ``[1, 100000]``      sensors
``robots``, ``sensors``         1 to 100,000 items
v2 ``robots[].battery_j``       ``(0, 1e18]``        J
v2 ``sensors[].dwell_s``        ``[0, 1e6]``         s
v2 ``sensors[].data_mb``        ``[0, 1e7]``         MB
v2 ``download_mbps``            ``[1e-6, 1e6]``      Mbit/s
==============================  ===================  ==========

Version 2 (``"schema_version": 2``) adds battery budgets and time at the sensors, all optional:
a v1 file that uses one of them is refused with the field named; a sensor gives ``dwell_s`` or
``data_mb``, not both, and ``data_mb`` needs the instance's ``download_mbps``
(``docs/instance-format.md``).

The ranges hold any wheeled robot from a desk toy to a truck (the defaults sit near
their geometric middle) and keep every downstream quantity finite in float64: segments
are shorter than 3e6 m plus a few turning circles, no speed bound is below 1e-3 m/s
(``v_max`` and ``sqrt(max_lateral_accel R)``), so durations stay below about 3e9 s and a
segment's energy below about 1e16 J. ``tests/test_instance.py`` builds action tables at
the corners of this box and checks that every energy is finite.

The file itself is bounded before anything is parsed: a regular file (never a device,
pipe, socket or folder) of at most :data:`MAX_FILE_BYTES`, UTF-8 (a leading byte-order
mark is ignored), arrays and objects nested at most :data:`MAX_NESTING_DEPTH` deep, no
number literal longer than :data:`MAX_NUMBER_CHARS` characters. A file with many
problems lists the first :data:`MAX_ISSUES_SHOWN` of them.

``energy`` fields default individually to :data:`mes_bench.energy.DEFAULT_ENERGY`
(Pioneer 3-DX-class DC-motor constants, see :mod:`mes_bench.energy.model`);
``vehicle.min_turn_radius`` defaults to :data:`DEFAULT_MIN_TURN_RADIUS_M`.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
import reprlib
import stat
import types
import typing
import unicodedata
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, StringConstraints, ValidationError

from mes_bench.energy.model import DEFAULT_ENERGY, EnergyModel
from mes_bench.errors import InputError, InputErrors, Issue

#: The version the generators and importers write (the v2 fields are all optional; a file without them is v1).
SCHEMA_VERSION = 1
#: Every version this code reads: 1, and 2 (v1 plus battery budgets and time at the sensors).
SCHEMA_VERSIONS = (1, 2)
#: Two points closer than this (metres) are "the same point".
SAME_POINT_M = 1e-6
#: Default minimum turning radius of the car-like robot, metres (a Pioneer 3-DX-sized
#: robot driven as a car; the seed paper gives none).
DEFAULT_MIN_TURN_RADIUS_M = 0.5
#: Default lateral-acceleration limit on arcs, m/s^2 (about 0.1 g, a traction and
#: comfort limit for a small indoor robot; our choice). On an arc of radius R the speed
#: bound is ``min(v_max, sqrt(max_lateral_accel R))``: 0.71 m/s at the default 0.5 m.
DEFAULT_MAX_LATERAL_ACCEL = 1.0

# -- documented limits (see the module docstring) ---------------------------------------
#: Largest ``|x|`` or ``|y|`` of a robot or sensor, m.
COORD_LIMIT_M = 1e6
#: ``energy.c1`` range, J s^3/m^2 (must be > 0: it is the only term that penalises
#: acceleration).
C1_RANGE = (1e-6, 1e6)
#: Upper bound of ``energy.c2`` (J s/m^2), ``c3`` (J/m) and ``c4`` (W); ``c2`` and ``c3`` may be 0.
C234_MAX = 1e6
#: ``energy.c4`` range, W (must be > 0: without a cost of time the free-time optimum is not attained,
#: every segment would last forever and an optimum of 0 J could be "proved").
C4_RANGE = (1e-6, C234_MAX)
#: ``energy.v_max`` range, m/s.
V_MAX_RANGE_M_S = (1e-3, 100.0)
#: ``vehicle.min_turn_radius`` range, m.
TURN_RADIUS_RANGE_M = (1e-3, 1e3)
#: ``vehicle.max_lateral_accel`` range, m/s^2.
LATERAL_ACCEL_RANGE_M_S2 = (1e-3, 1e3)
#: Largest ``comm_range``, m (beyond the diagonal of the coordinate box: everyone talks).
COMM_RANGE_MAX_M = 1e7
#: v2: ``robots[].battery_j`` range, J (above 0; the top is far beyond any tour of the coordinate box).
BATTERY_MAX_J = 1e18
#: v2: ``sensors[].dwell_s`` range, s (0 to about 11.6 days).
DWELL_MAX_S = 1e6
#: v2: ``sensors[].data_mb`` range, MB (0 to 10 TB).
DATA_MAX_MB = 1e7
#: v2: ``download_mbps`` range, Mbit/s.
RATE_RANGE_MBPS = (1e-6, 1e6)
#: Most robots and most sensors in one instance (also the largest ``m_max``).
MAX_ROBOTS = 100_000
MAX_SENSORS = 100_000
#: Largest instance file read, bytes (64 MiB; 100,000 sensors take about 6 MB).
MAX_FILE_BYTES = 64 * 1024 * 1024
#: Deepest nesting of JSON arrays and objects (an instance needs 3).
MAX_NESTING_DEPTH = 64
#: Longest number literal, characters (a float64 needs at most 24).
MAX_NUMBER_CHARS = 100
#: At most this many issues are listed per file; the rest are counted.
MAX_ISSUES_SHOWN = 100

_ID_PATTERN = r"^[^\s,\-]+$"


def _printable(text: str) -> str:
    """Reject control characters (invisible or harmful in reports, CSV and terminals).

    Lone surrogates never get here: pydantic refuses them as ``string_unicode``.
    """
    if text.isprintable():  # fast path: control characters are never printable
        return text
    for ch in text:
        if unicodedata.category(ch) == "Cc":
            raise ValueError(f"holds the control character \\u{ord(ch):04x}")
    return text


Id = Annotated[str, StringConstraints(min_length=1, max_length=64, pattern=_ID_PATTERN),
               AfterValidator(_printable)]
Coordinate = Annotated[float, Field(ge=-COORD_LIMIT_M, le=COORD_LIMIT_M, description="m")]


class _Strict(BaseModel):
    model_config = ConfigDict(strict=True, extra="forbid", allow_inf_nan=False, frozen=True)


class Robot(_Strict):
    """A robot's start pose: position (m) and heading (rad, counter-clockwise from +x); v2: the most
    energy one tour may use (``battery_j``, J; absent: unlimited)."""

    id: Id
    x: Coordinate
    y: Coordinate
    theta: Annotated[float, Field(ge=-2 * math.pi, le=2 * math.pi, description="rad")]
    battery_j: Annotated[float, Field(gt=0, le=BATTERY_MAX_J, description="J")] | None = None


class Sensor(_Strict):
    """A wireless sensor node at a fixed position (m); v2: the time a robot stops there, given as
    ``dwell_s`` (s) or as the data to download, ``data_mb`` (MB, at the instance's ``download_mbps``)."""

    id: Id
    x: Coordinate
    y: Coordinate
    dwell_s: Annotated[float, Field(ge=0, le=DWELL_MAX_S, description="s")] | None = None
    data_mb: Annotated[float, Field(ge=0, le=DATA_MAX_MB, description="MB")] | None = None


class EnergyParams(_Strict):
    """Constants of ``E = integral (c1 a^2 + c2 v^2 + c3 v + c4) dt`` and the speed bound."""

    c1: Annotated[float, Field(ge=C1_RANGE[0], le=C1_RANGE[1], description="J s^3/m^2")] = DEFAULT_ENERGY.c1
    c2: Annotated[float, Field(ge=0, le=C234_MAX, description="J s/m^2")] = DEFAULT_ENERGY.c2
    c3: Annotated[float, Field(ge=0, le=C234_MAX, description="J/m")] = DEFAULT_ENERGY.c3
    c4: Annotated[float, Field(ge=C4_RANGE[0], le=C4_RANGE[1], description="W")] = DEFAULT_ENERGY.c4
    v_max: Annotated[float, Field(ge=V_MAX_RANGE_M_S[0], le=V_MAX_RANGE_M_S[1],
                                  description="m/s")] = DEFAULT_ENERGY.v_max

    def model(self) -> EnergyModel:
        return EnergyModel(c1=self.c1, c2=self.c2, c3=self.c3, c4=self.c4, v_max=self.v_max)


class VehicleParams(_Strict):
    """Turning model of the car-like robot.

    ``min_turn_radius`` (m): no arc is tighter. ``max_lateral_accel`` (m/s^2): on an arc
    of radius ``R`` the speed is bounded by ``sqrt(max_lateral_accel R)`` (and ``v_max``).
    """

    min_turn_radius: Annotated[float, Field(ge=TURN_RADIUS_RANGE_M[0], le=TURN_RADIUS_RANGE_M[1],
                                            description="m")] = DEFAULT_MIN_TURN_RADIUS_M
    max_lateral_accel: Annotated[float, Field(ge=LATERAL_ACCEL_RANGE_M_S2[0], le=LATERAL_ACCEL_RANGE_M_S2[1],
                                              description="m/s^2")] = DEFAULT_MAX_LATERAL_ACCEL

    def arc_speed_bound(self, radius_m, v_max: float):
        """``min(v_max, sqrt(max_lateral_accel R))`` in m/s (array-friendly)."""
        from mes_bench.energy.path import arc_speed_bound

        return arc_speed_bound(radius_m, v_max, self.max_lateral_accel)


class Instance(_Strict):
    """A validated instance (schema version 1 or 2)."""

    schema_version: Literal[1, 2]
    name: Annotated[str, StringConstraints(min_length=1, max_length=200), AfterValidator(_printable)] | None = None
    robots: Annotated[list[Robot], Field(min_length=1, max_length=MAX_ROBOTS)]
    sensors: Annotated[list[Sensor], Field(min_length=1, max_length=MAX_SENSORS)]
    m_max: Annotated[int, Field(ge=1, le=MAX_SENSORS)]
    energy: EnergyParams = EnergyParams()
    vehicle: VehicleParams = VehicleParams()
    comm_range: Annotated[float, Field(gt=0, le=COMM_RANGE_MAX_M, description="m")] | None = None
    download_mbps: Annotated[float, Field(ge=RATE_RANGE_MBPS[0], le=RATE_RANGE_MBPS[1],
                                          description="Mbit/s")] | None = None

    # -- convenient arrays (cheap, derived) ------------------------------------------
    @property
    def n_robots(self) -> int:
        return len(self.robots)

    @property
    def n_sensors(self) -> int:
        return len(self.sensors)

    @property
    def robot_ids(self) -> list[str]:
        return [r.id for r in self.robots]

    @property
    def sensor_ids(self) -> list[str]:
        return [s.id for s in self.sensors]

    def robot_poses(self) -> np.ndarray:
        """``(N, 3)`` array of ``x, y, theta``."""
        return np.array([[r.x, r.y, r.theta] for r in self.robots], dtype=float)

    def sensor_xy(self) -> np.ndarray:
        """``(M, 2)`` array of sensor positions."""
        return np.array([[s.x, s.y] for s in self.sensors], dtype=float)

    def energy_model(self) -> EnergyModel:
        return self.energy.model()

    # -- v2: budgets and time at the sensors -------------------------------------------
    def dwell_s(self) -> np.ndarray:
        """``(M,)`` seconds a robot stops at each sensor: its ``dwell_s``, else ``data_mb`` x 8 /
        ``download_mbps`` (MB to Mbit), else 0 (a v1 instance: all 0)."""
        out = np.zeros(self.n_sensors)
        for j, s in enumerate(self.sensors):
            if s.dwell_s is not None:
                out[j] = s.dwell_s
            elif s.data_mb is not None and self.download_mbps is not None:
                out[j] = s.data_mb * 8.0 / self.download_mbps
        return out

    def batteries_j(self) -> np.ndarray:
        """``(N,)`` the most energy each robot's tour may use, J (``inf``: no budget)."""
        return np.array([math.inf if r.battery_j is None else r.battery_j for r in self.robots], dtype=float)

    @property
    def has_dwell(self) -> bool:
        return any(s.dwell_s or s.data_mb for s in self.sensors)

    @property
    def has_budgets(self) -> bool:
        return any(r.battery_j is not None for r in self.robots)

    def content_hash(self) -> str:
        """SHA-256 of everything that determines the action table (not name, comm_range; fields left
        out are left out of the hash too, so a v1 file hashes as it always did)."""
        payload = self.model_dump(mode="json", exclude={"name", "comm_range"}, exclude_none=True)
        text = json.dumps(payload, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()

    def to_json(self) -> str:
        return json.dumps(self.model_dump(mode="json", exclude_none=True), indent=2) + "\n"


# ---------------------------------------------------------------------------------------
# Error reporting

_REPR = reprlib.Repr()
_REPR.maxlevel, _REPR.maxdict, _REPR.maxlist, _REPR.maxtuple = 2, 4, 4, 4
_REPR.maxstring, _REPR.maxlong, _REPR.maxother = 60, 40, 60


def _num(x: float) -> str:
    """``1e6``, ``0.001``, ``100``: a bound as a reader would write it."""
    return f"{x:g}".replace("e+0", "e").replace("e+", "e").replace("e-0", "e-")


def _short(value: Any) -> str:
    """A repr of a user's value that stays short, however large the value."""
    return _REPR.repr(value)


#: Unit and documented range of each bounded field, by its last name (for messages).
_RANGES = {
    "x": f"m, |x| <= {_num(COORD_LIMIT_M)}", "y": f"m, |y| <= {_num(COORD_LIMIT_M)}",
    "theta": "theta is in radians, |theta| <= 2 pi",
    "c1": f"J s^3/m^2, {_num(C1_RANGE[0])} to {_num(C1_RANGE[1])}",
    "c2": f"J s/m^2, 0 to {_num(C234_MAX)}", "c3": f"J/m, 0 to {_num(C234_MAX)}", "c4": f"W, {_num(C4_RANGE[0])} to {_num(C4_RANGE[1])}",
    "v_max": f"m/s, {_num(V_MAX_RANGE_M_S[0])} to {_num(V_MAX_RANGE_M_S[1])}",
    "min_turn_radius": f"m, {_num(TURN_RADIUS_RANGE_M[0])} to {_num(TURN_RADIUS_RANGE_M[1])}",
    "max_lateral_accel": f"m/s^2, {_num(LATERAL_ACCEL_RANGE_M_S2[0])} to {_num(LATERAL_ACCEL_RANGE_M_S2[1])}",
    "comm_range": f"m, above 0 and at most {_num(COMM_RANGE_MAX_M)}",
    "battery_j": f"J, above 0 and at most {_num(BATTERY_MAX_J)}", "dwell_s": f"s, 0 to {_num(DWELL_MAX_S)}",
    "data_mb": f"MB, 0 to {_num(DATA_MAX_MB)}",
    "download_mbps": f"Mbit/s, {_num(RATE_RANGE_MBPS[0])} to {_num(RATE_RANGE_MBPS[1])}",
    "m_max": f"sensors per robot, 1 to {MAX_SENSORS:,}",
}


_PLAIN_KEY = re.compile(r"[A-Za-z0-9_]{1,64}")


def _fmt_loc(loc: tuple) -> str:
    """``robots[1].theta``; a key that is not plain (control characters, spaces, dots,
    very long) is written as a JSON string in brackets, so every message stays one line."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif _PLAIN_KEY.fullmatch(str(part)):
            out += ("." if out else "") + str(part)
        else:
            key = str(part)
            out += "[" + json.dumps(key[:64] + ("..." if len(key) > 64 else "")) + "]"
    return out or "(top level)"


def _unwrap(tp: Any) -> Any:
    """Strip ``Annotated`` and ``Optional`` from a type annotation."""
    while True:
        origin = typing.get_origin(tp)
        if origin is Annotated:
            tp = typing.get_args(tp)[0]
        elif origin in (typing.Union, types.UnionType):
            tp = next(a for a in typing.get_args(tp) if a is not type(None))
        else:
            return tp


def _model_at(loc: tuple) -> type[BaseModel] | None:
    """The pydantic model that owns the field at ``loc`` (to list its allowed keys)."""
    current: Any = Instance
    for part in loc[:-1]:
        current = _unwrap(current)
        if isinstance(part, int):
            if typing.get_origin(current) is not list:
                return None
            current = typing.get_args(current)[0]
        elif isinstance(current, type) and issubclass(current, BaseModel) and part in current.model_fields:
            current = current.model_fields[part].annotation
        else:
            return None
    current = _unwrap(current)
    return current if isinstance(current, type) and issubclass(current, BaseModel) else None


def _reason(err: dict) -> str:
    kind = err["type"]
    loc = err["loc"]
    value = err.get("input")
    last = loc[-1] if loc else None
    if kind == "missing":
        return "missing required field"
    if isinstance(value, _LongNumber) and kind != "extra_forbidden":
        return value.reason()
    if kind == "extra_forbidden":
        model = _model_at(loc)
        allowed = ", ".join(model.model_fields) if model else "?"
        return f"unknown field (allowed here: {allowed})"
    if kind == "finite_number":
        return f"must be a finite number, got {_short(value)}"
    if kind == "literal_error" and loc == ("schema_version",):
        return (f"unsupported schema_version {_short(value)}; this version of mes-bench reads "
                f"{' and '.join(str(v) for v in SCHEMA_VERSIONS)}")
    if kind == "string_pattern_mismatch":
        return (f"invalid id {_short(value)}: ids must be non-empty and contain no whitespace, "
                "',' or '-' ('-' joins sensor ids in action names)")
    if kind in ("greater_than", "greater_than_equal", "less_than", "less_than_equal"):
        hint = _RANGES.get(last) if isinstance(last, str) else None
        return f"{err['msg'].lower()}, got {_short(value)}" + (f" ({hint})" if hint else "")
    if kind == "too_long":
        ctx = err.get("ctx") or {}
        have, limit = ctx.get("actual_length"), ctx.get("max_length")
        if isinstance(have, int) and isinstance(limit, int):
            return f"has {have:,} items; at most {limit:,} are allowed"
        return err["msg"].lower()
    if kind == "string_unicode":
        return "is not valid Unicode text (it holds a lone surrogate such as \\ud800)"
    if kind == "value_error":
        return err["msg"].removeprefix("Value error, ")
    if kind.endswith("_type") or kind in ("model_type", "list_type", "dict_type"):
        return f"{err['msg'].lower()}, got {type(value).__name__} {_short(value)}"
    return f"{err['msg'].lower()} (got {_short(value)})"


def _capped(issues: list[Issue]) -> list[Issue]:
    """The first :data:`MAX_ISSUES_SHOWN` issues, and a count of the rest."""
    if len(issues) <= MAX_ISSUES_SHOWN:
        return issues
    rest = len(issues) - MAX_ISSUES_SHOWN
    return [*issues[:MAX_ISSUES_SHOWN], Issue("(file)", f"{rest:,} more issue(s) not shown")]


# ---------------------------------------------------------------------------------------
# Cross-field checks


def coincident_pairs(a: np.ndarray, b: np.ndarray | None) -> tuple[np.ndarray, int]:
    """Pairs of points closer than :data:`SAME_POINT_M`, by a k-d tree (never all pairs).

    ``b is None``: pairs ``(i, j)``, ``i < j``, within ``a``; else pairs ``(i, j)`` of
    ``a[i]`` and ``b[j]``. Returns up to :data:`MAX_ISSUES_SHOWN` pairs, sorted, and the
    total number of pairs. The distance test is ``norm(a[i] - b[j]) < SAME_POINT_M``, the
    same expression as an all-pairs check; the tree only narrows the candidates (its
    radius has a little slack so that its own round-off cannot drop a pair).
    """
    from scipy.spatial import cKDTree

    radius = SAME_POINT_M * (1 + 1e-6)
    empty = np.empty((0, 2), dtype=np.intp)
    tree_a = cKDTree(a)
    if b is None:
        if len(a) < 2:
            return empty, 0
        n_candidates = (int(tree_a.count_neighbors(tree_a, radius)) - len(a)) // 2
        if n_candidates <= MAX_ISSUES_SHOWN:
            pairs = tree_a.query_pairs(radius, output_type="ndarray").astype(np.intp).reshape(-1, 2)
            pairs = np.sort(pairs, axis=1)
        else:  # a cluster: list the first points that have an earlier neighbour
            counts = tree_a.query_ball_point(a, radius, return_length=True)
            rows = []
            for j in np.flatnonzero(counts > 1):
                earlier = [i for i in tree_a.query_ball_point(a[j], radius) if i < j]
                if earlier:
                    rows.append((min(earlier), j))
                if len(rows) >= MAX_ISSUES_SHOWN:
                    break
            pairs = np.array(rows, dtype=np.intp).reshape(-1, 2)
        other = a
    else:
        tree_b = cKDTree(b)
        n_candidates = int(tree_a.count_neighbors(tree_b, radius))
        if n_candidates <= MAX_ISSUES_SHOWN:
            near = tree_a.sparse_distance_matrix(tree_b, radius, output_type="ndarray")
            pairs = np.stack([near["i"], near["j"]], axis=1).astype(np.intp).reshape(-1, 2)
        else:  # many robots share a sensor's point: list the first pairs
            counts = tree_b.query_ball_point(a, radius, return_length=True)
            rows = []
            for i in np.flatnonzero(counts > 0):
                hits = sorted(tree_b.query_ball_point(a[i], radius))
                rows.extend((i, j) for j in hits[:MAX_ISSUES_SHOWN - len(rows)])
                if len(rows) >= MAX_ISSUES_SHOWN:
                    break
            pairs = np.array(rows, dtype=np.intp).reshape(-1, 2)
        other = b
    if len(pairs):
        d = np.linalg.norm(a[pairs[:, 0]] - other[pairs[:, 1]], axis=-1)
        pairs = pairs[d < SAME_POINT_M]
        pairs = pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]
    total = n_candidates if n_candidates > MAX_ISSUES_SHOWN else len(pairs)
    return pairs, total


def _semantic_issues(inst: Instance) -> list[Issue]:
    """Cross-field checks that pydantic's per-field validation cannot express."""
    issues: list[Issue] = []
    for kind, items in (("robots", inst.robots), ("sensors", inst.sensors)):
        first: dict[str, int] = {}
        for i, item in enumerate(items):
            if item.id in first:
                issues.append(Issue(f"{kind}[{i}].id",
                                    f"duplicate id {item.id!r} (first used by {kind}[{first[item.id]}])"))
            else:
                first[item.id] = i
    sxy = inst.sensor_xy()
    rxy = inst.robot_poses()[:, :2]
    pairs, total = coincident_pairs(sxy, None)
    for i, j in pairs:
        issues.append(Issue(f"sensors[{j}]",
                            f"sensor {inst.sensors[j].id!r} is at the same point as sensor "
                            f"{inst.sensors[i].id!r} (sensors[{i}]); the heading rule needs distinct points"))
    if total > len(pairs):
        issues.append(Issue("sensors", f"about {total:,} pairs of sensors are closer than {SAME_POINT_M:g} m "
                                       f"(the first {len(pairs)} are listed)"))
    pairs, total = coincident_pairs(sxy, rxy)
    for j, i in pairs:
        issues.append(Issue(f"sensors[{j}]",
                            f"sensor {inst.sensors[j].id!r} is on the start of robot "
                            f"{inst.robots[i].id!r} (robots[{i}]); the heading rule is undefined there"))
    if total > len(pairs):
        issues.append(Issue("sensors", f"about {total:,} sensor-robot pairs are closer than {SAME_POINT_M:g} m "
                                       f"(the first {len(pairs)} are listed)"))
    issues += _v2_issues(inst)
    n, m, k = inst.n_robots, inst.n_sensors, inst.m_max
    if k > m:
        issues.append(Issue("m_max", f"m_max {k} exceeds the number of sensors ({m})"))
    if n * k < m:
        issues.append(Issue("m_max", f"infeasible instance: {n} robots x m_max {k} = {n * k} "
                                     f"sensor visits < {m} sensors"))
    return issues


def _v2_issues(inst: Instance) -> list[Issue]:
    """The v2 fields: only in a ``schema_version: 2`` file; a sensor's stop given one way; data without a rate."""
    issues: list[Issue] = []
    v2 = [(f"robots[{i}].battery_j", r.battery_j) for i, r in enumerate(inst.robots)]
    v2 += [(f"sensors[{j}].{f}", getattr(s, f)) for j, s in enumerate(inst.sensors) for f in ("dwell_s", "data_mb")]
    v2 += [("download_mbps", inst.download_mbps)]
    if inst.schema_version == 1:
        for field, value in v2:
            if value is not None:
                issues.append(Issue(field, "a schema_version 2 field (battery budgets, time at the sensors); "
                                           "this file says schema_version 1"))
        return issues
    for j, s in enumerate(inst.sensors):
        if s.dwell_s is not None and s.data_mb is not None:
            issues.append(Issue(f"sensors[{j}]", f"sensor {s.id!r} gives both dwell_s and data_mb; give one "
                                                 "(data_mb is turned into a dwell at download_mbps)"))
        if s.data_mb is not None and inst.download_mbps is None:
            issues.append(Issue(f"sensors[{j}].data_mb", f"sensor {s.id!r} has data to download but the instance "
                                                         "has no download_mbps to download it at"))
    return issues


# ---------------------------------------------------------------------------------------
# Parsing


class _LongNumber:
    """Stands in for a number literal longer than :data:`MAX_NUMBER_CHARS` (never converted)."""

    __slots__ = ("n_chars",)

    def __init__(self, text: str):
        self.n_chars = len(text)

    def reason(self) -> str:
        return (f"number literal of {self.n_chars:,} characters; at most {MAX_NUMBER_CHARS} are allowed "
                "(no coordinate or constant needs more)")

    def __repr__(self) -> str:
        return f"<number of {self.n_chars:,} characters>"


def parse_instance(data: Any, source: str | Path = "<data>") -> Instance:
    """Validate already-parsed JSON data; raise :class:`InputError` listing every issue.

    Numbers are bounded to the documented ranges (module docstring), so every
    quantity computed from a returned instance is finite. The placeholders
    :func:`load_json` leaves for over-long number literals are reported where they are.
    """
    if not isinstance(data, dict):
        got = data.reason() if isinstance(data, _LongNumber) else f"must be a JSON object, got {type(data).__name__}"
        raise InputError(source, [Issue("(top level)", got)])
    pre: list[Issue] = []
    too_many = False
    for key, limit in (("robots", MAX_ROBOTS), ("sensors", MAX_SENSORS)):
        items = data.get(key)
        if isinstance(items, list) and len(items) > limit:  # say so, and validate only the first `limit`
            pre.append(Issue(key, f"has {len(items):,} items; at most {limit:,} are allowed"))
            data = {**data, key: items[:limit]}
            too_many = True
    try:
        inst = Instance.model_validate(data)
    except ValidationError as exc:
        issues = [Issue(_fmt_loc(e["loc"]), _reason(e)) for e in exc.errors()]
        raise InputError(source, _capped(pre + issues)) from None
    if too_many:  # no cross-field checks on a truncated list
        raise InputError(source, _capped(pre))
    issues = pre + _semantic_issues(inst)
    if issues:
        raise InputError(source, _capped(issues))
    if inst.name is None:
        stem = Path(str(source)).stem if source != "<data>" else "instance"
        inst = inst.model_copy(update={"name": stem})
    return inst


def _reject_duplicate_keys(pairs: list[tuple[str, Any]]) -> dict:
    out: dict = {}
    for key, value in pairs:
        if key in out:
            raise _DuplicateKey(key)
        out[key] = value
    return out


class _DuplicateKey(Exception):
    def __init__(self, key: str):
        self.key = key


#: Bytes that number literals are made of -> b"1", every other byte -> b"0".
_NUMBER_BYTES = bytes(0x31 if chr(c) in "-+.eE0123456789" else 0x30 for c in range(256))


def _maybe_long_number(raw: bytes) -> bool:
    """Whether ``raw`` holds a run of number characters longer than any allowed literal.

    The run may also be inside a string; then the hooks run and find nothing long. Two
    passes in C (``translate``, ``find``), where a regular expression took seconds.
    """
    return raw.translate(_NUMBER_BYTES).find(b"1" * (MAX_NUMBER_CHARS + 1)) >= 0


def _parse_int(text: str) -> int | _LongNumber:
    return _LongNumber(text) if len(text) > MAX_NUMBER_CHARS else int(text)


def _parse_float(text: str) -> float | _LongNumber:
    return _LongNumber(text) if len(text) > MAX_NUMBER_CHARS else float(text)


def nesting_overflow(data: bytes, limit: int = MAX_NESTING_DEPTH, *, chunk_bytes: int = 1 << 22) -> int | None:
    """Byte offset of the first ``[`` or ``{`` that opens level ``limit + 1``, or ``None``.

    Brackets inside JSON strings do not count (a ``"`` preceded by an odd number of
    backslashes does not end a string). Vectorised over chunks of ``chunk_bytes``, so
    memory stays bounded whatever the size of ``data``.
    """
    if data.count(b"[") + data.count(b"{") <= limit:
        return None
    depth, in_string, backslashes = 0, 0, 0  # state carried from one chunk to the next
    for offset in range(0, len(data), chunk_bytes):
        b = np.frombuffer(data, dtype=np.uint8, count=min(chunk_bytes, len(data) - offset), offset=offset)
        quotes = np.flatnonzero(b == 0x22)
        escaped = np.zeros(len(quotes), dtype=bool)
        after_bs = np.where(quotes > 0, b[np.maximum(quotes - 1, 0)] == 0x5C, backslashes > 0)
        if after_bs.any():  # count the backslash run before each such quote (rare: no pass otherwise)
            is_bs = b == 0x5C
            last_plain = np.maximum.accumulate(np.where(is_bs, -1, np.arange(len(b))))
            q = quotes[after_bs]
            at = last_plain[np.maximum(q - 1, 0)]
            run = np.where(q > 0, q - 1 - at, 0) + np.where((q == 0) | (at < 0), backslashes, 0)
            escaped[after_bs] = run % 2 == 1
        quotes = quotes[~escaped]
        brackets = np.flatnonzero((b == 0x5B) | (b == 0x7B) | (b == 0x5D) | (b == 0x7D))
        if in_string or len(quotes):
            brackets = brackets[(np.searchsorted(quotes, brackets) + in_string) % 2 == 0]
        if brackets.size:
            opening = (b[brackets] == 0x5B) | (b[brackets] == 0x7B)
            level = depth + np.cumsum(np.where(opening, 1, -1))
            over = np.flatnonzero(level > limit)
            if over.size:
                return offset + int(brackets[over[0]])
            depth = int(level[-1])
        in_string = (in_string + len(quotes)) % 2
        if b[-1] == 0x5C:
            plain = np.flatnonzero(b != 0x5C)
            backslashes = len(b) - 1 - int(plain[-1]) if plain.size else backslashes + len(b)
        else:
            backslashes = 0
    return None


def _line_col(data: bytes, offset: int) -> tuple[int, int]:
    line_start = data.rfind(b"\n", 0, offset) + 1
    column = len(data[line_start:offset].decode("utf-8", errors="replace")) + 1
    return data.count(b"\n", 0, offset) + 1, column


_FILE_KINDS = ((stat.S_ISCHR, "character device"), (stat.S_ISBLK, "block device"),
               (stat.S_ISFIFO, "named pipe"), (stat.S_ISSOCK, "socket"))


def _not_regular(mode: int) -> str | None:
    if stat.S_ISREG(mode):
        return None
    if stat.S_ISDIR(mode):
        return "is a directory, expected a JSON file"
    kind = next((name for test, name in _FILE_KINDS if test(mode)), "special file")
    return f"is a {kind}, not a regular file; instance files must be regular files"


def _os_reason(exc: OSError) -> str:
    return (exc.strerror or str(exc)).lower()


def read_bounded(path: str | Path, max_bytes: int = MAX_FILE_BYTES) -> bytes:
    """The bytes of a regular file of at most ``max_bytes``, checked before reading.

    The path is stat-ed first: folders, devices (``/dev/zero``), named pipes and sockets
    are refused without being opened, so nothing blocks. The file is then opened
    non-blocking and checked again (it may have been replaced in between), and at most
    ``max_bytes + 1`` bytes are read.

    Raises
    ------
    InputError
        Naming the file and the reason.
    """
    path = Path(path)

    def fail(reason: str) -> InputError:
        return InputError(path, [Issue("(file)", reason)])

    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise fail("no such file") from None
    except NotADirectoryError:
        raise fail("no such file (a part of the path is not a folder)") from None
    except OSError as exc:
        raise fail(f"cannot read: {_os_reason(exc)}") from None
    if (why := _not_regular(st.st_mode)) is not None:
        raise fail(why)
    limit_text = f"{max_bytes / 2**20:g} MiB" if max_bytes >= 2**20 else f"{max_bytes:,} bytes"
    if st.st_size > max_bytes:
        raise fail(f"is {st.st_size:,} bytes; instance files are limited to {limit_text}")
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0) | getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(path, flags)
    except OSError as exc:
        raise fail(f"cannot read: {_os_reason(exc)}") from None
    try:
        with os.fdopen(fd, "rb", buffering=0) as f:
            if (why := _not_regular(os.fstat(f.fileno()).st_mode)) is not None:
                raise fail(why)
            chunks, size = [], 0
            while size <= max_bytes:
                chunk = f.read(min(1 << 20, max_bytes + 1 - size))
                if not chunk:
                    break
                chunks.append(chunk)
                size += len(chunk)
    except OSError as exc:
        raise fail(f"cannot read: {_os_reason(exc)}") from None
    if size > max_bytes:
        raise fail(f"is larger than {limit_text}, the limit for instance files")
    return b"".join(chunks)


def load_json(path: str | Path, max_bytes: int = MAX_FILE_BYTES) -> Any:
    """Read one JSON file within the documented bounds; every failure is an InputError.

    Bounds: :func:`read_bounded` (regular file, size), UTF-8 (a leading byte-order mark
    is dropped), nesting depth :data:`MAX_NESTING_DEPTH`, no duplicate keys. Number
    literals longer than :data:`MAX_NUMBER_CHARS` are not converted: they come back as
    placeholders that :func:`parse_instance` reports with their field path.

    Raises
    ------
    InputError
        Naming the file, the place (line and column, or the duplicated key) and the reason.
    """
    path = Path(path)

    def fail(field: str, reason: str) -> InputError:
        return InputError(path, [Issue(field, reason)])

    raw = read_bounded(path, max_bytes)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line, col = _line_col(raw, exc.start)
        raise fail("(file)", f"not UTF-8 text: byte 0x{raw[exc.start]:02x} at line {line}, column {col} "
                             "cannot be decoded (instance files are UTF-8 JSON)") from None
    text = text.removeprefix("\ufeff")
    where = nesting_overflow(raw)
    if where is not None:
        line, col = _line_col(raw, where)
        raise fail("(file)", f"arrays and objects nested deeper than {MAX_NESTING_DEPTH} levels "
                             f"at line {line}, column {col} (an instance needs 3)")
    hooks = {}
    if _maybe_long_number(raw):  # else the C scanner converts every number at full speed
        hooks = {"parse_int": _parse_int, "parse_float": _parse_float}
    try:
        data = json.loads(text, object_pairs_hook=_reject_duplicate_keys, **hooks)
    except json.JSONDecodeError as exc:
        raise fail("(file)", f"malformed JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}") from None
    except _DuplicateKey as exc:
        raise fail(_fmt_loc((exc.key,)), "duplicate key in a JSON object (the later value would "
                                         "silently win)") from None
    except RecursionError:  # a backstop: the nesting check above should make it unreachable
        raise fail("(file)", "arrays and objects nested too deeply") from None
    return data


def load_instance(path: str | Path) -> Instance:
    """Read and validate one instance file.

    Raises
    ------
    InputError
        With every issue found (the first :data:`MAX_ISSUES_SHOWN`), each naming the
        file, the field path and the reason; never any other exception, whatever the
        file holds.
    """
    path = Path(path)
    return parse_instance(load_json(path, MAX_FILE_BYTES), path)


def json_schema() -> dict:
    """The JSON Schema of instance formats v1 and v2 (what ``instances/schema.json`` holds)."""
    schema = Instance.model_json_schema()
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["$id"] = "https://mes-bench.invalid/schema/instance-v2.json"
    schema["description"] = (
        "mes-bench instance format v1 and v2 (SI units: m, rad, J, W, m/s, s, MB, Mbit/s; v2 adds "
        "robots[].battery_j, sensors[].dwell_s or data_mb, download_mbps). Cross-field rules "
        "not expressible here are checked by `mes-bench validate`: unique ids, distinct "
        "sensor points, no sensor on a robot start, m_max <= sensors, robots x m_max >= sensors, "
        "v2 fields only with schema_version 2, one of dwell_s and data_mb per sensor, data_mb only with "
        "download_mbps. "
        f"Files are at most {MAX_FILE_BYTES // 2**20} MiB of UTF-8, nested at most "
        f"{MAX_NESTING_DEPTH} levels, with number literals of at most {MAX_NUMBER_CHARS} characters."
    )
    return schema


INSTANCE_SCHEMA_FILE = "schema.json"


#: Files of that name ending are plans (``mes-bench verify``'s format), not instances.
PLAN_SUFFIX = ".plan.json"


def _is_instance_name(name: str) -> bool:
    lower = name.lower()
    return lower.endswith(".json") and lower != INSTANCE_SCHEMA_FILE and not lower.endswith(PLAN_SUFFIX)


def _walk_json_files(root: Path) -> tuple[list[Path], list[InputError]]:
    """``*.json`` under ``root`` (any case), and one error per folder that cannot be listed.

    Symbolic links to folders are not followed (as ``Path.rglob``); anything else with a
    matching name is returned, so that loading it reports what it is.
    """
    found: list[Path] = []
    errors: list[InputError] = []
    stack = [root]
    while stack:
        folder = stack.pop()
        try:
            with os.scandir(folder) as it:
                entries = list(it)
        except OSError as exc:
            errors.append(InputError(folder, [Issue("(folder)", f"cannot be read ({_os_reason(exc)}); "
                                                                "its files were not checked")]))
            continue
        for entry in entries:
            path = Path(entry.path)
            try:
                is_real_dir = entry.is_dir(follow_symlinks=False)
                is_dir = is_real_dir or entry.is_dir()
            except OSError:
                is_real_dir = is_dir = False
            if is_real_dir:
                if not entry.name.startswith("."):  # hidden folders (a library's .runs/) hold no instances
                    stack.append(path)
            elif not is_dir and _is_instance_name(entry.name):
                found.append(path)
    return sorted(found), sorted(errors, key=lambda e: e.source)


def scan_instance_files(paths: list[str | Path]) -> tuple[list[Path], list[InputError]]:
    """Expand files and folders into instance files, and the problems found on the way.

    Folders are searched recursively for ``*.json`` in any letter case; ``schema.json``
    (the JSON Schema), plan files (``*.plan.json``) and hidden folders (``.name``) are skipped. A path that does not exist, a folder that holds no
    instance and a folder that cannot be listed are problems; nothing is skipped in
    silence. Files are returned sorted per folder, each once.
    """
    out: list[Path] = []
    errors: list[InputError] = []
    for p in paths:
        p = Path(p)
        try:
            is_dir = stat.S_ISDIR(os.stat(p).st_mode)
        except FileNotFoundError:
            errors.append(InputError(p, [Issue("(file)", "no such file or folder")]))
            continue
        except OSError:
            is_dir = False  # loading it reports why
        if is_dir:
            found, unreadable = _walk_json_files(p)
            errors.extend(unreadable)
            if not found and not unreadable:
                errors.append(InputError(p, [Issue("(folder)", "holds no instance files (*.json)")]))
            out.extend(found)
        else:
            out.append(p)
    seen: set[Path] = set()
    unique = []
    for f in out:
        try:
            r = f.resolve()
        except (OSError, RuntimeError):
            r = f.absolute()
        if r not in seen:
            seen.add(r)
            unique.append(f)
    return unique, errors


def find_instance_files(paths: list[str | Path]) -> list[Path]:
    """Expand files and folders (recursively, ``*.json`` in any case) into a list of files.

    Files named ``schema.json`` (the JSON Schema) are skipped. A path that does not
    exist, a folder holding no instance or a folder that cannot be read raises
    :class:`InputError` (one problem) or :class:`InputErrors` (several).
    """
    files, errors = scan_instance_files(paths)
    if len(errors) == 1:
        raise errors[0]
    if errors:
        raise InputErrors(errors)
    return files
