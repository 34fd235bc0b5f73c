"""Brute force over an action table: the reference every oracle answer is checked against."""

from __future__ import annotations

import numpy as np

from mes_bench.instance import parse_instance


def route_values(table, robot: int, prizes: np.ndarray) -> np.ndarray:
    """Value (prize sum minus energy) of every action of ``robot``."""
    masks = np.zeros((table.n_actions, table.n_sensors))
    for i, row in enumerate(table.seqs):
        masks[i, row[row >= 0]] = 1.0
    return masks @ prizes - table.energy_j[robot]


def cut_penalties(table, cuts) -> np.ndarray:
    """Each action's subset-row penalty: the sum of the duals of the triples it visits twice or more."""
    out = np.zeros(table.n_actions)
    for i, row in enumerate(table.seqs):
        seen = set(int(s) for s in row[row >= 0])
        out[i] = sum(d for trio, d in cuts if len(seen & set(trio)) >= 2)
    return out


def brute_best(table, robot, prizes, k=1, forbidden=(), required=(), max_len=None, min_value=-np.inf, cuts=(),
               budget=np.inf):
    """The ``k`` best actions as ``[(value, seq)]`` under the oracle's rules and tie order.

    ``cuts``: ``[(triple, dual <= 0)]``, subset-row penalties on the values; ``budget``: the robot's
    battery budget (actions of more energy are left out).
    """
    sizes = table.sizes
    cap = table.m_max if max_len is None else max_len
    values = route_values(table, robot, np.asarray(prizes, dtype=float))
    if len(cuts):
        values = values + cut_penalties(table, cuts)
    rows = []
    for i in range(table.n_actions):
        seq = tuple(table.sequence(i))
        if sizes[i] > cap or set(seq) & set(forbidden) or not set(required) <= set(seq):
            continue
        if table.energy_j[robot, i] > budget:
            continue
        if values[i] >= min_value:
            rows.append((float(values[i]), seq))
    rows.sort(key=lambda r: (-r[0], len(r[1]), r[1]))
    return rows[:k]


def line_instance(n_robots: int, n_sensors: int, m_max: int, spacing: float = 3.0):
    """Sensors on the x axis, robots above them facing along the line."""
    data = {
        "schema_version": 1, "name": "line",
        "robots": [{"id": f"A{i + 1}", "x": spacing * (i + 0.5), "y": 2.0, "theta": 0.0} for i in range(n_robots)],
        "sensors": [{"id": f"T{j + 1}", "x": spacing * (j + 1), "y": 0.0} for j in range(n_sensors)],
        "m_max": m_max,
    }
    return parse_instance(data, source="line instance")
