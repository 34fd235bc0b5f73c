"""Exhaustive analysis of small data-collection games: equilibria and potentials.

Every function here enumerates the whole joint action space ``A_1 x ... x A_N``
(``n^N`` joint actions, ``n`` actions per robot), so it is meant for small instances
(the paper's cases: ``17^3 = 4,913`` and ``41^3 = 68,921``). Above
:data:`MAX_JOINT_ACTIONS` every function raises :class:`ValueError`.

The enumeration is vectorised. Utilities depend on the opponents only through their
visit counts ``c_{-i}`` (:mod:`mes_bench.game`), so for each player the counts of every
``a_{-i}`` are summed from the action-sensor incidence, the distinct count vectors are
found with :func:`numpy.unique`, and :meth:`Game.utilities_given
<mes_bench.game.Game.utilities_given>` is called once per distinct vector: the analysis
evaluates the game's own utilities, never a copy of them. The result is a tensor
``U[i, a_1, ..., a_N]``; for player ``i`` the *lines* of axis ``i`` (``a_{-i}`` fixed)
are what unilateral deviations move along.

Tolerance
    Player ``i`` strictly improves by moving from ``y`` to ``x`` (others fixed) when
    ``U_i(x) > U_i(y) + tol * max(1, |U_i(y)|)``, ``tol`` = :data:`TOL` by default: the
    rule of :meth:`Game.is_nash <mes_bench.game.Game.is_nash>`, so the equilibria found
    here are exactly the joint actions ``is_nash`` accepts. The same rule (on ``phi``)
    decides when a potential increases; an exact potential may miss by
    ``tol * max(1, max |U_i|, max |phi|)`` on the line.

Potentials
    ``phi`` is exact if ``U_i(x, a_{-i}) - U_i(y, a_{-i}) = phi(x, a_{-i}) - phi(y, a_{-i})``
    for every deviation; ordinal if the two differences always have the same sign
    (the seed paper's definition); generalized ordinal if ``U_i`` increasing implies
    ``phi`` increasing. A finite game has a generalized ordinal potential if and only if
    its better-reply graph (an edge ``a -> (x, a_{-i})`` whenever ``U_i`` strictly
    increases) has no cycle (Monderer and Shapley 1996, Lemma 2.5).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph

from mes_bench.game.game import Game
from mes_bench.problem import Problem

#: Largest joint action space (``n^N``) that is enumerated.
MAX_JOINT_ACTIONS = 2_000_000
#: Relative tolerance of a strict improvement (the default of ``Game.is_nash``).
TOL = 1e-9
#: Pairwise comparisons (``lines x n x n``) held in memory at once.
_CHUNK = 2_000_000
#: Start nodes tried when extracting an improvement cycle.
_CYCLE_STARTS = 8


@dataclass(frozen=True)
class Deviation:
    """Player ``player`` alone switches, turning joint action ``before`` into ``after``.

    Attributes
    ----------
    player
        Index of the deviating robot.
    before, after
        The two joint actions (action rows, one per robot); they differ only at ``player``.
    utility_before, utility_after
        ``U_player`` at each.
    potential_before, potential_after
        The tested potential ``phi`` at each.
    """

    player: int
    before: tuple[int, ...]
    after: tuple[int, ...]
    utility_before: float
    utility_after: float
    potential_before: float
    potential_after: float

    @property
    def d_utility(self) -> float:
        """``U_i(after) - U_i(before)``."""
        return self.utility_after - self.utility_before

    @property
    def d_potential(self) -> float:
        """``phi(after) - phi(before)``."""
        return self.potential_after - self.potential_before

    def describe(self, problem: Problem) -> str:
        """One line: who moves, from which tour to which, and both differences."""
        t = problem.table
        rid = t.robot_ids[self.player]
        move = f"{t.label(self.before[self.player]) or '-'} -> {t.label(self.after[self.player]) or '-'}"
        return (f"{rid}: {move} in [{joint_label(problem, self.before)}]: dU = {self.d_utility:+.6g}, "
                f"dphi = {self.d_potential:+.6g}")


@dataclass(frozen=True)
class ExactPotentialCheck:
    """Result of :func:`check_exact_potential`.

    Attributes
    ----------
    is_exact
        ``phi`` is an exact potential (within the tolerance).
    max_violation
        Largest ``|(U_i(x) - U_i(y)) - (phi(x) - phi(y))|`` over all deviations.
    n_violating_lines
        Number of ``(i, a_{-i})`` on which it fails, out of ``n_lines``.
    n_lines
        ``N n^(N-1)``.
    counterexample
        The deviation ``y -> x`` on the worst line (``None`` if exact).
    """

    is_exact: bool
    max_violation: float
    n_violating_lines: int
    n_lines: int
    counterexample: Deviation | None


@dataclass(frozen=True)
class OrdinalPotentialCheck:
    """Result of :func:`check_ordinal_potential`.

    Attributes
    ----------
    has_generalized_ordinal_potential
        The better-reply graph is acyclic: *some* generalized ordinal potential exists.
    n_better_replies
        Edges of the better-reply graph (strictly improving unilateral deviations).
    n_on_cycles
        Joint actions lying on at least one better-reply cycle.
    cycle
        An improvement cycle (``None`` if there is none): each step strictly improves
        its mover and ``cycle[-1].after == cycle[0].before``. It is a shortest cycle
        through one of a few sampled joint actions, not necessarily the shortest overall.
    phi_is_ordinal
        The tested ``phi`` is an ordinal potential: ``U_i`` increases iff ``phi`` does.
    phi_is_generalized_ordinal
        ``U_i`` increasing always implies ``phi`` increasing.
    phi_counterexample
        A deviation breaking ordinality (one where ``U_i`` increases but ``phi`` does
        not, if there is one); ``None`` if ``phi`` is ordinal.
    """

    has_generalized_ordinal_potential: bool
    n_better_replies: int
    n_on_cycles: int
    cycle: tuple[Deviation, ...] | None
    phi_is_ordinal: bool
    phi_is_generalized_ordinal: bool
    phi_counterexample: Deviation | None


def joint_label(problem: Problem, a) -> str:
    """``"A1:T1-T2 A2:- A3:T3"``: each robot's tour, ``-`` for the empty action."""
    t = problem.table
    return " ".join(f"{rid}:{t.label(int(x)) or '-'}" for rid, x in zip(t.robot_ids, a))


def joint_size(game: Game) -> int:
    """Number of joint actions, ``n^N``."""
    return game.n ** game.N


class _Enumeration:
    """Utilities, potential, energy and acceptability of every joint action of ``game``.

    Parameters
    ----------
    game
        The game.
    potential
        ``None`` (the game's own potential, see :func:`check_exact_potential`), a callable
        on joint actions, or an array of shape ``(n,) * N``.
    """

    def __init__(self, game: Game, potential=None):
        size = joint_size(game)
        if size > MAX_JOINT_ACTIONS:
            raise ValueError(
                f"{game.problem.name}: {game.N} robots x {game.n} actions = {size:,} joint actions; "
                f"exhaustive analysis is limited to {MAX_JOINT_ACTIONS:,}")
        self.game = game
        self.N, self.n, self.M = game.N, game.n, game.M
        self.shape = (self.n,) * self.N
        self.size = size
        inc = np.zeros((self.n, self.M + 1), dtype=np.int16)
        np.add.at(inc, (np.repeat(np.arange(self.n), game.seqs.shape[1]), game.seqs.reshape(-1)), 1)
        self.inc = inc[:, : self.M]
        self.U = np.stack([self._player_tensor(i) for i in range(self.N)])
        counts = sum(self.inc.reshape(self._axis_shape(j) + (self.M,)) for j in range(self.N))
        self.acceptable = np.all(counts == 1, axis=-1)
        self.energy = sum(game.E[j].reshape(self._axis_shape(j)) for j in range(self.N))
        self.phi = self._potential(potential, counts)

    def _axis_shape(self, j: int, ndim: int | None = None) -> tuple[int, ...]:
        shape = [1] * (self.N if ndim is None else ndim)
        shape[j] = self.n
        return tuple(shape)

    def _player_tensor(self, i: int) -> np.ndarray:
        """``U_i`` over the joint space: one ``utilities_given`` call per distinct ``c_{-i}``."""
        others = self.N - 1
        c = np.zeros((1,) * others + (self.M,), dtype=np.int16)
        for k in range(others):
            c = c + self.inc.reshape(self._axis_shape(k, others) + (self.M,))
        uniq, inv = np.unique(c.reshape(-1, self.M), axis=0, return_inverse=True)
        g = self.game
        if g.rule.shared:  # the payoff also depends on the others' tours
            acc = np.stack([g.acceptable_with(u.astype(np.int64)) for u in uniq])[inv.reshape(-1)]
            players = [j for j in range(self.N) if j != i]
            R = np.zeros((1,) * others)
            for k, j in enumerate(players):
                R = R + g.ratio[j].reshape(self._axis_shape(k, others))
            R = np.broadcast_to(R, (self.n,) * others).reshape(-1, 1)
            lines = np.where(acc, R + g.ratio[i][None, :], -g.penalty).reshape((self.n,) * others + (self.n,))
            return np.moveaxis(lines, -1, i)
        rows = np.stack([g.utilities_given(i, u.astype(np.int64)) for u in uniq])
        lines = rows[inv.reshape(-1)].reshape((self.n,) * others + (self.n,))
        return np.moveaxis(lines, -1, i)

    def _potential(self, potential, counts: np.ndarray) -> np.ndarray:
        g = self.game
        if potential is None:
            if g.utility == "marginal":
                bad = np.sum(counts == 0, axis=-1) + np.sum(counts > 1, axis=-1)
                return -self.energy - g.penalty * bad
            if g.rule.shared:  # identical interests: the common payoff
                return self.U[0]
            return self.U.sum(axis=0)
        if callable(potential):
            values = [potential(np.array(a, dtype=np.int64)) for a in np.ndindex(self.shape)]
            return np.array(values, dtype=float).reshape(self.shape)
        phi = np.asarray(potential, dtype=float)
        if phi.shape != self.shape:
            raise ValueError(f"a potential array must have shape {self.shape}, got {phi.shape}")
        return phi

    # -- lines of one player ----------------------------------------------------------------
    def lines(self, arr: np.ndarray, i: int) -> np.ndarray:
        """``(n^(N-1), n)`` view of a joint-space array: row ``a_{-i}``, column ``a_i``."""
        return np.moveaxis(arr, i, -1).reshape(-1, self.n)

    def line_joint(self, i: int) -> np.ndarray:
        """``(n^(N-1), n)`` flat joint index of each line entry (same layout as :meth:`lines`)."""
        return self.lines(np.arange(self.size).reshape(self.shape), i)

    def joint(self, flat: int) -> tuple[int, ...]:
        """The joint action (one action row per robot) of a flat index."""
        return tuple(int(x) for x in np.unravel_index(int(flat), self.shape))

    def deviation(self, i: int, before: int, after: int) -> Deviation:
        """The :class:`Deviation` of player ``i`` between two flat joint indices."""
        b, a = self.joint(before), self.joint(after)
        return Deviation(i, b, a, float(self.U[i][b]), float(self.U[i][a]),
                         float(self.phi[b]), float(self.phi[a]))

    def chunks(self, n_lines: int):
        """Slices of lines whose ``(lines, n, n)`` comparisons hold about :data:`_CHUNK` entries."""
        step = max(1, _CHUNK // (self.n * self.n))
        for lo in range(0, n_lines, step):
            yield slice(lo, min(lo + step, n_lines))

    @staticmethod
    def improves(v: np.ndarray, tol: float) -> np.ndarray:
        """``(rows, n, n)``: entry ``[r, y, x]`` says moving ``y -> x`` strictly improves ``v``."""
        thr = v + tol * np.maximum(1.0, np.abs(v))
        return v[:, None, :] > thr[:, :, None]

    # -- analyses ----------------------------------------------------------------------------
    def nash_mask(self, tol: float) -> np.ndarray:
        """``(n,) * N`` bool: no player improves by deviating alone (best deviation per line)."""
        ok = np.ones(self.shape, dtype=bool)
        for i in range(self.N):
            u = self.U[i]
            best = u.max(axis=i, keepdims=True)
            ok &= ~(best > u + tol * np.maximum(1.0, np.abs(u)))
        return ok

    def exact_check(self, tol: float) -> ExactPotentialCheck:
        """See :func:`check_exact_potential`."""
        worst = 0.0
        violating = 0
        example, example_excess = None, 1.0              # the line most over its tolerance
        for i in range(self.N):
            u, p = self.lines(self.U[i], i), self.lines(self.phi, i)
            d = u - p                                    # constant on each line iff phi is exact
            spread = d.max(axis=1) - d.min(axis=1)
            scale = np.maximum(1.0, np.maximum(np.abs(u).max(axis=1), np.abs(p).max(axis=1)))
            excess = spread / (tol * scale) if tol > 0 else np.where(spread > 0, np.inf, 0.0)
            violating += int(np.sum(excess > 1))
            worst = max(worst, float(spread.max()))
            r = int(np.argmax(excess))
            if excess[r] > example_excess:
                flat = self.line_joint(i)[r]
                y, x = flat[np.argmin(d[r])], flat[np.argmax(d[r])]
                example, example_excess = self.deviation(i, y, x), excess[r]
        return ExactPotentialCheck(violating == 0, worst, violating, self.N * self.size // self.n, example)

    def ordinal_check(self, tol: float) -> OrdinalPotentialCheck:
        """See :func:`check_ordinal_potential`."""
        ordinal = generalized = True
        example: Deviation | None = None
        example_is_generalized = False
        rows, cols = [], []
        n, J = self.n, self.size
        n_edges = 0
        for i in range(self.N):
            u, p, flat = self.lines(self.U[i], i), self.lines(self.phi, i), self.line_joint(i)
            virtual = J * (1 + i) + np.arange(u.size).reshape(u.shape)   # one per (line, rank)
            order = np.argsort(u, axis=1, kind="stable")
            better_count = np.empty(u.shape, dtype=np.int64)
            for sl in self.chunks(len(u)):
                bu, bp = self.improves(u[sl], tol), self.improves(p[sl], tol)
                better_count[sl] = bu.sum(axis=2)
                gen_bad = bu & ~bp
                ord_bad = gen_bad | (bp & ~bu)
                if gen_bad.any() and not example_is_generalized:
                    r, y, x = np.argwhere(gen_bad)[0]
                    example, example_is_generalized = self.deviation(i, flat[sl][r, y], flat[sl][r, x]), True
                elif ord_bad.any() and example is None:
                    r, y, x = np.argwhere(ord_bad)[0]
                    example = self.deviation(i, flat[sl][r, y], flat[sl][r, x])
                generalized &= not gen_bad.any()
                ordinal &= not ord_bad.any()
            n_edges += int(better_count.sum())
            # The better replies of y are the actions ranked n - better_count(y) and up on its
            # line: y -> virtual(rank) -> virtual(rank + 1) -> ..., each virtual(k) -> its action.
            has = better_count > 0
            rows.append(flat[has])
            cols.append((virtual[:, :1] + n - better_count)[has])
            rows.append(virtual.reshape(-1))
            cols.append(np.take_along_axis(flat, order, axis=1).reshape(-1))
            rows.append(virtual[:, :-1].reshape(-1))
            cols.append(virtual[:, 1:].reshape(-1))
        cycle, n_on_cycles = self._cycle(np.concatenate(rows), np.concatenate(cols), J * (self.N + 1))
        return OrdinalPotentialCheck(cycle is None, n_edges, n_on_cycles, cycle, ordinal, generalized,
                                     None if ordinal else example)

    def _cycle(self, rows: np.ndarray, cols: np.ndarray, n_nodes: int):
        """An improvement cycle of the compressed better-reply graph; how many joint actions lie on one.

        Nodes ``< J`` are joint actions, the rest are the per-line rank nodes; reachability
        between joint actions is that of the better-reply graph. Edges into rank nodes
        weigh ``1 / (n_nodes + 1)`` (any simple path's rank edges weigh less than 1 in all),
        so a path of ``k`` moves weighs ``[k, k + 1)`` and a shortest path makes the fewest
        moves. Through each of a few sampled joint actions on cycles, a shortest cycle is
        found by Dijkstra searches of growing radius.
        """
        J = self.size
        weights = np.where(cols < J, 1.0, 1.0 / (n_nodes + 1))
        G = sp.csr_matrix((weights, (rows, cols)), shape=(n_nodes, n_nodes))
        _, labels = csgraph.connected_components(G, directed=True, connection="strong")
        on_cycle = np.flatnonzero(np.bincount(labels)[labels[:J]] > 1)
        if len(on_cycle) == 0:
            return None, 0
        into = G.tocsc()
        best = None                                      # (moves, start, predecessors, last node)
        for s in on_cycle[np.linspace(0, len(on_cycle) - 1, min(_CYCLE_STARTS, len(on_cycle))).astype(int)]:
            last = into.indices[into.indptr[s]:into.indptr[s + 1]]   # moves that end at s
            for k in itertools.count(2):                 # k moves to a node of `last`, one more to s
                if best is not None and k + 1 >= best[0]:
                    break                                # no shorter cycle through s
                dist, pred = csgraph.dijkstra(G, indices=int(s), limit=k + 1, return_predecessors=True)
                j = int(np.argmin(dist[last]))
                if np.isfinite(dist[last[j]]):
                    moves = int(dist[last[j]]) + 1
                    if best is None or moves < best[0]:
                        best = (moves, int(s), pred, int(last[j]))
                    break
        _, s, pred, w = best
        walk = [w]
        while walk[-1] != s:
            walk.append(int(pred[walk[-1]]))
        real = [v for v in reversed(walk) if v < J] + [s]
        steps = []
        for before, after in zip(real[:-1], real[1:]):
            b, a = self.joint(before), self.joint(after)
            (i,) = [j for j in range(self.N) if b[j] != a[j]]
            steps.append(self.deviation(i, before, after))
        return tuple(steps), len(on_cycle)


def pure_nash_equilibria(game: Game, tol: float = TOL) -> np.ndarray:
    """All pure Nash equilibria, by enumeration of the joint action space.

    Parameters
    ----------
    game
        The game (at most :data:`MAX_JOINT_ACTIONS` joint actions).
    tol
        Relative tolerance: ``a`` is an equilibrium when no player gains more than
        ``tol * max(1, |U_i(a)|)`` by deviating alone (as :meth:`Game.is_nash`).

    Returns
    -------
    numpy.ndarray
        ``(K, N)`` int64, one equilibrium per row, in lexicographic order.

    Raises
    ------
    ValueError
        If the joint action space is too large.
    """
    return np.argwhere(_Enumeration(game).nash_mask(tol)).astype(np.int64)


def check_exact_potential(game: Game, potential=None, tol: float = TOL) -> ExactPotentialCheck:
    """Check ``U_i(x, a_{-i}) - U_i(y, a_{-i}) = phi(x, a_{-i}) - phi(y, a_{-i})`` everywhere.

    Parameters
    ----------
    game
        The game (at most :data:`MAX_JOINT_ACTIONS` joint actions).
    potential
        ``phi``: ``None`` for :meth:`Game.potential <mes_bench.game.Game.potential>`
        (computed vectorised: the welfare ``W`` for the marginal utility, ``sum_i U_i``
        otherwise), a callable on joint actions (called once per joint action), or an
        array of shape ``(n,) * N``.
    tol
        An equality holds when the two differences agree within
        ``tol * max(1, max |U_i|, max |phi|)`` over the line ``a_{-i}``.

    Returns
    -------
    ExactPotentialCheck
        With the deviation of largest violation as the counterexample.

    Raises
    ------
    ValueError
        If the joint action space is too large or the array has the wrong shape.
    """
    return _Enumeration(game, potential).exact_check(tol)


def check_ordinal_potential(game: Game, potential=None, tol: float = TOL) -> OrdinalPotentialCheck:
    """Whether the game has a generalized ordinal potential, and whether ``phi`` is an ordinal one.

    The better-reply graph is searched for a cycle through its strongly connected
    components. It is stored compressed: on each line the better replies of an action
    are the actions ranked above a threshold, so each line holds one node per rank chained
    upwards, and each action points to the first rank it would improve to. That keeps
    ``N n^N`` extra nodes and ``3 N n^N`` edges instead of up to ``N n^N (n - 1) / 2``,
    with the same reachability between joint actions.

    Parameters
    ----------
    game
        The game (at most :data:`MAX_JOINT_ACTIONS` joint actions).
    potential
        ``phi`` as in :func:`check_exact_potential` (default: the game's potential, the
        paper's ``sum_i r_i`` for the paper utilities).
    tol
        Relative tolerance of a strict improvement (see the module docstring).

    Returns
    -------
    OrdinalPotentialCheck

    Raises
    ------
    ValueError
        If the joint action space is too large.
    """
    return _Enumeration(game, potential).ordinal_check(tol)


def equilibrium_report(problem: Problem, utility: str, penalty: float = 0.0, tol: float = TOL) -> dict:
    """Equilibria, acceptable plans and potential checks of one game, by enumeration.

    Parameters
    ----------
    problem
        The instance's action table (at most :data:`MAX_JOINT_ACTIONS` joint actions).
    utility
        One of :data:`mes_bench.game.UTILITIES`.
    penalty
        ``C`` of the game.
    tol
        Relative tolerance of a strict improvement.

    Returns
    -------
    dict
        Plain values, keyed:

        - ``instance, utility, penalty, robots, sensors, m_max, actions, joint_actions``;
        - ``pure_ne``: number of pure Nash equilibria; ``acceptable``: acceptable joint
          actions (every sensor exactly once); ``acceptable_ne``: acceptable equilibria;
          ``well_ordered``: acceptable joint actions whose tours are each robot's cheapest
          ordering of its set, ``well_ordered_ne`` how many of them are equilibria;
        - ``best_acceptable_j, worst_acceptable_j``: least and most energy over acceptable
          joint actions (``nan`` if none); ``best_acceptable_ne_j, worst_acceptable_ne_j``:
          the same over acceptable equilibria (``nan`` if none);
        - ``optimum_is_ne``: some least-energy acceptable joint action is an equilibrium;
        - ``max_potential_ne``: ``{"actions", "label", "energy_j", "acceptable",
          "potential"}`` of an equilibrium of largest potential (``None`` if no
          equilibrium exists);
        - ``exact``: :class:`ExactPotentialCheck`, ``ordinal``: :class:`OrdinalPotentialCheck`,
          both of the game's own potential.

    Raises
    ------
    ValueError
        If the joint action space is too large or the utility is unknown.
    """
    game = Game(problem, utility, penalty)
    e = _Enumeration(game)
    ne = e.nash_mask(tol)
    acc = e.acceptable
    cheapest = problem.pruned.energy_j[np.arange(e.N)[:, None], problem.set_id[None, :]]  # (N, n)
    ordered = np.ones(e.shape, dtype=bool)
    for j in range(e.N):
        ordered &= (game.E[j] <= cheapest[j] * (1 + tol)).reshape(e._axis_shape(j))
    well = acc & ordered

    def extreme(mask: np.ndarray, fn) -> float:
        return float(fn(e.energy[mask])) if mask.any() else float("nan")

    best_acc = extreme(acc, np.min)
    optimum_is_ne = bool(acc.any() and np.any(ne & acc & (e.energy <= best_acc * (1 + tol))))
    top = None
    if ne.any():
        flat = int(np.flatnonzero(ne.reshape(-1))[np.argmax(e.phi[ne])])
        a = e.joint(flat)
        top = {"actions": a, "label": joint_label(problem, a), "energy_j": float(e.energy[a]),
               "acceptable": bool(acc[a]), "potential": float(e.phi[a])}
    return {
        "instance": problem.name, "utility": utility, "penalty": float(penalty),
        "robots": e.N, "sensors": e.M, "m_max": problem.table.m_max, "actions": e.n, "joint_actions": e.size,
        "pure_ne": int(ne.sum()), "acceptable": int(acc.sum()), "acceptable_ne": int((ne & acc).sum()),
        "well_ordered": int(well.sum()), "well_ordered_ne": int((ne & well).sum()),
        "best_acceptable_j": best_acc, "worst_acceptable_j": extreme(acc, np.max),
        "best_acceptable_ne_j": extreme(ne & acc, np.min), "worst_acceptable_ne_j": extreme(ne & acc, np.max),
        "optimum_is_ne": optimum_is_ne, "max_potential_ne": top,
        "exact": e.exact_check(tol), "ordinal": e.ordinal_check(tol),
    }
