"""The data-collection game: players are robots, actions are rows of the action table.

A joint action ``a`` gives each sensor a visit count ``c(a)``; utilities depend on the
opponents only through their counts ``c_{-i} = c(a) - B[a_i]`` (``B`` the action-sensor
incidence), which is what makes every utility below one vectorised expression over all
of a player's actions at once (a gather over the ``(n, m_max)`` sequence array, or a
bitmask test when ``M <= 64``), with no Python loop over actions.

The utility readings are strategy objects (:mod:`mes_bench.game.utilities`); the team's
energy and acceptability are the problem's (:class:`~mes_bench.problem.Problem`), one
implementation for solvers and games alike.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mes_bench.game.routes import OutOfTime
from mes_bench.game.utilities import OVER_BUDGET, sensor_terms, utility_rule
from mes_bench.problem import Problem


@dataclass
class Game:
    """A game built from a :class:`~mes_bench.problem.Problem`.

    Parameters
    ----------
    problem
        The action table as solvers see it.
    utility
        One of :data:`UTILITIES`.
    penalty
        ``C`` of the marginal utility and of the global reward, J per sensor.
    deadline
        Optional :class:`~mes_bench.solving.stop.Deadline`: once it has expired, every utility
        computation (one pass over a player's actions) raises :class:`OutOfTime`, so a learner
        whose iteration is longer than its time limit stops inside the iteration, as it does over
        routes.
    """

    problem: Problem
    utility: str = "marginal"
    penalty: float = 0.0
    deadline: object = None

    def __post_init__(self) -> None:
        self.rule = utility_rule(self.utility)
        if not (self.penalty >= 0 and np.isfinite(self.penalty)):
            raise ValueError(f"penalty must be a finite number >= 0, got {self.penalty!r}")
        t = self.problem.table
        self.N, self.M, self.n = t.n_robots, t.n_sensors, t.n_actions
        self.E = t.energy_j                                   # (N, n)
        self.seqs = np.where(t.seqs >= 0, t.seqs, self.M)     # pad index M
        self.sizes = t.sizes.astype(np.int64)                 # (n,)
        self.P = self.E.max(axis=1)                           # (N,) most expensive action
        with np.errstate(divide="ignore"):
            self.ratio = np.where(self.E > 0, self.P[:, None] / np.where(self.E > 0, self.E, 1.0), 0.0)
        self._bits = t.masks[:, 0].copy() if self.M <= 64 else None
        #: battery budgets (v2): ``(N, n)`` whether each action is within its robot's budget, or ``None``
        self.budgeted = self.problem.has_budgets
        self.allowed = self.E <= self.problem.batteries_j[:, None] if self.budgeted else None

    def within_budget(self, a: np.ndarray) -> np.ndarray:
        """``(N,)`` whether each robot's action of joint action ``a`` is within its battery budget."""
        a = np.asarray(a, dtype=np.int64)
        return np.ones(len(a), dtype=bool) if self.allowed is None else self.allowed[np.arange(len(a)), a]

    def over_budget(self, i: int, x: int) -> bool:
        """Whether action ``x`` of robot ``i`` is over its battery budget."""
        return self.allowed is not None and not bool(self.allowed[i, int(x)])

    def _budgeted(self, i: int, u: np.ndarray) -> np.ndarray:
        """``u`` with robot ``i``'s actions over its budget at :data:`OVER_BUDGET` (module docstring)."""
        return u if self.allowed is None else np.where(self.allowed[i], u, OVER_BUDGET)

    # -- counts ------------------------------------------------------------------------------
    def counts(self, a: np.ndarray) -> np.ndarray:
        """``(M,)`` visit count of each sensor under joint action ``a``."""
        return self.problem.visits(a)

    def others(self, i: int, a: np.ndarray, counts: np.ndarray | None = None) -> np.ndarray:
        """``c_{-i}``: visit counts without player ``i``."""
        c = self.counts(a) if counts is None else counts.copy()
        own = self.seqs[int(a[i])]
        np.subtract.at(c, own[own < self.M], 1)
        return c

    # -- utilities ------------------------------------------------------------------------------
    def sensor_terms(self, c_other: np.ndarray) -> np.ndarray:
        """``g(s)`` of the marginal utility: +1 if no one else visits ``s``, -1 if exactly one does."""
        return sensor_terms(c_other)

    def marginal_from_terms(self, i: int, g: np.ndarray, penalty: float | None = None) -> np.ndarray:
        """``-E_i(x) + C sum_{s in x} g(s)`` for every action ``x`` (``g`` may be an average)."""
        self.check_time()
        C = self.penalty if penalty is None else penalty
        padded = np.zeros(self.M + 1)
        padded[: self.M] = g
        return self._budgeted(i, -self.E[i] + C * padded[self.seqs].sum(axis=1))

    def acceptable_with(self, c_other: np.ndarray) -> np.ndarray:
        """Whether each action completes an acceptable joint action with the others' counts."""
        self.check_time()
        if np.any(c_other > 1):
            return np.zeros(self.n, dtype=bool)
        free = c_other == 0
        hits = np.zeros(self.M + 1, dtype=np.int64)
        hits[: self.M] = free
        inside = hits[self.seqs].sum(axis=1)
        return (inside == self.sizes) & (self.sizes == int(free.sum()))

    def others_ratio(self, i: int, a: np.ndarray) -> float:
        """``sum_{j != i} P_j / E_j(a_j)`` (0 for idle robots): the others' share of ``phi``."""
        a = np.asarray(a, dtype=np.int64)
        return float(self.ratio[np.arange(self.N), a].sum() - self.ratio[i, a[i]])

    def utilities_given(self, i: int, c_other: np.ndarray, penalty: float | None = None,
                        others_ratio: float = 0.0) -> np.ndarray:
        """Utility of every action of player ``i`` against opponents' visit counts ``c_other``.

        ``others_ratio`` (:meth:`others_ratio`) is needed by ``paper-global`` only, whose
        payoff depends on the others' tours and not just on which sensors they visit.
        """
        self.check_time()
        C = self.penalty if penalty is None else penalty
        return self._budgeted(i, self.rule.values(self, i, c_other, C, others_ratio))

    def check_time(self) -> None:
        """Raise :class:`OutOfTime` once the game's deadline (if any) has expired."""
        if self.deadline is not None and self.deadline.expired():
            raise OutOfTime("time limit reached before a pass over a player's actions")

    def overlaps(self, occupied: np.ndarray) -> np.ndarray:
        """Whether each action visits a sensor in the boolean set ``occupied`` (bitmask if M <= 64)."""
        if self._bits is not None:
            mask = np.uint64(0)
            for s in np.flatnonzero(occupied):
                mask |= np.uint64(1) << np.uint64(s)
            return (self._bits & mask) != 0
        hit = np.zeros(self.M + 1, dtype=bool)
        hit[: self.M] = occupied
        return hit[self.seqs].any(axis=1)

    def utilities(self, i: int, a: np.ndarray, counts: np.ndarray | None = None,
                  penalty: float | None = None) -> np.ndarray:
        """Utility of every action of player ``i`` when the others play ``a_{-i}``."""
        extra = self.others_ratio(i, a) if self.rule.shared else 0.0
        return self.utilities_given(i, self.others(i, a, counts), penalty, extra)

    # -- team-level quantities -------------------------------------------------------------------
    def energy(self, a: np.ndarray) -> float:
        return self.problem.team_energy(a)

    def acceptable(self, a: np.ndarray) -> bool:
        return self.problem.is_acceptable(a)

    def welfare(self, a: np.ndarray, penalty: float | None = None) -> float:
        """``W(a) = -energy - C (#unvisited + #visited more than once)``."""
        C = self.penalty if penalty is None else penalty
        c = self.counts(a)
        return -self.energy(a) - C * float(np.sum(c == 0) + np.sum(c > 1))

    def potential(self, a: np.ndarray) -> float:
        """``W`` for marginal; the global reward for paper-global; ``phi = sum_i r_i`` otherwise."""
        return self.rule.potential(self, a)

    def global_reward(self, a: np.ndarray) -> float:
        """The paper's global reward: ``-C`` if not acceptable, else ``phi = sum_i P_i / E_i``."""
        if not self.acceptable(a):
            return -self.penalty
        a = np.asarray(a, dtype=np.int64)
        return float(self.ratio[np.arange(self.N), a].sum())

    def is_nash(self, a: np.ndarray, tol: float = 1e-9) -> bool:
        """No player gains more than ``tol`` (relative) by deviating alone."""
        c = self.counts(a)
        for i in range(self.N):
            u = self.utilities(i, a, c)
            if u.max() > u[int(a[i])] + tol * max(1.0, abs(u[int(a[i])])):
                return False
        return True
