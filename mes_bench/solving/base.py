"""The solver base: options, declared capabilities, presets and the ``skip`` hook.

Every solver has the shape of :class:`Solver` (``name``, ``kind``, ``solve``). Most derive from
:class:`SolverBase`, which adds what the runner and the conformance kit
(:func:`mes_bench.testing.check_solver`) rely on:

``defaults``
    option name -> default value: exactly the options the solver reads (an unknown option is
    an error, so the ``options`` column of a results row never holds one that had no effect).
``describe(preset)``
    one line for ``mes-bench solvers``.
``is_deterministic()``
    whether the seed can change the result *with these options* (a CBBA with one restart is
    deterministic, with three it is not); the runner runs deterministic cells for one seed only.
``is_anytime()``
    whether, with these options, it searches until its time limit whatever it has found (the
    peers by default): the conformance kit gives such a solver short limits.
``in_default_run``
    whether ``mes-bench run`` without ``--solvers`` includes it.
``needs_table``
    whether it cannot run without the action table (it is skipped, with the reason, where the
    table would not fit); ``prefers_table``: it can run either way and uses the table where one
    was built (its rows report which in ``info["actions"]``, ``table`` or ``oracle``).
``skip(problem) -> reason | None``
    called by the runner before ``solve``: a reason makes a ``skipped`` row, never an error.

Variants of one algorithm are *presets* (named option sets, :data:`mes_bench.registry.BUILTIN`),
not subclasses: the registered name is passed to the constructor and becomes ``self.name``.
"""

from __future__ import annotations

from typing import Any

from mes_bench.problem import Problem
from mes_bench.solving.sizes import Sizes
from mes_bench.solving.contract import Budget, Solution


def budget_reason(solver, problem: Problem) -> str | None:
    """Why ``solver`` declines ``problem`` for its battery budgets (v2), if it does not keep them."""
    if problem.has_budgets and not getattr(solver, "honours_budgets", False):
        return (f"{solver.name} does not keep tours within battery budgets (the instance's battery_j); "
                "the solvers that do: mes-bench solvers")
    return None


def skip_reason(solver, problem: Problem) -> str | None:
    """Why ``solver`` declines ``problem``: :func:`budget_reason`, else its own :meth:`SolverBase.skip`."""
    return budget_reason(solver, problem) or solver.skip(problem)


class SolverBase:
    """Base of the project's solvers (module docstring).

    Subclasses set ``name``, ``kind``, ``defaults`` and ``description``, may override
    ``deterministic`` (or :meth:`is_deterministic`), ``in_default_run``, ``needs_table`` and
    :meth:`skip`, and implement :meth:`solve`.
    """

    name: str = ""
    kind: str = ""
    deterministic: bool = False
    anytime: bool = False
    in_default_run: bool = True
    needs_table: bool = True
    prefers_table: bool = False
    defaults: dict[str, Any] = {}
    description: str = ""
    #: Whether every plan it returns keeps each tour within its robot's battery budget (v2 ``battery_j``);
    #: one that does not is skipped on problems with budgets (:func:`skip_reason`).
    honours_budgets: bool = False

    def __init__(self, name: str | None = None, **options: Any):
        if name is not None:
            self.name = name
        unknown = set(options) - set(self.defaults)
        if unknown:
            known = ", ".join(sorted(self.defaults)) or "none"
            raise ValueError(f"solver {self.name!r}: unknown option(s) {', '.join(sorted(unknown))}; "
                             f"known: {known}")
        self.options = {**self.defaults, **options}

    @classmethod
    def describe(cls, preset: dict[str, Any] | None = None) -> str:
        """One line: the description, with the preset's options if any."""
        if not preset:
            return cls.description
        return f"{cls.description} ({', '.join(f'{k} = {v}' for k, v in preset.items())})"

    def is_deterministic(self) -> bool:
        """Whether ``solve`` gives the same result for every seed, with these options."""
        return bool(self.deterministic)

    def is_anytime(self) -> bool:
        """Whether ``solve`` runs until its time limit whatever it has found, with these options."""
        return bool(self.anytime)

    def skip(self, problem: Problem) -> str | None:
        """Why this solver declines ``problem`` (``None``: it will solve it)."""
        return None

    def solve(self, problem: Problem, *, seed: int, budget: Budget) -> Solution:  # pragma: no cover
        raise NotImplementedError

    def memory_bytes(self, sizes: Sizes, *, table: bool = True) -> int | None:
        """Working memory (bytes) of one solve on a unit of ``sizes``, beyond the action table
        (when ``table``: the solver reads it) or the route oracle's memo, which the run adds.

        ``None`` (the default): the run's rule by what the solver reads
        (:func:`mes_bench.bench.memory.solver_bytes`). A solver whose model is large (a MILP)
        gives its own formula, kept beside its model and checked against measured peaks.
        """
        return None

    def extra_memory_bytes(self, sizes: Sizes, *, table: bool = True) -> int:
        """Working memory (bytes) a solver that keeps the run's rule (:meth:`memory_bytes` ``None``)
        allocates beyond it: arrays of its own that grow with the sizes (0 by default)."""
        return 0

    @classmethod
    def warmup(cls) -> None:
        """Pay one-time costs (heavy imports, solver start-up) before any timed solve."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.options})"
