"""Measure the learners' penalty and schedule choices; print markdown (docs/learner-tuning.md).

Usage: ``python scripts/tune_learners.py [--quick] > docs/learner-tuning.md``

Two panels, both against the exact `milp`:

* small games (10 random instances of 2-4 robots, 4-5 sensors, m_max 2-3, turn-line
  planner for speed): how often each learner ends at the MILP optimum, over seeds, with
  ``restarts`` 1 and 10;
* 10 robots x 20 sensors x m_max 3 (three instances, continuous planner): median gap and
  median wall time over seeds.

for the marginal utility's penalty ``C`` (in units of the sensor cost scale, see
``solvers/_learner.py``) and its schedule (annealed from 0.2 over 20 iterations, or fixed).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mes_bench.actions import build_action_table  # noqa: E402
from mes_bench.solving.contract import Budget  # noqa: E402
from mes_bench.generate import generate_instance  # noqa: E402
from mes_bench.instance import load_instance  # noqa: E402
from mes_bench.paths import make_planner  # noqa: E402
from mes_bench.problem import Problem  # noqa: E402
from mes_bench.registry import get_solver  # noqa: E402
from mes_bench.provenance import git_commit, now_utc  # noqa: E402

LEARNERS = ["jsfp-marden", "jsfp-marden-fading", "log-linear", "fictitious-play", "geometric-fp-0.3"]
SHAPES = [(3, 4, 2), (3, 4, 3), (3, 5, 2), (2, 4, 3), (4, 5, 2)]


def problem_of(inst, planner: str) -> Problem:
    return Problem(build_action_table(inst, make_planner(planner, inst)), inst.name)


def small_problems():
    out = []
    for k, shape in enumerate(SHAPES):
        for s in range(2):
            p = problem_of(generate_instance(*shape, seed=40 + 10 * k + s), "turn-line")
            out.append((p, get_solver("milp").solve(p, seed=0, budget=Budget(time_limit_s=60)).energy_j))
    return out


def big_problems():
    root = Path(__file__).resolve().parents[1]
    insts = [load_instance(root / "instances" / "random" / "r10x20_m3.json")]
    insts += [generate_instance(10, 20, 3, seed=s) for s in (11, 12)]
    out = []
    for inst in insts:
        p = problem_of(inst, "continuous")
        get_solver("milp").solve(p, seed=0, budget=Budget(time_limit_s=60))  # warm
        t = time.perf_counter()
        m = get_solver("milp").solve(p, seed=0, budget=Budget(time_limit_s=60))
        out.append((p, m.energy_j, time.perf_counter() - t))
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer seeds")
    args = ap.parse_args()
    seeds = range(2 if args.quick else 4)
    configs = [("anneal", 1.0), ("anneal", 2.0), ("anneal", 4.0), ("fixed", 2.0)]
    print("# Learner tuning: the marginal utility's penalty\n")
    print(f"Printed by `python scripts/tune_learners.py` ({now_utc()}, commit `{git_commit()}`); "
          "every number below comes from that run. `C` is in units of the sensor cost scale "
          "(the dearest sensor's cheapest single-sensor tour); `anneal` ramps it from 0.2 over "
          "the first 20 iterations.\n")
    small = small_problems()
    print(f"## Small games: runs ending at the MILP optimum ({len(small)} instances x {len(seeds)} seeds)\n")
    print("| learner | schedule | C | restarts 1 | restarts 10 |")
    print("|---|---|---|---|---|")
    for name in LEARNERS:
        for schedule, C in configs:
            rates = []
            for restarts in (1, 10):
                hits = 0
                for p, opt in small:
                    for s in seeds:
                        sol = get_solver(name, penalty=C, penalty_schedule=schedule, restarts=restarts).solve(
                            p, seed=s, budget=Budget(time_limit_s=60))
                        hits += bool(sol.acceptable and sol.energy_j <= opt * (1 + 1e-9))
                rates.append(f"{100 * hits / (len(small) * len(seeds)):.0f}%")
            print(f"| `{name}` | {schedule} | {C:g} | {rates[0]} | {rates[1]} |")
    big = big_problems()
    print(f"\n## 10 robots x 20 sensors x m_max 3: median gap and wall time ({len(big)} instances x "
          f"{len(seeds)} seeds, one run each)\n")
    print("MILP (pruned, presolve off) wall time: " + ", ".join(f"{t * 1e3:.0f} ms" for _, _, t in big) + ".\n")
    print("| learner | schedule | C | acceptable | median gap | max gap | median wall |")
    print("|---|---|---|---|---|---|---|")
    for name in LEARNERS:
        for schedule, C in configs:
            gaps, walls, acc = [], [], 0
            for p, opt, _ in big:
                for s in seeds:
                    t = time.perf_counter()
                    sol = get_solver(name, penalty=C, penalty_schedule=schedule).solve(
                        p, seed=s, budget=Budget(time_limit_s=60))
                    walls.append(time.perf_counter() - t)
                    if sol.acceptable:
                        acc += 1
                        gaps.append(abs(sol.energy_j - opt) / max(sol.energy_j, opt))
            g = np.array(gaps) if gaps else np.array([np.nan])
            print(f"| `{name}` | {schedule} | {C:g} | {acc}/{len(big) * len(seeds)} | "
                  f"{100 * np.median(g):.2f}% | {100 * np.max(g):.2f}% | {1e3 * np.median(walls):.0f} ms |")


if __name__ == "__main__":
    main()
