"""Segment planners: the path and energy of one tour segment between two poses.

A planner (:class:`Planner`) has ``name``, ``engines`` (the energy engines it can price its
segments with, names in :data:`mes_bench.energy.engines.ENGINES`), ``length_bound`` (the
admissible path-length bound that holds for its paths: ``"dubins"``, ``"turn-line"`` or
``"euclid"``, :mod:`mes_bench.routes.bounds`), ``cache_key() -> dict`` (everything its
results depend on), ``batch(starts, goals) -> (energy_j, length_m, duration_s)`` over arrays
of poses, ``plan(start, goal) -> PathPlan`` for one segment with its geometry and profile,
``warmup()`` (load its compiled kernels before any timed solve) and, optionally, ``segment_s``
(the seconds one planned segment takes, an order of magnitude declared with the planner and
measured once on the README's machine with a few times' margin: what a solver may assume
without timing the planner, so that its choices do not depend on the clock).

:data:`PLANNERS` (planner name -> factory) and :data:`ENGINES` (the names of the
engines that can price a segment, from the engine table) are what a command line offers
as choices.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from mes_bench.energy.engines import DEFAULT_ENGINE, SEGMENT_ENGINES, get_engine
from mes_bench.paths.continuous import ContinuousPlanner
from mes_bench.paths.geometry import Arc, Line, PathPlan, Pose, wrap_angle
from mes_bench.paths.turn_line import TurnLinePlanner


class Planner(Protocol):
    name: str
    engines: tuple[str, ...]
    length_bound: str
    segment_s: float

    def cache_key(self) -> dict: ...

    def warmup(self) -> None: ...

    def batch(self, starts: np.ndarray, goals: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...

    def plan(self, start: Pose, goal: Pose) -> PathPlan: ...


def _check_engine(cls, engine: str) -> None:
    if engine not in cls.engines:
        raise ValueError(f"the {cls.name} planner prices its segments with the {' or '.join(cls.engines)} "
                         f"engine only, not {engine!r}")


def _continuous(instance, engine):
    v = instance.vehicle
    return ContinuousPlanner(instance.energy_model(), v.min_turn_radius, v.max_lateral_accel, engine=engine)


def _lattice(instance, engine):
    # the lattice module (and scipy.integrate, for its heuristic) only when it is used
    from mes_bench.paths.lattice import LatticePlanner

    _check_engine(LatticePlanner, engine)
    v = instance.vehicle
    return LatticePlanner(instance.energy_model(), v.min_turn_radius, v.max_lateral_accel)


def _turn_line(instance, engine):
    _check_engine(TurnLinePlanner, engine)
    return TurnLinePlanner(instance.energy_model(), instance.vehicle.min_turn_radius)


#: Planner name -> factory(instance, engine). ``continuous`` is the default for tables;
#: ``lattice`` is the paper's pose-velocity A* (slow, for comparison); ``turn-line`` the
#: simple foundation planner (ignores the goal heading).
PLANNERS = {"continuous": _continuous, "lattice": _lattice, "turn-line": _turn_line}
DEFAULT_PLANNER = "continuous"
#: Names of the energy engines that can price a planner's segments (several pieces, rest
#: to rest, free time), read from :data:`mes_bench.energy.engines.ENGINES`.
ENGINES = SEGMENT_ENGINES


def make_planner(name: str, instance, engine: str = DEFAULT_ENGINE) -> Planner:
    """Build the planner ``name`` for an :class:`~mes_bench.instance.Instance`.

    Raises
    ------
    ValueError
        An unknown planner or engine, or an engine the planner does not support.
    """
    try:
        factory = PLANNERS[name]
    except KeyError:
        raise ValueError(f"unknown planner {name!r}; known: {', '.join(PLANNERS)}") from None
    get_engine(engine)
    if engine not in ENGINES:
        raise ValueError(f"the {engine} energy engine cannot price a planner's segments; use one of "
                         f"{', '.join(ENGINES)}")
    return factory(instance, engine)


__all__ = ["Arc", "ContinuousPlanner", "DEFAULT_PLANNER", "ENGINES", "Line", "PLANNERS", "PathPlan",
           "Planner", "Pose", "TurnLinePlanner", "make_planner", "wrap_angle"]
