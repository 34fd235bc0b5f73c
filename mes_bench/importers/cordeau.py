"""Cordeau's multi-depot VRP files (``p01``-``p23``, ``pr01``-``pr10``) as mes-bench instances.

The format (Cordeau, Gendreau and Laporte 1997; the files' README)::

    type m n t                      type 2 = MDVRP; m vehicles per depot; n customers; t depots
    D Q                             t lines: maximum route duration, vehicle capacity
    i x y d q f a list...           n customer lines: number, coordinates, service duration,
                                    demand, visit frequency, number of visit combinations,
                                    the combinations (and, in some files, a time window)
    i x y d q f a list...           t depot lines, same layout

The mapping: every depot becomes ``R`` robots at the depot's position (``R`` =
``--robots-per-depot``, default the file's ``m`` capped at ``ceil(n / m_max)``, the most robots
one depot needs to visit every customer on its own); every customer becomes a sensor;
headings follow :data:`~mes_bench.importers.common.HEADING_RULES`. Coordinates are abstract
units in the files; they are kept as metres, times ``--scale``. Durations, capacities,
demands, service times and visit combinations are dropped (the benchmark bounds a tour by
``m_max`` only).

Refused, with file, field and reason: a type other than 2, a malformed or truncated file,
non-finite numbers, duplicate customer or depot numbers, two customers at one point, a
customer on a depot, ``m_max`` above the number of customers, and
``depots x R x m_max < customers``.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mes_bench.errors import InputError, Issue
from mes_bench.importers.common import (
    ImportResult,
    build_instance,
    capacity_issue,
    check_options,
    coincidences,
    coordinate_issues,
    size_issues,
    default_name,
    depot_headings,
)

#: Problem types of Cordeau's format; only MDVRP maps onto the benchmark.
TYPES = {0: "VRP", 1: "PVRP", 2: "MDVRP", 3: "SDVRP", 4: "VRPTW", 5: "PVRPTW", 6: "MDVRPTW", 7: "SDVRPTW",
         8: "MDPVRP"}
MDVRP = 2
#: Fields a customer or depot line holds at least: ``i x y d q``.
MIN_NODE_FIELDS = 5


@dataclass(frozen=True)
class Node:
    """One customer or depot line: its number, position (file units) and line number."""

    number: int
    x: float
    y: float
    line: int


@dataclass(frozen=True)
class CordeauFile:
    """The parts of a Cordeau MDVRP file the mapping uses (plus the limits, for the record).

    Attributes
    ----------
    vehicles_per_depot
        ``m`` of the header.
    limits
        ``(D, Q)`` per depot: maximum route duration and vehicle load (not mapped).
    customers, depots
        The node lines, in file order.
    """

    vehicles_per_depot: int
    limits: tuple[tuple[float, float], ...]
    customers: tuple[Node, ...]
    depots: tuple[Node, ...]


def _content_lines(text: str) -> list[tuple[int, list[str]]]:
    """``(line number, tokens)`` of every non-blank line."""
    return [(k, line.split()) for k, line in enumerate(text.splitlines(), start=1) if line.strip()]


#: What a number of a Cordeau file looks like: ASCII digits, an optional sign, point and exponent
#: (Python's ``int()`` and ``float()`` alone also take ``3_7``, non-ASCII digits and ``inf``).
_INT = re.compile(r"[+-]?[0-9]+")
_FLOAT = re.compile(r"[+-]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][+-]?[0-9]+)?")


def _number(token: str, kind: type = float):
    if not (_INT if kind is int else _FLOAT).fullmatch(token):
        raise ValueError(token)
    value = kind(token)
    if kind is float and not math.isfinite(value):
        raise ValueError(token)
    return value


def read_cordeau(path: str | Path) -> CordeauFile:
    """Parse a Cordeau MDVRP file.

    Raises
    ------
    InputError
        Every problem found, each with ``line N (what)`` as the field and the reason.
    """
    from mes_bench.instance import read_bounded

    path = Path(path)
    raw = read_bounded(path)  # a folder, device, pipe or socket refused unopened; at most MAX_FILE_BYTES
    try:
        text = raw.decode("utf-8-sig")  # a leading byte-order mark is not part of the header
    except UnicodeDecodeError as exc:
        raise InputError(path, [Issue("(file)", f"cannot read: not UTF-8 ({exc.reason} at byte {exc.start})")]) from None
    lines = _content_lines(text)
    if not lines:
        raise InputError(path, [Issue("(file)", "is empty; expected the header line 'type m n t'")])
    k0, head = lines[0]
    field = f"line {k0} (header 'type m n t')"
    try:
        kind = _number(head[0], int)
    except ValueError:
        raise InputError(path, [Issue(field, f"type must be an integer, got {head[0]!r}; "
                                             "is this a Cordeau instance file?")]) from None
    if kind != MDVRP:
        what = TYPES.get(kind, "not a type of Cordeau's format")
        raise InputError(path, [Issue(f"{field}.type", f"type {kind} ({what}) cannot be mapped: only type 2 "
                                                       "(MDVRP: depots and customers, no periods, time "
                                                       "windows or split deliveries) can")])
    if len(head) != 4:
        raise InputError(path, [Issue(field, f"expected 4 integers 'type m n t', got {len(head)} fields: "
                                             f"{' '.join(head)!r}")])
    try:
        m, n, t = (_number(v, int) for v in head[1:])
    except ValueError:
        raise InputError(path, [Issue(field, f"m, n and t must be integers, got {' '.join(head[1:])!r}")]) from None
    issues = [Issue(f"{field}.{name}", f"must be >= 1, got {value}")
              for name, value in (("n", n), ("t", t)) if value < 1]
    if m < 0:
        issues.append(Issue(f"{field}.m", f"vehicles per depot must be >= 0, got {m}"))
    if issues:
        raise InputError(path, issues)
    expected = 1 + t + n + t
    if len(lines) < expected:
        last = lines[-1][0]
        raise InputError(path, [Issue("(file)", f"ends at line {last}: the header promises {t} depot limit lines, "
                                                f"{n} customer lines and {t} depot lines ({expected} non-blank "
                                                f"lines with the header), found {len(lines)}")])
    limits = []
    for k, tokens in lines[1:1 + t]:
        try:
            if len(tokens) != 2:
                raise ValueError
            limits.append((_number(tokens[0]), _number(tokens[1])))
        except ValueError:
            issues.append(Issue(f"line {k} (depot limits 'D Q')", f"expected two finite numbers, got {' '.join(tokens)!r}"))
    nodes: list[Node] = []
    for idx, (k, tokens) in enumerate(lines[1 + t:expected]):
        what = f"customer line {idx + 1} of {n}" if idx < n else f"depot line {idx - n + 1} of {t}"
        f = f"line {k} ({what})"
        if len(tokens) < MIN_NODE_FIELDS:
            issues.append(Issue(f, f"expected at least {MIN_NODE_FIELDS} fields 'i x y d q', got {len(tokens)}: "
                                   f"{' '.join(tokens)!r}"))
            continue
        try:
            number = _number(tokens[0], int)
        except ValueError:
            issues.append(Issue(f"{f}.i", f"must be an integer, got {tokens[0]!r}"))
            continue
        xy = []
        for axis, token in (("x", tokens[1]), ("y", tokens[2])):
            try:
                xy.append(_number(token))
            except ValueError:
                issues.append(Issue(f"{f}.{axis}", f"must be a finite number, got {token!r}"))
        if len(xy) == 2:
            nodes.append(Node(number, xy[0], xy[1], k))
    for k, tokens in lines[expected:]:
        issues.append(Issue(f"line {k}", f"unexpected data after the last depot line (the header says n = {n}, "
                                         f"t = {t}): {' '.join(tokens)[:60]!r}"))
        break
    if issues:
        raise InputError(path, issues)
    customers, depots = tuple(nodes[:n]), tuple(nodes[n:])
    for kind_name, group in (("customer", customers), ("depot", depots)):
        first: dict[int, int] = {}
        for node in group:
            if node.number in first:
                issues.append(Issue(f"line {node.line} ({kind_name} {node.number}).i",
                                    f"{kind_name} number {node.number} is also used on line {first[node.number]}"))
            else:
                first[node.number] = node.line
    if issues:
        raise InputError(path, issues)
    return CordeauFile(m, tuple(limits), customers, depots)


def choose_robots_per_depot(cf: CordeauFile, m_max: int, requested: int | None) -> tuple[int, str]:
    """``R`` and a sentence saying where it comes from."""
    if requested is not None:
        return requested, f"robots per depot: {requested} (--robots-per-depot; the file's m is {cf.vehicles_per_depot})"
    n = len(cf.customers)
    cap = math.ceil(n / m_max)
    m = cf.vehicles_per_depot
    if m < 1:
        return cap, (f"robots per depot: {cap} = ceil({n} customers / m_max {m_max}) (the file's m is {m}, "
                     "no vehicle count)")
    if m > cap:
        return cap, (f"robots per depot: {cap}, the file's m = {m} capped at ceil({n} customers / m_max {m_max}) "
                     f"= {cap}, the most robots one depot needs to visit every customer alone "
                     "(more identical robots at one depot only enlarge the game; --robots-per-depot overrides)")
    return m, f"robots per depot: {m} (the file's m)"


def cordeau_to_instance(cf: CordeauFile, *, source: str | Path, m_max: int, robots_per_depot: int | None = None,
                        heading: str = "centroid", scale: float = 1.0, name: str | None = None,
                        comm_range: float | None = None) -> ImportResult:
    """Map a parsed file to a validated :class:`~mes_bench.instance.Instance`.

    Parameters
    ----------
    cf
        From :func:`read_cordeau`.
    source
        The file's path (named in every error).
    m_max
        Most sensors per tour.
    robots_per_depot
        ``R``; ``None``: the file's ``m``, capped (see :func:`choose_robots_per_depot`).
    heading
        One of :data:`~mes_bench.importers.common.HEADING_RULES`.
    scale
        Metres per file unit.
    name
        Instance name (default: the file's stem).
    comm_range
        Optional communication range of the robots (m).

    Raises
    ------
    InputError
        With the file, the field (``--m-max``, ``line N (...)``) and the reason.
    """
    issues = check_options(source, m_max=m_max, scale=scale, heading=heading, comm_range=comm_range)
    if robots_per_depot is not None and robots_per_depot < 1:
        issues.append(Issue("--robots-per-depot", f"must be >= 1, got {robots_per_depot}"))
    if issues:
        raise InputError(source, issues)
    n, t = len(cf.customers), len(cf.depots)
    r, r_note = choose_robots_per_depot(cf, m_max, robots_per_depot)
    too_big = size_issues(t * r, n, "--robots-per-depot" if robots_per_depot is not None else "line 1 (m)",
                          "line 1 (n)")
    if too_big:  # before a robot is built
        raise InputError(source, too_big)
    cap = capacity_issue(t * r, m_max, n, f"{t} depots x {r} per depot")
    if cap is not None:
        raise InputError(source, [cap])
    with np.errstate(over="ignore"):
        cxy = np.array([[c.x, c.y] for c in cf.customers], dtype=float) * scale
        dxy = np.array([[d.x, d.y] for d in cf.depots], dtype=float) * scale
    far = (coordinate_issues(cxy, "customers", lambda i: f"line {cf.customers[i].line} (customer {cf.customers[i].number})")
           + coordinate_issues(dxy, "depots", lambda k: f"line {cf.depots[k].line} (depot {cf.depots[k].number})"))
    if far:
        raise InputError(source, far)
    for i, j in coincidences(cxy):
        a, b = cf.customers[i], cf.customers[j]
        issues.append(Issue(f"line {b.line} (customer {b.number})",
                            f"at the same point as customer {a.number} (line {a.line}); sensors must be distinct points"))
    for i, k in coincidences(cxy, dxy):
        c, d = cf.customers[i], cf.depots[k]
        issues.append(Issue(f"line {c.line} (customer {c.number})",
                            f"on depot {d.number} (line {d.line}); a sensor on a robot's start has no heading rule"))
    if issues:
        raise InputError(source, issues)
    theta = depot_headings(dxy, cxy, heading)
    robots = [{"id": f"D{d.number}_{k + 1}", "x": float(dxy[i, 0]), "y": float(dxy[i, 1]), "theta": float(theta[i])}
              for i, d in enumerate(cf.depots) for k in range(r)]
    sensors = [{"id": f"C{c.number}", "x": float(cxy[j, 0]), "y": float(cxy[j, 1])}
               for j, c in enumerate(cf.customers)]
    inst = build_instance(source, name=name or default_name(source), robots=robots, sensors=sensors,
                          m_max=m_max, comm_range=comm_range)
    notes = [r_note,
             f"headings: {heading}",
             f"units: the file's coordinates x {scale:g} = metres" if scale != 1 else
             "units: the file's abstract coordinates kept as metres (--scale to change)",
             ("dropped: route durations, vehicle capacities, demands, service times, visit combinations "
              "(m_max bounds each tour)")]
    return ImportResult(inst, notes)


def import_cordeau(path: str | Path, *, m_max: int, robots_per_depot: int | None = None, heading: str = "centroid",
                   scale: float = 1.0, name: str | None = None, comm_range: float | None = None) -> ImportResult:
    """Read and map a Cordeau MDVRP file (:func:`read_cordeau`, :func:`cordeau_to_instance`)."""
    return cordeau_to_instance(read_cordeau(path), source=path, m_max=m_max, robots_per_depot=robots_per_depot,
                               heading=heading, scale=scale, name=name, comm_range=comm_range)
