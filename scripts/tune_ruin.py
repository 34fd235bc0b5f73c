"""Choose coalition-rr's annealing temperatures and run length on some library families and report on the others.

Usage: ``python scripts/tune_ruin.py [--budget 10] [--seeds 3] [--quick] > docs/ruin-tuning.md`` (the
temperatures, one run) and ``python scripts/tune_ruin.py --runs [...] > docs/ruin-runs.md`` (the seconds
per sensor of one of the independent runs the clock could be split into equally; measured, the split
did not beat one run on the test families, and the default runs on the time left instead), and
``python scripts/tune_ruin.py --removal [...] > docs/ruin-removal.md`` (the removal sizes ``ruin_q`` and
the ruin stage's share of the time), and ``python scripts/tune_ruin.py --costs [...] > docs/ruin-costs.md``
(what the stage prices tours with, ``ruin_costs``, and how many robots its recreate offers a sensor to,
``ruin_granular``, on the library's instances of 80-250 sensors: :data:`COST_SIZES`), and
``python scripts/tune_ruin.py --stages [...] > docs/ruin-stages.md`` (the share of each chain on the
bounds alone before the turn surcharges take over, ``ruin_turns_from``; the test families are
:data:`TEST` and :data:`STAGE_TEST_MORE`), and ``python scripts/tune_ruin.py --race [...] > docs/ruin-race.md``
(how many chains are raced to a share of their schedule before the cheapest goes on, ``ruin_race``; the
same families as ``--stages``), and ``python scripts/tune_ruin.py --budgets [...] > docs/ruin-budgets.md``
(how the chains price battery budgets, ``ruin_budgets``: chosen on the ``budget`` family, reported on ``mule``),
and ``python scripts/tune_ruin.py --steps [...] > docs/ruin-steps.md`` (the cap on a chain's steps per sensor,
``ruin_steps``, past which a run ends and leaves the time to the next: the same families as ``--stages``),
and ``python scripts/tune_ruin.py --strings [...] > docs/ruin-strings.md`` (what a step removes, ``ruin_removal``:
the seed's nearest sensors, SISR's strings or a mix of the two; the same families as ``--stages``),
and ``python scripts/tune_ruin.py --recreate [...] > docs/ruin-recreate.md`` (how a step puts the sensors back,
``ruin_recreate``: greedy insertions in a random order, regret-2 or a mix; the same families as ``--stages``).

The split is fixed here, before any measurement: the temperatures are chosen on the
**training families** (:data:`TRAIN`) and the chosen setting is then reported on the
**test families** (:data:`TEST`), which took no part in the choice. Every run is
``coalition-rr`` on a cold route oracle (``continuous`` planner) under the budget, one
seed at a time, on the library's instances of :data:`SIZES` sensors; a run's gap is its
exact energy against the instance's best-known value in ``instances/lib/references.csv``.
The setting with the lowest median gap over the training runs wins (ties: the lower
worst gap). The old defaults (four chains of a fixed length, half the time) are reported
beside it on both splits.
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mes_bench.bench.cell import warm_oracle  # noqa: E402
from mes_bench.library import reference_cases  # noqa: E402
from mes_bench.paths import make_planner  # noqa: E402
from mes_bench.problem import Problem  # noqa: E402
from mes_bench.provenance import git_commit, now_utc  # noqa: E402
from mes_bench.registry import get_solver  # noqa: E402
from mes_bench.routes import RouteOracle  # noqa: E402
from mes_bench.routes.budgets import OVER_WEIGHT  # noqa: E402
from mes_bench.solvers import _ruin  # noqa: E402
from mes_bench.solving.contract import Budget  # noqa: E402

TRAIN = ("clustered", "uniform", "heavy", "light")
TEST = ("depot", "ring", "tight", "long")
SIZES = (160, 250)
#: the grid: first and last temperature, in units of the instance's mean single-sensor tour bound
T0 = (0.4, 0.8, 1.6)
T1 = (0.002, 0.008)
#: what is not tuned: one chain stretched over 0.8 of the time (measured beside the grid: the longer
#: chain beats the best of several short ones at equal steps)
FIXED = {"ruin_chains": 1, "ruin_share": 0.8, "ruin_fill": True, "ruin_steps": 20000, "ruin_runs": 1}
#: ``--runs``: seconds per sensor of one run (``None``: one run, the clock not split), the temperatures
#: at their defaults
RUN_S = (None, 1 / 40, 1 / 60, 1 / 80, 1 / 120, 1 / 160)
#: ``--removal``: how many sensors a ruin removes (``ruin_q``, drawn from the range) and the share of the time
#: the ruin stage takes (``ruin_share``), every other option at its default
Q = ((3, 10), (5, 15), (8, 25))
SHARE = (0.6, 0.8, 0.95)
#: ``--costs``: the ruin stage's tour costs (the bounds, or the bounds with turn surcharges) and the granular
#: recreate's nearest sensors as multiples of ``m_max`` (0: every robot), on instances of 80-250 sensors
COSTS = ("bounds", "turns")
GRANULAR_TOURS = (0, 2, 4)
COST_SIZES = (80, 250)
#: ``--stages``: ``ruin_costs = turns`` from these shares of each chain's schedule on (the bounds alone before
#: them; the default first: the bounds alone, ``None``, lost on both splits at e7e68b5, docs/ruin-stages.md);
#: tested on :data:`TEST` and these families too (battery budgets, which took no part in any choice of the
#: ruin stage)
TURNS_FROM = (0.75, 0.0, 0.5)
STAGE_TEST_MORE = ("budget", "mule")
#: ``--race``: chains raced in each chain's place (``ruin_race``; 1: no race), each for ``RACE_AT`` of its
#: schedule before the one with the cheapest plan goes on, on :data:`COST_SIZES`; tested on the families of
#: ``--stages``
RACE = (1, 2, 3)
RACE_AT = 0.3
#: ``--steps``: the cap on a chain's steps per sensor (first the default it was chosen against)
STEPS = (2000, 1000, 500)
#: ``--strings``: what a ruin step removes (first the default it was chosen against)
REMOVALS = ("radial", "strings", "mixed")
#: ``--recreate``: how a ruin step puts the sensors back (first the default it was chosen against)
RECREATES = ("greedy", "regret", "mixed")
#: ``--budgets``: how the chains price battery budgets, chosen on :data:`BUDGET_TRAIN`, reported on
#: :data:`BUDGET_TEST` (the library's only families with budgets)
BUDGETS = ("charge", "soft")
BUDGET_TRAIN = ("budget",)
BUDGET_TEST = ("mule",)
OLD = {"ruin_chains": 4, "ruin_share": 0.5, "ruin_fill": False, "ruin_steps": 400, "ruin_t0": 0.4, "ruin_t1": 0.008}


def instances(families, lib: Path, sizes=SIZES):
    return [(inst, float(ref["best_known_j"]))
            for _, inst, ref in reference_cases(lib, min_sensors=sizes[0], max_sensors=sizes[1], families=families)]


def run(inst, options: dict, seed: int, budget: float) -> tuple[float, float]:
    oracle = RouteOracle(inst, make_planner("continuous", inst))
    warm_oracle(oracle)  # the planner's compiled kernels, loaded before the first timed solve
    problem = Problem(None, inst.name, oracle=oracle)
    began = time.perf_counter()
    sol = get_solver("coalition-rr", **options).solve(problem, seed=seed, budget=Budget(time_limit_s=budget))
    return float(sol.energy_j), time.perf_counter() - began


def measure(cases, options, seeds, budget):
    gaps, walls = [], []
    for inst, best in cases:
        for seed in range(seeds):
            energy, wall = run(inst, options, seed, budget)
            gaps.append(100.0 * (energy / best - 1.0))
            walls.append(wall)
            print(f"  {inst.name} seed {seed} {options}: {gaps[-1]:.2f}% in {wall:.1f} s", file=sys.stderr, flush=True)
    return np.array(gaps), np.array(walls)


def measure_runs(cases, per_sensor, seeds, budget):
    """:func:`measure` with the clock split into ``budget / (per_sensor x sensors)`` runs (at least one)."""
    gaps, walls = [], []
    for inst, best in cases:
        runs = 1 if per_sensor is None else max(1, int(budget / (per_sensor * inst.n_sensors)))
        g, w = measure([(inst, best)], {"ruin_runs": runs}, seeds, budget)
        gaps.extend(g)
        walls.extend(w)
    return np.array(gaps), np.array(walls)


def _label(per_sensor) -> str:
    return "one run" if per_sensor is None else f"1/{round(1 / per_sensor)} s per sensor"


def tune_runs(args, train, test, seeds) -> int:
    grid = RUN_S[:2] if args.quick else RUN_S
    print("# coalition-rr's runs: how long one of them is, chosen on some families, reported on the others\n")
    print(f"Written by `python scripts/tune_ruin.py --runs --budget {args.budget:g} --seeds {seeds}` at commit "
          f"`{git_commit()}`, {now_utc()}, one run at a time on a cold route oracle (`continuous` planner). "
          f"Gaps are against the best-known values of `instances/lib/references.csv`. The clock is split into "
          f"`budget / (s x sensors)` independent runs from the nearest-robot start (at least one), each its "
          f"ruin chain, exact pair descent and kicks on an equal share of the time left; the best exact plan "
          f"is kept. The temperatures are the defaults (`docs/ruin-tuning.md`).\n")
    print(f"- training families: {', '.join(TRAIN)} ({', '.join(i.name for i, _ in train)})")
    print(f"- test families: {', '.join(TEST)} ({', '.join(i.name for i, _ in test)})")
    print(f"- grid: s in {', '.join(_label(x) for x in grid)}\n")
    table("Training", "seconds per sensor of a run")
    scores = []
    for k, per in enumerate(grid):
        gaps, walls = measure_runs(train, per, seeds, args.budget)
        scores.append(((float(np.median(gaps)), float(gaps.max())), k))
        print(row(_label(per), gaps, walls), flush=True)
    chosen = grid[min(scores)[1]]
    print(f"\nChosen: {_label(chosen)} (lowest median training gap; ties: the lower worst gap).\n")
    table(HELD_OUT, "seconds per sensor of a run")
    for per in dict.fromkeys((chosen, None)):
        gaps, walls = measure_runs(test, per, seeds, args.budget)
        print(row(("chosen: " if per == chosen else "") + _label(per), gaps, walls), flush=True)
    return 0


def tune_removal(args, train, test, seeds) -> int:
    grid = list(itertools.product(Q, SHARE))[:1 if args.quick else None]
    ruin = get_solver("coalition-rr").params.ruin
    current = (tuple(ruin.q), float(ruin.share))
    print("# coalition-rr's removal sizes and ruin share: chosen on some families, reported on the others\n")
    print(f"Written by `python scripts/tune_ruin.py --removal --budget {args.budget:g} --seeds {seeds}` at commit "
          f"`{git_commit()}`, {now_utc()}, one run at a time on a cold route oracle (`continuous` planner). "
          f"Gaps are against the best-known values of `instances/lib/references.csv`. Every other option is "
          f"`coalition-rr`'s default (temperatures: `docs/ruin-tuning.md`; runs on the time left).\n")
    print(f"- training families: {', '.join(TRAIN)} ({', '.join(i.name for i, _ in train)})")
    print(f"- test families: {', '.join(TEST)} ({', '.join(i.name for i, _ in test)})")
    print(f"- grid: `ruin_q` in {[list(q) for q in Q]}, `ruin_share` in {list(SHARE)}; the defaults before: "
          f"`ruin_q = {list(current[0])}`, `ruin_share = {current[1]:g}`\n")
    table("Training")
    scores = []
    for q, share in grid:
        gaps, walls = measure(train, {"ruin_q": q, "ruin_share": share}, seeds, args.budget)
        scores.append(((float(np.median(gaps)), float(gaps.max())), (q, share)))
        print(row(f"q {q[0]}-{q[1]}, share {share:g}" + (" (the defaults)" if (q, share) == current else ""),
                  gaps, walls), flush=True)
    (_, (q, share)) = min(scores)
    print(f"\nChosen: `ruin_q = {list(q)}`, `ruin_share = {share:g}` (lowest median training gap; ties: the lower "
          f"worst gap).\n")
    table(HELD_OUT)
    rows = [(f"chosen (q {q[0]}-{q[1]}, share {share:g})", (q, share))]
    if (q, share) != current:
        rows.append((f"the defaults before (q {current[0][0]}-{current[0][1]}, share {current[1]:g})", current))
    for label, setting in rows:
        gaps, walls = measure(test, {"ruin_q": setting[0], "ruin_share": setting[1]}, seeds, args.budget)
        print(row(label, gaps, walls), flush=True)
    return 0


def measure_costs(cases, costs, tours, seeds, budget):
    """:func:`measure` with ``ruin_costs = costs`` and ``ruin_granular = tours x m_max`` of each instance."""
    gaps, walls = [], []
    for inst, best in cases:
        g, w = measure([(inst, best)], {"ruin_costs": costs, "ruin_granular": tours * inst.m_max}, seeds, budget)
        gaps.extend(g)
        walls.extend(w)
    return np.array(gaps), np.array(walls)


def _costs_label(costs, tours) -> str:
    return f"{costs}, " + ("every robot" if tours == 0 else f"granular {tours} x m_max")


def tune_costs(args, lib, seeds) -> int:
    grid = list(itertools.product(COSTS, GRANULAR_TOURS))[:1 if args.quick else None]
    train, test = instances(TRAIN, lib, COST_SIZES), instances(TEST, lib, COST_SIZES)
    before = ("bounds", 0)
    print("# coalition-rr's ruin costs and granular recreate: chosen on some families, reported on the others\n")
    print(f"Written by `python scripts/tune_ruin.py --costs --budget {args.budget:g} --seeds {seeds}` at commit "
          f"`{git_commit()}`, {now_utc()}, one run at a time on a cold route oracle (`continuous` planner). "
          f"Gaps are against the best-known values of `instances/lib/references.csv`. Every other option is "
          f"`coalition-rr`'s default. `ruin_costs`: `bounds` prices a tour by its pair bounds, `turns` adds the "
          f"turn surcharges (`mes_bench/routes/turns.py`); `ruin_granular`: a removed sensor is offered to the "
          f"robots owning one of its `g` nearest sensors and those of its `ceil(g / m_max)` nearest homes "
          f"(0: to every robot).\n")
    print(f"- training families: {', '.join(TRAIN)} ({', '.join(i.name for i, _ in train)})")
    print(f"- test families: {', '.join(TEST)} ({', '.join(i.name for i, _ in test)})")
    print(f"- grid: `ruin_costs` in {list(COSTS)}, `ruin_granular` in {list(GRANULAR_TOURS)} x m_max; before: "
          f"{_costs_label(*before)}\n")
    table("Training")
    scores = []
    for costs, tours in grid:
        gaps, walls = measure_costs(train, costs, tours, seeds, args.budget)
        scores.append(((float(np.median(gaps)), float(gaps.max())), (costs, tours)))
        print(row(_costs_label(costs, tours) + (" (before)" if (costs, tours) == before else ""), gaps, walls),
              flush=True)
    (_, chosen) = min(scores)
    print(f"\nChosen: {_costs_label(*chosen)} (lowest median training gap; ties: the lower worst gap).\n")
    table(HELD_OUT)
    for setting in dict.fromkeys((chosen, before)):
        gaps, walls = measure_costs(test, *setting, seeds, args.budget)
        print(row(("chosen: " if setting == chosen else "before: ") + _costs_label(*setting), gaps, walls), flush=True)
    return 0


def _stage_options(share) -> dict:
    return {"ruin_costs": "bounds"} if share is None else {"ruin_costs": "turns", "ruin_turns_from": share}


def _stage_label(share) -> str:
    if share is None:
        return "the bounds alone"
    return "the turn surcharges throughout" if share == 0 else f"the bounds, then the turn surcharges from {share:g}"


def tune_stages(args, lib, seeds) -> int:
    grid = list(TURNS_FROM)[:1 if args.quick else None]
    train = instances(TRAIN, lib, COST_SIZES)
    test = instances(TEST + STAGE_TEST_MORE, lib, COST_SIZES)
    before = get_solver("coalition-rr").options
    before = None if before["ruin_costs"] == "bounds" else float(before["ruin_turns_from"])
    print("# coalition-rr's ruin stages: the bounds, then the turn surcharges; chosen on some families, "
          "reported on the others\n")
    print(f"Written by `python scripts/tune_ruin.py --stages --budget {args.budget:g} --seeds {seeds}` at commit "
          f"`{git_commit()}`, {now_utc()}, one run at a time on a cold route oracle (`continuous` planner). "
          f"Gaps are against the best-known values of `instances/lib/references.csv`. Every other option is "
          f"`coalition-rr`'s default. The bounds price a step fast and the turn surcharges "
          f"(`mes_bench/routes/turns.py`) price it nearer the exact energy at about 1.7 times the time: "
          f"`ruin_turns_from` is the share of each chain's schedule on the bounds alone before the surcharges "
          f"take over (`ruin_costs = turns`).\n")
    print(f"- training families: {', '.join(TRAIN)} ({', '.join(i.name for i, _ in train)})")
    print(f"- test families: {', '.join(TEST + STAGE_TEST_MORE)} ({', '.join(i.name for i, _ in test)})")
    print(f"- grid: {', '.join(_stage_label(x) for x in grid)}; before: {_stage_label(before)}\n")
    return choose_and_test(grid, before, _stage_label, _stage_options, train, test, seeds, args.budget)


def choose_and_test(grid, before, label, options, train, test, seeds, budget) -> int:
    """The training table over ``grid`` (``options(x)`` the solver's options of a grid point, ``label(x)`` its
    name), the choice (the lowest median training gap; ties: the lower worst gap), then the chosen point
    and ``before`` on the test families, with a per-instance table."""
    table("Training")
    scores = []
    for k, x in enumerate(grid):
        gaps, walls = measure(train, options(x), seeds, budget)
        scores.append(((float(np.median(gaps)), float(gaps.max())), k))
        print(row(label(x) + (" (before)" if x == before else ""), gaps, walls), flush=True)
    chosen = grid[min(scores)[1]]
    print(f"\nChosen: {label(chosen)} (lowest median training gap; ties: the lower worst gap).\n")
    table(HELD_OUT)
    per = {}
    for x in dict.fromkeys((chosen, before)):
        gaps, walls = measure(test, options(x), seeds, budget)
        per[x] = np.median(gaps.reshape(len(test), seeds), axis=1)
        print(row(("chosen: " if x == chosen else "before: ") + label(x), gaps, walls), flush=True)
    print("\n### Per test instance (median gap over seeds)\n")
    print("| instance | " + " | ".join(label(x) for x in per) + " |")
    print("|---|" + "---|" * len(per))
    for k, (inst, _) in enumerate(test):
        print(f"| {inst.name} | " + " | ".join(f"{v[k]:.2f}%" for v in per.values()) + " |")
    return 0


def one_option(args, lib, seeds, *, flag: str, option: str, title: str, what: str, grid, label, options=None,
               train_fams=TRAIN, test_fams=TEST + STAGE_TEST_MORE) -> int:
    """A report choosing one of coalition-rr's options (``option``, over ``grid``) on ``train_fams`` and reporting it
    on ``test_fams`` at :data:`COST_SIZES`: the header (``title``, the command of ``flag``, ``what`` the setting
    means), then :func:`choose_and_test`; ``options(x)``: the solver's options of a grid point (``{option: x}``)."""
    grid = list(grid)[:1 if args.quick else None]
    train = instances(train_fams, lib, COST_SIZES)
    test = instances(test_fams, lib, COST_SIZES)
    before = get_solver("coalition-rr").options[option]
    split = "one family, reported on the other" if len(train_fams) == len(test_fams) == 1 else \
        "some families, reported on the others"
    print(f"# coalition-rr's {title}: chosen on {split}\n")
    print(f"Written by `python scripts/tune_ruin.py {flag} --budget {args.budget:g} --seeds {seeds}` at commit "
          f"`{git_commit()}`, {now_utc()}, one run at a time on a cold route oracle (`continuous` planner). "
          f"Gaps are against the best-known values of `instances/lib/references.csv`. Every other option is "
          f"`coalition-rr`'s default. {what}\n")
    print(f"- training {'family' if len(train_fams) == 1 else 'families'}: {', '.join(train_fams)} "
          f"({', '.join(i.name for i, _ in train)})")
    print(f"- test {'family' if len(test_fams) == 1 else 'families'}: {', '.join(test_fams)} "
          f"({', '.join(i.name for i, _ in test)})")
    print(f"- grid: {', '.join(label(k) for k in grid)}; before: {label(before)}\n")
    return choose_and_test(grid, before, label, options or (lambda x: {option: x}), train, test, seeds, args.budget)


def tune_race(args, lib, seeds) -> int:
    return one_option(
        args, lib, seeds, flag="--race", option="ruin_race", title="raced chains", grid=RACE,
        label=lambda k: "one chain" if k == 1 else f"{k} chains raced to {RACE_AT:g} of the schedule",
        options=lambda race: {"ruin_race": race, "ruin_race_at": RACE_AT},
        what=f"`ruin_race = k`: each chain's place is taken by `k` chains from the start, each run to "
             f"`ruin_race_at = {RACE_AT:g}` of its schedule, and the one with the cheapest plan goes on to the end "
             f"(the `k` schedules stretched together over the chain's time).")


def tune_steps(args, lib, seeds) -> int:
    return one_option(
        args, lib, seeds, flag="--steps", option="ruin_steps", title="chain length", grid=STEPS,
        label=lambda steps: f"at most {steps:,} steps a sensor",
        what="`ruin_steps = s`: a chain stretches its schedule over its share of the clock but takes at most `s` x "
             "(sensors) steps; a run whose chain ends early leaves the time to another run from the nearest start "
             "(`ruin_runs = auto`).")


def tune_strings(args, lib, seeds) -> int:
    return one_option(
        args, lib, seeds, flag="--strings", option="ruin_removal", title="ruin, the seed's nearest sensors or strings",
        grid=REMOVALS,
        label=lambda kind: {"radial": "radial: the seed and its nearest sensors", "strings": "strings (SISR)",
                            "mixed": "mixed: strings on half of the steps"}[kind],
        what=f"`ruin_removal = radial`: a step removes a seed sensor and its nearest, `q` in `ruin_q`; `strings`: "
             f"Christiaens and Vanden Berghe (2020)'s string removal, up to `4 c / (1 + l) - 1` tours near the seed "
             f"each losing a string of at most `l` sensors (`c` the middle of `ruin_q`, `l` the mean tour's sensors, "
             f"at most {_ruin.SISR_LMAX}) through a sensor of theirs; `mixed`: each step draws one of the two, "
             f"strings with probability 1/2.")


def tune_recreate(args, lib, seeds) -> int:
    return one_option(
        args, lib, seeds, flag="--recreate", option="ruin_recreate", title="recreate, greedy or regret",
        grid=RECREATES,
        label=lambda kind: {"greedy": "greedy: a random order, each to its cheapest insertion",
                            "regret": "regret-2", "mixed": "mixed: regret-2 on half of the steps"}[kind],
        what="`ruin_recreate = greedy`: the removed sensors go back in a random order, each to its cheapest "
             "insertion among the robots it is offered; `regret`: regret-2 (Potvin and Rousseau 1993; Ropke and "
             "Pisinger 2006), the sensor whose second-cheapest robot costs most above its cheapest goes first "
             "(fewer than two robots with room: first); `mixed`: each step draws one of the two, regret with "
             "probability 1/2.")


def tune_budgets(args, lib, seeds) -> int:
    return one_option(
        args, lib, seeds, flag="--budgets", option="ruin_budgets", title="budgets in the ruin chains", grid=BUDGETS,
        label=lambda kind: {"charge": "a fixed charge and weight (Penalty)",
                            "soft": "soft: an adaptive weight, best within"}[kind],
        train_fams=BUDGET_TRAIN, test_fams=BUDGET_TEST,
        what=f"`ruin_budgets = charge`: a tour over its (scaled) budget costs its bound plus a fixed charge plus "
             f"{OVER_WEIGHT:g} per joule over; `soft`: no charge, a weight per joule over (first "
             f"{_ruin.SOFT_WEIGHT:g}) that rises 1.2x after a chunk of steps of which fewer than "
             f"{100 * _ruin.SOFT_TARGET:g}% ended within every budget and falls 0.85x otherwise (Vidal et al. "
             f"2012's HGS), and only plans within every budget become the best.")


#: the heading of every report's second table
HELD_OUT = "Test (families that took no part in the choice)"


def table(title: str, first: str = "setting") -> None:
    """A section's heading and its table's header: one row per setting (:func:`row`)."""
    print(f"## {title}\n")
    print(f"| {first} | median gap | worst gap | median wall (s) |")
    print("|---|---|---|---|")


def row(label, gaps, walls):
    return f"| {label} | {np.median(gaps):.2f}% | {gaps.max():.2f}% | {np.median(walls):.1f} |"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budget", type=float, default=10.0, help="time limit per run, s (default 10)")
    ap.add_argument("--seeds", type=int, default=3, help="seeds per instance (default 3)")
    ap.add_argument("--quick", action="store_true", help="one seed and the first grid point only (a smoke run)")
    ap.add_argument("--runs", action="store_true", help="tune the length of a run of an equal split instead")
    ap.add_argument("--removal", action="store_true", help="tune the removal sizes and the ruin share instead")
    ap.add_argument("--costs", action="store_true", help="tune the ruin costs and the granular recreate instead")
    ap.add_argument("--stages", action="store_true", help="tune when the turn surcharges take over instead")
    ap.add_argument("--race", action="store_true", help="tune how many chains are raced instead")
    ap.add_argument("--budgets", action="store_true", help="tune how the chains price battery budgets instead")
    ap.add_argument("--steps", action="store_true", help="tune the cap on a chain's steps per sensor instead")
    ap.add_argument("--strings", action="store_true", help="tune what a ruin step removes instead")
    ap.add_argument("--recreate", action="store_true", help="tune how a ruin step puts the sensors back instead")
    args = ap.parse_args(argv)
    lib = ROOT / "instances" / "lib"
    seeds = 1 if args.quick else args.seeds
    grid = list(itertools.product(T0, T1))[:1 if args.quick else None]
    get_solver("coalition-rr").warmup()
    train, test = instances(TRAIN, lib), instances(TEST, lib)
    if args.runs:
        return tune_runs(args, train, test, seeds)
    if args.removal:
        return tune_removal(args, train, test, seeds)
    for flag, tune in (("costs", tune_costs), ("stages", tune_stages), ("race", tune_race),
                       ("budgets", tune_budgets), ("steps", tune_steps), ("strings", tune_strings),
                       ("recreate", tune_recreate)):
        if getattr(args, flag):  # the reports over the library's instances of COST_SIZES
            return tune(args, lib, seeds)
    print("# coalition-rr's temperatures: chosen on some families, reported on the others\n")
    print(f"Written by `python scripts/tune_ruin.py --budget {args.budget:g} --seeds {seeds}` at commit "
          f"`{git_commit()}`, {now_utc()}, one run at a time on a cold route oracle (`continuous` planner). "
          f"Gaps are against the best-known values of `instances/lib/references.csv`.\n")
    print(f"- training families: {', '.join(TRAIN)} ({', '.join(i.name for i, _ in train)})")
    print(f"- test families: {', '.join(TEST)} ({', '.join(i.name for i, _ in test)})")
    print(f"- fixed: {FIXED}; grid: `ruin_t0` in {list(T0)}, `ruin_t1` in {list(T1)}\n")
    table("Training")
    scores = []
    for t0, t1 in grid:
        options = {**FIXED, "ruin_t0": t0, "ruin_t1": t1}
        gaps, walls = measure(train, options, seeds, args.budget)
        scores.append(((float(np.median(gaps)), float(gaps.max())), (t0, t1)))
        print(row(f"t0 {t0:g}, t1 {t1:g}", gaps, walls), flush=True)
    gaps, walls = measure(train, OLD, seeds, args.budget)
    print(row("old defaults (4 chains, half the time, t0 0.4, t1 0.008)", gaps, walls))
    (_, (t0, t1)) = min(scores)
    print(f"\nChosen: `ruin_t0 = {t0:g}`, `ruin_t1 = {t1:g}` (lowest median training gap).\n")
    table(HELD_OUT)
    for label, options in ((f"chosen (t0 {t0:g}, t1 {t1:g})", {**FIXED, "ruin_t0": t0, "ruin_t1": t1}),
                           ("old defaults", OLD)):
        gaps, walls = measure(test, options, seeds, args.budget)
        print(row(label, gaps, walls), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
