"""Check a plan made by anything: ``mes-bench verify INSTANCE PLAN.json``.

A plan file is JSON with a ``routes`` object mapping robot ids to their sensor ids in visiting
order (the ``routes`` column of ``results.csv``, and the files ``mes-bench run`` writes under
``plans/``); other fields are ignored. Robots left out have no tour.

* A malformed file (not JSON, no ``routes`` object, a route that is not a list of sensor ids) is an
  :class:`~mes_bench.errors.InputError` naming the file, the field and the reason.
* A plan that is not a solution gets every violation at once: an unknown robot or sensor, a tour
  longer than ``m_max``, a sensor visited twice, a sensor not visited
  (:func:`mes_bench.partition.plan_issues`); for a v2 instance with battery budgets, a tour whose
  energy, recomputed as below, is over its robot's ``battery_j``.
* A solution's team energy and each robot's are recomputed here, by a fresh route oracle that
  plans every segment of the plan (never read from the file or a cache); with a
  ``references.csv`` (the library's table: beside the instance file, or given) that names the
  instance, the gap to its best-known energy, and whether that one is proven optimal.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

from mes_bench.errors import InputError, Issue
from mes_bench.instance import Instance, load_json
from mes_bench.partition import plan_issues
from mes_bench.results import relative_gap

#: Largest plan file read (a plan of 1,000 sensors is about 10 KB).
MAX_PLAN_BYTES = 16 * 1024 * 1024
#: The library's table of reference values, looked for beside the instance file.
REFERENCES = "references.csv"


@dataclass
class Verdict:
    """What :func:`verify_plan` found."""

    instance: Instance
    routes: dict[str, list[str]]
    issues: list[str]
    energy_j: float | None = None
    robot_energy_j: dict[str, float] = field(default_factory=dict)
    planner: str = ""
    reference: dict | None = None

    @property
    def feasible(self) -> bool:
        return not self.issues

    @property
    def gap(self) -> float | None:
        """``Delta = |x - y| / max(x, y)`` to the reference's best-known energy, where there is one."""
        if self.energy_j is None or self.reference is None:
            return None
        return float(relative_gap(self.energy_j, self.reference["best_known_j"]))


def read_plan(path: str | Path) -> dict[str, list[str]]:
    """The ``routes`` of a plan file; :class:`InputError` (file, field, reason) when malformed."""
    path = Path(path)
    data = load_json(path, MAX_PLAN_BYTES)
    if not isinstance(data, dict):
        raise InputError(path, [Issue("(file)", f"a plan is a JSON object with a 'routes' object, got a "
                                                f"{type(data).__name__}")])
    if "routes" not in data:
        raise InputError(path, [Issue("routes", "missing: a plan maps robot ids to sensor ids in visiting order")])
    routes = data["routes"]
    if not isinstance(routes, dict):
        raise InputError(path, [Issue("routes", f"expected an object (robot id -> list of sensor ids), "
                                                f"got a {type(routes).__name__}")])
    issues = []
    for robot, route in routes.items():
        if not isinstance(route, list):
            issues.append(Issue(f"routes.{robot}", f"expected a list of sensor ids, got a {type(route).__name__}"))
            continue
        for k, sensor in enumerate(route):
            if not isinstance(sensor, str):
                issues.append(Issue(f"routes.{robot}[{k}]", f"expected a sensor id (a string), got {sensor!r}"))
    if issues:
        raise InputError(path, issues)
    return {str(r): list(route) for r, route in routes.items()}


def read_references(path: str | Path) -> dict[str, dict]:
    """A references table (``references.csv``) by instance: each row with ``best_known_j`` and
    ``lower_bound_j`` as floats (``nan`` where empty) and ``file``; empty where the file is absent.

    Raises
    ------
    InputError
        The file exists but is not a readable table, or a number field is not a number (line, field).
    """
    path = Path(path)
    if not path.is_file():
        return {}
    try:
        with open(path, newline="", encoding="utf-8") as f:
            reader = csv.DictReader(f)
            rows = list(reader)
            fields = reader.fieldnames or []
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise InputError(path, [Issue("(file)", f"not a readable references table: {exc}")]) from None
    if rows and "instance" not in fields:
        raise InputError(path, [Issue("instance", "missing column (a references.csv has one row per instance)")])
    out = {}
    for k, row in enumerate(rows, start=2):
        for col in ("best_known_j", "lower_bound_j"):
            try:
                row[col] = float(row[col]) if row.get(col) not in (None, "") else math.nan
            except ValueError:
                raise InputError(path, [Issue(f"line {k}: {col}", f"not a number: {row[col]!r}")]) from None
        row["file"] = str(path)
        out[row["instance"]] = row
    return out


def load_reference(instance_name: str, path: str | Path) -> dict | None:
    """The row of ``instance_name`` in a references table (:func:`read_references`); ``None`` if the
    file or the row is absent, or the row knows no energy yet."""
    row = read_references(path).get(instance_name)
    return row if row is not None and math.isfinite(row["best_known_j"]) else None


def robot_energies(instance: Instance, routes: dict[str, list[str]], oracle) -> dict[str, float]:
    """Energy (J) of each robot's tour in ``routes`` (robots with a tour only) through ``oracle``,
    summed per robot as the action table and the oracle sum them. Give a new oracle
    (:class:`~mes_bench.routes.RouteOracle` of ``instance``) for energies planned afresh; the plan
    need not visit every sensor."""
    index = {sid: j for j, sid in enumerate(instance.sensor_ids)}
    out = {}
    for i, rid in enumerate(instance.robot_ids):
        seq = [index[s] for s in routes.get(rid, [])]
        if seq:
            out[rid] = float(oracle.tour_energy(i, seq))
    return out


def verify_plan(instance: Instance, routes: dict[str, list[str]], planner, *,
                references: str | Path | None = None) -> Verdict:
    """Check ``routes`` against ``instance``; for a solution, recompute its energy with ``planner``.

    Every segment is planned afresh by a new route oracle (nothing is read from a cache), summed
    per robot as the action table and the oracle sum them.
    """
    from mes_bench.routes import RouteOracle

    verdict = Verdict(instance, routes, plan_issues(instance, routes), planner=getattr(planner, "name", ""))
    if not verdict.feasible:
        return verdict
    verdict.robot_energy_j = robot_energies(instance, routes, RouteOracle(instance, planner))
    batteries = dict(zip(instance.robot_ids, instance.batteries_j()))
    over = [f"robot {rid!r}: its tour uses {e:,.6f} J, over its battery budget of {batteries[rid]:,.6f} J "
            f"(battery_j)" for rid, e in verdict.robot_energy_j.items() if e > batteries[rid]]
    if over:
        verdict.issues = over
        return verdict
    verdict.energy_j = float(sum(verdict.robot_energy_j.values()))
    if references is not None:
        verdict.reference = load_reference(instance.name, references)
    return verdict


def render(verdict: Verdict, instance_path: str, plan_path: str) -> str:
    """The verdict as text: the violations, or the energies (and the reference's gap)."""
    inst = verdict.instance
    if not verdict.feasible:
        lines = [f"{plan_path}: not a solution of {instance_path} ({inst.name}): "
                 f"{len(verdict.issues)} violation(s):"]
        lines += [f"  - {i}" for i in verdict.issues]
        return "\n".join(lines) + "\n"
    lines = [f"{plan_path}: a solution of {instance_path} ({inst.name}): every one of the {inst.n_sensors} sensors "
             f"visited once, {len(verdict.robot_energy_j)} of {inst.n_robots} robots drive a tour",
             f"team energy {verdict.energy_j:,.6f} J (recomputed: every segment planned afresh, "
             f"{verdict.planner} planner)"]
    ref = verdict.reference
    if ref is not None:
        proven = "proven optimal" if ref["status"] == "proven" else "best known, not proven optimal"
        lines.append(f"gap {100 * verdict.gap:.4f}% to the reference {ref['best_known_j']:,.6f} J ({proven}; "
                     f"{ref['file']})")
    budgets = dict(zip(inst.robot_ids, inst.batteries_j()))
    lines.append("robot  sensors  energy (J)" + ("  budget (J)" if inst.has_budgets else ""))
    for rid in inst.robot_ids:
        if rid in verdict.robot_energy_j:
            cap = f"  {budgets[rid]:,.6f}" if inst.has_budgets else ""
            lines.append(f"{rid:<6} {len(verdict.routes[rid]):>7}  {verdict.robot_energy_j[rid]:,.6f}{cap}")
    return "\n".join(lines) + "\n"
