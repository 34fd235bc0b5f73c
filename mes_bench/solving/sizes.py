"""The sizes every memory estimate depends on (robots, sensors, ``m_max`` of one unit).

:meth:`mes_bench.solving.base.SolverBase.memory_bytes` receives them; the run's estimates
(:mod:`mes_bench.bench.memory`) add what the cell's process holds besides the solver.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: Segment planning: bytes per segment planned in one batch (poses, profiles, unique rows; measured
#: peaks in docs/design-measurements.md, with margins). Batches hold at most ``1 << 16`` segments.
PLAN_PER_SEGMENT = 4096
PLAN_BATCH = 1 << 16


@dataclass(frozen=True)
class Sizes:
    """The sizes every estimate depends on: robots, sensors and ``m_max`` of one unit."""

    n_robots: int
    n_sensors: int
    m_max: int

    @classmethod
    def of(cls, problem) -> "Sizes":
        """The sizes of a :class:`~mes_bench.problem.Problem` or an instance."""
        return cls(int(problem.n_robots), int(problem.n_sensors), int(problem.m_max))

    @property
    def k(self) -> int:
        """Longest tour that can occur: ``min(m_max, M)``."""
        return min(self.m_max, self.n_sensors)

    @property
    def n_actions(self) -> int:
        """``1 + sum_{k <= K} M! / (M - k)!``: actions per robot."""
        return 1 + sum(math.perm(self.n_sensors, k) for k in range(1, self.k + 1))

    @property
    def n_sets(self) -> int:
        """``sum_{k <= K} C(M, k)``: sensor sets per robot (the pruned table's columns)."""
        return sum(math.comb(self.n_sensors, k) for k in range(0, self.k + 1))

    @property
    def action_sensors(self) -> int:
        """Total sensors over all actions: ``sum_k k M! / (M - k)!`` (nonzeros of the incidence)."""
        return sum(k * math.perm(self.n_sensors, k) for k in range(1, self.k + 1))

    @property
    def set_sensors(self) -> int:
        """Total sensors over all sets: ``sum_k k C(M, k)``."""
        return sum(k * math.comb(self.n_sensors, k) for k in range(1, self.k + 1))

    @property
    def words(self) -> int:
        """64-bit words of a sensor bitmask."""
        return max(1, -(-self.n_sensors // 64))

    @property
    def slots(self) -> int:
        """Segment slots of the whole table, ``n (m_max + 1)``."""
        return self.n_actions * (self.m_max + 1)

    @property
    def segments(self) -> int:
        """Distinct segments the table's tours use (interior ones once)."""
        from mes_bench.routes.segments import possible_segments

        return possible_segments(self.n_robots, self.n_sensors, self.m_max)

    def describe(self) -> str:
        return (f"{self.n_robots} robots x {self.n_actions:,} actions "
                f"({self.n_sensors} sensors, m_max {self.m_max})")


def planning_bytes(s: Sizes) -> int:
    """The planner's batches of a solver that plans segments through the route oracle."""
    return int(PLAN_PER_SEGMENT * min(s.segments, PLAN_BATCH))
