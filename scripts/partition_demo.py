"""Split a generated 50-robot, 200-sensor instance into communication groups and draw it.

The instance is ``generate_instance(50, 200, m_max, seed, comm_range=...)`` (a 79 m square).
Defaults: ``m_max = 5`` (``m_max = 3`` would be infeasible: 50 x 3 < 200 sensors) and a
20 m communication range, which splits the team into 13 groups on seed 1. The script prints
each group (robots, capacity, the sensors of its Voronoi region and after rebalancing, its
sub-instance's ``m_max`` and action count per robot), the moved sensors and the median
time of :func:`mes_bench.partition.split` with and without the drawing boundaries, and
writes the figure.

Usage::

    python scripts/partition_demo.py OUT.png [--comm-range 20] [--m-max 5] [--seed 1]
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections import Counter

from mes_bench.actions import MAX_TABLE_ENTRIES, count_actions
from mes_bench.generate import generate_instance
from mes_bench.partition import split
from mes_bench.plotting.partition import partition_figure


def median_seconds(fn, repeats: int = 5) -> float:
    """Median wall time of ``repeats`` calls of ``fn()`` (s)."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", help="figure path (PNG)")
    parser.add_argument("--comm-range", type=float, default=20.0, help="metres (default 20)")
    parser.add_argument("--m-max", type=int, default=5, help="default 5")
    parser.add_argument("--seed", type=int, default=1, help="default 1")
    args = parser.parse_args()

    instance = generate_instance(50, 200, args.m_max, seed=args.seed, comm_range=args.comm_range)
    partition = split(instance)
    region = Counter(partition.nearest)
    print(f"{instance.name}: {instance.n_robots} robots, {instance.n_sensors} sensors, m_max {instance.m_max}, "
          f"comm range {instance.comm_range:g} m")
    print(f"{len(partition.groups)} groups (no clique cover has fewer than {partition.cover_lower_bound}), "
          f"{len(partition.links)} communication links, {len(partition.moves)} sensors moved, "
          f"{len(partition.boundaries)} boundary polylines")
    print()
    print(f"{'group':>5} {'robots':>6} {'capacity':>8} {'region':>6} {'sensors':>7} {'sub m_max':>9} "
          f"{'actions/robot':>13}  robot ids")
    for g in partition.groups:
        m_max = g.instance.m_max if g.instance is not None else 0
        actions = count_actions(len(g.sensors), m_max) if g.instance is not None else 1
        flag = " (table too large)" if len(g.robots) * actions > MAX_TABLE_ENTRIES else ""
        print(f"{g.index:>5} {len(g.robots):>6} {g.capacity:>8} {region[g.index]:>6} {len(g.sensors):>7} "
              f"{m_max:>9} {actions:>13,}  {','.join(g.robot_ids)}{flag}")
    if partition.moves:
        print()
        print("moved sensors (in order): sensor, from -> to, distance to the new hull (to the nearest)")
        for mv in partition.moves:
            print(f"  {instance.sensors[mv.sensor].id:>5}: {mv.from_group:>2} -> {mv.to_group:>2}, "
                  f"{mv.distance_m:6.2f} m ({mv.nearest_distance_m:.2f} m)")
    print()
    with_boundaries = median_seconds(lambda: split(instance))
    without = median_seconds(lambda: split(instance, boundary_cells=None))
    print(f"split(): {with_boundaries * 1e3:.1f} ms with boundaries, {without * 1e3:.1f} ms without "
          "(median of 5)")
    print(f"figure: {partition_figure(instance, partition, args.out)}")


if __name__ == "__main__":
    main()
