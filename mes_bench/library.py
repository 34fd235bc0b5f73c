"""The benchmark library: instance families at several sizes, and their reference values.

:data:`SPEC` lists the library's instances (family, sensors, ``m_max``, seed);
:func:`build` writes them (:func:`mes_bench.families.family_instance`) with a README that says
how each family was made. :func:`update_references` runs solvers on them and keeps, per
instance, the best plan that verifies (``plans/<instance>.plan.json``, energy recomputed from
freshly planned segments) and the best proven lower bound, in ``references.csv``:

``instance, family, n_robots, n_sensors, m_max, best_known_j, lower_bound_j, status, proven_gap,
plan_solver, plan_options, bound_solver, wall_s, time_limit_s, commit``

``status`` is ``proven`` when an exact solver proved the best-known energy optimal (or the bound
meets it to 1e-6), else ``open``. A value changes only for a better one: a plan that verifies and
costs less, a higher bound; a bound is never lowered, and a stored plan that no longer verifies
is dropped with a warning (its energy is recomputed on every update, never trusted).
"""

from __future__ import annotations

import csv
import io
import json
import math
import warnings
from dataclasses import dataclass
from pathlib import Path

from mes_bench.errors import InputError, Issue
from mes_bench.families import FAMILIES, family_instance, family_of
from mes_bench.fileio import atomic_write_text, safe_name
from mes_bench.instance import load_instance
from mes_bench.provenance import provenance
from mes_bench.verify import read_plan, read_references, verify_plan

#: Relative tolerance under which a bound proves a plan optimal.
PROVEN_TOL = 1e-6
#: Columns of ``references.csv``.
COLUMNS = ["instance", "family", "n_robots", "n_sensors", "m_max", "best_known_j", "lower_bound_j", "status",
           "proven_gap", "plan_solver", "plan_options", "bound_solver", "wall_s", "time_limit_s", "commit"]
#: Solvers whose plans and bounds the references take by default: the exact references and the
#: strongest heuristics (each skips, with its reason, what it cannot do at a size).
DEFAULT_SOLVERS = ("milp", "branch-price", "coalition-rr", "coalition-br", "pyvrp")


@dataclass(frozen=True)
class Entry:
    """One instance of the library."""

    family: str
    n_sensors: int
    m_max: int | None = None
    seed: int = 1

    def instance(self):
        return family_instance(self.family, self.n_sensors, self.m_max, self.seed)


def _spec() -> tuple[Entry, ...]:
    out = []
    for fam in ("uniform", "clustered", "depot", "ring", "tight", "long", "light", "heavy", "budget", "mule"):
        out += [Entry(fam, 16), Entry(fam, 24), Entry(fam, 80), Entry(fam, 200)]
    out += [Entry(f, 40) for f in ("uniform", "clustered", "depot", "ring")]
    out += [Entry("tight", 120), Entry("heavy", 120)]
    out += [Entry("uniform", 500), Entry("clustered", 1000)]
    return tuple(out)


#: The library: 10 families at 16, 24 (small: the action table fits where m_max allows), 80 (medium)
#: and 200 (large) sensors, 40 sensors for four of them, 120 for two, and two huge instances.
SPEC = _spec()


def reference_cases(lib_dir: str | Path, *, min_sensors: int = 0, max_sensors: float = math.inf,
                    families=None) -> list[tuple[Path, object, dict]]:
    """``(path, instance, reference row)`` of every instance of ``lib_dir`` (in file-name order) with
    ``min_sensors <= M <= max_sensors``, of one of ``families`` (all by default), and a row in its
    ``references.csv`` (:func:`mes_bench.verify.read_references`): what the measurement scripts and
    benchmarks run on."""
    lib_dir = Path(lib_dir)
    refs = read_references(lib_dir / "references.csv")
    out = []
    for path in sorted(lib_dir.glob("*.json")):
        inst = load_instance(path)
        if (min_sensors <= inst.n_sensors <= max_sensors and inst.name in refs
                and (families is None or family_of(inst.name) in families)):
            out.append((path, inst, refs[inst.name]))
    return out


def build(out_dir: str | Path, spec: tuple[Entry, ...] = SPEC) -> list[Path]:
    """Write every instance of ``spec`` to ``out_dir`` (``<name>.json``) and ``README.md``."""
    out_dir = Path(out_dir)
    paths = []
    rows = []
    for e in spec:
        inst = e.instance()
        path = out_dir / f"{safe_name(inst.name)}.json"
        atomic_write_text(path, inst.to_json())
        paths.append(path)
        rows.append(f"| `{path.name}` | {e.family} | {inst.n_robots} | {inst.n_sensors} | {inst.m_max} | {e.seed} |")
    fams = "\n".join(f"- **{f.name}**: {f.description}." for f in FAMILIES.values())
    readme = f"""# The benchmark library

{len(spec)} instances of {len({e.family for e in spec})} families, written by `mes-bench library`
from the list `mes_bench.library.SPEC` (each instance: `mes_bench.families.family_instance(family,
sensors, m_max, seed)`, a seeded `numpy.random.Generator`; the same command writes the same files).
Names say family, robots x sensors, `m_max` and seed.

## Families

{fams}

Every family keeps the point density of `mes-bench generate` (a square of side `5 sqrt(N + M)` m)
and, unless it fixes them, `N = ceil(M / (m_max - 1))` robots (one slot of slack per robot).

## Reference values

`references.csv` holds, per instance, the best-known energy and the best proven lower bound, whether
the best-known plan is proven optimal, the proven gap, which solver found each, the time limit
and the commit; `plans/<instance>.plan.json` the best-known plans (the format `mes-bench verify`
reads). `mes-bench references update DIR [--time-limit S]` reruns the solvers and changes a value
only for a better plan that verifies or a higher bound.

## Instances

| file | family | robots | sensors | m_max | seed |
|---|---|---|---|---|---|
""" + "\n".join(rows) + "\n"
    atomic_write_text(out_dir / "README.md", readme)
    return paths


# -- references ------------------------------------------------------------------------------------
def update_references(lib_dir: str | Path, *, time_limit_s: float = 600.0, solvers=DEFAULT_SOLVERS,
                      jobs: int = 1, progress: bool = True, runs_dir: str | Path | None = None,
                      planner: str = "continuous", memory_limit_bytes: int | None | str = "default") -> list[dict]:
    """Run ``solvers`` on every instance of ``lib_dir`` and improve its references (module docstring).

    The run goes to ``runs_dir`` (default ``lib_dir/.runs/<time limit>``, resumable like any run).
    Returns the new rows. A stored plan is verified again first (a fresh route oracle), so a
    stored energy is never taken on trust.
    """
    from mes_bench.bench.config import RunConfig
    from mes_bench.bench.runner import load_instances, run
    from mes_bench.paths import make_planner

    lib_dir = Path(lib_dir)
    loaded = load_instances([lib_dir])
    runs_dir = Path(runs_dir) if runs_dir is not None else lib_dir / ".runs" / f"limit_{time_limit_s:g}s"
    memory = {} if memory_limit_bytes == "default" else {"memory_limit_bytes": memory_limit_bytes}
    config = RunConfig(solvers=list(solvers), seeds=1, time_limit_s=time_limit_s, planner=planner, figures=False,
                       partition="none", jobs=jobs, **memory)
    result = run([p for p, _ in loaded], config, runs_dir, progress=progress, command="mes-bench references update")
    df = result.results
    stored = read_references(lib_dir / "references.csv")
    commit = provenance().get("git_commit", "")
    rows = []
    for path, inst in loaded:
        name = inst.name
        planner_obj = make_planner(planner, inst)
        old = stored.get(name, {})
        best_e, best_plan, plan_solver, plan_options = math.inf, None, "", ""
        plan_file = lib_dir / "plans" / f"{safe_name(name)}.plan.json"
        if plan_file.is_file():
            verdict = verify_plan(inst, read_plan(plan_file), planner_obj)
            if verdict.feasible:
                best_e, best_plan = verdict.energy_j, verdict.routes
                plan_solver, plan_options = old.get("plan_solver", ""), old.get("plan_options", "")
            else:
                warnings.warn(f"{plan_file}: the stored plan no longer verifies ({verdict.issues[0]}); dropped",
                              stacklevel=2)
        g = df[df["instance"] == name]
        for row in g.itertuples(index=False):
            if not isinstance(row.routes, str) or not row.routes or not bool(row.acceptable):
                continue
            verdict = verify_plan(inst, json.loads(row.routes), planner_obj)
            if verdict.feasible and verdict.energy_j < best_e * (1 - 1e-12):
                best_e, best_plan, plan_solver, plan_options = verdict.energy_j, verdict.routes, row.solver, row.options
        bound, bound_solver = old.get("lower_bound_j", math.nan), old.get("bound_solver", "")
        proven = old.get("status") == "proven" and math.isfinite(best_e) and abs(best_e - bound) <= PROVEN_TOL * best_e
        for row in g.itertuples(index=False):
            b = float(row.lower_bound_j) if row.lower_bound_j == row.lower_bound_j else math.nan
            if row.kind == "exact" and row.status == "optimal" and math.isfinite(row.energy_j):
                b = float(row.energy_j)
            if math.isfinite(b) and not (b <= bound):  # higher, or the first
                bound, bound_solver = b, row.solver
        if math.isfinite(bound) and math.isfinite(best_e) and bound > best_e * (1 + PROVEN_TOL):
            raise InputError(lib_dir / "references.csv", [Issue(name, f"bound {bound:.9g} J above the best plan "
                                                                      f"{best_e:.9g} J: a solver is wrong")])
        if math.isfinite(best_e) and math.isfinite(bound) and best_e - bound <= PROVEN_TOL * best_e:
            proven = True
        if best_plan is not None:
            atomic_write_text(plan_file, json.dumps({"instance": name, "solver": plan_solver, "energy_j": best_e,
                                                     "routes": best_plan}, indent=1) + "\n")
        walls = g["wall_s"].astype(float)
        rows.append({"instance": name, "family": family_of(name), "n_robots": inst.n_robots,
                     "n_sensors": inst.n_sensors, "m_max": inst.m_max,
                     "best_known_j": best_e if math.isfinite(best_e) else "",
                     "lower_bound_j": bound if math.isfinite(bound) else "",
                     "status": "proven" if proven else "open",
                     "proven_gap": max(0.0, (best_e - bound) / best_e)  # round-off may put the bound a hair above
                     if math.isfinite(best_e) and math.isfinite(bound) else "",
                     "plan_solver": plan_solver, "plan_options": plan_options, "bound_solver": bound_solver,
                     "wall_s": float(walls.sum()) if len(walls) else "", "time_limit_s": time_limit_s, "commit": commit})
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=COLUMNS, lineterminator="\n")
    writer.writeheader()
    for r in sorted(rows, key=lambda r: r["instance"]):
        # every digit of a float: a stored energy is compared with a recomputed one
        writer.writerow({c: repr(v) if isinstance(v, float) else v for c, v in r.items()})
    atomic_write_text(lib_dir / "references.csv", text.getvalue())
    return rows
