"""What a run does: :class:`RunConfig` and the run-wide defaults."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from mes_bench.bench.memory import DEFAULT_MEMORY_LIMIT
from mes_bench.paths import DEFAULT_PLANNER, ENGINES, PLANNERS
from mes_bench.registry import solver_names, solver_spec
from mes_bench.solving.contract import Budget

#: Ways to treat an instance's communication range (``--partition``).
PARTITIONS = ("none", "voronoi", "both")
#: Readings of a communication group (``--groups``; :data:`mes_bench.partition.GROUPINGS`).
GROUPS = ("clique", "component")
#: Where cells run (``--isolate``): "auto" runs a cell in a child process when its memory
#: estimate is large or it crashed its process before, "always" every cell, "never" none.
ISOLATION = ("auto", "always", "never")
#: How a cell's route oracle starts (``--oracle``): "cold", every cell on a fresh oracle holding
#: only what its unit's action table planned (so a solver's row does not depend on the cells run
#: before it); "shared", every cell of a unit on the unit's one oracle (segments planned by
#: earlier cells are reused: faster, but a cell's time depends on the order of the cells).
ORACLE_STARTS = ("cold", "shared")


#: ``--time-limit auto``: a cell's budget grows with its instance: ``M / AUTO_PER_SENSORS`` seconds for
#: ``M`` sensors, at least ``AUTO_MIN_S`` and at most ``AUTO_MAX_S`` (1 s up to 50 sensors, 4 s at
#: 200, 10 s at 500, 20 s from 1,000).
AUTO_PER_SENSORS, AUTO_MIN_S, AUTO_MAX_S = 50.0, 1.0, 20.0


def auto_time_limit(n_sensors: int) -> float:
    """The ``auto`` budget (s) of a cell on ``n_sensors`` sensors."""
    return float(min(AUTO_MAX_S, max(AUTO_MIN_S, n_sensors / AUTO_PER_SENSORS)))


def all_solvers() -> list[str]:
    """Every registered solver except those that opt out of default runs (``in_default_run``)."""
    return [n for n in solver_names() if solver_spec(n).in_default_run]


def default_solvers() -> list[str]:
    """The main job's panel (:data:`mes_bench.registry.MAIN_PANEL`) and every third-party solver that
    takes part in default runs."""
    from mes_bench.registry import BUILTIN, MAIN_PANEL

    return [n for n in all_solvers() if n in MAIN_PANEL or n not in BUILTIN]


#: Largest seed a run may use (results store seeds as 64-bit integers).
MAX_SEED = 2**63 - 1


@dataclass
class RunConfig:
    """What to run. ``seeds`` seeds starting at ``seed0``; deterministic solvers run once."""

    solvers: list[str] | None = None
    solver_options: dict = field(default_factory=dict)
    seeds: int = 1
    seed0: int = 0
    #: seconds per cell, ``None`` (no limit) or ``"auto"`` (:func:`auto_time_limit` of the cell's unit)
    time_limit_s: float | None | str = 60.0
    max_iter: int | None = None
    planner: str = DEFAULT_PLANNER
    energy_engine: str = "analytic"
    cache_dir: str | Path | None = None
    use_cache: bool = True
    figures: bool = True
    #: applies to instances with a comm_range: "voronoi" solves each communication group alone,
    #: "none" the whole team, "both" both (the report gives the price of partitioning)
    partition: str = "voronoi"
    #: a communication group is a clique of the graph ("clique") or a connected component ("component")
    groups: str = "clique"
    jobs: int = 1
    scheduler: object = None  # a Dask scheduler address or Client
    #: a cell whose estimated memory exceeds this (bytes) is skipped; ``None``: no limit
    memory_limit_bytes: int | None = DEFAULT_MEMORY_LIMIT
    isolate: str = "auto"
    oracle: str = "cold"

    def __post_init__(self) -> None:
        if self.solvers is None:
            self.solvers = default_solvers()
        if self.seeds < 1:
            raise ValueError(f"seeds must be >= 1, got {self.seeds}")
        if not 0 <= self.seed0 or self.seed0 + self.seeds - 1 > MAX_SEED:
            raise ValueError(f"--seed {self.seed0} --seeds {self.seeds}: seeds run from {self.seed0} to "
                             f"{self.seed0 + self.seeds - 1}, past the largest seed 2^63 - 1 (results store seeds "
                             "as 64-bit integers)")
        if not self.solvers:
            raise ValueError("no solver selected")
        if isinstance(self.time_limit_s, str) and self.time_limit_s != "auto":
            raise ValueError(f"time_limit_s must be seconds, None or 'auto', got {self.time_limit_s!r}")
        Budget(None if self.time_limit_s == "auto" else self.time_limit_s, self.max_iter)  # validates
        if self.planner not in PLANNERS:
            raise ValueError(f"unknown planner {self.planner!r}; known: {', '.join(PLANNERS)}")
        if self.energy_engine not in ENGINES:
            raise ValueError(f"unknown energy engine {self.energy_engine!r}; known: {', '.join(ENGINES)}")
        if self.partition not in PARTITIONS:
            raise ValueError(f"unknown partition {self.partition!r}; known: {', '.join(PARTITIONS)}")
        if self.groups not in GROUPS:
            raise ValueError(f"unknown grouping {self.groups!r}; known: {', '.join(GROUPS)}")
        if int(self.jobs) < 1:
            raise ValueError(f"jobs must be >= 1, got {self.jobs}")
        if self.memory_limit_bytes is not None and not int(self.memory_limit_bytes) >= 1:
            raise ValueError(f"memory_limit_bytes must be a positive number of bytes or None, "
                             f"got {self.memory_limit_bytes!r}")
        if self.isolate not in ISOLATION:
            raise ValueError(f"unknown isolation {self.isolate!r}; known: {', '.join(ISOLATION)}")
        if self.oracle not in ORACLE_STARTS:
            raise ValueError(f"unknown oracle start {self.oracle!r}; known: {', '.join(ORACLE_STARTS)}")

    def time_limit_for(self, unit) -> float | None:
        """A cell's time limit (s) on ``unit`` (anything with ``n_sensors``: an instance, a problem,
        a prepared unit's instance); ``None``: no limit."""
        if self.time_limit_s == "auto":
            return auto_time_limit(int(unit.n_sensors))
        return self.time_limit_s

    def budget_for(self, unit) -> Budget:
        """A cell's budget on ``unit`` (:meth:`time_limit_for`, the iteration cap)."""
        return Budget(self.time_limit_for(unit), self.max_iter)

    @property
    def budget(self) -> Budget:
        """The budget of a fixed time limit (``"auto"`` has none without a unit: :meth:`budget_for`)."""
        if self.time_limit_s == "auto":
            raise ValueError("time_limit_s = 'auto' depends on the unit: use budget_for(unit)")
        return Budget(self.time_limit_s, self.max_iter)
