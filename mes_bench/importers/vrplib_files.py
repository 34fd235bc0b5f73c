"""VRPLIB files (CVRP and relatives) as mes-bench instances, read with the ``vrplib`` package.

``vrplib`` is optional (``pip install "mes-bench[peers]"``); without it
:func:`import_vrplib` raises :class:`~mes_bench.importers.common.MissingDependencyError`
naming the extra.

The mapping: the nodes of ``DEPOT_SECTION`` become robot starts, every other node a sensor;
``--robots R`` robots in all (default: the ``VEHICLES`` field when the file has one, else
``ceil(customers / m_max)``, and at least one per depot), dealt to the depots in turn (robot
``k`` starts at depot ``k mod D``); headings follow
:data:`~mes_bench.importers.common.HEADING_RULES`; coordinates (``NODE_COORD_SECTION``) are
kept as metres, times ``--scale``. Capacities, demands, service times and time windows are
dropped (``m_max`` bounds each tour).

Node numbers are read from ``NODE_COORD_SECTION`` (``vrplib`` drops them): rows may come in any
order, and node ``k`` is the row numbered ``k`` wherever it is; numbers that are not exactly
``1..n`` once each are refused. Refused, with file, field and reason: a file ``vrplib`` cannot read,
larger than the instance-file limit, or not a regular file; no ``NODE_COORD_SECTION``
(an ``EXPLICIT`` distance matrix alone gives no positions); coordinates that are not planar
(``GEO`` latitude/longitude, 3-D); ``DIMENSION`` not matching the coordinates; a missing or
bad ``DEPOT_SECTION``; no customer; two customers at one point; a customer on a depot;
fewer robots than depots; ``m_max`` above the number of customers; ``robots x m_max <
customers``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from mes_bench.errors import InputError, Issue
from mes_bench.importers.common import (
    ImportResult,
    MissingDependencyError,
    build_instance,
    capacity_issue,
    check_options,
    coincidences,
    coordinate_issues,
    size_issues,
    default_name,
    depot_headings,
)

#: ``EDGE_WEIGHT_TYPE`` values whose coordinates are points of a plane.
PLANAR_TYPES = ("EUC_2D", "CEIL_2D", "FLOOR_2D", "EXACT_2D", "ATT", "MAN_2D", "MAX_2D")
EXTRA = "peers"


def _vrplib():
    try:
        import vrplib
    except ImportError:
        raise MissingDependencyError(
            "import vrplib needs the optional package 'vrplib', which is not installed; "
            f"install the extra: pip install \"mes-bench[{EXTRA}]\" (or pip install vrplib)") from None
    return vrplib


#: Key of :func:`read_vrplib`'s result holding the node numbers of ``NODE_COORD_SECTION``, row by row
#: (``vrplib`` drops them and assumes rows ``1..n`` in order).
NODE_IDS = "_node_ids"


def _group(lines: list[str]) -> tuple[list[str], list[list[str]]]:
    """Specification lines and sections (header line first), up to a line that is ``EOF`` alone.

    ``vrplib``'s own grouping stops at any line containing ``EOF`` (a ``COMMENT`` that mentions it
    cut the file short); otherwise the same rules: a section runs to the next ``_SECTION`` line, and
    a specification after a section is refused.
    """
    specs, sections, current = [], [], None
    for line in lines:
        if line.strip().upper() == "EOF":
            break
        if "_SECTION" in line:
            current = [line]
            sections.append(current)
        elif current is not None:
            if ":" in line:
                raise ValueError("Specification presented after section.")
            current.append(line)
        elif ":" in line:
            specs.append(line)
        else:
            raise RuntimeError("Instance does not conform to the VRPLIB format.")
    return specs, sections


def read_vrplib(path: str | Path) -> dict:
    """A VRPLIB file as ``vrplib.read_instance`` reads it, every failure an :class:`InputError`.

    The file is read with the size and file-type checks of instance files
    (:func:`mes_bench.instance.read_bounded`: a folder, device, pipe or socket is refused without
    being opened, nothing above ``MAX_FILE_BYTES`` is read), its lines grouped by :func:`_group`
    and each part parsed by ``vrplib``'s own parsers. The node numbers of ``NODE_COORD_SECTION``
    are kept under :data:`NODE_IDS`.
    """
    import sys

    from mes_bench.instance import read_bounded

    path = Path(path)
    _vrplib()
    raw = read_bounded(path)
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(path, [Issue("(file)", f"cannot read: not UTF-8 ({exc.reason} at byte {exc.start})")]) from None
    parser = sys.modules["vrplib.parse.parse_vrplib"]
    utils = sys.modules["vrplib.parse.parse_utils"]
    try:
        specs, sections = _group(utils.text2lines(text))
        data: dict = {}
        for spec in specs:
            key, value = parser.parse_specification(spec)
            data[key] = value
        for section in sections:
            name, values = parser.parse_section(section, data)
            if name in data:
                raise ValueError(f"{name.upper()} is used both as specification and section.")
            data[name] = values
            if name == "node_coord":
                data[NODE_IDS] = [line.split()[0] if line.split() else "" for line in section[1:]]
    except Exception as exc:  # noqa: BLE001 - the third-party parser fails in many ways on bad text
        reason = str(exc) or type(exc).__name__
        raise InputError(path, [Issue("(file)", f"not a readable VRPLIB file ({type(exc).__name__}: {reason})")]) from None
    return data


def _node_order(ids: list[str], n_nodes: int, issues: list[Issue]) -> np.ndarray | None:
    """Row of each node ``1..n`` from the section's node numbers, or ``None`` (with issues) when they
    are not exactly ``1..n`` once each."""
    numbers = []
    for row, token in enumerate(ids, start=1):
        try:
            k = int(token, 10) if token.isascii() else None
        except ValueError:
            k = None
        if k is None:
            issues.append(Issue("NODE_COORD_SECTION", f"row {row}: node number {token!r} is not an integer"))
            return None
        numbers.append(k)
    seen: dict[int, int] = {}
    for row, k in enumerate(numbers, start=1):
        if k in seen:
            issues.append(Issue("NODE_COORD_SECTION", f"node {k} is listed twice (rows {seen[k]} and {row})"))
            return None
        seen[k] = row
    outside = sorted(k for k in numbers if not 1 <= k <= n_nodes)
    if outside:
        issues.append(Issue("NODE_COORD_SECTION", f"node number(s) {outside[:5]} outside 1..{n_nodes} "
                                                  f"({n_nodes} rows)"))
        return None
    order = np.empty(n_nodes, dtype=np.int64)
    order[np.asarray(numbers) - 1] = np.arange(n_nodes)
    return order


def _int_field(data: dict, key: str, issues: list[Issue]) -> int | None:
    value = data.get(key)
    if value is None:
        return None
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool) and value >= 1:
        return int(value)
    issues.append(Issue(key.upper(), f"must be an integer >= 1, got {value!r}"))
    return None


def vrplib_to_instance(data: dict, *, source: str | Path, m_max: int, robots: int | None = None,
                       heading: str = "centroid", scale: float = 1.0, name: str | None = None,
                       comm_range: float | None = None) -> ImportResult:
    """Map ``vrplib.read_instance`` output to a validated :class:`~mes_bench.instance.Instance`.

    Parameters
    ----------
    data
        The dictionary ``vrplib.read_instance`` returns (lower-case keys).
    source
        The file's path (named in every error).
    m_max
        Most sensors per tour.
    robots
        Robots in all; ``None``: ``VEHICLES`` if present, else ``ceil(customers / m_max)``,
        at least the number of depots.
    heading, scale, name, comm_range
        As for :func:`mes_bench.importers.cordeau.cordeau_to_instance`.

    Raises
    ------
    InputError
        With the file, the field (a VRPLIB keyword or section, or an option) and the reason.
    """
    issues = check_options(source, m_max=m_max, scale=scale, heading=heading, comm_range=comm_range)
    if robots is not None and robots < 1:
        issues.append(Issue("--robots", f"must be >= 1, got {robots}"))
    if issues:
        raise InputError(source, issues)
    weight_type = str(data.get("edge_weight_type", "")).strip().upper()
    coords = data.get("node_coord")
    if coords is None:
        if weight_type == "EXPLICIT" or "edge_weight" in data:
            reason = ("missing: the file gives only an explicit distance matrix (EDGE_WEIGHT_TYPE "
                      f"{weight_type or '?'}), no positions; robots and sensors need coordinates")
        else:
            reason = "missing: robots and sensors need node coordinates"
        raise InputError(source, [Issue("NODE_COORD_SECTION", reason)])
    if weight_type == "GEO":
        raise InputError(source, [Issue("EDGE_WEIGHT_TYPE", "GEO coordinates are latitude/longitude in degrees, "
                                                            "not points of a plane; convert them to metres first")])
    coords = np.asarray(coords, dtype=object)
    if coords.ndim != 2 or coords.shape[1] != 2:
        shape = "rows of different lengths" if coords.ndim != 2 else f"{coords.shape[1]} coordinates per node"
        raise InputError(source, [Issue("NODE_COORD_SECTION", f"expected 'node x y' rows (planar), got {shape}")])
    try:
        xy = coords.astype(float)
    except (TypeError, ValueError):
        raise InputError(source, [Issue("NODE_COORD_SECTION", "coordinates must be numbers")]) from None
    if not np.isfinite(xy).all():
        bad = int(np.flatnonzero(~np.isfinite(xy).all(axis=1))[0]) + 1
        raise InputError(source, [Issue("NODE_COORD_SECTION", f"node {bad}: coordinates must be finite")])
    n_nodes = len(xy)
    ids = data.get(NODE_IDS)
    if ids is not None:  # rows may list the nodes in any order: node k is the row numbered k
        if len(ids) != n_nodes:
            raise InputError(source, [Issue("NODE_COORD_SECTION", "rows and coordinates differ in number")])
        order = _node_order(list(ids), n_nodes, issues)
        if order is None:
            raise InputError(source, issues)
        xy = xy[order]
    dim = _int_field(data, "dimension", issues)
    if dim is not None and dim != n_nodes:
        issues.append(Issue("DIMENSION", f"says {dim} nodes, NODE_COORD_SECTION has {n_nodes}"))
    vehicles = _int_field(data, "vehicles", issues)
    depot = data.get("depot")
    if depot is None:
        issues.append(Issue("DEPOT_SECTION", "missing: the depots become the robots' starts"))
    else:
        depot = np.asarray(depot).reshape(-1)
        if depot.size == 0:
            issues.append(Issue("DEPOT_SECTION", "lists no depot"))
        elif not np.issubdtype(depot.dtype, np.integer):
            issues.append(Issue("DEPOT_SECTION", f"depots must be node numbers, got {depot.tolist()!r}"))
        else:
            out = [int(d) + 1 for d in depot if not 0 <= d < n_nodes]
            if out:
                issues.append(Issue("DEPOT_SECTION", f"node(s) {out} do not exist (nodes 1..{n_nodes})"))
            if len(set(depot.tolist())) != depot.size:
                issues.append(Issue("DEPOT_SECTION", "lists a depot twice"))
    if issues:
        raise InputError(source, issues)
    depots = [int(d) for d in depot]
    is_depot = np.zeros(n_nodes, dtype=bool)
    is_depot[depots] = True
    customers = np.flatnonzero(~is_depot)
    n_cust, n_dep = len(customers), len(depots)
    if n_cust == 0:
        raise InputError(source, [Issue("NODE_COORD_SECTION", "every node is a depot; there is no customer")])
    if robots is not None:
        n_robots, r_note = robots, f"robots: {robots} (--robots)"
        if robots < n_dep:
            raise InputError(source, [Issue("--robots", f"{robots} robot{'s' if robots != 1 else ''} cannot start at {n_dep} depots; "
                                                        f"give at least {n_dep}")])
    elif vehicles is not None:
        n_robots = max(vehicles, n_dep)
        r_note = f"robots: {n_robots} (the VEHICLES field{'' if n_robots == vehicles else f' {vehicles}, raised to one per depot'})"
    else:
        need = math.ceil(n_cust / m_max)
        n_robots = max(need, n_dep)
        r_note = (f"robots: {n_robots} = ceil({n_cust} customers / m_max {m_max})"
                  + ("" if n_robots == need else ", raised to one per depot") + " (the file has no VEHICLES field)")
    how = ("--robots" if robots is not None else "the VEHICLES field" if vehicles is not None
           else "ceil(customers / m_max)")
    too_big = size_issues(n_robots, n_cust, "--robots" if robots is not None else "VEHICLES", "NODE_COORD_SECTION")
    if too_big:  # before a robot is built
        raise InputError(source, too_big)
    cap = capacity_issue(n_robots, m_max, n_cust, how)
    if cap is not None:
        raise InputError(source, [cap])
    with np.errstate(over="ignore"):
        xy = xy * scale
    far = coordinate_issues(xy, "NODE_COORD_SECTION", lambda i: f"node {i + 1}")
    if far:
        raise InputError(source, far)
    cxy, dxy = xy[customers], xy[depots]
    for i, j in coincidences(cxy):
        issues.append(Issue("NODE_COORD_SECTION", f"node {customers[j] + 1} is at the same point as node "
                                                  f"{customers[i] + 1}; sensors must be distinct points"))
    for i, k in coincidences(cxy, dxy):
        issues.append(Issue("NODE_COORD_SECTION", f"node {customers[i] + 1} is on depot node {depots[k] + 1}; a "
                                                  "sensor on a robot's start has no heading rule"))
    if issues:
        raise InputError(source, issues)
    theta = depot_headings(dxy, cxy, heading)
    per_depot = [0] * n_dep
    robot_rows = []
    for k in range(n_robots):
        d = k % n_dep
        per_depot[d] += 1
        robot_rows.append({"id": f"D{depots[d] + 1}_{per_depot[d]}", "x": float(dxy[d, 0]), "y": float(dxy[d, 1]),
                           "theta": float(theta[d])})
    sensors = [{"id": f"C{j + 1}", "x": float(xy[j, 0]), "y": float(xy[j, 1])} for j in customers]
    file_name = data.get("name")
    inst_name = name or (str(file_name).strip() if isinstance(file_name, (str, int)) and str(file_name).strip()
                         else default_name(source))
    inst = build_instance(source, name=inst_name, robots=robot_rows, sensors=sensors, m_max=m_max,
                          comm_range=comm_range)
    notes = [r_note + (f", dealt to {n_dep} depots in turn" if n_dep > 1 else ""),
             f"headings: {heading}",
             f"units: the file's coordinates x {scale:g} = metres" if scale != 1 else
             "units: the file's coordinates kept as metres (--scale to change)"]
    dropped = [k.upper() for k in ("capacity", "demand", "service_time", "time_window", "edge_weight") if k in data]
    # (NODE_IDS is ours: the node numbers, used above)
    if dropped:
        notes.append(f"dropped: {', '.join(dropped)} (m_max bounds each tour)")
    return ImportResult(inst, notes)


def import_vrplib(path: str | Path, *, m_max: int, robots: int | None = None, heading: str = "centroid",
                  scale: float = 1.0, name: str | None = None, comm_range: float | None = None) -> ImportResult:
    """Read a VRPLIB file (:func:`read_vrplib`) and map it (:func:`vrplib_to_instance`)."""
    return vrplib_to_instance(read_vrplib(path), source=path, m_max=m_max, robots=robots, heading=heading,
                              scale=scale, name=name, comm_range=comm_range)
