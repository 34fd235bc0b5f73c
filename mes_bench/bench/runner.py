"""Run cells (instance x solver x seed) and collect one tidy results table: orchestration only.

The runner validates every input before it computes anything, builds (or reads
from the cache) each instance's action table, runs each cell, checks each returned
solution against the table, and writes, in ``out_dir``:

* ``cells.jsonl``: one line per finished cell, appended as cells finish;
* ``traces.jsonl``: each learner cell's per-iteration team energy and acceptability;
* ``results.csv``: the merged table, written only when every cell has run;
* ``groups.csv``: with ``partition="voronoi"``, the rows of each group's cells;
* ``run.json``: what the report needs besides the tables (:func:`run_record`): the run's
  settings, each instance, the tours to draw (planned once, here) and each split;
* ``plans/<instance>/<solver>_seed<k>.json``: each row's plan, in the format ``mes-bench verify``
  reads (:func:`write_plans`).

The runner never writes the report: :func:`mes_bench.report.run.write_report` reads these
files (the CLI calls it after :func:`run`).

**Resuming.** A cell is identified by its instance (and group), the action table's key,
the solver, its effective options, the seed, the time limit and the iteration cap. Cells
already in ``cells.jsonl`` with the same identity are not run again if their stored row is
sound (:func:`mes_bench.bench.store.row_problem`: the row schema, the identity, and here the
plan priced again on the instance to the stored energy; a learner's trace present); any other
is run again, with a warning. A cell skipped or killed under a lower memory limit runs again
when the limit is raised. So a rerun of an interrupted run (Ctrl-C, a killed worker) picks up
where it stopped and loses nothing that finished. ``results.csv`` and ``report.md`` of an
earlier run are removed before anything runs, so a folder never holds a complete-looking
table this run did not write.

**Limits.** Before any work the output folder is checked (:func:`mes_bench.fileio.output_dir_problem`)
and locked (:class:`~mes_bench.bench.store.RunLock`: a second run into it refuses). A unit's
action table is built only if building it fits the memory limit and some selected solver
that reads it fits too (:mod:`mes_bench.bench.memory`); each cell whose estimate exceeds the
limit is skipped with the reason. Cells with large estimates (and every cell with
``--jobs N`` or ``--isolate always``) run in worker processes that are killed when they
overrun their time or memory (:mod:`mes_bench.bench.workers`), so a crash in one cell is
that cell's ``error`` row, never the end of the run. A cell that was running in the
runner's own process when that process died is run in a worker the next time.

**Partitioning.** With ``partition="voronoi"`` an instance with a ``comm_range`` is split
into communication groups (:mod:`mes_bench.partition`); every group with sensors is solved
on its own (its own oracle, table and cells) and the team's row for a solver and seed is the
union of its groups' plans (column ``partition = voronoi``): energies and times add up, the
plan is acceptable when every group's is and the union visits every sensor once. With
``partition="both"`` the whole team is solved too (``partition = none``), and gaps are
against the whole team's optimum, so the report can say what the split costs; with
``voronoi`` alone the reference is the sum of the groups' optima, the best plan within the
partition, which the report never calls the team optimum.
"""

from __future__ import annotations

import json
import math
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import pandas as pd

from mes_bench.actions import build_action_table, table_key
from mes_bench.bench.cell import Prepared, cell_key, reads_views, solver_for
from mes_bench.bench.config import RunConfig
from mes_bench.bench.execute import execute, scheduler_problem, wants_isolation, worker_count
from mes_bench.bench.memory import fmt_bytes, reads_table, skip_reason, solver_bytes, table_build_bytes
from mes_bench.solving.sizes import Sizes
from mes_bench.results import REFERENCE_SOLVER, finish_table, team_rows, to_csv_text
from mes_bench.bench.store import (CellLog, RunLock, clear_outputs, mark_running, read_log, read_running,
                                   row_problem, trace_problem)
from mes_bench.errors import InputError, InputErrors, Issue, TooLargeError
from mes_bench.fileio import OutputWriteError, atomic_write_text, figure_stems, output_dir_problem, safe_name
from mes_bench.instance import Instance, find_instance_files, load_instance
from mes_bench.paths import make_planner
from mes_bench.problem import Problem
from mes_bench.progress import Progress
from mes_bench.provenance import provenance
from mes_bench.registry import solver_names, solver_spec
from mes_bench.routes import RouteOracle


class ResumeWarning(UserWarning):
    """Stored cells that could not be reused (damaged lines, rows failing validation): they run again."""


class OutputPathError(ValueError):
    """The output folder cannot be used (checked before any work)."""


class SchedulerError(ValueError):
    """The Dask scheduler named by ``--scheduler`` cannot be used (checked before any work)."""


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


def budget_check(loaded: list[tuple[Path, Instance]], config: RunConfig) -> None:
    """Refuse the instances whose battery budgets (v2) provably leave no plan, before any work: every file
    with its sensors and robots named (:func:`mes_bench.routes.budgets.budget_issues`)."""
    from mes_bench.routes.budgets import budget_issues

    errors = []
    for f, inst in loaded:
        if inst.has_budgets:
            issues = budget_issues(inst, RouteOracle(inst, make_planner(config.planner, inst, config.energy_engine)))
            if issues:
                errors.append(InputError(f, issues))
    if errors:
        raise InputErrors(errors)


def resolve_solvers(names: list[str]) -> tuple[list[str], bool]:
    """Check names; add the reference MILP if no exact solver is selected.

    Returns the list to run and whether the reference was added.
    """
    known = set(solver_names())
    unknown = [n for n in names if n not in known]
    if unknown:
        raise KeyError(f"unknown solver(s) {', '.join(unknown)}; registered: {', '.join(sorted(known))}")
    seen = list(dict.fromkeys(names))
    if not any(solver_spec(n).kind == "exact" for n in seen):
        return [REFERENCE_SOLVER, *seen], True
    return seen, False


def prepare(loaded, config: RunConfig, on_table: Callable[[str], None] | None = None, *,
            need_table: bool = True, solvers: list | None = None,
            on_units: Callable[[int], None] | None = None) -> list[Prepared]:
    """Every unit (each instance, or each group of a partitioned one) with its route oracle.

    With ``need_table`` (some selected solver reads the action table), each unit's table is
    built (or read from the cache, which then seeds the oracle) where it fits: within the size
    limit, building it within ``config.memory_limit_bytes``, and with at least one of
    ``solvers`` (solver objects; ``None``: any) that reads it fitting the limit too. A unit
    whose table is not built gets none, and the solvers that need it are skipped there with
    the reason. ``on_units(n)`` is told the number of units once the instances are split,
    before any is prepared; ``on_table(name)`` after each unit. A built table's views
    (:meth:`~mes_bench.problem.Problem.table_views`) are computed with it when one of ``solvers``
    that reads it fits the memory limit.
    """
    limit = config.memory_limit_bytes
    readers = [s for s in (solvers or []) if reads_table(s, True)]
    out = []
    planned = []
    for f, inst in loaded:
        units: list[tuple[Instance, int | None, object]] = [(inst, None, None)]
        if config.partition in ("voronoi", "both") and inst.comm_range is not None:
            from mes_bench.partition import DEFAULT_BOUNDARY_CELLS, split

            # the boundaries are only drawn: traced once here when the run draws figures
            part = split(inst, groups=config.groups,
                         boundary_cells=DEFAULT_BOUNDARY_CELLS if config.figures else None)
            groups = [(g.instance, g.index, part) for g in part.groups if g.instance is not None]
            units = groups if config.partition == "voronoi" else units + groups
        planned.append((f, inst, units))
    if on_units:
        on_units(sum(len(units) for _, _, units in planned))
    for f, inst, units in planned:
        for sub, group, part in units:
            planner = make_planner(config.planner, sub, config.energy_engine)
            oracle = RouteOracle(sub, planner)
            table, reason, no_limit = None, "", None
            if need_table:
                sizes = Sizes.of(sub)
                why = skip_reason(table_build_bytes(sizes), limit, f"building the action table ({sizes.describe()})")
                if why is None and limit is not None and readers and all(
                        solver_bytes(s, sizes, has_table=True) > limit for s in readers):
                    why = (f"no selected solver that reads it fits the memory limit of {fmt_bytes(limit)} "
                           "(each row gives its estimate)")
                if why is not None:
                    reason, no_limit = f"no action table: {why}", limit
                else:
                    try:
                        table = build_action_table(sub, planner, cache_dir=config.cache_dir,
                                                   use_cache=config.use_cache, oracle=oracle)
                    except TooLargeError as exc:
                        reason = f"no action table: {exc}"
                if table is not None and table.cached:
                    oracle.seed(table)
            prep = Prepared(sub, f, None, parent=inst.name, group=group, partition=part,
                            key=table_key(sub, planner), no_table_reason=reason, no_table_limit=no_limit)
            prep.problem = Problem(table, prep.name, oracle=oracle)
            if any(reads_views(s, prep, config) for s in readers):
                prep.problem.table_views()  # with the table, before any cell: no cell's clock pays for them
            out.append(prep)
            if on_table:
                on_table(prep.name)
    return out


def cells_for(prepared: list[Prepared], solvers: list[str], config: RunConfig) -> list[tuple[int, str, int]]:
    """``(unit index, solver, seed)`` of every cell, in a fixed order (deterministic solvers: one seed)."""
    seeds = list(range(config.seed0, config.seed0 + config.seeds))
    single = {name: solver_for(name, config).is_deterministic() for name in solvers}
    out = []
    for i in range(len(prepared)):
        for name in solvers:
            out.extend((i, name, s) for s in (seeds[:1] if single[name] else seeds))
    return out


def _plan_problem(row: dict, prep: Prepared) -> str | None:
    """Why a stored row's plan does not price to its energy on the unit (``None``: it does)."""
    if not row["routes"]:
        return None
    problem = prep.problem
    routes = json.loads(row["routes"])
    if set(routes) != set(problem.robot_ids):
        return "its routes name other robots than the instance's"
    index = {s: i for i, s in enumerate(problem.sensor_ids)}
    try:
        tours = problem.check_tours([[index[s] for s in routes[r]] for r in problem.robot_ids])
    except KeyError as exc:
        return f"its routes name an unknown sensor {exc.args[0]!r}"
    except ValueError as exc:
        return f"its routes are not a plan: {exc}"
    energy = problem.team_energy(problem.rows_of(tours)) if problem.table_built else problem.tours_energy(tours)
    if not math.isclose(energy, row["energy_j"], rel_tol=1e-9, abs_tol=1e-9):
        return f"its plan costs {energy:.9g} J, not the stored {row['energy_j']:.9g} J"
    if problem.tours_acceptable(tours) != row["acceptable"]:
        return "its acceptable flag disagrees with its plan"
    return None


def recheck_energies(rows: list[dict], cells: list[tuple], prepared: list[Prepared], config: RunConfig) -> list[dict]:
    """Every plan's energy recomputed from freshly planned segments before it is written; the rows
    that disagreed.

    A row's energy came from its unit's action table or route oracle, which may have been read from
    the cache (checked by a checksum and a spot-check of a sample of actions, which a forged file can
    pass). Here one new route oracle per unit, with a new planner, plans every segment of every plan
    afresh (:func:`mes_bench.verify.robot_energies`, what ``mes-bench verify`` recomputes); a plan
    whose team energy differs (relative ``1e-9``) turns its row into an ``error`` with both figures
    and the fresh energy, and drops its lower bound (proved on the same energies), so it can never be
    reported as an optimum, a bound or a plan's cost.
    """
    from mes_bench.verify import robot_energies

    by_unit: dict[int, list[dict]] = {}
    for row, cell in zip(rows, cells):
        energy = row.get("energy_j")
        if row.get("routes") and isinstance(energy, (int, float)) and math.isfinite(energy):
            by_unit.setdefault(cell[0], []).append(row)
    bad = []
    for i, group in by_unit.items():
        inst = prepared[i].instance
        oracle = RouteOracle(inst, make_planner(config.planner, inst, config.energy_engine))
        source = "action table" if prepared[i].problem.table_built else "route oracle"
        for row in group:
            fresh = sum(robot_energies(inst, json.loads(row["routes"]), oracle).values())
            if math.isclose(fresh, row["energy_j"], rel_tol=1e-9, abs_tol=1e-9):
                continue
            row["error"] = (f"energy check failed: this plan costs {fresh:.9g} J with every segment planned afresh, "
                            f"not the {row['energy_j']:.9g} J its {source} gave; the table cache is damaged or "
                            "was edited: run again with --no-cache (or clear the cache folder)")
            row["status"] = "error"
            row["energy_j"] = fresh
            row["lower_bound_j"] = math.nan  # a bound proved on those energies proves nothing
            bad.append(row)
    return bad


def stored_problem(row: dict, cell: tuple, prep: Prepared, key: str, config: RunConfig,
                   trace: dict | None) -> tuple[str, bool] | None:
    """Why a stored row is not reused for ``cell``: ``(reason, damaged)``, or ``None`` to reuse it.

    ``damaged`` is false for a row that is sound but stale (skipped or killed under a lower
    memory limit than this run's).
    """
    solver = solver_for(cell[1], config)
    problem = prep.problem
    why = row_problem(row, key=key, instance=prep.name, solver=cell[1], seed=cell[2], options=solver.options,
                      n_robots=problem.n_robots, n_sensors=problem.n_sensors, m_max=problem.m_max)
    if why is None and row.get("_traced"):
        why = trace_problem(trace)
    if why is None:
        try:
            why = _plan_problem(row, prep)
        except Exception as exc:  # a row that cannot even be priced is not a result
            why = f"its plan cannot be priced ({type(exc).__name__}: {exc})"
    if why is not None:
        return why, True
    limit = json.loads(row["info"]).get("memory_limit_bytes")
    if isinstance(limit, (int, float)) and (config.memory_limit_bytes is None or config.memory_limit_bytes > limit):
        return "it was skipped or stopped under a lower memory limit", False
    return None


def execute_cells(cells: list[tuple[int, str, int]], prepared: list[Prepared], config: RunConfig, out_dir: Path,
                  *, bar=None) -> tuple[dict[tuple, dict], dict[tuple, dict]]:
    """Run ``cells`` (those not already finished in ``out_dir``), logging each as it finishes.

    Cells whose identity (:func:`~mes_bench.bench.cell.cell_key`) is in ``out_dir/cells.jsonl``
    with a sound row (:func:`stored_problem`) are reused (``resumed = True``); the others run
    on ``config.jobs`` processes or ``config.scheduler``, those with large memory estimates
    (or that crashed the runner's process before) in a worker process
    (:func:`~mes_bench.bench.execute.wants_isolation`). Returns ``(rows, traces)`` by cell; a
    row keeps its ``_key``.

    Raises
    ------
    OutputWriteError
        When the logs cannot be read or written (the message says what was kept).
    """
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputWriteError(out_dir, f"{out_dir}: cannot make the folder: {(exc.strerror or str(exc)).lower()}")
    with RunLock(out_dir):
        return _execute_locked(cells, prepared, config, out_dir, bar)


def _execute_locked(cells, prepared, config, out_dir, bar):
    stored = read_log(out_dir)
    keys = {cell: cell_key(prepared[cell[0]], cell[1], cell[2], config) for cell in cells}
    done: dict[tuple, dict] = {}
    rejected: list[str] = []
    for c in cells:
        row = stored.rows.get(keys[c])
        if row is None:
            continue
        why = stored_problem(row, c, prepared[c[0]], keys[c], config, stored.traces.get(keys[c]))
        if why is None:
            done[c] = row
        elif why[1]:
            rejected.append(f"line {stored.lines.get(keys[c], '?')} ({prepared[c[0]].name} / {c[1]} / seed {c[2]}): "
                            f"{why[0]}")
    log_path = out_dir / "cells.jsonl"
    if stored.damaged:
        warnings.warn(f"{log_path.parent}: {len(stored.damaged)} stored line(s) could not be read and were skipped "
                      f"(first: {stored.damaged[0]}); their cells run again", ResumeWarning, stacklevel=3)
    if rejected:
        warnings.warn(f"{log_path}: {len(rejected)} stored cell(s) failed validation and run again "
                      f"(first: {rejected[0]})", ResumeWarning, stacklevel=3)
    todo = [c for c in cells if c not in done]
    suspect = read_running(out_dir)
    isolated = {c for c in todo if keys[c] == suspect
                or wants_isolation(prepared[c[0]], solver_for(c[1], config), config)}
    workers = worker_count(config.jobs, config.scheduler) if todo else 1
    if todo and config.scheduler is None and config.jobs == 1:
        for name in dict.fromkeys(c[1] for c in todo if c not in isolated):
            solver_spec(name).cls.warmup()
    rows: dict[tuple, dict] = {}
    traces: dict[tuple, dict] = {}
    for c in cells:
        if c in done:
            rows[c] = {**done[c], "resumed": True}
            if keys[c] in stored.traces:
                traces[c] = stored.traces[keys[c]]
            if bar is not None:
                bar.advance("resumed")

    def started(cell):
        mark_running(out_dir, keys[cell])

    def ended(cell):
        mark_running(out_dir, None)

    stamp = provenance()
    with CellLog(out_dir) as log:
        try:
            for cell, row in execute(todo, prepared, config, jobs=config.jobs, scheduler=config.scheduler,
                                     isolated=isolated, on_start=started, on_end=ended):
                trace = row.pop("_trace", None)
                row.update({"workers": workers, "resumed": False, "_key": keys[cell]})
                row.update(stamp)  # where and with what this cell ran, kept with the row when reused
                row.setdefault("isolated", False)
                if trace is not None:  # the trace first: a logged learner cell always has its trace
                    item = {"_key": keys[cell], "instance": row["instance"], "solver": cell[1], "seed": cell[2],
                            **trace}
                    log.write_trace(item)
                    traces[cell] = item
                    row["_traced"] = True
                rows[cell] = row
                log.write_row(row)
                if bar is not None:
                    bar.advance(f"{prepared[cell[0]].name} / {cell[1]} / seed {cell[2]}")
        finally:  # a crash suspect that has not run yet stays marked: it runs in a worker next time
            unfinished = [c for c in todo if keys[c] == suspect and c not in rows]
            mark_running(out_dir, suspect if unfinished else None)
    return rows, traces


def units_note(units: int, instances: int, partition: str = "voronoi") -> str:
    """What the preparation stage counts when it is not one item per instance."""
    if units == instances:
        return ""
    return f"{'teams + ' if partition == 'both' else ''}groups of {instances} inst."


def cells_note(cells: list[tuple[int, str, int]], prepared: list[Prepared], config: RunConfig | None = None) -> str:
    """What the cells stage counts in terms of ``results.csv`` (group cells merge into team rows), and
    what the cells' time budgets add up to: the run's length where every cell used its whole budget
    (cells that finish sooner take less; building action tables comes on top)."""
    rows = {(prepared[i].parent, prepared[i].group is not None, name, seed) for i, name, seed in cells}
    parts = [] if len(rows) == len(cells) else [f"-> {len(rows)} rows"]
    if config is not None and cells:
        limits = [config.time_limit_for(prepared[i].instance) for i, _, _ in cells]
        if all(x is not None for x in limits):
            total = sum(limits) / max(1, worker_count(config.jobs, config.scheduler))
            parts.append(f"time budgets add up to {total / 60:.1f} min")
    return "; ".join(parts)


@dataclass
class RunResult:
    out_dir: Path
    results: pd.DataFrame
    reference_added: bool
    errors: int


def run_record(df: pd.DataFrame, parents: dict[str, Instance], prepared: list[Prepared], config: RunConfig, *,
               reference_added: bool, command: str, references: dict | None = None) -> dict:
    """``run.json``: the run's settings and, per instance, what a report draws and describes.

    Per instance: the instance itself (as JSON, so the report needs no input file), the plan
    to draw (:func:`mes_bench.results.drawn_plan`) with its segments planned here (with
    ``figures`` only) and the split of a partitioned instance (:meth:`Partition.to_dict`).
    """
    from mes_bench.results import drawn_plan
    from mes_bench.tours import plan_tours, tours_to_json

    partitions = {p.parent: p.partition for p in prepared if p.partition is not None}
    instances = {}
    for name, g in df.groupby("instance", sort=True):
        inst = parents.get(name)
        if inst is None:
            continue
        drawn = None
        ref = drawn_plan(g) if config.figures else None
        if ref is not None:
            solver, routes, energy, what = ref
            tours = plan_tours(inst, routes, make_planner(config.planner, inst, config.energy_engine))
            drawn = {"solver": solver, "energy_j": energy, "what": what, "tours": tours_to_json(tours)}
        part = partitions.get(name)
        instances[name] = {"instance": inst.model_dump(mode="json", exclude_none=True), "drawn": drawn,
                           "library_reference": (references or {}).get(name),
                           "partition": None if part is None else part.to_dict()}
    return {"command": command, "reference_added": bool(reference_added), "reference_solver": REFERENCE_SOLVER,
            "time_limit_s": config.time_limit_s, "planner": config.planner, "energy_engine": config.energy_engine,
            "oracle": config.oracle, "figures": bool(config.figures), "instances": instances}


def library_references(loaded) -> dict[str, dict]:
    """Instance name -> its row in the ``references.csv`` beside its file, for the instances that
    have one with a known energy (a library's; each folder's table read once)."""
    from mes_bench.verify import REFERENCES, read_references

    tables: dict[Path, dict] = {}
    out = {}
    for path, inst in loaded:
        folder = Path(path).parent
        if folder not in tables:
            tables[folder] = read_references(folder / REFERENCES)
        ref = tables[folder].get(inst.name)
        if ref is not None and math.isfinite(ref["best_known_j"]):
            out[inst.name] = ref
    return out


def write_plans(df: pd.DataFrame, out_dir: Path) -> int:
    """Each row's plan as a plan file (:mod:`mes_bench.verify`'s format) under ``out_dir/plans/``:
    ``<instance>/<solver>_seed<k>.json`` (``_voronoi`` added for plans made within a partition);
    returns the number written."""
    stems = figure_stems(df["instance"].unique(), suffixes=("",))
    n = 0
    for folder in [out_dir / "plans", *(out_dir / "plans" / s for s in stems.values())]:
        if folder.is_symlink() or (folder.exists() and not folder.is_dir()):
            raise OSError(f"{folder} is a link or not a folder (never written through)")
    for row in df.itertuples(index=False):
        if not isinstance(row.routes, str) or not row.routes:
            continue
        part = "" if row.partition == "none" else f"_{safe_name(str(row.partition))}"
        path = out_dir / "plans" / stems[row.instance] / f"{safe_name(row.solver)}_seed{int(row.seed)}{part}.json"
        energy = float(row.energy_j) if row.energy_j == row.energy_j else None
        plan = {"instance": row.instance, "file": row.file, "solver": row.solver, "seed": int(row.seed),
                "partition": row.partition, "status": row.status, "acceptable": bool(row.acceptable),
                "energy_j": energy, "routes": json.loads(row.routes)}
        atomic_write_text(path, json.dumps(plan, indent=1) + "\n")
        n += 1
    return n


class EnergyCheckWarning(UserWarning):
    """A plan's energy from the (cached) table differed from its freshly planned segments."""


def run(paths: list[str | Path], config: RunConfig, out_dir: str | Path, *, progress: bool = True,
        command: str = "", fresh: bool = False) -> RunResult:
    """Validate, prepare, run every cell and write the results to ``out_dir`` (not the report).

    Cells already finished in ``out_dir`` (same identity, sound rows) are reused unless ``fresh``.
    Writes ``groups.csv`` (partitioned runs), ``run.json`` (:func:`run_record`) and, last,
    ``results.csv``; :func:`mes_bench.report.run.write_report` turns them into ``report.md``.

    Raises
    ------
    OutputPathError
        ``out_dir`` cannot be a run folder (checked before anything else; nothing is written).
    InputErrors
        Bad instance files (nothing is written).
    KeyError
        Unknown solver names (nothing is written).
    FolderBusyError
        Another run is writing to ``out_dir``.
    OutputWriteError
        A log or result could not be written (a full disk): the message says what was kept.
    """
    out_dir = Path(out_dir)
    why = output_dir_problem(out_dir)
    if why is not None:
        raise OutputPathError(f"{out_dir}: --out: {why}; nothing was run")
    loaded = load_instances(paths)
    why = scheduler_problem(config.scheduler)
    if why is not None:
        raise SchedulerError(f"--scheduler {config.scheduler}: {why}; nothing was run")
    refs = library_references(loaded)  # a damaged references table is bad input: refused before any work
    budget_check(loaded, config)
    solvers, added = resolve_solvers(config.solvers)
    chosen = [solver_for(name, config) for name in solvers]  # options are valid
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputPathError(f"{out_dir}: --out: cannot make the folder: {(exc.strerror or str(exc)).lower()}; "
                              "nothing was run") from None
    with RunLock(out_dir), Progress(enabled=progress) as bar:
        need_table = any(s.needs_table or s.prefers_table for s in chosen)
        prepared = prepare(loaded, config, on_table=lambda name: bar.advance(name), need_table=need_table,
                           solvers=chosen,
                           on_units=lambda n: bar.start("action tables" if need_table else "route oracles", n,
                                                        note=units_note(n, len(loaded), config.partition)))
        cells = cells_for(prepared, solvers, config)
        try:
            clear_outputs(out_dir, cells=fresh)
        except OSError as exc:
            raise OutputWriteError(out_dir, f"{out_dir}: cannot remove an earlier run's files: "
                                            f"{(exc.strerror or str(exc)).lower()}; nothing was run") from None
        bar.start("cells", len(cells), note=cells_note(cells, prepared, config))
        results, _ = execute_cells(cells, prepared, config, out_dir, bar=bar)
        rows = [{k: v for k, v in results[c].items() if k not in ("_key", "_traced")} for c in cells]
        forged = recheck_energies(rows, cells, prepared, config)
        if forged:
            warnings.warn(f"{len(forged)} plan(s) cost other than their table said when every segment was planned "
                          f"afresh; their rows are errors (first: {forged[0]['error']})", EnergyCheckWarning,
                          stacklevel=2)
        units: dict[str, list[Prepared]] = {}
        for p in prepared:
            if p.group is not None:  # team_rows merges the groups (with "both", not the whole-team unit)
                units.setdefault(p.parent, []).append(p)
        parents = {inst.name: inst for _, inst in loaded}
        team, group_rows = team_rows(rows, units, parents)
        hashes = {p.name: p.instance.content_hash() for p in prepared}
        hashes.update({name: inst.content_hash() for name, inst in parents.items()})
        for row in [*team, *group_rows]:  # the content a row was computed on: `compare` tells a changed
            row["instance_hash"] = hashes.get(row["instance"])  # instance from a changed optimum
        df = finish_table(team, refs)
        groups = pd.DataFrame(group_rows) if group_rows else None
        record = run_record(df, parents, prepared, config, reference_added=added, command=command, references=refs)
        written = []
        try:
            if groups is not None:
                atomic_write_text(out_dir / "groups.csv", to_csv_text(groups))
                written.append("groups.csv")
            atomic_write_text(out_dir / "run.json", json.dumps(record, allow_nan=True) + "\n")
            written.append("run.json")
            write_plans(df, out_dir)
            written.append("plans/")
            atomic_write_text(out_dir / "results.csv", to_csv_text(df))
        except OSError as exc:
            done = f"{', '.join(written)} written, " if written else ""
            raise OutputWriteError(
                out_dir, f"{out_dir}: cannot write the results: {(exc.strerror or str(exc)).lower()}; {done}no "
                         f"results.csv; kept: every cell in {out_dir / 'cells.jsonl'}; free some space and run the "
                         "same command again to write them (no cell runs again)") from None
    errors = int((df["status"] == "error").sum())
    return RunResult(out_dir, df, added, errors)
