"""What the parts of coalition-br share: the gain tolerance and the next move, candidate pairs and their layout,
the stop signal of a pricing call and object arrays of sensor sets."""

from __future__ import annotations

import numpy as np
from numba import njit

from mes_bench.problem import Problem

#: A move must save more than this share of the plan (and of 1 J) to count as an improvement.
GAIN_TOL = 1e-9


@njit(cache=True, nogil=True)
def next_move(gain, cost, tol, n, moves_left, chunk):  # pragma: no cover - compiled
    """The compiled descents' next pair: ``(k, code)``, the pair of the largest gain (first of ties) with code
    -1, or code 0 no pair gains more than ``tol`` of the plan (and of 1 J), 1 ``moves_left`` moves made, 2
    ``chunk`` made (the caller checks its clock)."""
    k = 0
    for q in range(1, len(gain)):
        if gain[q] > gain[k]:
            k = q
    tot = 0.0
    for r in range(len(cost)):
        tot += cost[r]
    if gain[k] <= tol * max(1.0, tot):
        return k, 0
    if n >= moves_left:
        return k, 1
    if n >= chunk:
        return k, 2
    return k, -1


def neighbour_pairs(problem: Problem, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Candidate pairs ``(I, J)``, ``I < J``: ``j`` among the ``k`` robots nearest to ``i``'s home or vice versa.

    All pairs when ``N <= k + 1`` or when the problem has no geometry (a table alone).
    Distances are between start positions; ties go to the lower index. Sorted by ``(I, J)``. Both
    contiguous int64 arrays, whichever the case (the compiled descents are compiled for that layout
    once, outside the timed solves).
    """
    N = problem.n_robots
    if N <= k + 1 or problem.oracle is None:
        return tuple(np.ascontiguousarray(x, dtype=np.int64) for x in np.triu_indices(N, k=1))
    homes = problem.oracle.instance.robot_poses()[:, :2]
    d = np.hypot(homes[:, None, 0] - homes[None, :, 0], homes[:, None, 1] - homes[None, :, 1])
    np.fill_diagonal(d, np.inf)
    near = np.argsort(d, axis=1, kind="stable")[:, :k]
    adj = np.zeros((N, N), dtype=bool)
    adj[np.repeat(np.arange(N), k), near.reshape(-1)] = True
    adj |= adj.T
    I, J = np.nonzero(np.triu(adj, k=1))
    return np.ascontiguousarray(I, dtype=np.int64), np.ascontiguousarray(J, dtype=np.int64)


def pair_layout(I, J, N: int):
    """Each robot's candidate partners (sorted) and the ``(N, pairs)`` incidence of robots in pairs
    (computed once per solve: every run shares the pairs)."""
    partners = [np.unique(np.concatenate([J[I == r], I[J == r]])) for r in range(N)]
    incidence = np.zeros((N, len(I)), dtype=bool)
    incidence[I, np.arange(len(I))] = True
    incidence[J, np.arange(len(J))] = True
    return partners, incidence


class Stopped(Exception):
    """The deadline passed inside a pricing call (oracle mode): the run keeps its current plan."""


def objects(items) -> np.ndarray:
    """A 1-D object array holding ``items`` (tuples stay whole)."""
    out = np.empty(len(items), dtype=object)
    for n, x in enumerate(items):
        out[n] = x
    return out
