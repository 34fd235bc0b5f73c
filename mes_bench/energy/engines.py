"""The energy engines: one table of what each supports and one function that dispatches.

An *engine* computes the energy-optimal speed profile along a path of pieces (lengths
``L_i`` in m, speed bounds ``u_i`` in m/s), with free or fixed total duration and given
boundary speeds. :data:`ENGINES` maps each engine's name to an :class:`Engine` record;
:func:`solve` checks a request against it and calls the engine; :func:`solve_line` is
the common case of one straight piece under ``v_max``. Planners read the same table
(:mod:`mes_bench.paths`): an engine that can price a planner's segments
(:attr:`Engine.prices_segments`) is one a planner may take.

This module imports every engine's module; none of them imports it back (the constants
live in :mod:`mes_bench.energy.model`, which imports no engine). The numerical engines
import their solvers (CasADi, cvxpy) only when they first solve something.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

from mes_bench.energy.analytic import line_profile
from mes_bench.energy.casadi_engine import solve_path_casadi
from mes_bench.energy.convex import line_qp
from mes_bench.energy.model import EnergyModel
from mes_bench.energy.path import path_profile
from mes_bench.energy.piece import piece_profile

#: Options of a request that an engine may or may not support.
FIXED_TIME, MOVING_ENDS = "fixed_time", "moving_ends"


@dataclass(frozen=True)
class Engine:
    """What one engine supports, and how to call it.

    Attributes
    ----------
    name
        The name callers pass (``engine=...``, ``--energy-engine``).
    summary
        One line: how it computes the profile.
    one_piece
        Options supported on a single piece: a subset of ``{FIXED_TIME, MOVING_ENDS}``
        (free time from rest to rest is always supported).
    many_pieces
        Options supported on paths of several pieces, or ``None`` if it takes one piece only.
    solve
        ``solve(model, lengths, bounds, duration_s, v0, vf)`` returning a profile with
        ``energy_j``, ``duration_s``, ``length_m`` and ``sample(n) -> (t, v, a)``.
    """

    name: str
    summary: str
    one_piece: frozenset[str]
    many_pieces: frozenset[str] | None
    solve: Callable

    @property
    def prices_segments(self) -> bool:
        """Whether it can price a planner's segment: several pieces, rest to rest, free time."""
        return self.many_pieces is not None

    def refusal(self, n_pieces: int, duration_s: float | None, v0: float, vf: float) -> str | None:
        """Why a request is outside what the engine supports, or ``None`` if it is supported."""
        supported = self.one_piece if n_pieces == 1 else self.many_pieces
        if supported is None:
            return f"the {self.name} engine handles one straight piece, not {n_pieces}"
        wanted = {FIXED_TIME} if duration_s is not None else set()
        if v0 or vf:
            wanted.add(MOVING_ENDS)
        missing = sorted(wanted - supported)
        if missing:
            what = {FIXED_TIME: "a fixed duration", MOVING_ENDS: "non-zero boundary speeds"}
            scope = "one piece" if n_pieces == 1 else "paths of several pieces"
            return (f"the {self.name} engine solves {scope} rest to rest with free time only; "
                    f"not with {' or '.join(what[m] for m in missing)}")
        return None


def _analytic(model: EnergyModel, lengths, bounds, duration_s, v0, vf):
    if len(lengths) == 1:
        if duration_s is None and v0 == 0 and vf == 0 and bounds[0] == model.v_max:
            return line_profile(model, lengths[0])  # the rest-to-rest closed form
        return piece_profile(model, lengths[0], v0, vf, bounds[0], duration_s)
    return path_profile(model, lengths, bounds)


def _casadi(model: EnergyModel, lengths, bounds, duration_s, v0, vf):
    return solve_path_casadi(model, lengths, bounds, duration_s=duration_s, v0=v0, vf=vf)


def _cvxpy(model: EnergyModel, lengths, bounds, duration_s, v0, vf):
    return line_qp(model, lengths[0], duration_s=duration_s, v0=v0, vf=vf, u=bounds[0])


_BOTH = frozenset({FIXED_TIME, MOVING_ENDS})

#: Engine name -> :class:`Engine`. ``analytic`` is the default everywhere.
ENGINES: dict[str, Engine] = {e.name: e for e in (
    Engine("analytic", "closed forms (Tokekar et al.); junction speeds of several pieces optimised",
           _BOTH, frozenset(), _analytic),
    Engine("casadi", "multi-phase optimal control, CasADi and Ipopt (piecewise-linear speeds)",
           _BOTH, _BOTH, _casadi),
    Engine("cvxpy", "convex QP in the sampled speeds (CLARABEL); free time by a 1-D search",
           _BOTH, None, _cvxpy),
)}
DEFAULT_ENGINE = "analytic"
#: Names of the engines that can price a planner's segments (:attr:`Engine.prices_segments`).
SEGMENT_ENGINES = tuple(name for name, e in ENGINES.items() if e.prices_segments)


def get_engine(name: str) -> Engine:
    """The :class:`Engine` called ``name``; ``ValueError`` naming the known ones otherwise."""
    try:
        return ENGINES[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown energy engine {name!r}; known: {', '.join(ENGINES)}") from None


def solve(model: EnergyModel, lengths: Sequence[float], bounds: Sequence[float], *,
          duration_s: float | None = None, v0: float = 0.0, vf: float = 0.0, engine: str = DEFAULT_ENGINE):
    """Energy-optimal profile along consecutive pieces (lines and arcs) by the engine ``engine``.

    Parameters
    ----------
    model
        The energy model.
    lengths, bounds
        Piece lengths (m) and each piece's speed bound (m/s): equal, non-zero lengths.
    duration_s
        ``None``: free final time (the energy optimum); else the fixed duration, s.
    v0, vf
        Boundary speeds, m/s (every tour segment has ``0, 0``).
    engine
        A name in :data:`ENGINES`.

    Returns
    -------
    An object with ``energy_j``, ``duration_s``, ``length_m`` and ``sample(n) -> (t, v, a)``.

    Raises
    ------
    ValueError
        An unknown engine, a request it does not support (:meth:`Engine.refusal`), or
        inputs the engine rejects.
    """
    eng = get_engine(engine)
    lengths = [float(x) for x in lengths]
    bounds = [float(x) for x in bounds]
    if len(lengths) != len(bounds) or not lengths:
        raise ValueError("lengths and bounds must be non-empty and of equal length")
    reason = eng.refusal(len(lengths), duration_s, v0, vf)
    if reason:
        raise ValueError(reason)
    return eng.solve(model, lengths, bounds, duration_s, float(v0), float(vf))


def solve_line(model: EnergyModel, length_m: float, *, duration_s: float | None = None, v0: float = 0.0,
               vf: float = 0.0, engine: str = DEFAULT_ENGINE):
    """Energy-optimal profile along a straight line of ``length_m`` m under ``model.v_max`` (:func:`solve`)."""
    return solve(model, [length_m], [model.v_max], duration_s=duration_s, v0=v0, vf=vf, engine=engine)


__all__ = ["DEFAULT_ENGINE", "ENGINES", "Engine", "FIXED_TIME", "MOVING_ENDS", "SEGMENT_ENGINES", "get_engine", "solve", "solve_line"]
