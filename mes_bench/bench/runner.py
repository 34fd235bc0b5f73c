"""Run cells (instance x solver x seed) and collect one tidy results table: orchestration only.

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
on its own (its own oracle, table and cells) and the team's row for a solver and seed is the
union of its groups' plans (column ``partition = voronoi``): energies and times add up, the
plan is acceptable when every group's is and the union visits every sensor once. With
``partition="both"`` the whole team is solved too (``partition = none``), and gaps are
against the whole team's optimum, so the report can say what the split costs; with
``voronoi`` alone the reference is the sum of the groups' optima, the best plan within the
partition, which the report never calls the team optimum.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import pandas as pd

from mes_bench.actions import build_action_table, table_key
from mes_bench.bench.cell import Prepared, cell_key, solver_for
from mes_bench.bench.config import REFERENCE_SOLVER, RunConfig
from mes_bench.bench.execute import execute, worker_count
from mes_bench.bench.results import finish_table, team_rows
from mes_bench.bench.store import CellLog, clear_outputs, read_done
from mes_bench.errors import InputError, InputErrors, Issue, TooLargeError
from mes_bench.fileio import atomic_write_text
from mes_bench.instance import Instance, find_instance_files, load_instance
from mes_bench.paths import make_planner
from mes_bench.problem import Problem
from mes_bench.progress import Progress
from mes_bench.registry import solver_names, solver_spec
from mes_bench.routes import RouteOracle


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
    seen = list(dict.fromkeys(names))
    if not any(solver_spec(n).kind == "exact" for n in seen):
        return [REFERENCE_SOLVER, *seen], True
    return seen, False


def prepare(loaded, config: RunConfig, on_table: Callable[[str], None] | None = None, *,
            need_table: bool = True, on_units: Callable[[int], None] | None = None) -> list[Prepared]:
    """Every unit (each instance, or each group of a partitioned one) with its route oracle.

    With ``need_table`` (some selected solver reads the action table), each unit's table is
    built (or read from the cache, which then seeds the oracle) where it fits within the size
    limit; a unit whose table would not fit gets none, and the solvers that need it are
    skipped there with the reason. ``on_units(n)`` is told the number of units once the
    instances are split, before any is prepared; ``on_table(name)`` after each unit.
    """
    out = []
    planned = []
    for f, inst in loaded:
        units: list[tuple[Instance, int | None, object]] = [(inst, None, None)]
        if config.partition in ("voronoi", "both") and inst.comm_range is not None:
            from mes_bench.partition import split

            part = split(inst, boundary_cells=None)
            groups = [(g.instance, g.index, part) for g in part.groups if g.instance is not None]
            units = groups if config.partition == "voronoi" else units + groups
        planned.append((f, inst, units))
    if on_units:
        on_units(sum(len(units) for _, _, units in planned))
    for f, inst, units in planned:
        for sub, group, part in units:
            planner = make_planner(config.planner, sub, config.energy_engine)
            oracle = RouteOracle(sub, planner)
            table, reason = None, ""
            if need_table:
                try:
                    table = build_action_table(sub, planner, cache_dir=config.cache_dir, use_cache=config.use_cache,
                                               oracle=oracle)
                except TooLargeError as exc:
                    reason = f"no action table: {exc}"
                if table is not None and table.cached:
                    oracle.seed(table)
            prep = Prepared(sub, f, None, parent=inst.name, group=group, partition=part,
                            key=table_key(sub, planner), no_table_reason=reason)
            prep.problem = Problem(table, prep.name, oracle=oracle)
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


def execute_cells(cells: list[tuple[int, str, int]], prepared: list[Prepared], config: RunConfig, out_dir: Path,
                  *, bar=None) -> tuple[dict[tuple, dict], dict[tuple, dict]]:
    """Run ``cells`` (those not already finished in ``out_dir``), logging each as it finishes.

    Cells whose identity (:func:`~mes_bench.bench.cell.cell_key`) is in ``out_dir/cells.jsonl``
    are reused (``resumed = True``); the others run on ``config.jobs`` local processes or
    ``config.scheduler``. Returns ``(rows, traces)`` by cell; a row keeps its ``_key``.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    done, done_traces = read_done(out_dir)
    keys = {cell: cell_key(prepared[cell[0]], cell[1], cell[2], config) for cell in cells}
    todo = [c for c in cells if keys[c] not in done]
    workers = worker_count(config.jobs, config.scheduler) if todo else 1
    if todo and config.scheduler is None and config.jobs == 1:
        for name in dict.fromkeys(c[1] for c in todo):
            solver_spec(name).cls.warmup()
    rows: dict[tuple, dict] = {}
    traces: dict[tuple, dict] = {}
    for c in cells:
        if keys[c] in done:
            rows[c] = {**done[keys[c]], "resumed": True}
            if keys[c] in done_traces:
                traces[c] = done_traces[keys[c]]
            if bar is not None:
                bar.advance("resumed")
    with CellLog(out_dir) as log:
        for cell, row in execute(todo, prepared, config, jobs=config.jobs, scheduler=config.scheduler):
            trace = row.pop("_trace", None)
            row.update({"workers": workers, "resumed": False, "_key": keys[cell]})
            rows[cell] = row
            log.write_row(row)
            if trace is not None:
                item = {"_key": keys[cell], "instance": row["instance"], "solver": cell[1], "seed": cell[2], **trace}
                traces[cell] = item
                log.write_trace(item)
            if bar is not None:
                bar.advance(f"{prepared[cell[0]].name} / {cell[1]} / seed {cell[2]}")
    return rows, traces


def units_note(units: int, instances: int, partition: str = "voronoi") -> str:
    """What the preparation stage counts when it is not one item per instance."""
    if units == instances:
        return ""
    return f"{'teams + ' if partition == 'both' else ''}groups of {instances} inst."


def cells_note(cells: list[tuple[int, str, int]], prepared: list[Prepared]) -> str:
    """What the cells stage counts in terms of ``results.csv``: group cells merge into team rows."""
    rows = {(prepared[i].parent, prepared[i].group is not None, name, seed) for i, name, seed in cells}
    return "" if len(rows) == len(cells) else f"-> {len(rows)} rows"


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
    """
    from mes_bench.report.run import write_report

    loaded = load_instances(paths)
    solvers, added = resolve_solvers(config.solvers)
    for name in solvers:
        solver_for(name, config)  # options are valid
    out_dir = Path(out_dir)
    with Progress(enabled=progress) as bar:
        need_table = any(s.needs_table or s.prefers_table for s in (solver_for(n, config) for n in solvers))
        prepared = prepare(loaded, config, on_table=lambda name: bar.advance(name), need_table=need_table,
                           on_units=lambda n: bar.start("action tables" if need_table else "route oracles", n,
                                                        note=units_note(n, len(loaded), config.partition)))
        cells = cells_for(prepared, solvers, config)
        out_dir.mkdir(parents=True, exist_ok=True)
        clear_outputs(out_dir, cells=fresh)
        bar.start("cells", len(cells), note=cells_note(cells, prepared))
        results, _ = execute_cells(cells, prepared, config, out_dir, bar=bar)
    rows = [{k: v for k, v in results[c].items() if k != "_key"} for c in cells]
    units: dict[str, list[Prepared]] = {}
    for p in prepared:
        if p.group is not None:  # team_rows merges the groups (with "both", not the whole-team unit)
            units.setdefault(p.parent, []).append(p)
    parents = {inst.name: inst for _, inst in loaded}
    team, group_rows = team_rows(rows, units, parents)
    df = finish_table(team)
    partitions = {p.parent: p.partition for p in prepared if p.partition is not None}
    write_report(df, out_dir, instances=parents, config=config, reference_added=added, command=command,
                 partitions=partitions, groups=pd.DataFrame(group_rows) if group_rows else None)
    if group_rows:
        atomic_write_text(out_dir / "groups.csv", pd.DataFrame(group_rows).to_csv(index=False))
    atomic_write_text(out_dir / "results.csv", df.to_csv(index=False))
    errors = int((df["status"] == "error").sum())
    return RunResult(out_dir, df, added, errors)
