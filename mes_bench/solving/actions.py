"""The ``actions`` option of the solvers that can read either the action table or the route oracle.

``actions`` is ``"auto"`` (the action table when the problem's table is built, else the
route oracle), ``"table"`` or ``"oracle"``. A solver that can work either way sets
``needs_table = False`` and ``prefers_table = True`` (the runner then builds the table where
it fits) and records the mode it used in ``info["actions"]``.
"""

from __future__ import annotations

ACTION_MODES = ("auto", "table", "oracle")
#: Largest set whose orderings are enumerated (6! = 720); larger ones use the oracle's DP.
ENUMERATE_MAX = 6


def check_actions_option(solver) -> None:
    """Raise ``ValueError`` unless ``solver.options["actions"]`` is one of :data:`ACTION_MODES`."""
    mode = solver.options["actions"]
    if mode not in ACTION_MODES:
        raise ValueError(f"solver {solver.name!r}: actions must be one of {', '.join(ACTION_MODES)}, got {mode!r}")


def actions_mode(solver, problem) -> str:
    """``"table"`` or ``"oracle"``: what ``solver`` reads on ``problem``."""
    mode = solver.options["actions"]
    if mode == "auto":
        if problem.table_built or problem.oracle is None:
            return "table"
        return "oracle"
    return mode


def actions_skip(solver, problem) -> str | None:
    """Why ``solver`` cannot run on ``problem`` in its ``actions`` mode (``None``: it can)."""
    mode = actions_mode(solver, problem)
    if mode == "table" and not problem.has_table:
        return f"{solver.name} with actions=table needs the action table, which this problem does not have"
    if mode == "oracle" and problem.oracle is None:
        return f"{solver.name} with actions=oracle needs the route oracle, which this problem does not have"
    return None
