"""What a solver sees: the action table of one instance and views derived from it.

Solvers read a :class:`Problem`, never the geometry. The views are computed lazily
and cached on the problem, so several solvers on the same instance share them.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.sparse as sp

from mes_bench.actions import ActionTable, count_actions, sequence_codes
from mes_bench.tours import check_tour, home_code, none_code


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


class NoTableError(RuntimeError):
    """A solver asked for the action table of a problem that has none (too large, or not built)."""


class Problem:
    """An instance as solvers see it: its route oracle and, where it fits, its action table.

    A plan is one tour per robot (sensor indices in visiting order); where a table exists it
    is also one table row per robot (a *joint action*). Energies of tours come from the
    oracle (the table is the oracle materialised, so both agree bit for bit), or from the
    table when the problem was built from a table alone.

    Parameters
    ----------
    table
        The action table, or ``None``.
    name
        Instance name (for messages and results).
    oracle
        The :class:`~mes_bench.routes.RouteOracle` of the instance (required without a table).
    table_factory
        Called (once) the first time :attr:`table` is read when no table was given; it may
        raise :class:`~mes_bench.errors.TooLargeError`.
    """

    def __init__(self, table: ActionTable | None = None, name: str = "instance", *, oracle=None,
                 table_factory=None):
        if table is None and oracle is None:
            raise ValueError("a problem needs an action table or a route oracle")
        self._table = table
        self._table_factory = table_factory
        self.oracle = oracle
        self.name = name
        src = table if table is not None else oracle
        self.robot_ids = list(table.robot_ids if table is not None else oracle.instance.robot_ids)
        self.sensor_ids = list(table.sensor_ids if table is not None else oracle.instance.sensor_ids)
        self.m_max = int(src.m_max)
        #: ``(N,)`` the most energy each robot's tour may use, J (v2 ``battery_j``; ``inf``: none)
        self.batteries_j = (oracle.instance.batteries_j() if oracle is not None
                            else np.full(len(self.robot_ids), np.inf))

    @property
    def has_budgets(self) -> bool:
        """Whether some robot's tour has a battery budget (v2 instances)."""
        return bool(np.isfinite(self.batteries_j).any())

    #: The views derived from the action table alone (:meth:`table_views`), cached per problem.
    TABLE_VIEWS = ("incidence", "_sets", "set_id", "pruned")

    def table_views(self) -> None:
        """Compute the views derived from the built action table (incidence, sensor sets, the
        pruned table), so that a run can prepare them once per unit, outside any cell's clock."""
        if self.table_built:
            for name in self.TABLE_VIEWS:
                getattr(self, name)
            self.table.masks  # the sensor bitmasks, cached on the table itself

    def with_oracle(self, oracle) -> "Problem":
        """The same problem seen through another route oracle: the same action table, if any, and
        the table views already computed (they depend on the table alone)."""
        other = Problem(self._table, self.name, oracle=oracle, table_factory=self._table_factory)
        for name in self.TABLE_VIEWS:
            if name in self.__dict__:
                other.__dict__[name] = self.__dict__[name]
        return other

    # -- the table ----------------------------------------------------------------------
    @property
    def table(self) -> ActionTable:
        """The action table (built on first use by the factory); :class:`NoTableError` if none."""
        if self._table is None:
            if self._table_factory is None:
                raise NoTableError(f"{self.name}: no action table (this problem is solved through its route oracle)")
            self._table = self._table_factory()
            self._table_factory = None
        return self._table

    @property
    def has_table(self) -> bool:
        """Whether the table is built (or can be, by the factory)."""
        return self._table is not None or self._table_factory is not None

    @property
    def table_built(self) -> bool:
        return self._table is not None

    # -- sizes ----------------------------------------------------------------------
    @property
    def n_robots(self) -> int:
        return len(self.robot_ids)

    @property
    def n_sensors(self) -> int:
        return len(self.sensor_ids)

    @property
    def n_actions(self) -> int:
        """Actions per robot, ``1 + sum_k M!/(M-k)!`` (whether or not the table exists)."""
        return self._table.n_actions if self._table is not None else count_actions(self.n_sensors, self.m_max)

    @property
    def energy_j(self) -> np.ndarray:
        """``(N, n)`` energies of the full table."""
        return self.table.energy_j

    # -- plans as tours --------------------------------------------------------------------
    def tours_of(self, actions) -> list[tuple[int, ...]]:
        """The tours (sensor indices in visiting order) of a joint action of table rows."""
        return [tuple(self.table.sequence(int(a))) for a in actions]

    def check_tours(self, tours) -> list[tuple[int, ...]]:
        """Validate a plan given as one tour per robot; return it as tuples of ints."""
        if len(tours) != self.n_robots:
            raise ValueError(f"a plan has one tour per robot ({self.n_robots}), got {len(tours)}")
        return [check_tour(tour, self.n_sensors, self.m_max, f"robot {self.robot_ids[r]}")
                for r, tour in enumerate(tours)]

    def tour_visits(self, tours) -> np.ndarray:
        """``(M,)`` number of robots visiting each sensor."""
        flat = [s for t in tours for s in t]
        return np.bincount(np.asarray(flat, dtype=np.int64), minlength=self.n_sensors)

    def tours_acceptable(self, tours, energies: np.ndarray | None = None) -> bool:
        """Every sensor visited exactly once, and no tour over its robot's battery budget (v2); ``energies``:
        the tours' :meth:`tour_energies`, where the caller has them."""
        if not np.all(self.tour_visits(tours) == 1):
            return False
        return not self.budget_violations(tours, energies)

    def budget_violations(self, tours, energies: np.ndarray | None = None) -> list[int]:
        """Robots whose tour uses more energy than their battery budget (none without budgets)."""
        if not self.has_budgets:
            return []
        used = self.tour_energies(tours) if energies is None else energies
        return [int(r) for r in np.flatnonzero(used > self.batteries_j)]

    @staticmethod
    def padded(tours) -> np.ndarray:
        """Tours as one ``(N, width)`` ``int64`` array, ``-1``-padded (width at least 1)."""
        width = max([len(t) for t in tours] + [1])
        seqs = np.full((len(tours), width), -1, dtype=np.int64)
        for r, t in enumerate(tours):
            seqs[r, :len(t)] = t
        return seqs

    def tour_energies(self, tours) -> np.ndarray:
        """``(N,)`` each robot's tour energy (J): the oracle's (the table's without an oracle)."""
        if self.oracle is None:
            t = self.table
            return np.array([t.energy_j[r, t.index_of(tour)] for r, tour in enumerate(tours)], dtype=float)
        return self.oracle.tour_energies(np.arange(len(tours)), self.padded(tours))

    def tours_energy(self, tours) -> float:
        """Team energy (J) of a plan: the oracle's tour energies (the table's without an oracle, added in
        Python's order, which numpy's pairwise sum of :meth:`tour_energies` would not keep bit for bit)."""
        if self.oracle is None:
            t = self.table
            return float(sum(t.energy_j[r, t.index_of(tour)] for r, tour in enumerate(tours)))
        return float(self.tour_energies(tours).sum())

    def rows_of(self, tours) -> np.ndarray:
        """Table rows of a plan's tours (the table must exist)."""
        return self.table.indices_of(self.padded(tours))

    def routes_of(self, tours) -> dict[str, list[str]]:
        """Robot id -> sensor ids, in visiting order."""
        return {rid: [self.sensor_ids[s] for s in t] for rid, t in zip(self.robot_ids, tours)}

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
        codes = sequence_codes(np.where(keyed < M, keyed, -1), M)
        if codes is not None:  # each sorted row as one integer: a 1-D unique, 10x faster than by rows
            _, first, inv = np.unique(codes, return_index=True, return_inverse=True)
            uniq = keyed[first]
        else:
            uniq, inv = np.unique(keyed, axis=0, return_inverse=True)
        # within one size the padding sits in the same places, so both orders are lexicographic there;
        # order sets like actions: by size, then lexicographically (empty set first)
        sizes = (uniq < M).sum(axis=1)
        uniq = np.where(uniq == M, -1, uniq).astype(np.int32)
        order = np.argsort(sizes, kind="stable")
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
        order = np.argsort(set_id, kind="stable")  # by set, then row (shared by every robot)
        sid = set_id[order]
        starts = np.flatnonzero(np.r_[True, sid[1:] != sid[:-1]])  # every set has an ordering
        counts = np.diff(np.r_[starts, len(sid)])
        for r in range(N):
            e = E[r, order]
            hit = np.flatnonzero(e == np.repeat(np.minimum.reduceat(e, starts), counts))
            first = hit[np.r_[True, sid[hit[1:]] != sid[hit[:-1]]]]  # the lowest row at the minimum
            best[r, sid[first]] = order[first]
        return PrunedTable(set_seqs, best, np.take_along_axis(E, best, axis=1))

    # -- evaluating joint actions -------------------------------------------------------
    def visits(self, actions: np.ndarray) -> np.ndarray:
        """``(M,)`` number of robots visiting each sensor under joint action ``actions``."""
        seqs = self.table.seqs[np.asarray(actions, dtype=np.int64)]
        s = seqs[seqs >= 0]
        return np.bincount(s, minlength=self.n_sensors)

    def is_acceptable(self, actions: np.ndarray) -> bool:
        """Every sensor visited exactly once, and no action over its robot's battery budget (v2)."""
        if not np.all(self.visits(actions) == 1):
            return False
        if not self.has_budgets:
            return True
        a = np.asarray(actions, dtype=np.int64)
        return bool(np.all(self.table.energy_j[np.arange(self.n_robots), a] <= self.batteries_j))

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


def nearest_sets(problem: Problem) -> list[list[int]] | None:
    """Sensors to their nearest robot with room: one sensor list per robot, or ``None`` without geometry.

    Sensors are taken in order of their distance to the nearest robot home (closest first,
    ties by index) and given to the nearest robot (by home) with spare capacity ``m_max``.
    Deterministic, nothing planned; ``None`` for a problem built from a table alone.
    """
    if problem.oracle is None:
        return None
    inst = problem.oracle.instance
    homes = inst.robot_poses()[:, :2]
    xy = inst.sensor_xy()
    d = np.hypot(xy[:, None, 0] - homes[None, :, 0], xy[:, None, 1] - homes[None, :, 1])  # (M, N)
    room = np.full(problem.n_robots, problem.m_max)
    sets: list[list[int]] = [[] for _ in range(problem.n_robots)]
    for s in np.argsort(d.min(axis=1), kind="stable"):
        for r in np.argsort(d[s], kind="stable"):
            if room[r] > 0:
                sets[r].append(int(s))
                room[r] -= 1
                break
    return sets


def sensor_cost_scale(problem: Problem) -> float:
    """The dearest sensor to visit alone: ``max_s min_r E_r(home -> s -> home)``, J.

    A penalty ``C`` at least this large makes every lone unvisited sensor worth a
    single-sensor tour of the robot nearest to it, so the welfare's maximiser visits
    every sensor whenever a robot is free. Read from the table when it is built, else from
    the oracle's single-sensor tours (the same numbers).
    """
    if problem.table_built or problem.oracle is None:
        t = problem.table
        single = np.flatnonzero(t.sizes == 1)
        if len(single) == 0:
            return 1.0
        return float(t.energy_j[:, single].min(axis=0).max())
    N, M = problem.n_robots, problem.n_sensors
    if M == 0:
        return 1.0
    oracle = problem.oracle
    H, NONE = home_code(M), none_code(M)
    # the oracle's admissible segment bounds (nothing planned) narrow each sensor's candidates:
    # a robot whose single-sensor tour is bounded above a tour already planned for that sensor
    # cannot be the nearest; only the others are planned, nearest bound first
    r, s = (x.reshape(-1) for x in np.meshgrid(np.arange(N), np.arange(M), indexing="ij"))
    bound = (oracle.segment_bound(r, np.full(r.size, H), s, np.full(r.size, H))
             + oracle.segment_bound(r, s, np.full(r.size, H), np.full(r.size, NONE))).reshape(N, M)
    exact = np.full((N, M), np.inf)
    best = np.full(M, np.inf)
    while True:
        open_ = (bound < best[None, :]) & np.isinf(exact)
        if not open_.any():
            break
        # each sensor's open robot with the smallest bound, planned together
        cand = np.where(open_, bound, np.inf)
        rr = np.argmin(cand, axis=0)
        ss = np.flatnonzero(np.isfinite(cand[rr, np.arange(M)]))
        rr = rr[ss]
        exact[rr, ss] = oracle.tour_energies(rr, ss[:, None])
        best = exact.min(axis=0)
    return float(best.max())
