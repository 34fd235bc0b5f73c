"""Solver registry: an explicit table of names -> solver classes and preset options.

The registry sits *above* the solvers (``solvers/``, installed as ``mes_bench.solvers``): it
imports them, they never import it. The CLI, the runner and the tests all go through it.

* :data:`BUILTIN` lists the project's solvers. A variant of one algorithm is a *preset* of its
  class (``geometric-fp-0.3`` is ``geometric-fp`` with ``gamma = 0.3``), not a subclass.
* Third-party solvers join through the entry-point group ``mes_bench.solvers``: each entry
  point names a solver class (``pkg.module:MySolver``; registered under ``MySolver.name``) or a
  module that calls :func:`register` when imported.

Classes are imported on first use, so ``mes-bench --help`` stays fast.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from importlib import import_module, metadata
from typing import Any

from mes_bench.solving.base import SolverBase
from mes_bench.solving.contract import KINDS

#: name -> (``module:Class``, preset options).
BUILTIN: dict[str, tuple[str, dict[str, Any]]] = {
    "best-response": ("mes_bench.solvers.best_response:BestResponse", {}),
    "branch-price": ("mes_bench.solvers.branch_price:BranchPrice", {}),
    "brute-force": ("mes_bench.solvers.brute_force:BruteForce", {}),
    "cbba": ("mes_bench.solvers.cbba:CBBA", {}),
    "coalition-br": ("mes_bench.solvers.coalition_br:CoalitionBR", {}),
    "coalition-rr": ("mes_bench.solvers.coalition_br:CoalitionBR", {"presolve": "ruin", "restarts": 0}),
    "fictitious-play": ("mes_bench.solvers.fictitious_play:FictitiousPlay", {}),
    "geometric-fp-0.3": ("mes_bench.solvers.fictitious_play:FictitiousPlay", {"gamma": 0.3}),
    "geometric-fp-0.1": ("mes_bench.solvers.fictitious_play:FictitiousPlay", {"gamma": 0.1}),
    "geometric-fp-0.05": ("mes_bench.solvers.fictitious_play:FictitiousPlay", {"gamma": 0.05}),
    "greedy": ("mes_bench.solvers.greedy:GreedyInsertion", {}),
    "jsfp-inertia": ("mes_bench.solvers.jsfp_inertia:JsfpInertia", {}),
    "jsfp-marden": ("mes_bench.solvers.jsfp_marden:JsfpMarden", {}),
    "jsfp-marden-fading": ("mes_bench.solvers.jsfp_marden:JsfpMarden", {"rho": 0.1}),
    "log-linear": ("mes_bench.solvers.log_linear:LogLinear", {}),
    "lp-bound": ("mes_bench.solvers.lp_bound:LpBound", {}),
    "lp-round": ("mes_bench.solvers.lp_round:LpRound", {}),
    "milp": ("mes_bench.solvers.milp:Milp", {}),
    "milp-compact": ("mes_bench.solvers.milp_compact:MilpCompact", {}),
    "milp-full": ("mes_bench.solvers.milp:MilpFull", {}),
    "ortools": ("mes_bench.solvers.peer_ortools:ORToolsPeer", {}),
    "ortools-capped": ("mes_bench.solvers.peer_ortools:ORToolsPeer", {"solution_limit": "auto"}),
    "pyvrp": ("mes_bench.solvers.peer_pyvrp:PyVRPPeer", {}),
    "pyvrp-capped": ("mes_bench.solvers.peer_pyvrp:PyVRPPeer", {"no_improvement": 300}),
}


#: The main job's panel (``mes-bench run`` without ``--solvers``): the exact references (each where it
#: can prove within its budget; skipped with the reason where its model does not fit), the strongest
#: heuristics, the paper's learners (fictitious play and JSFP with inertia, its Algorithm 1) and the
#: practitioners' peers (skipped, with the extra to install, where they are not installed).
#: ``--solvers all`` runs every registered solver that takes part in default runs.
MAIN_PANEL = ("milp", "branch-price", "coalition-rr", "coalition-br", "greedy", "fictitious-play", "jsfp-inertia",
              "pyvrp", "ortools")


@dataclass(frozen=True)
class SolverSpec:
    """One registered name: its class and the preset options the name stands for."""

    name: str
    cls: type[SolverBase]
    preset: dict[str, Any] = field(default_factory=dict)

    @property
    def kind(self) -> str:
        return self.cls.kind

    @property
    def description(self) -> str:
        return self.cls.describe(self.preset)

    @property
    def defaults(self) -> dict[str, Any]:
        """The options of this name: the class defaults with the preset applied."""
        return {**self.cls.defaults, **self.preset}

    @property
    def in_default_run(self) -> bool:
        return bool(self.cls.in_default_run)

    def make(self, **options: Any) -> SolverBase:
        """A new solver under this name, with the preset and then ``options`` applied."""
        return self.cls(name=self.name, **{**self.preset, **options})


_SPECS: dict[str, SolverSpec] = {}
_loaded = False


def register(cls: type[SolverBase], name: str | None = None, **preset: Any) -> type[SolverBase]:
    """Add ``cls`` under ``name`` (default ``cls.name``) with ``preset`` options; usable as a decorator."""
    name = name or cls.name
    if not name:
        raise ValueError(f"{cls.__name__} has no name")
    if cls.kind not in KINDS:
        raise ValueError(f"{cls.__name__}.kind must be one of {KINDS}, got {cls.kind!r}")
    unknown = set(preset) - set(cls.defaults)
    if unknown:
        raise ValueError(f"preset {name!r}: unknown option(s) {', '.join(sorted(unknown))} of {cls.__name__}")
    old = _SPECS.get(name)
    if old is not None and (old.cls is not cls or old.preset != preset):
        raise ValueError(f"solver name {name!r} registered twice")
    _SPECS[name] = SolverSpec(name, cls, dict(preset))
    return cls


def _import(target: str):
    module, _, attr = target.partition(":")
    obj = import_module(module)
    return getattr(obj, attr) if attr else obj


def _load() -> None:
    global _loaded
    if _loaded:
        return
    _loaded = True
    for name, (target, preset) in BUILTIN.items():
        register(_import(target), name, **preset)
    for ep in metadata.entry_points(group="mes_bench.solvers"):
        obj = ep.load()
        if isinstance(obj, type) and issubclass(obj, SolverBase):
            register(obj)


def solver_names(kind: str | None = None) -> list[str]:
    """Registered names (of one kind, if given), sorted."""
    _load()
    return sorted(n for n, s in _SPECS.items() if kind is None or s.kind == kind)


def solver_spec(name: str) -> SolverSpec:
    """The registered entry ``name`` (``KeyError`` listing the known names if there is none)."""
    _load()
    try:
        return _SPECS[name]
    except KeyError:
        raise KeyError(f"unknown solver {name!r}; registered: {', '.join(solver_names())}") from None


def solver_class(name: str) -> type[SolverBase]:
    return solver_spec(name).cls


def get_solver(name: str, **options) -> SolverBase:
    """A new instance of the solver registered as ``name`` (its preset, then ``options``)."""
    return solver_spec(name).make(**options)
