"""One cell: a unit (an instance or one communication group of it) x a solver x a seed.

:func:`run_cell` never raises for a solver's failure: an exception becomes an ``error``
row, a solver that declines the unit (:meth:`~mes_bench.solving.base.SolverBase.skip`)
or whose memory estimate exceeds the run's limit (:mod:`mes_bench.bench.memory`) a
``skipped`` row with its reason. :func:`failed_row` is the ``error`` row of a cell whose
process died or was killed (:mod:`mes_bench.bench.workers`). :func:`cell_key` is the
identity used to resume.
"""

from __future__ import annotations

import functools
import json
import math
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mes_bench.bench.config import RunConfig
from mes_bench.bench.memory import reads_table, skip_reason, solver_bytes
from mes_bench.solving.sizes import Sizes
from mes_bench.solving.base import skip_reason as solver_skip_reason
from mes_bench.instance import Instance
from mes_bench.problem import Problem
from mes_bench.registry import get_solver, solver_spec
from mes_bench.solving.contract import Solution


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
    key: str = ""               # what the unit's energies depend on (instance content, planner)
    no_table_reason: str = ""   # why there is no action table, if there is none
    #: the memory limit that kept the table from being built (``None``: it was not memory)
    no_table_limit: int | None = None

    def __post_init__(self) -> None:
        self.parent = self.parent or self.instance.name
        if not self.key and self.problem is not None and self.problem.table_built:
            self.key = self.problem.table.key

    @property
    def name(self) -> str:
        return self.parent if self.group is None else f"{self.parent}/g{self.group}"


def jsonable(value):
    """``value`` as plain JSON: numpy scalars and arrays converted (recursively through lists and
    dicts), non-finite floats -> ``None``."""
    if isinstance(value, dict):
        return {k: jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        value = float(value)
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def solver_for(name: str, config: RunConfig):
    """The solver ``name`` with the run-wide options that it accepts (e.g. ``utility``)."""
    known = solver_spec(name).defaults
    return get_solver(name, **{k: v for k, v in config.solver_options.items() if k in known})


def _solution_fields(sol: Solution, problem: Problem) -> dict:
    return {
        "status": sol.status,
        "energy_j": sol.energy_j,
        "lower_bound_j": sol.lower_bound_j if sol.lower_bound_j is not None else math.nan,
        "acceptable": bool(sol.acceptable),
        "iterations": sol.iterations,
        "converged_at": sol.converged_at,
        "build_s": sol.build_s,
        "solve_s": sol.solve_s,
        "routes": json.dumps(problem.routes_of(sol.tours)) if sol.tours is not None else "",
        "info": json.dumps({k: jsonable(v) for k, v in sol.info.items()}, sort_keys=True),
    }


_NO_SOLUTION = {"energy_j": math.nan, "lower_bound_j": math.nan, "acceptable": False, "iterations": None,
                "converged_at": None, "build_s": math.nan, "solve_s": math.nan, "routes": ""}


def uses_table(solver, prep: Prepared, config: RunConfig) -> bool:
    """Whether ``solver``'s cell reads the unit's action table.

    A solver that needs the table reads it; one that only prefers it (it can price through the
    route oracle) reads it where the unit has one, unless reading it would exceed the memory limit
    and going without fits: then it runs on the route oracle alone, as on a unit without a table."""
    problem = prep.problem
    if problem is None or not problem.has_table:
        return False
    if getattr(solver, "needs_table", True):
        return True
    if not getattr(solver, "prefers_table", False):
        return False
    limit = config.memory_limit_bytes
    if limit is None or problem.oracle is None:
        return True
    sizes, t = Sizes.of(problem), config.time_limit_for(prep.instance)
    return (solver_bytes(solver, sizes, has_table=True, time_limit_s=t) <= limit
            or solver_bytes(solver, sizes, has_table=False, time_limit_s=t) > limit)


def reads_views(solver, prep: Prepared, config: RunConfig) -> bool:
    """Whether ``solver``'s cell reads the unit's built table, and so its views, within the memory limit."""
    problem = prep.problem
    return (problem is not None and problem.table_built and uses_table(solver, prep, config)
            and memory_skip(solver, prep, config) is None)


def memory_skip(solver, prep: Prepared, config: RunConfig) -> tuple[str, dict] | None:
    """``(reason, info)`` when the cell's memory estimate exceeds the run's limit, else ``None``."""
    limit = config.memory_limit_bytes
    if limit is None:
        return None
    problem = prep.problem
    need = solver_bytes(solver, Sizes.of(problem), has_table=uses_table(solver, prep, config),
                        time_limit_s=config.time_limit_for(prep.instance))
    reason = skip_reason(need, limit, f"{solver.name} on {Sizes.of(problem).describe()}")
    if reason is None:
        return None
    return reason, {"memory_estimate_bytes": int(need), "memory_limit_bytes": int(limit)}


def _head(prep: Prepared, solver_name: str, kind: str, seed: int) -> dict:
    return {"instance": prep.name, "parent": prep.parent, "group": prep.group, "file": str(prep.file),
            "partition": "none" if prep.group is None else "voronoi",
            "solver": solver_name, "kind": kind, "seed": seed, "error": ""}


def cell_problem(prep: Prepared, config: RunConfig, solver=None) -> Problem:
    """What one cell's solver sees: with ``config.oracle == "cold"`` the unit's problem on a fresh
    route oracle (a new planner, seeded with the segments of the unit's action table where there
    is one, as the unit's own oracle was before any cell ran); with "shared" the unit's problem.

    A ``solver`` that prefers the table but does not fit the memory limit with it sees the problem
    without it (:func:`uses_table`). For a ``solver`` that reads the action table, the table's views (:meth:`Problem.table_views`)
    are computed first, once per unit and outside the cell's clock, like the table itself: no
    cell pays for them because it happens to be the first to read them.
    """
    problem = prep.problem
    if solver is not None and reads_views(solver, prep, config):
        problem.table_views()
    if problem is None or problem.oracle is None:
        return problem
    # a solver that would read the table but goes without it (uses_table) sees the problem without it
    with_table = solver is None or not (problem.has_table and reads_table(solver, True)) \
        or uses_table(solver, prep, config)
    if config.oracle == "shared":
        return problem if with_table else Problem(None, problem.name, oracle=problem.oracle)
    from mes_bench.paths import make_planner
    from mes_bench.routes import RouteOracle

    oracle = RouteOracle(prep.instance, make_planner(config.planner, prep.instance, config.energy_engine))
    if problem.table_built:
        oracle.seed(problem.table)
    return problem.with_oracle(oracle) if with_table else Problem(None, problem.name, oracle=oracle)


def _limit_or_nan(limit: float | None) -> float:
    return math.nan if limit is None else float(limit)


def _tail(prep: Prepared, config: RunConfig, wall: float, problem: Problem | None = None) -> dict:
    problem = problem if problem is not None else prep.problem
    table = problem.table if problem.table_built else None
    planner = problem.oracle.planner.name if problem.oracle is not None else table.planner
    out = {
        "wall_s": wall,
        "n_robots": problem.n_robots, "n_sensors": problem.n_sensors, "m_max": problem.m_max,
        "actions_per_robot": problem.n_actions, "planner": planner, "energy_engine": config.energy_engine,
        "table_build_s": table.build_s if table is not None else math.nan,
        "table_cached": table.cached if table is not None else None,
        "time_limit_s": _limit_or_nan(config.time_limit_for(prep.instance)),
        "oracle": config.oracle if problem.oracle is not None else "",
    }
    if problem.oracle is not None:
        out["segments_planned"] = problem.oracle.stats()["segments_planned"]
    return out


def run_job(prep: Prepared, solver_name: str, seed: int, config: RunConfig) -> dict:
    """:func:`run_cell` after the solver's warm-up (once per process; a no-op afterwards)."""
    from mes_bench.registry import solver_class

    solver_class(solver_name).warmup()
    return run_cell(prep, solver_name, seed, config)


_WARM_PLANNERS: set = set()


def warm_planner(prep: Prepared) -> None:
    """Warm the unit's planner and its oracle's segment bounds, once per process and planner class.

    The planners' compiled kernels are loaded (or compiled) on their first call in a process;
    without this, the first solver of a run that plans through the route oracle would pay it
    inside its timed solve. The planner's own :meth:`~mes_bench.paths.Planner.warmup` and the
    bounds' plan throwaway segments, not through the oracle, so no memo or counter changes.
    """
    warm_oracle(prep.problem.oracle if prep.problem is not None else None)


def warm_oracle(oracle) -> None:
    """:func:`warm_planner` for a route oracle (``None``: nothing to warm): what a script that times
    solves on its own oracles calls before the first one."""
    planner = getattr(oracle, "planner", None)
    key = type(planner)
    if planner is None or key in _WARM_PLANNERS:
        return
    from mes_bench.routes.segments import warmup as segments_warmup

    segments_warmup()  # the memo's compiled keys and reads: every solver's first lookups
    _WARM_PLANNERS.add(key)
    try:
        planner.warmup()
        oracle.bounds.warmup()
    except Exception:  # noqa: BLE001 - a warm-up never decides a cell; the solve reports any failure
        pass


def run_cell(prep: Prepared, solver_name: str, seed: int, config: RunConfig) -> dict:
    """Run one cell; return its results row (never raises for solver failures).

    A learner's per-iteration trace travels in the row under ``_trace`` (the runner
    writes it to ``traces.jsonl`` and drops it from the table).
    """
    budget = config.budget_for(prep.instance)
    solver = solver_for(solver_name, config)
    row = _head(prep, solver_name, solver.kind, seed)
    row["options"] = json.dumps({k: jsonable(v) for k, v in solver.options.items()}, sort_keys=True)
    warm_planner(prep)
    problem = cell_problem(prep, config, solver)
    t0 = time.perf_counter()
    sol = None
    try:
        reason, extra = solver_skip_reason(solver, problem), {}
        if reason is None:
            too_big = memory_skip(solver, prep, config)
            if too_big is not None:
                reason, extra = too_big
        if reason is None and solver.needs_table and not problem.has_table:
            reason = prep.no_table_reason or f"{solver_name} needs the action table, which this instance does not have"
            if prep.no_table_limit is not None:
                extra = {"memory_limit_bytes": int(prep.no_table_limit)}
        if reason is not None:
            row.update({"status": "skipped", **_NO_SOLUTION, "info": json.dumps({"reason": reason, **extra})})
        else:
            sol = solver.solve(problem, seed=seed, budget=budget)
    except Exception as exc:  # a failing solver is a result, not a crash of the run
        row["error"] = f"{type(exc).__name__}: {exc}"
        row.update({"status": "error", **_NO_SOLUTION,
                    "info": json.dumps({"traceback": traceback.format_exc(limit=5)})})
    wall = time.perf_counter() - t0
    row["actions"] = ""
    if sol is not None:
        # what the solver read: its own word (learners that can do both), else by its kind of access
        row["actions"] = str(sol.info.get("actions") or ("table" if solver.needs_table else "oracle"))
        try:
            row.update(_solution_fields(sol, problem))
        except Exception as exc:  # an info value JSON cannot hold is the solver's error, not the run's
            row["error"] = f"{type(exc).__name__}: {exc}"
            row.update({"status": "error", **_NO_SOLUTION, "info": json.dumps({"traceback": traceback.format_exc(limit=5)})})
            sol = None
        if sol is not None and sol.trace_energy is not None:
            row["_trace"] = {"energy_j": jsonable(np.asarray(sol.trace_energy, dtype=float)),
                             "acceptable": jsonable(np.asarray(sol.trace_acceptable, dtype=bool))}
    row.update(_tail(prep, config, wall, problem))
    return row


def failed_row(prep: Prepared, solver_name: str, seed: int, config: RunConfig, *, error: str, info: dict,
               wall_s: float = math.nan) -> dict:
    """The ``error`` row of a cell that produced no row of its own (its process died or was killed)."""
    solver = solver_for(solver_name, config)
    row = _head(prep, solver_name, solver.kind, seed)
    row["options"] = json.dumps({k: jsonable(v) for k, v in solver.options.items()}, sort_keys=True)
    row.update({"status": "error", **_NO_SOLUTION, "error": error, "actions": "",
                "info": json.dumps(jsonable(info), sort_keys=True)})
    row.update(_tail(prep, config, wall_s))
    return row


@functools.lru_cache(maxsize=1)
def code_version() -> str:
    """The code a cell ran: mes-bench's version and commit (``+dirty`` with uncommitted changes), read
    once per process (two ``git`` calls per cell would add seconds to a run of hundreds)."""
    from mes_bench import __version__
    from mes_bench.provenance import git_commit

    return f"{__version__}+{git_commit()}"


def cell_key(prep: Prepared, solver: str, seed: int, config: RunConfig) -> str:
    """Identity of a cell for resuming: unit, instance and planner key, solver, effective options, seed, budget,
    and the code (:func:`code_version`): a row another version of the code produced is never reused."""
    options = solver_for(solver, config).options
    return json.dumps({"unit": prep.name, "table": prep.key, "solver": solver, "seed": seed,
                       "options": {k: jsonable(v) for k, v in options.items()},
                       "time_limit_s": config.time_limit_for(prep.instance), "max_iter": config.max_iter,
                       "oracle": config.oracle, "code": code_version()}, sort_keys=True)
