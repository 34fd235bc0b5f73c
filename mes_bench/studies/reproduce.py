"""Reproduce the seed paper: its two cases, its figures and its claims, beside our measurements.

``mes-bench reproduce --out reports/paper`` runs, on ``instances/paper/case1.json`` and
``case2.json``:

* the enumeration of every acceptable allocation (best and worst; the worst over
  well-ordered tours too, each robot flying its cheapest ordering of its set);
* the exact models (``milp``, ``milp-full`` as the paper poses it, and ``milp-compact``
  when registered), timed over several repetitions;
* the paper's learners under each reading of its utility (``paper``, ``paper-gated``) and
  under ``marginal``, and our learners and heuristics under ``marginal``, over ``seeds``
  seeds each (one run per seed, no restarts, as the paper);

and writes ``report.md`` (tables in the shape of the paper's, the paper's own numbers beside
ours, a verdict for each claim), ``results.csv`` (one row per run) and ``figures/`` (Fig. 1
groups and Voronoi regions, Figs. 2-3 team cost against iteration, Figs. 4-5 trajectories).
Every number in the report comes from the run that wrote it.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from mes_bench.bench.cell import Prepared
from mes_bench.bench.config import RunConfig
from mes_bench.bench.results import relative_gap
from mes_bench.bench.runner import execute_cells, load_instances, prepare
from mes_bench.bench.store import clear_outputs
from mes_bench.fileio import atomic_write_text
from mes_bench.generate import generate_instance
from mes_bench.partition import split
from mes_bench.plotting.paper import cost_figure, trajectory_figure
from mes_bench.plotting.partition import partition_figure
from mes_bench.provenance import command_line, git_commit, machine, now_utc, package_versions
from mes_bench.registry import get_solver, solver_class, solver_names, solver_spec
from mes_bench.solving.contract import Budget

PAPER_LEARNERS = ["best-response", "fictitious-play", "geometric-fp-0.3", "geometric-fp-0.1",
                  "geometric-fp-0.05", "jsfp-inertia"]
OUR_LEARNERS = ["jsfp-marden", "jsfp-marden-fading", "log-linear", "cbba", "coalition-br"]
HEURISTICS = ["lp-round", "greedy"]
READINGS = ["paper", "paper-gated", "paper-global", "marginal"]
EXACT = ["milp", "milp-full", "milp-compact"]
EXACT_REPEATS = 5

#: The seed paper's own numbers (J, relative gaps), by case.
PAPER_NUMBERS = {
    "case1": {"best": 493.2, "worst": 728.7, "jsfp-inertia": (660.7, 0.253),
              "fictitious-play": (728.7, None), "geometric-fp-0.3": (728.7, None),
              "geometric-fp-0.1": (728.7, None), "geometric-fp-0.05": (728.7, None)},
    "case2": {"best": None, "worst": None, "geometric-fp-0.3": (716.4, 0.3116),
              "geometric-fp-0.1": (716.4, 0.3116), "jsfp-inertia": (633.3, 0.2212)},
}
#: Labels the paper uses.
PAPER_LABELS = {"best-response": "BR", "fictitious-play": "FP", "geometric-fp-0.3": "GFP 0.3",
                "geometric-fp-0.1": "GFP 0.1", "geometric-fp-0.05": "GFP 0.05", "jsfp-inertia": "JSFP"}


@dataclass
class CaseResult:
    name: str
    prep: Prepared
    enumeration: dict
    exact: dict                     # solver -> {"energy_j", "wall_s"}
    rows: list = field(default_factory=list)
    traces: dict = field(default_factory=dict)  # (solver, utility, seed) -> per-iteration energies
    accept: dict = field(default_factory=dict)  # (solver, utility, seed) -> per-iteration acceptability


def enumerate_allocations(problem) -> dict:
    """Best and worst acceptable joint actions, over all orderings and over well-ordered tours."""
    E = problem.energy_j
    N, n, M = problem.n_robots, problem.n_actions, problem.n_sensors
    sizes = problem.table.sizes
    masks = problem.table.masks[:, 0] if M <= 64 else None
    if masks is None or n ** N > 5_000_000:
        raise ValueError("enumeration is for the paper's small cases")
    grids = np.meshgrid(*[np.arange(n)] * N, indexing="ij")
    joint = np.stack([g.reshape(-1) for g in grids], axis=1)
    total = sizes[joint].sum(axis=1)
    cover = np.bitwise_or.reduce(masks[joint], axis=1)
    full = np.uint64((1 << M) - 1)
    acc = (total == M) & (cover == full)
    energy = E[np.arange(N)[None, :], joint].sum(axis=1)
    pr = problem.pruned
    cheapest = pr.energy_j[np.arange(N)[:, None], problem.set_id[None, :]]
    ordered = np.all(E[np.arange(N)[None, :], joint] <= cheapest[np.arange(N)[None, :], joint] * (1 + 1e-12), axis=1)
    well = acc & ordered
    best = int(np.flatnonzero(acc)[np.argmin(energy[acc])])
    worst_well = int(np.flatnonzero(well)[np.argmax(energy[well])])
    return {"acceptable": int(acc.sum()), "well_ordered": int(well.sum()),
            "best_j": float(energy[best]), "best_routes": problem.routes(joint[best]),
            "worst_j": float(energy[acc].max()), "worst_well_ordered_j": float(energy[worst_well]),
            "worst_routes": problem.routes(joint[worst_well]),
            "acceptable_energies": np.sort(energy[well])}


def time_exact(prep: Prepared, names: list[str]) -> dict:
    out = {}
    for name in names:
        solver_class(name).warmup()
        walls, sol = [], None
        for _ in range(EXACT_REPEATS):
            t0 = time.perf_counter()
            sol = get_solver(name).solve(prep.problem, seed=0, budget=Budget(time_limit_s=120))
            walls.append(time.perf_counter() - t0)
        out[name] = {"energy_j": sol.energy_j, "status": sol.status, "wall_s": float(np.median(walls))}
    return out


def _cells(seeds: list[int]) -> list[tuple[str, str, int]]:
    cells = [(name, u, s) for name in PAPER_LEARNERS for u in READINGS for s in seeds]
    cells += [(name, "marginal", s) for name in OUR_LEARNERS + HEURISTICS for s in seeds
              if not (get_solver(name).is_deterministic() and s != seeds[0])]
    return cells


def run_case(prep: Prepared, seeds: list[int], cells_dir: Path, *, jobs: int = 1, bar=None) -> CaseResult:
    """Every learner and heuristic cell of one case, through the bench's cells (resumable, ``jobs``)."""
    problem = prep.problem
    exact = [n for n in EXACT if n in solver_names()]
    res = CaseResult(prep.instance.name, prep, enumerate_allocations(problem), time_exact(prep, exact))
    by_utility: dict[str, list[tuple[str, int]]] = {}
    for name, utility, seed in _cells(seeds):
        by_utility.setdefault(utility, []).append((name, seed))
    for utility, pairs in by_utility.items():
        config = RunConfig(solvers=sorted({n for n, _ in pairs}), solver_options={"utility": utility},
                           time_limit_s=60, jobs=jobs)
        cells = [(0, name, seed) for name, seed in pairs]
        rows, traces = execute_cells(cells, [prep], config, cells_dir, bar=bar)
        for cell in cells:
            _, name, seed = cell
            row = {k: v for k, v in rows[cell].items() if k != "_key"}
            row["utility"] = utility if "utility" in solver_spec(name).defaults else "-"
            res.rows.append(row)
            trace = traces.get(cell)
            if trace is not None:
                res.traces[name, row["utility"], seed] = np.asarray(trace["energy_j"], dtype=float)
                res.accept[name, row["utility"], seed] = np.asarray(trace["acceptable"], dtype=bool)
    return res


# -- summaries ---------------------------------------------------------------------------


def case_frame(res: CaseResult) -> pd.DataFrame:
    df = pd.DataFrame(res.rows)
    best = res.enumeration["best_j"]
    acc = df["acceptable"].astype(bool)
    df["gap"] = np.where(acc, relative_gap(df["energy_j"], best), np.nan)
    df["converged_at"] = df["converged_at"].astype(float)
    return df


def summary(df: pd.DataFrame, res: CaseResult) -> pd.DataFrame:
    rows = []
    for (solver, utility), g in df.groupby(["solver", "utility"], sort=False):
        acc = g["acceptable"].astype(bool)
        row = {"solver": solver, "utility": utility, "runs": len(g), "acceptable": int(acc.sum()),
               "energy_med": g["energy_j"].median(), "energy_min": g["energy_j"].min(),
               "energy_max": g["energy_j"].max(),
               "gap_med": g.loc[acc, "gap"].median() if acc.any() else math.nan,
               "gap_q1": g.loc[acc, "gap"].quantile(0.25) if acc.any() else math.nan,
               "gap_q3": g.loc[acc, "gap"].quantile(0.75) if acc.any() else math.nan,
               "conv_med": g["converged_at"].median(), "conv_max": g["converged_at"].max(),
               "converged": int((g["status"] == "converged").sum()),
               "wall_med": g["wall_s"].median()}
        for name, ex in res.exact.items():
            row[f"speedup_{name}"] = ex["wall_s"] / row["wall_med"]
        rows.append(row)
    return pd.DataFrame(rows)


def _pct(x) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100 * x:.2f}%"


def _j(x) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.1f}"


def _ms(s: float) -> str:
    return f"{s * 1e3:.2f} ms" if s < 1 else f"{s:.2f} s"


def case_table(s: pd.DataFrame, res: CaseResult, case: str) -> list[str]:
    paper = PAPER_NUMBERS.get(case, {})
    ex = list(res.exact)
    head = ["learner", "utility", "acceptable", "energy (J), median [min, max]", "gap, median [IQR]",
            "converged at, median (max)", "wall, median"] + [f"speed-up vs `{n}`" for n in ex] + ["paper"]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join(["---"] * len(head)) + "|"]
    en = res.enumeration
    p_best, p_worst = paper.get("best"), paper.get("worst")
    lines.append("| best acceptable (enumeration) | - | - | " + _j(en["best_j"]) + " | 0 | - | - | "
                 + " | ".join("-" for _ in ex) + f" | {_j(p_best) if p_best else '-'} |")
    lines.append("| worst acceptable, well-ordered tours | - | - | " + _j(en["worst_well_ordered_j"]) + " | "
                 + _pct(relative_gap(en["worst_well_ordered_j"], en["best_j"])) + " | - | - | "
                 + " | ".join("-" for _ in ex) + f" | {_j(p_worst) if p_worst else '-'} |")
    lines.append("| worst acceptable, any ordering | - | - | " + _j(en["worst_j"]) + " | "
                 + _pct(relative_gap(en["worst_j"], en["best_j"])) + " | - | - | "
                 + " | ".join("-" for _ in ex) + " | - |")
    for name, e in res.exact.items():
        lines.append(f"| `{name}` (exact) | - | - | {_j(e['energy_j'])} | {_pct(relative_gap(e['energy_j'], en['best_j']))}"
                     f" | - | {_ms(e['wall_s'])} | " + " | ".join(
                         f"{res.exact[n]['wall_s'] / e['wall_s']:.2f}x" for n in ex) + " | - |")
    for _, r in s.iterrows():
        pn = paper.get(r["solver"]) if r["utility"].startswith("paper") else None
        paper_cell = "-" if pn is None else (f"{pn[0]:.1f} J" + (f", {100 * pn[1]:.2f}%" if pn[1] else ""))
        label = PAPER_LABELS.get(r["solver"])
        name = f"`{r['solver']}`" + (f" ({label})" if label else "")
        lines.append("| " + " | ".join([
            name, r["utility"], f"{r['acceptable']}/{r['runs']}",
            f"{_j(r['energy_med'])} [{_j(r['energy_min'])}, {_j(r['energy_max'])}]",
            f"{_pct(r['gap_med'])} [{_pct(r['gap_q1'])}, {_pct(r['gap_q3'])}]",
            f"{r['conv_med']:.0f} ({r['conv_max']:.0f})" if not math.isnan(r["conv_med"]) else "-",
            _ms(r["wall_med"])] + [f"{r[f'speedup_{n}']:.2f}x" for n in ex] + [paper_cell]) + " |")
    return lines


# -- claims --------------------------------------------------------------------------------


def _get(s: pd.DataFrame, solver: str, utility: str) -> pd.Series:
    return s[(s["solver"] == solver) & (s["utility"] == utility)].iloc[0]


def claims(results: dict[str, CaseResult], summaries: dict[str, pd.DataFrame],
           frames: dict[str, pd.DataFrame]) -> list[str]:
    out = []
    readings = READINGS

    def verdict(ok: bool) -> str:
        return "**reproduced**" if ok else "**not reproduced**"

    # 1. BR never reaches an acceptable action (both cases)
    for u in readings:
        parts, ok = [], True
        for case, s in summaries.items():
            r = _get(s, "best-response", u)
            flags = [f for (n, uu, _), f in results[case].accept.items() if n == "best-response" and uu == u]
            ever = sum(bool(np.any(f)) for f in flags)
            parts.append(f"{case}: final plan acceptable in {r['acceptable']}/{r['runs']} runs, "
                         f"an acceptable joint action reached at some iteration in {ever}/{len(flags)}")
            ok &= ever == 0
        out.append(f"- *Best response never reaches an acceptable action* ({u}): {verdict(ok)}; " + "; ".join(parts) + ".")
    # 2. FP and GFPs settle within 20 iterations on the worst allocation (case 1)
    s, en = summaries["case1"], results["case1"].enumeration
    worst = en["worst_well_ordered_j"]
    for u in readings:
        parts, ok = [], True
        for name in ["fictitious-play", "geometric-fp-0.3", "geometric-fp-0.1", "geometric-fp-0.05"]:
            df = frames["case1"]
            g = df[(df["solver"] == name) & (df["utility"] == u)]
            within = int(((g["status"] == "converged") & (g["converged_at"] <= 20)).sum())
            at_worst = int((g["acceptable"].astype(bool) & np.isclose(g["energy_j"], worst, rtol=1e-9)).sum())
            parts.append(f"{PAPER_LABELS[name]} settles within 20 iterations in {within}/{len(g)} runs, "
                         f"on the worst well-ordered allocation ({worst:.1f} J) in {at_worst}/{len(g)}")
            ok &= within > len(g) / 2 and at_worst > len(g) / 2
        out.append(f"- *FP and the GFPs settle within 20 iterations on the worst allocation, case 1* ({u}): "
                   f"{verdict(ok)}; " + "; ".join(parts) + ".")
    # 3. JSFP needs more iterations but finds a cheaper allocation (case 1)
    for u in readings:
        j = _get(s, "jsfp-inertia", u)
        fps = [_get(s, n, u) for n in ["fictitious-play", "geometric-fp-0.3", "geometric-fp-0.1", "geometric-fp-0.05"]]
        more = all(j["conv_med"] > f["conv_med"] for f in fps)
        cheaper = all((not math.isnan(j["gap_med"])) and (math.isnan(f["gap_med"]) or j["gap_med"] < f["gap_med"])
                      for f in fps)
        out.append(f"- *JSFP needs more iterations than FP/GFP but finds a cheaper allocation, case 1* ({u}): "
                   f"{verdict(more and cheaper)}; JSFP converges at {j['conv_med']:.0f} (median) against "
                   + ", ".join(f"{PAPER_LABELS[f['solver']]} {f['conv_med']:.0f}" for f in fps)
                   + f"; median gap {_pct(j['gap_med'])} against "
                   + ", ".join(f"{PAPER_LABELS[f['solver']]} {_pct(f['gap_med'])}" for f in fps)
                   + " (paper: JSFP 25.3%, FP/GFP on the worst, 32.3%).")
    # 4. GFP 0.05, FP and BR fail in case 2; GFP 0.3/0.1 succeed; JSFP cheaper than them
    s2 = summaries["case2"]
    for u in readings:
        fail = {n: _get(s2, n, u) for n in ["geometric-fp-0.05", "fictitious-play", "best-response"]}
        succ = {n: _get(s2, n, u) for n in ["geometric-fp-0.3", "geometric-fp-0.1", "jsfp-inertia"]}
        ok_fail = all(r["acceptable"] <= r["runs"] / 2 for r in fail.values())
        ok_succ = all(r["acceptable"] > r["runs"] / 2 for r in succ.values())
        j, g3, g1 = succ["jsfp-inertia"], succ["geometric-fp-0.3"], succ["geometric-fp-0.1"]
        cheaper = not math.isnan(j["gap_med"]) and all(
            math.isnan(g["gap_med"]) or j["gap_med"] < g["gap_med"] for g in (g3, g1))
        out.append(f"- *GFP 0.05, FP and BR fail in case 2, GFP 0.3 and 0.1 converge, JSFP finds a cheaper plan* "
                   f"({u}): {verdict(ok_fail and ok_succ and cheaper)}; acceptable runs: "
                   + ", ".join(f"{PAPER_LABELS[n]} {r['acceptable']}/{r['runs']}" for n, r in {**fail, **succ}.items())
                   + f"; median gaps JSFP {_pct(j['gap_med'])}, GFP 0.3 {_pct(g3['gap_med'])}, "
                     f"GFP 0.1 {_pct(g1['gap_med'])} (paper: 22.12%, 31.16%, 31.16%).")
    # 5. about ten times faster than the MILP
    classical = "milp-compact" if "milp-compact" in next(iter(results.values())).exact else "milp-full"
    for case, s in summaries.items():
        paper_rows = s[s["solver"].isin(PAPER_LEARNERS)]
        parts = []
        ok = True
        for name in results[case].exact:
            med = float(paper_rows[f"speedup_{name}"].median())
            parts.append(f"median speed-up over `{name}` {med:.1f}x (range {paper_rows[f'speedup_{name}'].min():.1f}-"
                         f"{paper_rows[f'speedup_{name}'].max():.1f}x)")
            if name == classical:
                ok = med >= 10
        out.append(f"- *The learners are about ten times faster than the classical MILP*, {case} (paper's learners, "
                   f"all readings): {verdict(ok)} against `{classical}`, the route MILP closest to the paper's "
                   "\"classical MILP\"; " + "; ".join(parts) + ".")
    return out


# -- figures -------------------------------------------------------------------------------


def groups_figure(path: Path, seed: int) -> tuple[Path, str]:
    """Fig. 1: a team split into communication groups with generalized Voronoi regions."""

    inst = generate_instance(12, 30, 3, seed=seed, comm_range=9.0, name="fig1_demo")
    part = split(inst)
    partition_figure(inst, part, path)
    return path, (f"generated instance (12 robots, 30 sensors, communication range 9 m, seed {seed}) split into "
                  f"{len(part.groups)} fully connected groups")


# -- the whole reproduction ------------------------------------------------------------------


def reproduce(out_dir: str | Path, *, seeds: int = 20, seed0: int = 0,
              instances: str | Path = "instances/paper", progress: bool = True, jobs: int = 1,
              fresh: bool = False) -> Path:
    """Run the reproduction and write ``out_dir/report.md``, ``results.csv`` and ``figures/``.

    The learner cells are logged in ``out_dir/cells/`` as they finish, so an interrupted
    reproduction resumes where it stopped (``fresh`` discards them); ``jobs`` cells run at once.
    """
    from mes_bench.paths import make_planner
    from mes_bench.progress import Progress

    t_start = time.perf_counter()
    out_dir = Path(out_dir)
    loaded = {inst.name: (f, inst) for f, inst in load_instances([instances])}
    missing = [c for c in ("case1", "case2") if c not in loaded]
    if missing:
        raise ValueError(f"{instances}: the paper's cases {', '.join(missing)} are missing")
    seed_list = list(range(seed0, seed0 + seeds))
    config = RunConfig(solvers=["milp"])
    results: dict[str, CaseResult] = {}
    with Progress(enabled=progress) as bar:
        preps = prepare([loaded["case1"], loaded["case2"]], config)
        cells_dir = out_dir / "cells"
        if fresh:
            clear_outputs(cells_dir, cells=True)
        bar.start("reproduce", 2 * len(_cells(seed_list)))
        for prep in preps:
            results[prep.instance.name] = run_case(prep, seed_list, cells_dir, jobs=jobs, bar=bar)
    frames = {c: case_frame(r) for c, r in results.items()}
    summaries = {c: summary(frames[c], r) for c, r in results.items()}
    figs = out_dir / "figures"
    fig1, fig1_note = groups_figure(figs / "fig1_groups.png", seed0)
    cost_figure(results["case1"], figs / "fig2_case1_cost.png", "Fig. 2: team cost, case 1 (m_max = 2)",
                PAPER_LEARNERS, READINGS, PAPER_LABELS)
    cost_figure(results["case2"], figs / "fig3_case2_cost.png", "Fig. 3: team cost, case 2 (m_max = 3)",
                PAPER_LEARNERS, READINGS, PAPER_LABELS)
    planner1 = make_planner("continuous", results["case1"].prep.instance)
    planner2 = make_planner("continuous", results["case2"].prep.instance)
    trajectory_figure(results["case1"], "fictitious-play", "paper-gated", figs / "fig4_case1_fp.png", planner1,
                      PAPER_LABELS)
    trajectory_figure(results["case2"], "jsfp-inertia", "paper-gated", figs / "fig5_case2_jsfp.png", planner2,
                      PAPER_LABELS)
    all_rows = pd.concat(frames.values(), ignore_index=True)
    atomic_write_text(out_dir / "results.csv", all_rows.to_csv(index=False))
    elapsed = time.perf_counter() - t_start
    text = render(results, summaries, frames, seed_list, fig1_note, elapsed)
    atomic_write_text(out_dir / "report.md", text)
    return out_dir / "report.md"


def render(results, summaries, frames, seeds, fig1_note: str, elapsed: float) -> str:
    v = package_versions()
    L = ["# Reproducing the seed paper", ""]
    L.append(f"Generated {now_utc()} by `{command_line()}` in {elapsed:.0f} s; mes-bench {v['mes-bench']}, "
             f"commit `{git_commit()}`; {machine()}; "
             + ", ".join(f"{k} {x}" for k, x in v.items() if k != "mes-bench") + ".")
    L.append("")
    L.append(f"Seeds {seeds[0]}..{seeds[-1]} ({len(seeds)} runs per learner and utility, one run per seed, "
             "no restarts, as the paper). Segment planner `continuous`, energy engine `analytic`.")
    L.append("")
    L.append("**The paper gives no coordinates and no motor constants.** Our cases share one layout of our "
             "choosing (`instances/paper/`, 3 robots A1-A3, 4 sensors T1-T4) and the default Pioneer 3-DX-class "
             "constants, so joules differ from the paper's; the relative gaps are what compare. The paper's "
             "gaps are `Delta = |x - y| / max(x, y)`; ours are the same.")
    L.append("")
    L.append("Utility readings (`mes_bench/game.py`, analysis in `docs/game-analysis.md`): `paper` is the "
             "reward as written (positive when a robot's sensors overlap nobody's); `paper-gated` pays the "
             "positive reward only when the joint action is acceptable; `paper-global` pays every robot the "
             "paper's shared global reward (`-C` unless acceptable, else `sum_i P_i / E_i`); `marginal` is "
             "the wonderful-life utility (an exact potential game). Our learners run under `marginal` only.")
    L.append("")
    L.append("## The paper's claims, checked")
    L.append("")
    L.extend(claims(results, summaries, frames))
    L.append("")
    for case, res in results.items():
        en = res.enumeration
        t = res.prep.problem.table
        L.append(f"## {case}: {t.n_robots} robots, {t.n_sensors} sensors, m_max {t.m_max}, "
                 f"{t.n_actions} actions per robot")
        L.append("")
        L.append(f"{en['acceptable']} acceptable joint actions, {en['well_ordered']} with well-ordered tours. "
                 f"Best {en['best_j']:.1f} J ({_routes(en['best_routes'])}); worst well-ordered "
                 f"{en['worst_well_ordered_j']:.1f} J ({_routes(en['worst_routes'])}), "
                 f"{_pct(relative_gap(en['worst_well_ordered_j'], en['best_j']))} above the best "
                 + ("(paper: 493.2 J and 728.7 J, 32.3% apart)." if case == "case1" else "."))
        L.append("")
        L.extend(case_table(summaries[case], res, case))
        L.append("")
        L.append("Gap: against the best acceptable allocation, over acceptable runs only (median and "
                 "interquartile range over seeds). Converged at: the iteration at which the final joint action "
                 "was first played. Speed-up: median wall time of the exact model over the learner's.")
        L.append("")
    L.append("## Figures")
    L.append("")
    L.append("![Fig. 1](figures/fig1_groups.png)")
    L.append("")
    L.append(f"Fig. 1, splitting a team into communication groups and generalized Voronoi regions: {fig1_note}. "
             "The paper's cases have no communication range (one group).")
    L.append("")
    for n, (f, cap) in enumerate([("fig2_case1_cost.png", "team cost against iteration, case 1"),
                                  ("fig3_case2_cost.png", "team cost against iteration, case 2")], start=2):
        L.append(f"![Fig. {n}](figures/{f})")
        L.append("")
        L.append(f"Fig. {n}, {cap}: median (line) and interquartile band over seeds for each of the paper's "
                 "learners, one panel per utility reading; runs that stopped early hold their last value.")
        L.append("")
    L.append("![Fig. 4](figures/fig4_case1_fp.png)")
    L.append("")
    L.append("Fig. 4, trajectories for case 1 with fictitious play (paper-gated reading, first seed).")
    L.append("")
    L.append("![Fig. 5](figures/fig5_case2_jsfp.png)")
    L.append("")
    L.append("Fig. 5, trajectories for case 2 with joint-strategy fictitious play (paper-gated reading, first seed).")
    L.append("")
    return "\n".join(L)


def _routes(routes: dict) -> str:
    return ", ".join(f"{r}: {'-'.join(s) if s else 'idle'}" for r, s in routes.items())
