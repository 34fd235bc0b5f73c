"""What every importer shares: headings, argument checks, building, validating, writing."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mes_bench.errors import InputError, Issue
from mes_bench.instance import (COORD_LIMIT_M, MAX_ROBOTS, MAX_SENSORS, SAME_POINT_M, SCHEMA_VERSION, Instance,
                                coincident_pairs, parse_instance)

#: Heading rules for robots placed at depots (``--heading``):
#:
#: ``centroid`` (default)
#:     face the centroid of all customers (the direction the work lies in); a depot that
#:     sits on the centroid (closer than :data:`~mes_bench.instance.SAME_POINT_M`) faces its
#:     nearest customer instead;
#: ``nearest``
#:     face the nearest customer (ties: the one listed first);
#: ``east``
#:     ``theta = 0`` for every robot.
HEADING_RULES = ("centroid", "nearest", "east")


class MissingDependencyError(RuntimeError):
    """An importer needs an optional package that is not installed (the message names the extra)."""


@dataclass
class ImportResult:
    """A validated imported instance and what the mapping did.

    Attributes
    ----------
    instance
        The instance (validated like any instance file).
    notes
        One line per choice or dropped field worth telling the user (robots per depot and
        why, the heading rule, the unit, ignored fields).
    """

    instance: Instance
    notes: list[str] = field(default_factory=list)


def check_options(source: str | Path, *, m_max: int, scale: float, heading: str,
                  comm_range: float | None) -> list[Issue]:
    """Issues with the importer options that do not depend on the file's content."""
    issues = []
    if not (isinstance(m_max, int) and m_max >= 1):
        issues.append(Issue("--m-max", f"must be an integer >= 1, got {m_max!r}"))
    if not (math.isfinite(scale) and scale > 0):
        issues.append(Issue("--scale", f"must be a positive finite number (metres per file unit), got {scale!r}"))
    if heading not in HEADING_RULES:
        issues.append(Issue("--heading", f"unknown rule {heading!r} (choose from {', '.join(HEADING_RULES)})"))
    if comm_range is not None and not (math.isfinite(comm_range) and comm_range > 0):
        issues.append(Issue("--comm-range", f"must be a positive number of metres, got {comm_range!r}"))
    return issues


def depot_headings(depots_xy: np.ndarray, customers_xy: np.ndarray, rule: str) -> np.ndarray:
    """Heading (rad, in ``(-pi, pi]``) of a robot at each depot under ``rule``.

    Parameters
    ----------
    depots_xy
        ``(D, 2)`` depot positions (m).
    customers_xy
        ``(C, 2)`` customer positions (m), ``C >= 1``.
    rule
        One of :data:`HEADING_RULES`.

    Returns
    -------
    numpy.ndarray
        ``(D,)`` headings, counter-clockwise from +x.
    """
    depots_xy = np.asarray(depots_xy, dtype=float).reshape(-1, 2)
    customers_xy = np.asarray(customers_xy, dtype=float).reshape(-1, 2)
    if rule == "east":
        return np.zeros(len(depots_xy))
    # nearest customer of each depot (argmin takes the first of equals)
    d = np.linalg.norm(customers_xy[None, :, :] - depots_xy[:, None, :], axis=-1)
    nearest = customers_xy[np.argmin(d, axis=1)] - depots_xy
    if rule == "nearest":
        target = nearest
    elif rule == "centroid":
        target = customers_xy.mean(axis=0)[None, :] - depots_xy
        on_centroid = np.hypot(target[:, 0], target[:, 1]) < SAME_POINT_M
        target = np.where(on_centroid[:, None], nearest, target)
    else:
        raise ValueError(f"unknown heading rule {rule!r} (choose from {', '.join(HEADING_RULES)})")
    return np.arctan2(target[:, 1], target[:, 0])


def coincidences(xy: np.ndarray, other: np.ndarray | None = None) -> list[tuple[int, int]]:
    """Pairs of points closer than :data:`SAME_POINT_M`, by the loader's own search and test
    (:func:`mes_bench.instance.coincident_pairs`), so that a pair the loader accepts is never refused
    here; like the loader, at most :data:`~mes_bench.instance.MAX_ISSUES_SHOWN` pairs are listed.

    With ``other`` ``None``: pairs ``(i, j)``, ``i < j``, within ``xy``; otherwise pairs
    ``(i, k)`` of a point of ``xy`` and a point of ``other``. Sorted.
    """
    a = np.asarray(xy, dtype=float).reshape(-1, 2)
    b = None if other is None else np.asarray(other, dtype=float).reshape(-1, 2)
    pairs, _ = coincident_pairs(a, b)
    return [(int(i), int(j)) for i, j in pairs]


def size_issues(n_robots: int, n_customers: int, robots_field: str, customers_field: str) -> list[Issue]:
    """The limits of instance files (robots, sensors), checked before anything is built from the counts."""
    out = []
    if n_robots > MAX_ROBOTS:
        out.append(Issue(robots_field, f"{n_robots:,} robots exceed the limit of {MAX_ROBOTS:,} of an instance file"))
    if n_customers > MAX_SENSORS:
        out.append(Issue(customers_field, f"{n_customers:,} customers exceed the limit of {MAX_SENSORS:,} sensors"))
    return out


def coordinate_issues(xy: np.ndarray, field_name: str, label) -> list[Issue]:
    """Points (already scaled to metres) outside ``|x|, |y| <= COORD_LIMIT_M``: the first five, by ``label(i)``.

    Checked before any distance is computed (a k-d tree over ``1e300`` overflows).
    """
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    with np.errstate(over="ignore", invalid="ignore"):
        bad = np.flatnonzero(~(np.abs(xy) <= COORD_LIMIT_M).all(axis=1))
    return [Issue(field_name, f"{label(int(i))}: coordinates ({xy[i, 0]:.6g}, {xy[i, 1]:.6g}) m are outside "
                              f"|x|, |y| <= {COORD_LIMIT_M:g} m (after --scale)") for i in bad[:5]]


def capacity_issue(n_robots: int, m_max: int, n_customers: int, how: str) -> Issue | None:
    """The ``--m-max`` issue when ``n_robots x m_max`` cannot cover every customer, else ``None``."""
    if m_max > n_customers:
        return Issue("--m-max", f"m_max {m_max} exceeds the number of customers ({n_customers})")
    if n_robots * m_max < n_customers:
        return Issue("--m-max", f"{n_robots} robots ({how}) x m_max {m_max} = {n_robots * m_max} "
                                f"sensor visits < {n_customers} customers; raise --m-max or the number of robots")
    return None


def build_instance(source: str | Path, *, name: str, robots: list[dict], sensors: list[dict], m_max: int,
                   comm_range: float | None) -> Instance:
    """Validate the mapped data as an :class:`Instance`; problems are reported against ``source``."""
    data: dict = {"schema_version": SCHEMA_VERSION, "name": name, "robots": robots, "sensors": sensors,
                  "m_max": m_max}
    if comm_range is not None:
        data["comm_range"] = float(comm_range)
    try:
        return parse_instance(data, source=source)
    except InputError as exc:
        # The importer's own checks should have caught these; say what the output would break.
        raise InputError(source, [Issue(f"(imported instance) {i.field}", i.reason) for i in exc.issues]) from None


def write_instance(instance: Instance, out: str | Path, *, source: str | Path | None = None) -> Path:
    """Write ``instance`` to ``out`` atomically, after checking the exact text validates.

    The JSON text is parsed back and validated before anything touches ``out``, and the
    write goes through a temporary file and a rename, so ``out`` is either the complete,
    valid instance or left as it was. Refuses to overwrite ``source`` (the file imported).
    """
    from mes_bench.fileio import atomic_write_text

    out = Path(out)
    if source is not None and out.exists() and out.resolve() == Path(source).resolve():
        raise InputError(out, [Issue("--out", "is the file being imported; choose another output file")])
    if out.is_dir():
        raise InputError(out, [Issue("--out", "is a folder; give a file name")])
    if out.exists() and not out.is_file():  # a device, a pipe, a socket: never replaced by a file
        raise InputError(out, [Issue("--out", "exists and is not a regular file")])
    text = instance.to_json()
    parse_instance(json.loads(text), source=out)
    atomic_write_text(out, text)
    return out


def default_name(path: str | Path) -> str:
    """The instance name for an imported file: its stem (``p01`` for ``data/p01.txt``)."""
    return Path(path).stem or Path(path).name
