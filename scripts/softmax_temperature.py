"""The softmax temperature of jsfp-inertia (the paper's Algorithm 1) under each utility reading.

For the paper's two cases, 10 seeds each, ``tau`` 1 (the paper's literal ``exp(r)``) and 0.01:
the median over runs of ``info["softmax_max_p_median"]`` (the median, over a run's draws, of
the largest softmax probability: 1 means the draw is an argmax, ``1/|A_i|`` uniform), how
many runs end acceptable, and their median gap to the optimum. Used by docs/paper-map.md::

    python scripts/softmax_temperature.py
"""
import statistics

from mes_bench.actions import build_action_table
from mes_bench.instance import load_instance
from mes_bench.paths import make_planner
from mes_bench.problem import Problem
from mes_bench.registry import get_solver
from mes_bench.solving.contract import Budget

for case in ("case1","case2"):
    inst = load_instance(f"instances/paper/{case}.json")
    p = Problem(build_action_table(inst, make_planner("continuous", inst)), inst.name)
    opt = get_solver("milp").solve(p, seed=0, budget=Budget(time_limit_s=60)).energy_j
    for u in ("paper","paper-gated","paper-global","marginal"):
        for tau in (1.0, 0.01):
            mp=[]; acc=0; gaps=[]
            for seed in range(10):
                s = get_solver("jsfp-inertia", utility=u, tau=tau).solve(p, seed=seed, budget=Budget(time_limit_s=30))
                mp.append(s.info.get("softmax_max_p_median"))
                if s.acceptable: acc+=1; gaps.append(abs(s.energy_j-opt)/max(s.energy_j,opt))
            mp=[x for x in mp if x is not None]
            print(case, u, tau, "median max p", round(statistics.median(mp),3) if mp else None, "acceptable", acc, "/10", "median gap", round(100*statistics.median(gaps),2) if gaps else None, flush=True)
