"""Run cells (instance x solver x seed) and collect one tidy results table.

The runner validates every input before it computes anything, builds (or reads
from the cache) each instance's action table, runs each cell, checks each returned
solution against the table, and writes, in ``out_dir``:

* ``cells.jsonl``: one line per finished cell, appended as cells finish;
* ``traces.jsonl``: each learner cell's per-iteration team energy and acceptability;
* ``results.csv``: the merged table, written only when every cell has run;
* ``groups.csv``: with ``partition="voronoi"``, the rows of each group's cells;
* ``report.md`` and ``figures/`` (by :mod:`mes_bench.report`).

**Resuming.** A cell is identified by its instance (and group), the action table's key,
the solver, its effective options, the seed, the time limit and the iteration cap. Cells
already in ``cells.jsonl`` with the same identity are not run again, so a rerun of an
interrupted run (Ctrl-C, a killed worker) picks up where it stopped and loses nothing that
finished. ``results.csv`` and ``report.md`` of an earlier run are removed before anything
runs, so a folder never holds a complete-looking table this run did not write.

**Partitioning.** With ``partition="voronoi"`` an instance with a ``comm_range`` is split
into communication groups (:mod:`mes_bench.partition`); every group with sensors is solved
on its own (its own action table and cells) and the team's row for a solver and seed is the
union of its groups' plans: energies and times add up, the plan is acceptable when every
group's is and the union visits every sensor once. The gap is against the sum of the
groups' optima (the partitioned problem's optimum).
"""

from __future__ import annotations

import json
import math
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd

from mes_bench.actions import build_action_table
from mes_bench.solving.contract import Budget, Solution
from mes_bench.errors import InputError, InputErrors, Issue
from mes_bench.fileio import atomic_write_text
from mes_bench.instance import Instance, find_instance_files, load_instance
from mes_bench.paths import DEFAULT_PLANNER, ENGINES, PLANNERS, make_planner
from mes_bench.problem import Problem
from mes_bench.provenance import provenance
from mes_bench.registry import get_solver, solver_class, solver_names, solver_spec

#: Solvers run when ``--solvers`` is not given: :func:`default_solvers`.
DEFAULT_SOLVERS = None


def default_solvers() -> list[str]:
    """Every registered solver except those that opt out of default runs (``in_default_run``)."""
    return [n for n in solver_names() if solver_spec(n).in_default_run]
#: The exact solver added as the gap reference when the selection has none.
REFERENCE_SOLVER = "milp"

RESULT_COLUMNS = [
    "instance", "file", "solver", "kind", "seed", "status", "energy_j", "lower_bound_j",
    "acceptable", "gap", "iterations", "converged_at", "build_s", "solve_s", "wall_s",
    "routes", "options", "n_robots", "n_sensors", "m_max", "actions_per_robot", "planner", "energy_engine",
    "table_build_s", "table_cached", "time_limit_s", "groups", "workers", "resumed", "info", "error",
    "mes_bench_version", "git_commit", "python", "machine", "versions",
]
REPORT_FILES = ("results.csv", "groups.csv", "report.md")
CELL_FILES = ("cells.jsonl", "traces.jsonl")


@dataclass
class RunConfig:
    """What to run. ``seeds`` seeds starting at ``seed0``; deterministic solvers run once."""

    solvers: list[str] | None = None
    solver_options: dict = field(default_factory=dict)
    seeds: int = 1
    seed0: int = 0
    time_limit_s: float | None = 60.0
    max_iter: int | None = None
    planner: str = DEFAULT_PLANNER
    energy_engine: str = "analytic"
    cache_dir: str | Path | None = None
    use_cache: bool = True
    figures: bool = True
    partition: str = "voronoi"  # applies to instances with a comm_range; "none" ignores it
    jobs: int = 1
    scheduler: object = None  # a Dask scheduler address or Client

    def __post_init__(self) -> None:
        if self.solvers is None:
            self.solvers = default_solvers()
        if self.seeds < 1:
            raise ValueError(f"seeds must be >= 1, got {self.seeds}")
        if not self.solvers:
            raise ValueError("no solver selected")
        Budget(self.time_limit_s, self.max_iter)  # validates
        if self.planner not in PLANNERS:
            raise ValueError(f"unknown planner {self.planner!r}; known: {', '.join(PLANNERS)}")
        if self.energy_engine not in ENGINES:
            raise ValueError(f"unknown energy engine {self.energy_engine!r}; known: {', '.join(ENGINES)}")
        if self.partition not in ("none", "voronoi"):
            raise ValueError(f"unknown partition {self.partition!r}; known: none, voronoi")
        if int(self.jobs) < 1:
            raise ValueError(f"jobs must be >= 1, got {self.jobs}")


@dataclass
class Prepared:
    """One unit ready to solve: an instance, or one communication group of it.

    ``parent`` is the instance's name; ``group`` the group index (``None``: the whole
    instance); ``partition`` the parent's :class:`mes_bench.partition.Partition` if split.
    """

    instance: Instance
    file: Path
    problem: Problem
    parent: str = ""
    group: int | None = None
    partition: object = None

    def __post_init__(self) -> None:
        self.parent = self.parent or self.instance.name

    @property
    def name(self) -> str:
        return self.parent if self.group is None else f"{self.parent}/g{self.group}"


def load_instances(paths: list[str | Path]) -> list[tuple[Path, Instance]]:
    """Validate every file first; raise :class:`InputErrors` listing all problems of all files."""
    files = find_instance_files(paths)
    loaded, errors = [], []
    for f in files:
        try:
            loaded.append((f, load_instance(f)))
        except InputError as exc:
            errors.append(exc)
    names: dict[str, Path] = {}
    for f, inst in loaded:
        if inst.name in names:
            errors.append(InputError(f, [Issue("name", f"instance name {inst.name!r} is also used by "
                                                       f"{names[inst.name]}; names must be unique in a run")]))
        else:
            names[inst.name] = f
    if errors:
        raise InputErrors(errors)
    return loaded


def resolve_solvers(names: list[str]) -> tuple[list[str], bool]:
    """Check names; add the reference MILP if no exact solver is selected.

    Returns the list to run and whether the reference was added.
    """
    known = set(solver_names())
    unknown = [n for n in names if n not in known]
    if unknown:
        raise KeyError(f"unknown solver(s) {', '.join(unknown)}; registered: {', '.join(sorted(known))}")
    seen: list[str] = []
    for n in names:
        if n not in seen:
            seen.append(n)
    if not any(solver_class(n).kind == "exact" for n in seen):
        return [REFERENCE_SOLVER, *seen], True
    return seen, False


def prepare(loaded, config: RunConfig, on_table: Callable[[str], None] | None = None) -> list[Prepared]:
    """Action tables of every unit: each instance, or each group of a partitioned one."""
    out = []
    for f, inst in loaded:
        units: list[tuple[Instance, int | None, object]] = [(inst, None, None)]
        if config.partition == "voronoi" and inst.comm_range is not None:
            from mes_bench.partition import split

            part = split(inst, boundary_cells=None)
            units = [(g.instance, g.index, part) for g in part.groups if g.instance is not None]
        for sub, group, part in units:
            planner = make_planner(config.planner, sub, config.energy_engine)
            table = build_action_table(sub, planner, cache_dir=config.cache_dir, use_cache=config.use_cache)
            prep = Prepared(sub, f, None, parent=inst.name, group=group, partition=part)
            prep.problem = Problem(table, prep.name)
            out.append(prep)
            if on_table:
                on_table(prep.name)
    return out


def cells_for(prepared: list[Prepared], solvers: list[str], config: RunConfig) -> list[tuple[int, str, int]]:
    """``(instance index, solver, seed)`` of every cell, in a fixed order."""
    seeds = list(range(config.seed0, config.seed0 + config.seeds))
    out = []
    for i in range(len(prepared)):
        for name in solvers:
            run_seeds = seeds[:1] if solver_for(name, config).is_deterministic() else seeds
            out.extend((i, name, s) for s in run_seeds)
    return out


def _jsonable(value):
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.floating,)):
        return float(value)
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def solver_for(name: str, config: RunConfig):
    """The solver ``name`` with the run-wide options that it accepts (e.g. ``utility``)."""
    known = solver_spec(name).defaults
    return get_solver(name, **{k: v for k, v in config.solver_options.items() if k in known})


def run_cell(prep: Prepared, solver_name: str, seed: int, config: RunConfig) -> dict:
    """Run one cell; return its results row (never raises for solver failures).

    A learner's per-iteration trace travels in the row under ``_trace`` (the runner
    writes it to ``traces.jsonl`` and drops it from the table).
    """
    problem = prep.problem
    budget = Budget(config.time_limit_s, config.max_iter)
    cls = solver_class(solver_name)
    row = {"instance": prep.name, "parent": prep.parent, "group": prep.group, "file": str(prep.file),
           "solver": solver_name, "kind": cls.kind, "seed": seed, "error": ""}
    solver = solver_for(solver_name, config)
    row["options"] = json.dumps({k: _jsonable(v) for k, v in solver.options.items()}, sort_keys=True)
    t0 = time.perf_counter()
    try:
        sol: Solution = solver.solve(problem, seed=seed, budget=budget)
        wall = time.perf_counter() - t0
    except Exception as exc:  # a failing solver is a result, not a crash of the run
        wall = time.perf_counter() - t0
        sol = None
        row["error"] = f"{type(exc).__name__}: {exc}"
        row["info"] = json.dumps({"traceback": traceback.format_exc(limit=5)})
    if sol is not None:
        row.update({
            "status": sol.status,
            "energy_j": sol.energy_j,
            "lower_bound_j": sol.lower_bound_j if sol.lower_bound_j is not None else math.nan,
            "acceptable": bool(sol.acceptable),
            "iterations": sol.iterations,
            "converged_at": sol.converged_at,
            "build_s": sol.build_s,
            "solve_s": sol.solve_s,
            "routes": json.dumps(problem.routes(sol.actions)) if sol.actions is not None else "",
            "info": json.dumps({k: _jsonable(v) for k, v in sol.info.items()}, sort_keys=True),
        })
        if sol.trace_energy is not None:
            row["_trace"] = {"energy_j": _jsonable(np.asarray(sol.trace_energy, dtype=float)),
                             "acceptable": _jsonable(np.asarray(sol.trace_acceptable, dtype=bool))}
    else:
        row.update({"status": "error", "energy_j": math.nan, "lower_bound_j": math.nan,
                    "acceptable": False, "iterations": None, "converged_at": None,
                    "build_s": math.nan, "solve_s": math.nan, "routes": ""})
    table = problem.table
    row.update({
        "wall_s": wall,
        "n_robots": table.n_robots, "n_sensors": table.n_sensors, "m_max": table.m_max,
        "actions_per_robot": table.n_actions, "planner": table.planner, "energy_engine": config.energy_engine,
        "table_build_s": table.build_s, "table_cached": table.cached,
        "time_limit_s": config.time_limit_s if config.time_limit_s is not None else math.nan,
    })
    return row


def relative_gap(x, y):
    """``Delta = |x - y| / max(x, y)`` (the paper's relative difference), elementwise."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        d = np.abs(x - y) / np.maximum(x, y)
    return np.where((x == y), 0.0, d)


def add_gaps(df: pd.DataFrame) -> pd.DataFrame:
    """Fill ``gap`` against each instance's best proven optimum (exact rows with status optimal).

    The gap of a plan that does not visit every sensor exactly once is left empty: it
    would compare the energy of a different task. A bound's gap is that of its value.
    """
    df = df.copy()
    exact = df[(df["kind"] == "exact") & (df["status"] == "optimal")]
    ref = exact.groupby("instance")["energy_j"].min()
    reference = df["instance"].map(ref)
    value = np.where(df["kind"] == "bound", df["lower_bound_j"],
                     np.where(df["acceptable"].astype(bool), df["energy_j"], np.nan))
    df["gap"] = relative_gap(value, reference.to_numpy(dtype=float))
    return df


def finish_table(rows: list[dict]) -> pd.DataFrame:
    prov = provenance()
    df = pd.DataFrame(rows)
    for k, v in prov.items():
        df[k] = v
    df = add_gaps(df)
    for col in RESULT_COLUMNS:
        if col not in df:
            df[col] = None
    df = df[RESULT_COLUMNS]
    order = {name: i for i, name in enumerate(dict.fromkeys(df["solver"]))}
    df = df.assign(_o=df["solver"].map(order)).sort_values(["instance", "_o", "seed"], kind="stable")
    return df.drop(columns="_o").reset_index(drop=True)


def clear_outputs(out_dir: Path, *, cells: bool = False) -> None:
    """Remove an earlier run's report files (and its cell logs if ``cells``)."""
    for name in REPORT_FILES + (CELL_FILES if cells else ()):
        (out_dir / name).unlink(missing_ok=True)
    figs = out_dir / "figures"
    if figs.is_dir():
        for f in figs.glob("*.png"):
            f.unlink()


def cell_key(prep: Prepared, solver: str, seed: int, config: RunConfig) -> str:
    """Identity of a cell for resuming (see the module docstring)."""
    options = solver_for(solver, config).options
    return json.dumps({"unit": prep.name, "table": prep.problem.table.key, "solver": solver, "seed": seed,
                       "options": {k: _jsonable(v) for k, v in options.items()},
                       "time_limit_s": config.time_limit_s, "max_iter": config.max_iter}, sort_keys=True)


def read_done(out_dir: Path) -> tuple[dict[str, dict], dict[str, dict]]:
    """Finished rows and traces of earlier runs in ``out_dir``, by cell key (torn last lines skipped)."""
    rows, traces = {}, {}
    for name, target in (("cells.jsonl", rows), ("traces.jsonl", traces)):
        path = out_dir / name
        if not path.exists():
            continue
        for line in path.read_text(encoding="utf-8").splitlines():
            try:
                item = json.loads(line)
            except json.JSONDecodeError:
                continue  # a line cut short by an interruption
            key = item.get("_key")
            if key:
                target[key] = item
    return rows, traces


def _team_info(parts: list[dict], groups: int, moved: int) -> dict:
    """The first group's solver info, with the partition's size; ``nash`` only if every group's is."""
    infos = [json.loads(r.get("info") or "{}") for r in parts]
    info = {**infos[0], "groups": groups, "moved_sensors": moved}
    flags = [i.get("nash") for i in infos]
    if all(f is not None for f in flags):
        info["nash"] = all(flags)
    return info


def _end_with_newline(path: Path) -> None:
    if path.exists() and path.stat().st_size:
        with open(path, "rb+") as f:
            f.seek(-1, 2)
            if f.read(1) != b"\n":
                f.write(b"\n")


def team_rows(rows: list[dict], preps: list[Prepared]) -> tuple[list[dict], list[dict]]:
    """Merge the rows of partitioned instances' groups into one team row per solver and seed.

    Returns ``(team rows, group rows)``; unpartitioned rows pass through unchanged.
    """
    by_parent: dict[str, list[Prepared]] = {}
    for p in preps:
        by_parent.setdefault(p.parent, []).append(p)
    out, groups = [], []
    merged: dict[tuple, list[dict]] = {}
    for row in rows:
        if row.get("group") is None or (isinstance(row.get("group"), float) and math.isnan(row["group"])):
            out.append({**row, "groups": 1})
            continue
        groups.append(row)
        merged.setdefault((row["parent"], row["solver"], row["seed"]), []).append(row)
    for (parent, solver, seed), parts in merged.items():
        units = by_parent[parent]
        if len(parts) != len(units):  # a deterministic solver's single seed, or a failed cell
            continue
        part = units[0].partition
        first = parts[0]
        routes: dict[str, list[str]] = {}
        for r in parts:
            if r.get("routes"):
                routes.update(json.loads(r["routes"]))
        planned = all(bool(r.get("routes")) for r in parts)
        visited = [s for v in routes.values() for s in v]
        all_sensors = sorted(s for g in part.groups for s in g.sensor_ids)
        acceptable = planned and all(bool(r["acceptable"]) for r in parts) and sorted(visited) == all_sensors
        statuses = {r["status"] for r in parts}
        status = next((s for s in ("error", "no_solution", "infeasible", "time_limit", "max_iter", "skipped")
                       if s in statuses), first["status"])
        for g in part.groups:  # robots of groups without sensors stay home
            for rid in g.robot_ids:
                routes.setdefault(rid, [])
        lb = [r["lower_bound_j"] for r in parts]
        team = {**first, "instance": parent, "group": None, "status": status, "groups": len(units),
                "energy_j": float(sum(r["energy_j"] for r in parts)) if planned else math.nan,
                "lower_bound_j": float(sum(lb)) if all(x is not None and np.isfinite(x) for x in lb) else math.nan,
                "acceptable": acceptable,
                "iterations": max((r["iterations"] or 0) for r in parts) if any(r["iterations"] for r in parts) else None,
                "converged_at": None,
                "build_s": float(sum(r["build_s"] for r in parts)), "solve_s": float(sum(r["solve_s"] for r in parts)),
                "wall_s": float(sum(r["wall_s"] for r in parts)),
                "routes": json.dumps(routes) if planned else "",
                "n_robots": sum(len(g.robots) for g in part.groups), "n_sensors": len(all_sensors),
                "actions_per_robot": max(r["actions_per_robot"] for r in parts),
                "table_build_s": float(sum(r["table_build_s"] for r in parts)),
                "table_cached": all(bool(r["table_cached"]) for r in parts),
                "resumed": all(bool(r.get("resumed")) for r in parts),
                "error": "; ".join(r["error"] for r in parts if r.get("error")),
                "info": json.dumps(_team_info(parts, len(units), len(part.moves)), sort_keys=True)}
        out.append(team)
    return out, groups


@dataclass
class RunResult:
    out_dir: Path
    results: pd.DataFrame
    reference_added: bool
    errors: int


def run(paths: list[str | Path], config: RunConfig, out_dir: str | Path, *, progress: bool = True,
        command: str = "", fresh: bool = False) -> RunResult:
    """Validate, prepare, run every cell and write results, report and figures to ``out_dir``.

    Cells already finished in ``out_dir`` (same identity) are reused unless ``fresh``.

    Raises
    ------
    InputErrors
        Bad instance files (nothing is written).
    KeyError
        Unknown solver names (nothing is written).
    TooLargeError
        An action table over the size limit (nothing is written).
    """
    from mes_bench.execute import execute, worker_count
    from mes_bench.progress import Progress

    loaded = load_instances(paths)
    solvers, added = resolve_solvers(config.solvers)
    for name in solvers:
        solver_for(name, config)  # options are valid
    out_dir = Path(out_dir)
    with Progress(enabled=progress) as bar:
        bar.start("action tables", len(loaded))
        prepared = prepare(loaded, config, on_table=lambda name: bar.advance(name))
        cells = cells_for(prepared, solvers, config)
        out_dir.mkdir(parents=True, exist_ok=True)
        clear_outputs(out_dir, cells=fresh)
        done, done_traces = read_done(out_dir)
        keys = {cell: cell_key(prepared[cell[0]], cell[1], cell[2], config) for cell in cells}
        todo = [c for c in cells if keys[c] not in done]
        workers = worker_count(config.jobs, config.scheduler) if todo else 1
        if config.scheduler is None and config.jobs == 1:
            for name in solvers:
                solver_class(name).warmup()
        results: dict[tuple, dict] = {}
        traces: dict[tuple, dict] = {}
        for c in cells:
            if keys[c] in done:
                results[c] = {**done[keys[c]], "resumed": True}
                if keys[c] in done_traces:
                    traces[c] = done_traces[keys[c]]
        bar.start("cells", len(cells))
        for _ in range(len(cells) - len(todo)):
            bar.advance("resumed")
        for name in CELL_FILES:  # a line torn by an interruption must not swallow the next one
            _end_with_newline(out_dir / name)
        with open(out_dir / "cells.jsonl", "a", encoding="utf-8") as log, \
                open(out_dir / "traces.jsonl", "a", encoding="utf-8") as tlog:
            for cell, row in execute(todo, prepared, config, jobs=config.jobs, scheduler=config.scheduler):
                trace = row.pop("_trace", None)
                row.update({"workers": workers, "resumed": False, "_key": keys[cell]})
                results[cell] = row
                log.write(json.dumps({k: _jsonable(v) for k, v in row.items()}) + "\n")
                log.flush()
                if trace is not None:
                    item = {"_key": keys[cell], "instance": row["instance"], "solver": cell[1], "seed": cell[2],
                            **trace}
                    traces[cell] = item
                    tlog.write(json.dumps(item) + "\n")
                    tlog.flush()
                bar.advance(f"{prepared[cell[0]].name} / {cell[1]} / seed {cell[2]}")
    rows = [{k: v for k, v in results[c].items() if k != "_key"} for c in cells]
    team, group_rows = team_rows(rows, prepared)
    df = finish_table(team)
    from mes_bench.report import write_report

    partitions = {p.parent: p.partition for p in prepared if p.partition is not None}
    instances = {name: inst for _, inst in loaded for name in [inst.name]}
    write_report(df, out_dir, instances=instances, config=config, reference_added=added, command=command,
                 partitions=partitions, groups=pd.DataFrame(group_rows) if group_rows else None)
    if group_rows:
        atomic_write_text(out_dir / "groups.csv", pd.DataFrame(group_rows).to_csv(index=False))
    atomic_write_text(out_dir / "results.csv", df.to_csv(index=False))
    errors = int((df["status"] == "error").sum())
    return RunResult(out_dir, df, added, errors)
