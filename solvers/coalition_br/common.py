"""What the parts of coalition-br share: the gain tolerance, candidate pairs and their layout,
the stop signal of a pricing call and object arrays of sensor sets."""

from __future__ import annotations

import numpy as np

from mes_bench.problem import Problem

#: A move must save more than this share of the plan (and of 1 J) to count as an improvement.
GAIN_TOL = 1e-9


def neighbour_pairs(problem: Problem, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Candidate pairs ``(I, J)``, ``I < J``: ``j`` among the ``k`` robots nearest to ``i``'s home or vice versa.

    All pairs when ``N <= k + 1`` or when the problem has no geometry (a table alone).
    Distances are between start positions; ties go to the lower index. Sorted by ``(I, J)``.
    """
    N = problem.n_robots
    if N <= k + 1 or problem.oracle is None:
        return np.triu_indices(N, k=1)
    homes = problem.oracle.instance.robot_poses()[:, :2]
    d = np.hypot(homes[:, None, 0] - homes[None, :, 0], homes[:, None, 1] - homes[None, :, 1])
    np.fill_diagonal(d, np.inf)
    near = np.argsort(d, axis=1, kind="stable")[:, :k]
    adj = np.zeros((N, N), dtype=bool)
    adj[np.repeat(np.arange(N), k), near.reshape(-1)] = True
    adj |= adj.T
    I, J = np.nonzero(np.triu(adj, k=1))
    return I, J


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
