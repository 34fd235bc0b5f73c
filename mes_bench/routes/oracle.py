"""The route oracle: one per instance, the only place that knows segments.

Everything a solver asks about tours goes through :class:`RouteOracle`: a segment's
energy (planned on first use, memoised), an admissible bound on it, a tour's energy, the
cheapest ordering of a sensor set, and the best routes under node prizes. The action
table is one client (:func:`mes_bench.actions.build_action_table` materialises the
oracle for every sequence); branch-and-price and learners' best responses are others.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable
from contextlib import contextmanager

import numpy as np

from mes_bench.routes import orders as _orders
from mes_bench.routes import pricing as _pricing
from mes_bench.routes.bounds import SegmentBounds, resolve_mode, resolve_slack
from mes_bench.routes.segments import DENSE_LIMIT, KINDS, SegmentMemo, possible_segments, segment_poses
from mes_bench.tours import sequence_triples


#: Segments planned per planner call inside a search with a deadline (about 0.1 s on this machine).
PLAN_CHUNK = 1500


def stop_energies_j(instance, planner) -> np.ndarray | None:
    """``(M,)`` the energy of the stop at each sensor (v2 dwell), J: the idle power ``c4`` of the energy
    model the segments are planned with (the planner's, else the instance's) times the dwell; ``None``
    for an instance without stops."""
    if not instance.has_dwell:
        return None
    model = getattr(planner, "energy", None) or instance.energy_model()
    return float(model.c4) * np.asarray(instance.dwell_s(), dtype=float)


class RouteOracle:
    """Segments, tours, orderings and prize-collecting routes of one instance under one planner.

    Parameters
    ----------
    instance
        The :class:`~mes_bench.instance.Instance`.
    planner
        A segment planner (``batch(starts, goals) -> (energy_j, length_m, duration_s)``,
        :mod:`mes_bench.paths`). Segments are planned only through :meth:`batch`, one call
        per request, identical poses once.
    bound
        The path-length bound behind :meth:`segment_bound`: ``"auto"`` (by planner:
        Dubins for ``continuous`` and ``lattice``, the turn-then-line length for
        ``turn-line``, Euclidean otherwise), ``"dubins"``, ``"turn-line"`` or ``"euclid"``
        (:mod:`mes_bench.routes.bounds`).
    dense_limit
        Largest memo table kept as a dense array (entries); larger ones are hash maps.

    Notes
    -----
    Node codes are those of :mod:`mes_bench.tours`: sensors ``0..M-1``, home ``M``, none
    ``M + 1``; a segment ``(a, b, c)`` goes from ``a`` to ``b`` with the heading rule.
    """

    def __init__(self, instance, planner, *, bound: str = "auto", dense_limit: int = DENSE_LIMIT):
        self.instance = instance
        self.planner = planner
        self.n_robots = instance.n_robots
        self.n_sensors = instance.n_sensors
        self.m_max = instance.m_max
        self.homes = instance.robot_poses()
        self.sensor_xy = instance.sensor_xy()
        self.memo = SegmentMemo(self.n_robots, self.n_sensors, dense_limit)
        # segment bounds, memoised like the energies: pricing asks for the same triples' bounds
        # round after round (a Dubins distance costs about as much as reading a thousand bounds)
        self.bound_memo = SegmentMemo(self.n_robots, self.n_sensors, dense_limit)
        model = getattr(planner, "energy", None) or instance.energy_model()
        mode = resolve_mode(planner, bound)
        radius = float(instance.vehicle.min_turn_radius)
        if mode == "turn-line" and isinstance(getattr(planner, "radius", None), (int, float)):
            radius = float(planner.radius)  # the turn-line planner's own path: its own radius
        elif isinstance(getattr(planner, "min_turn_radius", None), (int, float)):
            # the Dubins distance only shrinks with the radius: the smaller one is safe
            radius = min(radius, float(planner.min_turn_radius))
        self.bounds = SegmentBounds(model, self.homes, self.sensor_xy, radius, mode, resolve_slack(planner))
        # v2: the stop at a sensor belongs to the segment that arrives there, so every energy and bound
        # read from the memos includes it (``None``: no stops, the v1 model); home and none: no stop
        stops = stop_energies_j(instance, planner)
        self.dwell_j = None if stops is None else np.append(stops, np.zeros(2))
        #: ``(N,)`` each robot's battery budget, J (v2 ``battery_j``; ``inf``: none): :meth:`best_routes` keeps to it
        self.batteries_j = np.asarray(instance.batteries_j(), dtype=float)
        self._planned = 0          # distinct poses sent to the planner
        self._deadline = None      # the deadline of the search under way (best_routes), if any
        self._planning_s = 0.0
        self._batches = 0
        self._lookups = 0
        self._bounds = 0
        self._pricing = {"calls": 0, "seconds": 0.0, "labels": 0, "labels_pruned": 0, "labels_dominated": 0,
                         "candidates": 0, "pruned_pair_bound": 0, "pruned_segment_bound": 0, "pruned_exact": 0,
                         "closings": 0, "closings_pruned": 0, "closings_ahead": 0, "seeds": 0, "pruned_budget": 0}
        self.last_pricing: dict = {}
        self._set_costs = None
        self._stop_pairs = None

    # -- construction from a cached table ---------------------------------------------------
    @classmethod
    def from_table(cls, instance, planner, table, **kwargs) -> RouteOracle:
        """An oracle whose memo already holds every segment of ``table`` (no planning for them).

        ``table`` must be the :class:`~mes_bench.actions.ActionTable` of the same instance
        and planner (as :func:`~mes_bench.actions.build_action_table` returns it, from the
        cache or not).
        """
        oracle = cls(instance, planner, **kwargs)
        oracle.seed(table)
        return oracle

    def seed(self, table) -> int:
        """Store the segment table of an action table in the memo; returns the triples added."""
        if table.segment_triples is None or table.segment_energy_j is None:
            raise ValueError("the action table carries no segment table (built before cache format 2?)")
        if list(table.robot_ids) != list(self.instance.robot_ids) or list(table.sensor_ids) != list(
                self.instance.sensor_ids):
            raise ValueError("the action table belongs to another instance (robot or sensor ids differ)")
        trip = np.asarray(table.segment_triples, dtype=np.int64)
        energy = np.asarray(table.segment_energy_j, dtype=float)
        if energy.shape != (self.n_robots, len(trip)):
            raise ValueError(f"segment energies have shape {energy.shape}, expected {(self.n_robots, len(trip))}")
        robot = np.repeat(np.arange(self.n_robots), len(trip))
        kind, idx = self.memo.keys(robot, np.tile(trip[:, 0], self.n_robots), np.tile(trip[:, 1], self.n_robots),
                                   np.tile(trip[:, 2], self.n_robots))
        values = energy.reshape(-1)
        first, _ = self.memo.distinct(kind, idx)  # interior triples repeat for every robot
        kind, idx, values = kind[first], idx[first], values[first]
        new = np.isnan(self.memo.get(kind, idx))
        self.memo.set(kind[new], idx[new], values[new])
        return int(new.sum())

    # -- segments -----------------------------------------------------------------------------
    def segment_energy(self, robot, a, b, c) -> np.ndarray:
        """Energy (J) of segments ``(a, b, c)`` of ``robot``, broadcast together.

        Segments not yet known are planned first, all in one :meth:`planner.batch` call
        (identical poses once), and memoised.

        Raises
        ------
        ValueError
            If a triple is not a tour segment or a robot index is out of range.
        """
        shape = np.broadcast_shapes(*(np.shape(x) for x in (robot, a, b, c)))
        kind, idx = self.memo.keys(robot, a, b, c)
        return self._lookup(kind, idx).reshape(shape)

    def segment_bound(self, robot, a, b, c) -> np.ndarray:
        """Admissible lower bound (J) on :meth:`segment_energy`, without planning (broadcast)."""
        shape = np.broadcast_shapes(*(np.shape(x) for x in (robot, a, b, c)))
        robot, a, b, c = (np.asarray(x) for x in np.broadcast_arrays(robot, a, b, c))
        self.memo.keys(robot, a, b, c)  # validates
        return self._bound(robot.reshape(-1), a.reshape(-1), b.reshape(-1), c.reshape(-1)).reshape(shape)

    def trusted_segment_bounds(self, robot, a, b, c) -> np.ndarray:
        """:meth:`segment_bound` of 1-D triples the caller built from the oracle's own node codes
        (:func:`mes_bench.tours.sequence_triples`), without validating them (a hot path)."""
        return self._bound(robot, a, b, c)

    def trusted_tour_energies(self, robot: np.ndarray, seqs: np.ndarray) -> np.ndarray:
        """:meth:`tour_energies` of ``int64`` tours known to be valid (``robot``: ``(n,)`` ``int64``),
        without validating them (a hot path)."""
        return self._tour_energies(robot, seqs)

    @property
    def bounds_computed(self) -> int:
        """Segment bounds computed so far (a memoised one once; see :meth:`trusted_tour_lower_bounds`)."""
        return self._bounds

    @property
    def set_costs(self):
        """The oracle's :class:`~mes_bench.routes.sets.SetCosts` (exact least energies of sensor
        sets), made on first use and kept with the oracle: its memos are functions of the oracle
        alone, so they live and die with it."""
        if self._set_costs is None:
            from mes_bench.routes.sets import SetCosts

            self._set_costs = SetCosts(self)
        return self._set_costs

    def stop_pair_bounds(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The heading-free pair bounds with the stops (v2): ``(into (M, M), out (N, M), back (N, M))``, a
        segment into a sensor (from a sensor, from a start) with the stop there, and one from a sensor back
        to a start; without stops the bounds' own matrices (``out`` is ``back``). Computed once per oracle:
        pricing reads them on every call."""
        if self._stop_pairs is None:
            p_ss, p_hs = self.bounds.pairs()
            if self.dwell_j is None:
                self._stop_pairs = (p_ss, p_hs, p_hs)
            else:
                stop = self.dwell_j[:self.n_sensors][None, :]
                self._stop_pairs = (p_ss + stop, p_hs + stop, p_hs)
        return self._stop_pairs

    def _bound(self, robot, a, b, c) -> np.ndarray:
        """Segment bounds of trusted triples, 1-D (memoised like the energies)."""
        if len(a) == 0:
            return np.zeros(0)
        kind, idx = self.bound_memo.keys(robot, a, b, c, check=False)
        return self._memoised(self.bound_memo, kind, idx, self._compute_bounds)

    def _energy(self, robot, a, b, c) -> np.ndarray:
        """Energies of trusted triples (built by the oracle itself), 1-D."""
        kind, idx = self.memo.keys(robot, a, b, c, check=False)
        return self._lookup(kind, idx)

    def count_lookups(self, n: int) -> None:
        """Count ``n`` segment energies read from the memo by compiled code (``stats()["lookups"]``)."""
        self._lookups += n

    def _lookup(self, kind: np.ndarray, idx: np.ndarray) -> np.ndarray:
        self._lookups += len(idx)
        return self._memoised(self.memo, kind, idx, self._plan)

    @staticmethod
    def _memoised(memo: SegmentMemo, kind: np.ndarray, idx: np.ndarray, compute) -> np.ndarray:
        """Values of keys from ``memo``; the missing ones computed once each by ``compute(kind, idx)``."""
        values = memo.get(kind, idx)
        missing = np.isnan(values)
        if missing.any():
            k, i = kind[missing], idx[missing]
            first, inverse = memo.distinct(k, i)
            fresh = compute(k[first], i[first])
            memo.set(k[first], i[first], fresh)
            values[missing] = fresh[inverse]
        return values

    def _compute_bounds(self, kind: np.ndarray, idx: np.ndarray) -> np.ndarray:
        return self._bounds_of(*self.bound_memo.decode(kind, idx))

    def _bounds_of(self, robot, a, b, c) -> np.ndarray:
        """Segment bounds of trusted triples, computed (not read from the memo)."""
        starts, goals = segment_poses(robot, a, b, c, self.homes, self.sensor_xy)
        self._bounds += len(a)
        return self._with_stop(self.bounds.segments(starts, goals), b)

    def _with_stop(self, energy: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Segment energies (or bounds) of segments arriving at node ``b``, with the stop there (v2)."""
        return energy if self.dwell_j is None else energy + self.dwell_j[b]

    @contextmanager
    def planning_deadline(self, deadline):
        """Within the block, segment planning goes in chunks of :data:`PLAN_CHUNK` and raises
        :class:`~mes_bench.routes.PricingTimeout` between chunks once ``deadline`` (anything with
        ``expired()``, or ``None``: no check) has expired; what was planned stays memoised."""
        previous, self._deadline = self._deadline, deadline
        try:
            yield
        finally:
            self._deadline = previous

    def _plan(self, kind: np.ndarray, idx: np.ndarray) -> np.ndarray:
        """Energies of distinct keys, planned in one batch (identical poses once)."""
        robot, a, b, c = self.memo.decode(kind, idx)
        starts, goals = segment_poses(robot, a, b, c, self.homes, self.sensor_xy)
        rows = np.hstack([starts, goals])
        uniq, inv = np.unique(rows, axis=0, return_inverse=True)
        deadline = self._deadline
        # inside a search with a deadline, plan in chunks and stop between them once it has expired
        # (a level's batch on a cold 50 x 200 oracle plans tens of thousands of segments, seconds)
        step = PLAN_CHUNK if deadline is not None else max(len(uniq), 1)
        parts = []
        for lo in range(0, len(uniq), step):
            if lo and deadline.expired():
                raise _pricing.PricingTimeout("the deadline expired while planning a batch of segments")
            chunk = uniq[lo:lo + step]
            t0 = time.perf_counter()
            energy, _, _ = self.planner.batch(chunk[:, :3], chunk[:, 3:])
            self._planning_s += time.perf_counter() - t0
            self._batches += 1
            self._planned += len(chunk)
            energy = np.asarray(energy, dtype=float)
            if energy.shape != (len(chunk),) or not np.all(np.isfinite(energy)):
                raise ValueError(f"planner {getattr(self.planner, 'name', '?')!r} returned invalid energies")
            parts.append(energy)
        energy = np.concatenate(parts) if parts else np.zeros(0)
        return self._with_stop(energy[inv.reshape(-1)], b)

    # -- tours ----------------------------------------------------------------------------------
    def tour_energies(self, robot, seqs) -> np.ndarray:
        """Energies (J) of tours ``seqs`` (``(n, m)`` sensor indices, ``-1``-padded) of ``robot``.

        ``robot`` is an index or an ``(n,)`` array. Segment energies are added left to
        right exactly as :func:`mes_bench.actions.compute_energies` adds them, so a tour's
        energy equals its action-table entry bit for bit when both come from the same
        planned segments.
        """
        seqs = np.asarray(seqs)
        if seqs.ndim != 2:
            raise ValueError(f"tours must be a 2-D array (n, m) padded with -1, got shape {seqs.shape}")
        if seqs.size and not np.issubdtype(seqs.dtype, np.integer):
            raise ValueError(f"tours must hold integer sensor indices, got dtype {seqs.dtype}")
        n, width = seqs.shape
        M = self.n_sensors
        robot = np.broadcast_to(np.asarray(robot), (n,))
        if n and (not np.issubdtype(robot.dtype, np.integer) or robot.min() < 0 or robot.max() >= self.n_robots):
            raise ValueError(f"robot indices must be integers in [0, {self.n_robots})")
        if n == 0:
            return np.zeros(0)
        seqs = seqs.astype(np.int64)
        if seqs.min() < -1 or seqs.max() >= M:
            raise ValueError(f"tour entries must be sensor indices in [0, {M}) or -1 (padding)")
        used = seqs >= 0
        if width > 1 and np.any(~used[:, :-1] & used[:, 1:]):
            raise ValueError("tours must be padded with -1 after their last sensor only")
        srt = np.sort(np.where(used, seqs, -1 - np.arange(width)), axis=1)
        if width > 1 and np.any(srt[:, 1:] == srt[:, :-1]):
            raise ValueError("a tour visits each sensor at most once")
        return self._tour_energies(robot.astype(np.int64), seqs)

    def _tour_segments(self, seqs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The segments of valid tours, laid out as the action table sums them: ``valid`` (which
        of the ``max(width, m_max) + 1`` positions of each tour holds a segment), the tour of each
        segment (``rows``) and its node triple (``codes``, ``(k, 3)``)."""
        n, width = seqs.shape
        w = max(width, self.m_max)  # the table's width: same summation
        padded = np.full((n, w), -1, dtype=np.int64)
        padded[:, :width] = seqs
        triples, valid = sequence_triples(padded, self.n_sensors)
        return valid, np.nonzero(valid)[0], triples[valid]

    def _tour_energies(self, robot: np.ndarray, seqs: np.ndarray) -> np.ndarray:
        """:meth:`tour_energies` of tours known to be valid."""
        valid, rows, codes = self._tour_segments(seqs)
        seg = np.zeros(valid.shape)
        seg[valid] = self._energy(robot[rows], codes[:, 0], codes[:, 1], codes[:, 2])
        return seg.sum(axis=1)

    def trusted_tour_lower_bounds(self, robot: np.ndarray, seqs: np.ndarray, *,
                                  memoise: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Admissible lower bounds on :meth:`tour_energies` of valid ``int64`` tours, planning nothing.

        Each segment counts its planned energy where the memo holds it and its segment bound
        otherwise, added left to right in the same positions as :meth:`tour_energies`. Rounded
        addition is monotone, so a bound is never above the tour's energy in floating point
        either, and it equals it bit for bit when every segment was planned: the second array
        says which tours those are (their bound *is* their energy). ``memoise=False``: the segment
        bounds are computed, not read from or stored in their memo (for a caller that asks for few
        twice: storing them costs more than computing them again).
        """
        valid, rows, codes = self._tour_segments(seqs)
        kind, idx = self.memo.keys(robot[rows], codes[:, 0], codes[:, 1], codes[:, 2], check=False)
        known = self.memo.get(kind, idx)
        missing = np.isnan(known)
        if missing.any():
            m = np.flatnonzero(missing)
            bound = self._bound if memoise else self._bounds_of
            known[m] = bound(robot[rows[m]], codes[m, 0], codes[m, 1], codes[m, 2])
        seg = np.zeros(valid.shape)
        seg[valid] = known
        exact = np.ones(len(seqs), dtype=bool)
        exact[rows[missing]] = False
        return seg.sum(axis=1), exact

    def tour_energy(self, robot: int, seq) -> float:
        """Energy (J) of one tour: sensor indices in visiting order (0 for the empty tour)."""
        seq = [int(s) for s in seq]
        if not seq:
            return 0.0
        return float(self.tour_energies(int(robot), np.array([seq], dtype=np.int64))[0])

    def cheapest_orders(self, robot, sets, method: str = "auto") -> tuple[np.ndarray, np.ndarray]:
        """The least-energy ordering of each sensor set (exact).

        Parameters
        ----------
        robot
            Robot index, or an ``(n,)`` array (one per set).
        sets
            ``(n, m)`` sensor indices, ``-1``-padded; the order within a row is ignored.
        method
            ``"auto"`` (enumeration up to 6 sensors, else the Held-Karp DP), ``"enumerate"``
            or ``"dp"`` (:mod:`mes_bench.routes.orders`).

        Returns
        -------
        energy_j
            ``(n,)`` least tour energies, J (0 for an empty set).
        orders
            ``(n, m)`` the orderings, ``-1``-padded.
        """
        return _orders.cheapest_orders(self, robot, sets, method)

    def cheapest_order(self, robot: int, sensors) -> tuple[float, tuple[int, ...]]:
        """``(energy_j, order)``: the least-energy ordering of one set of sensors (exact)."""
        members = [int(s) for s in sensors]
        if not members:
            return 0.0, ()
        e, o = self.cheapest_orders(int(robot), np.array([members], dtype=np.int64))
        return float(e[0]), tuple(int(s) for s in o[0] if s >= 0)

    # -- prize-collecting routes ------------------------------------------------------------------
    def route_value_bounds(self, robots, prizes, forbidden=None, max_len: int | None = None) -> np.ndarray:
        """Upper bounds on the best route value of each robot (no labelling, nothing planned).

        The same arguments as :meth:`best_routes` (robots as a sequence, ``prizes`` of shape
        ``(M,)`` or ``(len(robots), M)``); required sensors are not needed (dropping them only relaxes).
        :func:`mes_bench.routes.pricing.value_bounds` says how.
        """
        robots = np.atleast_1d(np.asarray(robots, dtype=np.int64))
        p = np.array(np.broadcast_to(np.asarray(prizes, dtype=float), (len(robots), self.n_sensors)))
        if not np.all(np.isfinite(p)):
            raise ValueError("prizes must be finite")
        allowed = ~_masks(forbidden, len(robots), self.n_sensors, "forbidden", True)
        cap = self.m_max if max_len is None else min(int(max_len), self.m_max)
        return _pricing.value_bounds(self, robots, p, allowed, cap)

    def best_routes(self, robot, prizes, k: int = 1, forbidden=None, required=None, max_len: int | None = None,
                    min_value=-math.inf, max_labels: int = _pricing.MAX_LABELS, deadline=None, hints=None,
                    cuts=None):
        """The ``k`` best routes of ``robot`` under node prizes (exact).

        Maximises ``sum of prizes[s] over the route - its energy`` over elementary routes of
        ``0..min(m_max, max_len)`` sensors from the robot's start and back, never visiting a
        forbidden sensor and visiting every required one; labelling with dominance and
        bound-based pruning (:mod:`mes_bench.routes.pricing`). A robot with a battery budget
        (:attr:`batteries_j`) gets only routes whose energy is within it.

        Parameters
        ----------
        robot
            A robot index, or a sequence of them: all are priced together, with one
            planner batch per level for all (what column generation wants).
        prizes
            ``(M,)`` prizes (J, any sign; finite), or ``(R, M)``, one row per robot.
        k
            Routes wanted (per robot).
        forbidden, required
            Sensor indices (an iterable) or ``(M,)`` boolean masks; for several robots
            one shared, or one per robot (a sequence of R of them, or ``(R, M)`` masks).
        max_len
            Most sensors on a route (default and at most ``m_max``).
        min_value
            Routes worth less are not returned (scalar, or one per robot).
        max_labels
            Raise :class:`~mes_bench.routes.LabelLimitError` when one level of the search
            holds more labels or candidate extensions than this.
        deadline
            A :class:`~mes_bench.solving.stop.Deadline` (anything with ``expired()``): checked
            before each level, :class:`~mes_bench.routes.PricingTimeout` when it has expired.
        hints
            Routes expected to be good, one sequence of sequences per priced robot (or
            ``None``): the valid ones seed the search beside its planning-free beam (a good
            seed only speeds the search; the answer is the same).
        cuts
            Subset-row cuts and their duals (:class:`~mes_bench.routes.pricing.Cuts`, or
            ``None``): a route's value also loses each cut's ``|dual|`` where it visits at
            least two sensors of the cut's triple.

        Returns
        -------
        list of Route
            Best first: by value descending, then fewer sensors, then the sequence of
            sensor indices lexicographically. The empty route (value 0) is a candidate
            unless ``required`` is non-empty. A list of such lists for several robots.
        """
        many = np.ndim(robot) > 0
        robots = np.atleast_1d(np.asarray(robot))
        if robots.size and not np.issubdtype(robots.dtype, np.integer):
            raise ValueError(f"robot must be an integer index or indices, got {robot!r}")
        robots = robots.astype(np.int64).reshape(-1)
        R, M = len(robots), self.n_sensors
        if R and (robots.min() < 0 or robots.max() >= self.n_robots):
            raise ValueError(f"robot indices must lie in [0, {self.n_robots}), got {robots.tolist()}")
        if not (isinstance(k, (int, np.integer)) and k >= 1):
            raise ValueError(f"k must be an integer >= 1, got {k!r}")
        cap = self.m_max if max_len is None else int(max_len)
        if max_len is not None and not (isinstance(max_len, (int, np.integer)) and max_len >= 0):
            raise ValueError(f"max_len must be an integer >= 0, got {max_len!r}")
        cap = min(cap, self.m_max)
        p = np.asarray(prizes, dtype=float)
        if p.shape == (M,):
            p = np.broadcast_to(p, (R, M))
        if p.shape != (R, M):
            raise ValueError(f"prizes must have shape ({M},) or ({R}, {M}), got {np.shape(prizes)}")
        if not np.all(np.isfinite(p)):
            raise ValueError("prizes must be finite numbers")
        p = np.ascontiguousarray(p)
        mv = np.broadcast_to(np.asarray(min_value, dtype=float), (R,)).copy()
        if np.any(np.isnan(mv)):
            raise ValueError("min_value must be a number (or -inf)")
        allowed = ~_masks(forbidden, R, M, "forbidden", many)
        req = _masks(required, R, M, "required", many)
        hint_arrays = None
        if hints is not None:
            hint_list = [hints] if not many else list(hints)
            if len(hint_list) != R:
                raise ValueError(f"hints: one list of routes per robot ({R}), got {len(hint_list)}")
            pos = [i for i, hs in enumerate(hint_list) for h in hs if len(h)]
            seqs = [tuple(int(x) for x in h) for hs in hint_list for h in hs if len(h)]
            if any(len(set(h)) != len(h) for h in seqs):
                raise ValueError("hints: a route visits each sensor at most once")
            width = max([len(h) for h in seqs] + [1])
            arr = np.full((len(seqs), width), -1, dtype=np.int64)
            for j, h in enumerate(seqs):
                arr[j, :len(h)] = h
            if len(seqs) and (arr.max() >= M or arr.min() < -1):
                raise ValueError("hints: sensor indices out of range")
            hint_arrays = (np.asarray(pos, dtype=np.int64), arr)
        with self.planning_deadline(deadline):  # the planner batches of this search check it between chunks
            if cuts is not None and not isinstance(cuts, _pricing.Cuts):
                raise ValueError(f"cuts must be a mes_bench.routes.pricing.Cuts or None, got {type(cuts).__name__}")
            if cuts is not None and cuts.M != M:
                raise ValueError(f"cuts are over {cuts.M} sensors, this oracle has {M}")
            routes, st = _pricing.best_routes(self, robots, p, allowed, req, int(k), cap, mv, int(max_labels),
                                              deadline, hint_arrays, cuts if cuts is not None and len(cuts) else None)
        self.last_pricing = st
        self._pricing["calls"] += 1
        for key in self._pricing:
            if key in st and key != "calls":
                self._pricing[key] += st[key]
        return routes if many else routes[0]

    # -- materialisation for the action table --------------------------------------------------
    def materialise(self, seqs: np.ndarray):
        """Every robot's energy of every sequence, and the segment table behind it.

        Returns
        -------
        energy
            ``(N, n)`` tour energies, J.
        n_planned
            Distinct segment poses planned by this call.
        segment_table
            ``(triples (U, 3) int32, energy (N, U))``: every distinct triple used by
            some sequence and its energy for each robot.
        """
        N, M = self.n_robots, self.n_sensors
        planned0 = self._planned
        triples, valid = sequence_triples(np.asarray(seqs), M)
        codes = triples[valid]
        base = M + 2
        flat = (codes[:, 0] * base + codes[:, 1]) * base + codes[:, 2]
        uniq_codes, inv = np.unique(flat, return_inverse=True)
        uniq = np.stack([uniq_codes // (base * base), (uniq_codes // base) % base, uniq_codes % base], axis=1)
        per_robot = self.segment_energy(np.arange(N)[:, None], uniq[None, :, 0], uniq[None, :, 1],
                                        uniq[None, :, 2])  # (N, U), one planner batch
        seg_index = np.zeros(valid.shape, dtype=np.int64)
        seg_index[valid] = inv.reshape(-1)
        energy = np.zeros((N, len(seqs)))
        for r in range(N):
            e = per_robot[r][seg_index]
            energy[r] = np.where(valid, e, 0.0).sum(axis=1)
        return energy, self._planned - planned0, (uniq.astype(np.int32), per_robot)

    # -- introspection ----------------------------------------------------------------------------
    @property
    def n_possible(self) -> int:
        """Distinct segments some tour of at most ``m_max`` sensors uses (interior ones once)."""
        return possible_segments(self.n_robots, self.n_sensors, self.m_max)

    def stats(self) -> dict:
        """Counters since construction.

        Keys: ``segments_planned`` (distinct poses sent to the planner),
        ``segments_stored`` (triples in the memo) and per kind, ``segments_possible``,
        ``share_of_possible``, ``planning_s``, ``planner_batches``, ``lookups`` (segment
        energies read), ``bounds`` (distinct segment bounds computed; they are memoised), ``pricing`` (cumulative
        counters of :meth:`best_routes`: calls, seconds, labels kept, labels pruned by
        their bound, labels dominated, candidate extensions, extensions pruned by the pair
        bound, by the segment bound and with the exact energy, closings evaluated, pruned
        and planned ahead, seed routes) and ``last_pricing`` (the same for the last call,
        with its levels, largest level, segments planned and planning seconds).
        """
        stored = self.memo.stored
        possible = self.n_possible
        return {
            "segments_planned": self._planned,
            "segments_stored": stored,
            "segments_stored_by_kind": {name: t.count for name, t in zip(KINDS, self.memo.tables)},
            "segments_possible": possible,
            "share_of_possible": stored / possible if possible else 0.0,
            "planning_s": self._planning_s,
            "planner_batches": self._batches,
            "lookups": self._lookups,
            "bounds": self._bounds,
            "bound": self.bounds.mode,
            "pricing": dict(self._pricing),
            "last_pricing": dict(self.last_pricing),
        }


def _masks(value, R: int, M: int, name: str, many: bool) -> np.ndarray:
    """``(R, M)`` boolean masks from None, sensor indices, a mask, or one of those per robot."""
    out = np.zeros((R, M), dtype=bool)
    if value is None:
        return out
    if isinstance(value, np.ndarray) and value.dtype == bool:
        if value.shape == (M,):
            out[:] = value
            return out
        if many and value.shape == (R, M):
            return value.copy()
        raise ValueError(f"{name} mask must have shape ({M},)" + (f" or ({R}, {M})" if many else "")
                         + f", got {value.shape}")
    items = list(value) if isinstance(value, Iterable) else None
    if items is None:
        raise ValueError(f"{name} must be sensor indices or a boolean mask, got {value!r}")
    per_robot = many and len(items) == R and all(isinstance(x, Iterable) and not isinstance(x, str) for x in items)
    rows = items if per_robot else [items] * R
    for i, row in enumerate(rows):
        if isinstance(row, np.ndarray) and row.dtype == bool:
            if row.shape != (M,):
                raise ValueError(f"{name} mask must have shape ({M},), got {row.shape}")
            out[i] = row
            continue
        for s in row:
            if not isinstance(s, (int, np.integer)) or isinstance(s, bool) or not 0 <= s < M:
                raise ValueError(f"{name} sensors must be indices in [0, {M}), got {s!r}")
            out[i, int(s)] = True
    return out
