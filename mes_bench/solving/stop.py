"""Stopping criteria for iterative solvers, in the spirit of PyVRP's ``pyvrp/stop``.

A :class:`Deadline` is the wall-clock budget of one solve; a :class:`StoppingRule` combines it
with an iteration cap and a patience rule, and says after each iteration whether to stop and
with which status:

``converged``
    the state has not changed for ``patience`` iterations, from iteration ``settle`` on,
    and the optional ``equilibrium`` check holds;
``max_iter``
    the iteration cap was reached first;
``time_limit``
    the deadline expired first.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable


class Deadline:
    """A wall-clock budget started now (``limit_s = None``: unlimited)."""

    def __init__(self, limit_s: float | None, start: float | None = None):
        self.limit_s = limit_s
        self.start = time.perf_counter() if start is None else start

    def elapsed(self) -> float:
        return time.perf_counter() - self.start

    def remaining(self) -> float:
        """Seconds left (``inf`` when unlimited, never negative)."""
        if self.limit_s is None:
            return math.inf
        return max(0.0, self.limit_s - self.elapsed())

    def expired(self) -> bool:
        return self.limit_s is not None and self.elapsed() > self.limit_s


@dataclass
class StoppingRule:
    """Patience, an iteration cap and a deadline (module docstring).

    Call :meth:`update` once per iteration ``t = 1, 2, ...`` with whether the state changed;
    it returns the status to stop with, or ``None`` to go on.
    """

    max_iter: int
    patience: int | None = None
    deadline: Deadline | None = None
    settle: int = 1
    equilibrium: Callable[[], bool] | None = None
    unchanged: int = field(default=0, init=False)

    def update(self, t: int, changed: bool) -> str | None:
        self.unchanged = 0 if changed else self.unchanged + 1
        if (self.patience is not None and self.unchanged >= self.patience and t >= self.settle
                and (self.equilibrium is None or self.equilibrium())):
            return "converged"
        if t >= self.max_iter:
            return "max_iter"
        if self.deadline is not None and self.deadline.expired():
            return "time_limit"
        return None
