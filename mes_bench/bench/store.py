"""The files of a run folder, and what makes a run resumable.

* ``cells.jsonl``: one line per finished cell, appended (and flushed) as cells finish;
* ``traces.jsonl``: each learner cell's per-iteration team energy and acceptability,
  written *before* its cell's line, so a logged cell always has its trace on disk;
* ``results.csv``, ``groups.csv``, ``report.md``, ``figures/``: written at the end;
* ``.lock``: held (``flock``) by the run writing the folder; a second run refuses;
* ``.running``: the cell running in the runner's own process, removed when it ends; left
  behind only when the process died (a crash in native code), so the next run knows.

A cell already in ``cells.jsonl`` with the same identity (:func:`mes_bench.bench.cell.cell_key`)
is not run again *if its stored row passes* :func:`row_problem`: every field of the row
schema present with its type, a status from the contract's list, the identity matching the
cell, and (checked by the runner against the instance) the plan pricing to the stored energy.
Lines that are not UTF-8, not JSON, or JSON but not an object are skipped (the cell runs
again). The report files of an earlier run are removed before anything runs, so a folder
never holds a complete-looking table this run did not write.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

from mes_bench.bench.cell import jsonable
from mes_bench.fileio import OutputWriteError, open_regular
from mes_bench.solving.contract import KINDS, STATUSES

REPORT_FILES = ("results.csv", "groups.csv", "run.json", "report.md")
CELL_FILES = ("cells.jsonl", "traces.jsonl")
LOCK_FILE = ".lock"
RUNNING_FILE = ".running"


def clear_outputs(out_dir: Path, *, cells: bool = False) -> None:
    """Remove an earlier run's report files (and its cell logs if ``cells``)."""
    for name in REPORT_FILES + (CELL_FILES if cells else ()):
        (out_dir / name).unlink(missing_ok=True)
    figs = out_dir / "figures"
    if figs.is_dir():
        for f in figs.glob("*.png"):
            f.unlink()
    plans = out_dir / "plans"
    if plans.is_dir() and not plans.is_symlink():  # an earlier run's plan files (only those)
        for f in plans.glob("*/*.json"):
            if f.is_file() and not f.is_symlink() and not f.parent.is_symlink():
                f.unlink()


# -- reading the logs -------------------------------------------------------------------------------------
@dataclass
class StoredLog:
    """What :func:`read_log` found: rows and traces by key, and the lines it could not use."""

    rows: dict[str, dict] = field(default_factory=dict)
    traces: dict[str, dict] = field(default_factory=dict)
    lines: dict[str, int] = field(default_factory=dict)     # key -> line number of its row
    damaged: list[str] = field(default_factory=list)        # "file:line: why" (a torn last line excluded)


def _lines(path: Path, target: dict, lines: dict | None, damaged: list[str]) -> None:
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return
    except IsADirectoryError:
        raise OutputWriteError(path, f"{path} is a folder, not a cell log; move it away "
                                     "(nothing was run)") from None
    except OSError as exc:
        raise OutputWriteError(path, f"{path}: cannot read: {(exc.strerror or str(exc)).lower()} "
                                     "(nothing was run)") from None
    parts = data.split(b"\n")
    last = len(parts) - 1
    for no, raw in enumerate(parts, start=1):
        if not raw.strip():
            continue
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError:
            damaged.append(f"{path.name}:{no}: not valid UTF-8")
            continue
        try:
            item = json.loads(text)
        except (json.JSONDecodeError, RecursionError):
            if no - 1 != last:  # the last line may be cut short by an interruption
                damaged.append(f"{path.name}:{no}: not valid JSON")
            continue
        if not isinstance(item, dict):
            damaged.append(f"{path.name}:{no}: a JSON {type(item).__name__}, not an object")
            continue
        key = item.get("_key")
        if isinstance(key, str) and key:
            target[key] = item
            if lines is not None:
                lines[key] = no


def read_log(out_dir: Path) -> StoredLog:
    """Rows and traces of earlier runs in ``out_dir``, by cell key (later lines win).

    Raises
    ------
    OutputWriteError
        When ``cells.jsonl`` or ``traces.jsonl`` is a folder or cannot be read.
    """
    log = StoredLog()
    _lines(out_dir / "cells.jsonl", log.rows, log.lines, log.damaged)
    _lines(out_dir / "traces.jsonl", log.traces, None, log.damaged)
    return log


def read_done(out_dir: Path) -> tuple[dict[str, dict], dict[str, dict]]:
    """Finished rows and traces of earlier runs in ``out_dir``, by cell key (unusable lines skipped)."""
    log = read_log(out_dir)
    return log.rows, log.traces


# -- the row schema ---------------------------------------------------------------------------------------
_NUM = (int, float)
#: field -> (allowed types, may be null). Floats that were NaN are stored as null.
ROW_SCHEMA: dict[str, tuple[tuple, bool]] = {
    "_key": ((str,), False), "instance": ((str,), False), "parent": ((str,), False), "group": ((int,), True),
    "file": ((str,), False), "partition": ((str,), False), "solver": ((str,), False), "kind": ((str,), False),
    "seed": ((int,), False), "error": ((str,), False), "options": ((str,), False), "status": ((str,), False),
    "energy_j": (_NUM, True), "lower_bound_j": (_NUM, True), "acceptable": ((bool,), False),
    "iterations": ((int,), True), "converged_at": ((int,), True), "build_s": (_NUM, True),
    "solve_s": (_NUM, True), "routes": ((str,), False), "info": ((str,), False), "actions": ((str,), False),
    "wall_s": (_NUM, True), "n_robots": ((int,), False), "n_sensors": ((int,), False), "m_max": ((int,), False),
    "actions_per_robot": ((int,), False), "planner": ((str,), False), "energy_engine": ((str,), False),
    "table_build_s": (_NUM, True), "table_cached": ((bool,), True), "time_limit_s": (_NUM, True),
    "workers": ((int,), False),
}
#: statuses that may carry a plan (the others never do)
PLAN_STATUSES = ("optimal", "time_limit", "converged", "max_iter", "done")


def _type_ok(value, types: tuple, nullable: bool) -> bool:
    if value is None:
        return nullable
    if isinstance(value, bool) and bool not in types:
        return False  # JSON true is not a number
    if isinstance(value, float) and not math.isfinite(value):
        return False
    return isinstance(value, types)


def row_problem(row: dict, *, key: str, instance: str, solver: str, seed: int, options: dict,
                n_robots: int, n_sensors: int, m_max: int) -> str | None:
    """Why a stored row cannot stand for the cell it is filed under (``None``: it can).

    Checks the schema (:data:`ROW_SCHEMA`), the status, the kind, the identity (key, unit,
    solver, seed, options, sizes) and the shape of the plan: ``routes`` is empty without a
    plan, else a JSON object from robot ids to lists of sensor ids; ``info`` is a JSON object.
    Whether the plan prices to the stored energy is checked by the runner (it needs the instance).
    """
    for name, (types, nullable) in ROW_SCHEMA.items():
        if name not in row:
            return f"field {name} is missing"
        if not _type_ok(row[name], types, nullable):
            return f"field {name}: {row[name]!r} is not {'/'.join(t.__name__ for t in types)}" + \
                   (" or null" if nullable else "")
    if row["status"] not in STATUSES:
        return f"status {row['status']!r} is not one of {', '.join(STATUSES)}"
    if row["kind"] not in KINDS:
        return f"kind {row['kind']!r} is not one of {', '.join(KINDS)}"
    if row["partition"] not in ("none", "voronoi"):
        return f"partition {row['partition']!r} is not none or voronoi"
    expected = {"_key": key, "instance": instance, "solver": solver, "seed": seed, "n_robots": n_robots,
                "n_sensors": n_sensors, "m_max": m_max}
    for name, value in expected.items():
        if row[name] != value:
            return f"field {name} is {row[name]!r}, expected {value!r}"
    try:
        stored_options = json.loads(row["options"])
        info = json.loads(row["info"])
    except (json.JSONDecodeError, RecursionError):
        return "options or info is not valid JSON"
    if stored_options != jsonable(options):
        return "options differ from this run's"
    if not isinstance(info, dict):
        return "info is not a JSON object"
    has_plan = row["routes"] != ""
    if has_plan and row["status"] not in PLAN_STATUSES:
        return f"status {row['status']} comes with a plan"
    if has_plan:
        try:
            routes = json.loads(row["routes"])
        except (json.JSONDecodeError, RecursionError):
            return "routes is not valid JSON"
        if not (isinstance(routes, dict) and all(isinstance(v, list) and all(isinstance(s, str) for s in v)
                                                 for v in routes.values())):
            return "routes is not an object of robot ids to lists of sensor ids"
        if row["energy_j"] is None:
            return "a plan without an energy"
    return None


def trace_problem(trace: dict | None) -> str | None:
    """Why a stored trace is unusable (``None``: it is fine)."""
    if trace is None:
        return "its trace is missing from traces.jsonl"
    energy, acc = trace.get("energy_j"), trace.get("acceptable")
    if not (isinstance(energy, list) and isinstance(acc, list) and len(energy) == len(acc)):
        return "its trace is not two lists of equal length"
    if not all(e is None or (_type_ok(e, _NUM, False)) for e in energy) or not all(isinstance(a, bool) for a in acc):
        return "its trace holds values of the wrong type"
    return None


# -- writing the logs -------------------------------------------------------------------------------------
def _end_with_newline(path: Path) -> None:
    if path.exists() and path.stat().st_size:
        with open_regular(path, "rb+") as f:
            f.seek(-1, 2)
            if f.read(1) != b"\n":
                f.write(b"\n")


class CellLog:
    """Appends finished cells and traces to the run folder's logs (``with CellLog(dir) as log``).

    A write that fails (a full disk, an I/O error) raises
    :class:`~mes_bench.fileio.OutputWriteError` saying what is kept: every line written
    before (a torn last line is ignored on resume, so the cell runs again).
    """

    def __init__(self, out_dir: Path):
        self.out_dir = out_dir
        self.written = 0

    def __enter__(self) -> "CellLog":
        try:
            for name in CELL_FILES:  # a line torn by an interruption must not swallow the next one
                _end_with_newline(self.out_dir / name)
            self._cells = open_regular(self.out_dir / "cells.jsonl", "a")
            self._traces = open_regular(self.out_dir / "traces.jsonl", "a")
        except OSError as exc:
            raise self._error(exc, "cells.jsonl") from exc
        return self

    def __exit__(self, *exc) -> None:
        for f in (self._cells, self._traces):
            try:
                f.close()
            except OSError:
                pass

    def _error(self, exc: OSError, name: str) -> OutputWriteError:
        path = self.out_dir / name
        return OutputWriteError(
            path, f"{path}: cannot write: {(exc.strerror or str(exc)).lower()}; kept: every cell logged "
                  f"before ({self.written} in this run) in {self.out_dir / 'cells.jsonl'} (a partly written "
                  "last line is ignored); free some space and run the same command again to resume")

    def _append(self, f, name: str, text: str) -> None:
        try:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        except OSError as exc:
            raise self._error(exc, name) from exc

    def write_row(self, row: dict) -> None:
        self._append(self._cells, "cells.jsonl", json.dumps({k: jsonable(v) for k, v in row.items()}) + "\n")
        self.written += 1

    def write_trace(self, item: dict) -> None:
        self._append(self._traces, "traces.jsonl", json.dumps(jsonable(item)) + "\n")


# -- the running cell and the folder's lock ---------------------------------------------------------------
def read_running(out_dir: Path) -> str | None:
    """The key of a cell whose run in the runner's process never ended (its process died), if any."""
    try:
        with open_regular(out_dir / RUNNING_FILE, "r") as f:
            return f.read().strip() or None
    except (OSError, UnicodeDecodeError):
        return None


def mark_running(out_dir: Path, key: str | None) -> None:
    """Record (or with ``None`` clear) the cell running in this process."""
    path = out_dir / RUNNING_FILE
    if key is None:
        path.unlink(missing_ok=True)
        return
    with open_regular(path, "w") as f:
        f.write(key)


class FolderBusyError(RuntimeError):
    """Another run holds the run folder's lock."""


_held: dict[str, list] = {}


class RunLock:
    """``with RunLock(dir):`` hold the run folder's lock (re-entrant within one process).

    Raises
    ------
    FolderBusyError
        When another process holds it (two runs into one ``--out``).
    """

    def __init__(self, out_dir: Path):
        self.path = Path(out_dir) / LOCK_FILE

    def __enter__(self) -> "RunLock":
        key = str(self.path.resolve())
        if key in _held:
            _held[key][1] += 1
            return self
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not POSIX: no lock
            _held[key] = [None, 1]
            return self
        try:
            f = open_regular(self.path, "a+")
        except OSError as exc:
            raise FolderBusyError(f"{self.path}: cannot take the run folder's lock: {exc.strerror or exc}; "
                                  "a run never writes through a link or onto a special file: move it away") from None
        try:
            fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.seek(0)
            other = f.read().strip() or "another process"
            f.close()
            raise FolderBusyError(f"{self.path.parent}: another mes-bench run (pid {other}) is writing to this "
                                  "folder; wait for it to finish or choose another --out") from None
        f.seek(0)
        f.truncate()
        f.write(str(os.getpid()))
        f.flush()
        _held[key] = [f, 1]
        return self

    def __exit__(self, *exc) -> None:
        key = str(self.path.resolve())
        entry = _held.get(key)
        if entry is None:
            return
        entry[1] -= 1
        if entry[1] == 0:
            del _held[key]
            if entry[0] is not None:
                entry[0].close()  # closing releases the flock
