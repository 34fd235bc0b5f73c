"""Print the tables of ``docs/game-analysis.md``: equilibria and potentials of small games.

Every joint action of each game is enumerated (:mod:`mes_bench.analysis`). The instances
are the paper's two cases and a few generated ones, all with the continuous planner; the
utilities are the paper's reward read literally (``paper``), gated by acceptability
(``paper-gated``), and the marginal-contribution utility with a large penalty
(``C = 2 max P``, above every tour cost) and a small one (``C = 0.25 max P``), where
``max P`` is the dearest action of any robot.

Usage::

    python scripts/analyze_games.py            # markdown on stdout
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

from mes_bench.actions import build_action_table
from mes_bench.game.analysis import equilibrium_report
from mes_bench.game import Game
from mes_bench.generate import generate_instance
from mes_bench.instance import load_instance
from mes_bench.paths import make_planner
from mes_bench.problem import Problem

REPO = Path(__file__).resolve().parents[1]
#: (robots, sensors, m_max, seed) of the generated instances.
GENERATED = [(2, 4, 2, 1), (2, 5, 3, 6), (3, 3, 2, 8), (3, 5, 2, 2), (4, 5, 2, 4)]
#: (label, utility, penalty as a fraction of max P).
READINGS = [("paper (literal)", "paper", 0.0), ("paper-gated", "paper-gated", 0.0),
            ("marginal, C = 2 max P", "marginal", 2.0), ("marginal, C = 0.25 max P", "marginal", 0.25)]


def problems() -> list[Problem]:
    """The paper's cases and the generated instances, each with its continuous-planner table."""
    instances = [load_instance(REPO / "instances" / "paper" / f"{c}.json") for c in ("case1", "case2")]
    instances += [generate_instance(*args) for args in GENERATED]
    return [Problem(build_action_table(inst, make_planner("continuous", inst)), inst.name)
            for inst in instances]


def joules(x: float) -> str:
    return "-" if math.isnan(x) else f"{x:.1f}"


def gap(x: float, best: float) -> str:
    return "-" if math.isnan(x) else f"{100 * (x - best) / best:.1f}%"


def yes(flag: bool) -> str:
    return "yes" if flag else "no"


def instance_table(problem_list: list[Problem], reports: dict) -> list[str]:
    """Sizes, acceptable plans and the optimum of each instance."""
    lines = ["| instance | N x M, m_max | actions | joint actions | acceptable | well-ordered "
             "| optimum (J) | dearest acceptable (J) | cheapest J per sensor / max P |",
             "|---|---|---|---|---|---|---|---|---|"]
    for p in problem_list:
        r = reports[(p.name, READINGS[0][0])]
        per_sensor = (p.energy_j[:, 1:] / p.table.sizes[1:]).min()   # row 0 is the empty action
        lines.append(
            f"| {p.name} | {r['robots']} x {r['sensors']}, {r['m_max']} | {r['actions']} "
            f"| {r['joint_actions']:,} | {r['acceptable']:,} | {r['well_ordered']:,} "
            f"| {joules(r['best_acceptable_j'])} | {joules(r['worst_acceptable_j'])} "
            f"| {per_sensor / p.energy_j.max():.4f} |")
    return lines


def reading_table(problem_list: list[Problem], reports: dict, label: str) -> list[str]:
    """Equilibria and potential checks of one utility reading, one row per instance."""
    lines = ["| instance | pure NE | acceptable NE | optimum is NE | acceptable NE: best / worst (gap) "
             "| max-phi NE: energy, acceptable | phi exact (max violation) | better-reply cycle "
             "| phi ordinal | analysis (s) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for p in problem_list:
        r = reports[(p.name, label)]
        top, ex, od = r["max_potential_ne"], r["exact"], r["ordinal"]
        cycle = (f"yes: {len(od.cycle)} moves; {od.n_on_cycles:,} joint actions on cycles"
                 if od.cycle else "none")
        lines.append(
            f"| {p.name} | {r['pure_ne']:,} | {r['acceptable_ne']:,} of {r['acceptable']:,} "
            f"| {yes(r['optimum_is_ne'])} "
            f"| {joules(r['best_acceptable_ne_j'])} / {joules(r['worst_acceptable_ne_j'])} "
            f"({gap(r['worst_acceptable_ne_j'], r['best_acceptable_j'])}) "
            f"| {joules(top['energy_j'])}, {yes(top['acceptable'])} "
            f"| {yes(ex.is_exact)} ({ex.max_violation:.3g}) | {cycle} "
            f"| {yes(od.phi_is_ordinal)} | {r['seconds']:.2f} |")
    return lines


def examples(problem: Problem, reports: dict) -> list[str]:
    """The counterexamples found for the paper's utilities on one instance."""
    out = [f"Counterexamples on {problem.name}:", ""]
    for label in ("paper (literal)", "paper-gated"):
        r = reports[(problem.name, label)]
        if r["exact"].counterexample is not None:
            out.append(f"- {label}, not exact: {r['exact'].counterexample.describe(problem)}")
        if r["ordinal"].phi_counterexample is not None:
            out.append(f"- {label}, phi not ordinal: {r['ordinal'].phi_counterexample.describe(problem)}")
        if r["ordinal"].cycle is not None:
            out.append(f"- {label}, an improvement cycle ({len(r['ordinal'].cycle)} moves, each strictly "
                       f"improving its mover):")
            out.extend(f"  {k + 1}. {step.describe(problem)}" for k, step in enumerate(r["ordinal"].cycle))
    return out


def main(argv=None) -> None:
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args(argv)
    problem_list = problems()
    reports = {}
    for p in problem_list:
        for label, utility, fraction in READINGS:
            t0 = time.perf_counter()
            r = equilibrium_report(p, utility, fraction * float(p.energy_j.max()))
            r["seconds"] = time.perf_counter() - t0
            reports[(p.name, label)] = r
    print("### Instances", "", *instance_table(problem_list, reports), "", sep="\n")
    for label, _, _ in READINGS:
        print(f"### {label}", "", *reading_table(problem_list, reports, label), "", sep="\n")
    print("### Examples", "", *examples(problem_list[0], reports), "", sep="\n")
    idle = [p.name for p in problem_list
            if Game(p, "marginal", 0.25 * float(p.energy_j.max())).is_nash([0] * p.n_robots)]
    print(f"All-idle plan an NE of the marginal game with C = 0.25 max P on: {', '.join(idle) or 'none'}.")


if __name__ == "__main__":
    main()
