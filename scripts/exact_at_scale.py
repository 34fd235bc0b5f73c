"""Run one exact solver on one instance in this process and print one JSON line of what happened.

Used by ``benchmarks/test_bench_exact.py`` (one process per case, so the peak memory is the
case's own) and by hand::

    python scripts/exact_at_scale.py instances/random/r10x20_m3.json --solver branch-price --time-limit 60
    python scripts/exact_at_scale.py --generate 20,40,4,9 --solver branch-price --time-limit 120

``--solver milp`` builds the action table first (cold: no cache) and counts its time; every
solver starts from a cold route oracle (no segment planned), so the times are end to end.
Output keys: solver, instance, status, energy_j, lower_bound_j, proven_gap, wall_s (end to end),
table_s, solve_s, peak_rss_mb, and the solver's info counters.
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("instance", nargs="?", help="instance file")
    p.add_argument("--generate", default=None, metavar="N,M,K,SEED", help="a generated instance instead")
    p.add_argument("--solver", default="branch-price")
    p.add_argument("--time-limit", type=float, default=600.0)
    p.add_argument("--planner", default="continuous")
    p.add_argument("--seed", type=int, default=0, help="the solve's seed (default 0)")
    args = p.parse_args(argv)

    from mes_bench.actions import build_action_table
    from mes_bench.generate import generate_instance
    from mes_bench.instance import load_instance
    from mes_bench.paths import make_planner
    from mes_bench.problem import Problem
    from mes_bench.registry import get_solver
    from mes_bench.routes import RouteOracle
    from mes_bench.solving.contract import Budget

    if args.generate:
        n, m, k, seed = (int(x) for x in args.generate.split(","))
        inst = generate_instance(n, m, k, seed, name=f"gen_{n}x{m}_m{k}_s{seed}")
    else:
        inst = load_instance(args.instance)
    solver = get_solver(args.solver)
    solver.warmup()
    planner = make_planner(args.planner, inst)
    planner.batch(inst.robot_poses()[:1], inst.robot_poses()[:1] + [[1.0, 0.0, 0.0]])  # compile kernels outside the clock
    from mes_bench.paths.dubins import warm_kernels

    warm_kernels()  # and the segment bounds' kernel
    t0 = time.perf_counter()
    oracle = RouteOracle(inst, planner)
    table_s = 0.0
    if solver.needs_table:
        table = build_action_table(inst, planner, use_cache=False, oracle=oracle)
        table_s = time.perf_counter() - t0
        problem = Problem(table, inst.name, oracle=oracle)
    else:
        problem = Problem(None, inst.name, oracle=oracle)
    sol = solver.solve(problem, seed=args.seed, budget=Budget(time_limit_s=args.time_limit))
    wall = time.perf_counter() - t0
    gap = None
    if sol.lower_bound_j is not None and sol.energy_j == sol.energy_j and sol.energy_j > 0:
        gap = (sol.energy_j - sol.lower_bound_j) / sol.energy_j
    out = {"solver": args.solver, "seed": args.seed, "instance": inst.name, "robots": inst.n_robots, "sensors": inst.n_sensors,
           "m_max": inst.m_max, "status": sol.status, "energy_j": sol.energy_j, "lower_bound_j": sol.lower_bound_j,
           "proven_gap": gap, "wall_s": wall, "table_s": table_s, "solve_s": sol.solve_s,
           "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
           "info": {k: v for k, v in sol.info.items() if k != "gap_trace"}}
    print(json.dumps(out, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
