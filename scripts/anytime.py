"""Energy against budget on the library's medium and large instances: our heuristics and the peers at equal budgets.

Usage::

    python scripts/anytime.py [--budgets 1,3,10] [--seeds 1] [--solvers ...] [--min-sensors 80]
                              [--families ...] [--out reports/anytime] [--rows FILE.csv] [--add]

Every cell is one solver, one instance, one seed and one budget, run on a cold route oracle
(``continuous`` planner, no action table) in this process, one cell at a time. Its energy is
the oracle's exact energy of the plan returned within the budget; its gap is against the
instance's best-known value in ``instances/lib/references.csv``. A heuristic that fills its
budget (``coalition-rr``, the peers) is a different run at each budget, so the curve of a
solver is the sweep over budgets, not the trace of one run; so is a learner's (stopped by the
budget it returns its plan of that moment, or none when that plan misses a sensor). ``branch-price``'s incumbent is
also read off its own gap trace at each budget of its longest run.

The rows go to ``runs.csv`` in the output folder (``--rows`` re-renders a report from such a
file without running anything); the report (``report.md``) and its figure are written from them.
``--add`` keeps the folder's earlier rows that this run does not measure again (same instance,
solver, seed and budget) and their provenance (``measured.txt``, one line per run), so a run can
add a budget or a solver to a report without running the rest again. A cell no run measured is
left out of every median and of the contest with ``pyvrp``.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mes_bench.bench.cell import warm_oracle  # noqa: E402
from mes_bench.families import family_of  # noqa: E402
from mes_bench.library import reference_cases  # noqa: E402
from mes_bench.paths import make_planner  # noqa: E402
from mes_bench.plotting.figure import solver_colour  # noqa: E402
from mes_bench.problem import Problem  # noqa: E402
from mes_bench.provenance import git_commit, machine, now_utc  # noqa: E402
from mes_bench.registry import get_solver, solver_spec  # noqa: E402
from mes_bench.routes import RouteOracle  # noqa: E402
from mes_bench.solving.contract import Budget  # noqa: E402

#: Our local search, our construction, the learners the paper names, the peers and the exact reference.
SOLVERS = ("coalition-rr", "greedy", "best-response", "fictitious-play", "geometric-fp-0.3", "geometric-fp-0.1",
           "geometric-fp-0.05", "jsfp-inertia", "pyvrp", "ortools", "branch-price")
#: Kinds that count as "ours" against the peers (the peers are heuristics too: told apart by class).
OURS_KINDS = ("local-search", "heuristic", "learner")
FIELDS = ("instance", "family", "n_sensors", "solver", "kind", "seed", "budget_s", "status", "energy_j", "wall_s",
          "gap", "source")


def cases(lib: Path, min_sensors: int, families=None):
    out = [(inst, float(ref["best_known_j"]))
           for _, inst, ref in reference_cases(lib, min_sensors=min_sensors, families=families)]
    return sorted(out, key=lambda c: (c[0].n_sensors, c[0].name))


def run_cell(inst, solver: str, seed: int, budget: float):
    problem = Problem(None, inst.name, oracle=RouteOracle(inst, make_planner("continuous", inst)))
    warm_oracle(problem.oracle)  # the planner's compiled kernels, loaded before the first timed solve
    began = time.perf_counter()
    sol = get_solver(solver).solve(problem, seed=seed, budget=Budget(time_limit_s=budget))
    wall = time.perf_counter() - began
    energy = float(sol.energy_j) if sol.has_plan and sol.acceptable else math.nan
    return sol, energy, wall


def measure(args) -> list[dict]:
    lib = ROOT / "instances" / "lib"
    budgets = sorted(args.budgets)
    rows = []
    for name in args.solvers:
        solver_spec(name).cls.warmup()
    for inst, best in cases(lib, args.min_sensors, args.families):
        for solver in args.solvers:
            kind = solver_spec(solver).kind
            seeds = 1 if get_solver(solver).is_deterministic() else args.seeds
            for seed in range(seeds):
                for budget in budgets:
                    sol, energy, wall = run_cell(inst, solver, seed, budget)
                    base = {"instance": inst.name, "family": family_of(inst.name), "n_sensors": inst.n_sensors,
                            "solver": solver, "kind": kind, "seed": seed}
                    rows.append({**base, "budget_s": budget, "status": sol.status, "energy_j": energy,
                                 "wall_s": wall, "gap": energy / best - 1.0, "source": "run"})
                    print(f"{inst.name} {solver} seed {seed} {budget:g} s: {sol.status} "
                          f"{100 * (energy / best - 1):.2f}% in {wall:.1f} s", file=sys.stderr, flush=True)
                    if solver == "branch-price" and budget == budgets[-1]:
                        trace = sol.info.get("gap_trace") or []
                        for b in budgets[:-1]:
                            seen = [inc for t, inc, _ in trace if t <= b and inc is not None]
                            e = float(seen[-1]) if seen else math.nan
                            rows.append({**base, "solver": "branch-price (trace)", "budget_s": b, "status": "trace",
                                         "energy_j": e, "wall_s": b, "gap": e / best - 1.0, "source": "trace"})
    return rows


def write_rows(rows, path: Path) -> None:
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=FIELDS)
        w.writeheader()
        for r in rows:
            w.writerow({k: r[k] for k in FIELDS})


def read_rows(path: Path) -> list[dict]:
    with open(path, newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        for k in ("n_sensors", "seed"):
            r[k] = int(r[k])
        for k in ("budget_s", "energy_j", "wall_s", "gap"):
            r[k] = float(r[k])
    return rows


def is_peer(name: str) -> bool:
    """Whether ``name`` is one of the practitioners' tools (a :class:`PeerSolver`), not ours."""
    from mes_bench.solvers._peers import PeerSolver

    try:
        return issubclass(solver_spec(name).cls, PeerSolver)
    except (KeyError, ValueError):
        return False


def _pct(x: float) -> str:
    return "-" if not math.isfinite(x) else f"{100 * x:.2f}%"


def _rank(solver: str) -> tuple[int, bool]:
    """A solver's place in the report: the order of :data:`SOLVERS` (a derived row such as
    ``branch-price (trace)`` after its solver), whatever order a run added the rows in."""
    base = solver.split(" (")[0]
    return (SOLVERS.index(base) if base in SOLVERS else len(SOLVERS), base != solver)


def report(rows, out: Path, header: str) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    budgets = sorted({r["budget_s"] for r in rows if r["source"] == "run"})
    rows = sorted(rows, key=lambda r: _rank(r["solver"]))  # stable: each solver's rows keep their order
    solvers = list(dict.fromkeys(r["solver"] for r in rows))
    instances = list(dict.fromkeys(r["instance"] for r in rows))
    gap = {}
    for r in rows:
        gap.setdefault((r["solver"], r["instance"], r["budget_s"]), []).append(r["gap"])

    def med(s, i, b):  # median over seeds; a run without a plan counts as no plan (inf)
        g = [x if math.isfinite(x) else math.inf for x in gap.get((s, i, b), [])]
        return float(np.median(g)) if g else math.nan

    lines = [f"# Energy against budget: heuristics, learners and peers at equal budgets\n", header, ""]
    lines.append("![median gap against budget](figures/gap_vs_budget.png)\n")
    lines.append("Each solver's median over instances of its gap E / best-known - 1 (each instance's gap the median "
                 "over seeds, exact energies from the route oracle) against the budget (log scale); an instance "
                 "where it returned no plan is left out of its median (the table below counts them). A solver has "
                 "one colour in every figure.\n")
    lines.append("## Median and worst gap over instances, by budget\n")
    lines.append("Each instance's gap is its median over seeds; `no plan` counts the instances where the "
                 "solver returned none within the budget.\n")
    lines.append("| solver | kind | " + " | ".join(f"{b:g} s, E / best-known - 1: median / worst / no plan" for b in budgets) + " |")
    lines.append("|---|---|" + "---|" * len(budgets))
    kinds = {r["solver"]: r["kind"] for r in rows}
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for s in solvers:
        cells = []
        ys = []
        for b in budgets:
            g = np.array([med(s, i, b) for i in instances])
            g = g[~np.isnan(g)]
            finite = g[np.isfinite(g)]
            none = int(np.sum(~np.isfinite(g)))
            cells.append(f"{_pct(float(np.median(finite))) if finite.size else '-'} / "
                         f"{_pct(float(finite.max())) if finite.size else '-'} / {none}")
            ys.append(100 * float(np.median(finite)) if finite.size else np.nan)
        lines.append(f"| `{s}` | {kinds[s]} | " + " | ".join(cells) + " |")
        ax.plot(budgets, ys, marker="o", label=s, color=solver_colour(s))
    ax.set_xscale("log")
    ax.set_xlabel("budget (s)")
    ax.set_ylabel("median gap to best-known (%)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out / "figures" / "gap_vs_budget.png", dpi=120)
    plt.close(fig)

    lines.append("\n## Time to within 1% and 2%\n")
    lines.append("The smallest budget of the sweep at which the instance's median gap is within the "
                 "threshold; `> X s` where some instance never is, X the least of those instances' largest "
                 "measured budgets (a budget not measured on an instance is no evidence either way); median "
                 "and worst over instances.\n")
    lines.append("| solver | within 1% of best-known: median / worst | within 2% of best-known: median / worst |")
    lines.append("|---|---|---|")
    for s in solvers:
        cells = []
        for thr in (0.01, 0.02):
            reach, tried = [], []
            for i in instances:
                measured = [b for b in budgets if not math.isnan(med(s, i, b))]
                if not measured:
                    continue
                ok = [b for b in measured if med(s, i, b) <= thr]
                reach.append(min(ok) if ok else math.inf)
                if not ok:
                    tried.append(max(measured))
            if not reach:
                cells.append("- / -")
                continue
            reach = np.array(reach)
            m, w = float(np.median(reach)), float(reach.max())
            cells.append(f"{m:g} s / {w:g} s".replace("inf s", f"> {min(tried, default=0):g} s"))
        lines.append(f"| `{s}` | " + " | ".join(cells) + " |")

    families = list(dict.fromkeys(r["family"] for r in rows))
    fam_of = {r["instance"]: r["family"] for r in rows}
    if len(families) > 1:
        lines.append("\n## By family\n")
        lines.append("Median / worst over the family's instances of each instance's median gap over seeds "
                     "(`-`: no plan on any).\n")
        lines.append("| family | solver (cells: E / best-known - 1) | " + " | ".join(f"{b:g} s" for b in budgets) + " |")
        lines.append("|---|---|" + "---|" * len(budgets))
        for f in families:
            members = [i for i in instances if fam_of[i] == f]
            for s in solvers:
                cells = []
                for b in budgets:
                    g = np.array([med(s, i, b) for i in members])
                    g = g[np.isfinite(g)]
                    cells.append(f"{_pct(float(np.median(g)))} / {_pct(float(g.max()))}" if g.size else "-")
                lines.append(f"| {f} | `{s}` | " + " | ".join(cells) + " |")

    ours = [s for s in solvers if kinds[s] in OURS_KINDS and not is_peer(s)]
    if "pyvrp" in solvers and ours:
        lines.append("\n## Our best heuristic against `pyvrp` at equal budgets\n")
        lines.append(f"Per instance, the best of {', '.join(f'`{s}` ({kinds[s]})' for s in ours)} (each its "
                     "median over seeds) against `pyvrp`'s (median over seeds), at each budget; a tie within "
                     "0.01% counts for neither.\n")
        lines.append("| budget | ours better | pyvrp better | ties | ours better, share |")
        lines.append("|---|---|---|---|---|")
        for b in budgets:
            win = lose = tie = 0
            for i in instances:
                measured = [med(s, i, b) for s in ours]
                measured = [x for x in measured if not math.isnan(x)]
                p = med("pyvrp", i, b)
                if not measured or math.isnan(p):  # a cell no run measured: no contest
                    continue
                o = min(measured)
                if abs(o - p) <= 1e-4 or (math.isinf(o) and math.isinf(p)):
                    tie += 1
                elif o < p:
                    win += 1
                else:
                    lose += 1
            n = win + lose + tie
            lines.append(f"| {b:g} s | {win} | {lose} | {tie} | {win / n:.0%} |" if n else f"| {b:g} s | - | - | - | - |")

    lines.append("\n## Per instance (median over seeds)\n")
    lines.append("| instance (cells: E / best-known - 1) | " + " | ".join(f"`{s}` {b:g} s" for s in solvers for b in budgets) + " |")
    lines.append("|---|" + "---|" * (len(solvers) * len(budgets)))
    for i in instances:
        lines.append(f"| {i} | " + " | ".join(_pct(med(s, i, b)) for s in solvers for b in budgets) + " |")
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budgets", default="1,3,10", help="comma-separated seconds (default 1,3,10)")
    ap.add_argument("--seeds", type=int, default=1, help="seeds per cell of a seeded solver (default 1)")
    ap.add_argument("--solvers", default=",".join(SOLVERS), help=f"comma-separated (default {','.join(SOLVERS)})")
    ap.add_argument("--min-sensors", type=int, default=80, help="smallest instance, sensors (default 80)")
    ap.add_argument("--out", default=str(ROOT / "reports" / "anytime"), help="output folder")
    ap.add_argument("--rows", default=None, help="render the report from this runs.csv without running")
    ap.add_argument("--families", default=None, help="comma-separated library families (default: every one)")
    ap.add_argument("--add", action="store_true",
                    help="keep the output folder's rows this run does not measure again (module docstring)")
    args = ap.parse_args(argv)
    args.budgets = [float(x) for x in args.budgets.split(",")]
    args.solvers = [s.strip() for s in args.solvers.split(",") if s.strip()]
    args.families = tuple(f.strip() for f in args.families.split(",") if f.strip()) if args.families else None
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.rows:
        rows = read_rows(Path(args.rows))
        # the rows' provenance travels beside them (measured.txt, written by the run that measured them)
        measured = Path(args.rows).with_name("measured.txt")
        header = (measured.read_text(encoding="utf-8").strip() + " " if measured.exists() else "") + \
            f"Rendered from `{args.rows}` at commit `{git_commit()}`."
    else:
        began = now_utc()
        rows = measure(args)
        header = (f"Written by `python scripts/anytime.py --budgets {','.join(f'{b:g}' for b in args.budgets)} "
                  f"--seeds {args.seeds} --solvers {','.join(args.solvers)} --min-sensors {args.min_sensors}"
                  f"{' --families ' + ','.join(args.families) if args.families else ''}"
                  f"{' --add' if args.add else ''}` at commit `{git_commit()}`, {machine()}, started {began}: one "
                  f"cell at a time on a cold route oracle (`continuous` planner, no action table); gaps against the "
                  f"best-known values of `instances/lib/references.csv`; the rows are in `runs.csv`.")
        if args.add and (out / "runs.csv").exists():
            key = lambda r: (r["instance"], r["solver"], int(r["seed"]), float(r["budget_s"]))  # noqa: E731
            fresh = {key(r) for r in rows}
            rows = [r for r in read_rows(out / "runs.csv") if key(r) not in fresh] + rows
            before = out / "measured.txt"
            earlier = before.read_text(encoding="utf-8").strip() if before.exists() else ""
            header = (earlier + " " if earlier else "") + f"Added rows: {header}"
        write_rows(rows, out / "runs.csv")
        (out / "measured.txt").write_text(header + "\n", encoding="utf-8")
    print(report(rows, out, header))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
