"""What a solver sees: the action table of one instance and views derived from it.

Solvers read a :class:`Problem`, never the geometry. The views are computed lazily
and cached on the problem, so several solvers on the same instance share them.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.sparse as sp

from mes_bench.actions import ActionTable


@dataclass(frozen=True)
class PrunedTable:
    """Each robot's cheapest ordering of every sensor set (exact for set partitioning).

    Only the *set* of sensors in an action enters the partitioning constraints, so
    keeping, per robot and set, the cheapest ordering loses no optimal solution.

    Attributes
    ----------
    set_seqs
        ``(S, m_max)`` sorted sensor indices of each set, ``-1``-padded; row 0 is empty.
    best_action
        ``(N, S)`` row in the full table of each robot's cheapest ordering of each set.
    energy_j
        ``(N, S)`` its energy.
    """

    set_seqs: np.ndarray
    best_action: np.ndarray
    energy_j: np.ndarray

    @property
    def n_sets(self) -> int:
        return len(self.set_seqs)


class Problem:
    """An instance as solvers see it: its action table plus derived views.

    Parameters
    ----------
    table
        The action table.
    name
        Instance name (for messages and results).
    """

    def __init__(self, table: ActionTable, name: str = "instance"):
        self.table = table
        self.name = name

    # -- sizes ----------------------------------------------------------------------
    @property
    def n_robots(self) -> int:
        return self.table.n_robots

    @property
    def n_sensors(self) -> int:
        return self.table.n_sensors

    @property
    def n_actions(self) -> int:
        return self.table.n_actions

    @property
    def energy_j(self) -> np.ndarray:
        """``(N, n)`` energies of the full table."""
        return self.table.energy_j

    # -- derived views ----------------------------------------------------------------
    @cached_property
    def incidence(self) -> sp.csr_matrix:
        """``(n, M)`` 0/1 matrix: action ``a`` visits sensor ``s``."""
        seqs = self.table.seqs
        rows, cols = np.nonzero(seqs >= 0)
        return sp.csr_matrix((np.ones(len(rows)), (rows, seqs[rows, cols])),
                             shape=(self.n_actions, self.n_sensors))

    @cached_property
    def set_id(self) -> np.ndarray:
        """``(n,)`` index of each action's sensor set in :attr:`pruned` ``.set_seqs``."""
        return self._sets[1]

    @cached_property
    def _sets(self) -> tuple[np.ndarray, np.ndarray]:
        seqs = self.table.seqs
        # sort each row with -1 padding last: replace -1 by M, sort, restore
        M = self.n_sensors
        keyed = np.where(seqs >= 0, seqs, M)
        keyed.sort(axis=1)
        uniq, inv = np.unique(keyed, axis=0, return_inverse=True)
        uniq = np.where(uniq == M, -1, uniq).astype(np.int32)
        # order sets like actions: by size, then lexicographically (empty set first)
        sizes = (uniq >= 0).sum(axis=1)
        order = np.lexsort(tuple(uniq[:, j] for j in range(uniq.shape[1] - 1, -1, -1)) + (sizes,))
        rank = np.empty_like(order)
        rank[order] = np.arange(len(order))
        return uniq[order], rank[inv.reshape(-1)]

    @cached_property
    def pruned(self) -> PrunedTable:
        """The cheapest ordering of each sensor set per robot (see :class:`PrunedTable`)."""
        set_seqs, set_id = self._sets
        E = self.table.energy_j
        N, S = self.n_robots, len(set_seqs)
        best = np.empty((N, S), dtype=np.int64)
        for r in range(N):
            order = np.lexsort((np.arange(self.n_actions), E[r], set_id))  # by set, energy, row
            first = np.ones(len(order), dtype=bool)
            first[1:] = set_id[order[1:]] != set_id[order[:-1]]
            best[r, set_id[order[first]]] = order[first]
        return PrunedTable(set_seqs, best, np.take_along_axis(E, best, axis=1))

    # -- evaluating joint actions -------------------------------------------------------
    def visits(self, actions: np.ndarray) -> np.ndarray:
        """``(M,)`` number of robots visiting each sensor under joint action ``actions``."""
        seqs = self.table.seqs[np.asarray(actions, dtype=np.int64)]
        s = seqs[seqs >= 0]
        return np.bincount(s, minlength=self.n_sensors)

    def is_acceptable(self, actions: np.ndarray) -> bool:
        """Every sensor visited exactly once."""
        return bool(np.all(self.visits(actions) == 1))

    def team_energy(self, actions: np.ndarray) -> float:
        """Total energy (J) of a joint action: the sum of each robot's action energy."""
        a = np.asarray(actions, dtype=np.int64)
        return float(self.table.energy_j[np.arange(self.n_robots), a].sum())

    def routes(self, actions: np.ndarray) -> dict[str, list[str]]:
        """Robot id -> list of sensor ids, in visiting order."""
        ids = self.table.sensor_ids
        return {rid: [ids[s] for s in self.table.sequence(int(a))]
                for rid, a in zip(self.table.robot_ids, actions)}

    def check_actions(self, actions) -> np.ndarray:
        """Validate a joint action (shape, integer rows in range); return it as int64."""
        a = np.asarray(actions)
        if a.shape != (self.n_robots,):
            raise ValueError(f"a joint action has one entry per robot ({self.n_robots}), got shape {a.shape}")
        if not np.issubdtype(a.dtype, np.integer):
            raise ValueError(f"joint action entries must be integers, got {a.dtype}")
        if a.min() < 0 or a.max() >= self.n_actions:
            raise ValueError(f"joint action entries must lie in [0, {self.n_actions}), got {a.tolist()}")
        return a.astype(np.int64)


def sensor_cost_scale(problem: Problem) -> float:
    """The dearest sensor to visit alone: ``max_s min_r E_r(home -> s -> home)``, J.

    A penalty ``C`` at least this large makes every lone unvisited sensor worth a
    single-sensor tour of the robot nearest to it, so the welfare's maximiser visits
    every sensor whenever a robot is free.
    """
    t = problem.table
    single = np.flatnonzero(t.sizes == 1)
    if len(single) == 0:
        return 1.0
    return float(t.energy_j[:, single].min(axis=0).max())
