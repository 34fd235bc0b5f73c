"""Reproduce the seed paper: its two cases, its figures and its claims, beside our measurements.

``mes-bench reproduce --out reports/paper`` runs, on ``instances/paper/case1.json`` and
``case2.json``:

* the enumeration of every acceptable allocation (best and worst; the worst over
  well-ordered tours too, each robot flying its cheapest ordering of its set);
* the exact models (``milp``, ``milp-full`` as the paper poses it, and ``milp-compact``
  when registered), timed over several repetitions;
* the paper's learners under each reading of its utility (``paper``, ``paper-gated``,
  ``paper-global``) and under ``marginal``, each ambiguity of the paper run both ways
  (fictitious play's initial beliefs ``prior = uniform | random-play``, JSFP's averaging
  start ``t0 = 0 | 1``; ``docs/paper-map.md``), and our learners and heuristics under
  ``marginal``, over ``seeds`` seeds each (one run per seed, no restarts, as the paper);

and writes ``report.md`` (tables in the shape of the paper's, the paper's own numbers beside
ours, a verdict for each claim under every reading), ``results.csv`` (one row per run) and ``figures/`` (Fig. 1
groups and Voronoi regions, Figs. 2-3 team cost against iteration, Figs. 4-5 trajectories).
Every number in the report comes from the run that wrote it.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from mes_bench.bench.cell import Prepared
from mes_bench.bench.config import RunConfig
from mes_bench.results import relative_gap, to_csv_text
from mes_bench.bench.runner import execute_cells, load_instances, prepare
from mes_bench.bench.store import clear_outputs
from mes_bench.fileio import atomic_write_text
from mes_bench.generate import generate_instance
from mes_bench.partition import GROUPINGS, split
from mes_bench.plotting.paper import cost_figure, trajectory_figure
from mes_bench.plotting.partition import partition_figure
from mes_bench.provenance import command_line, git_commit, machine, now_utc, package_versions
from mes_bench.registry import get_solver, solver_class, solver_names, solver_spec
from mes_bench.solving.contract import Budget

PAPER_LEARNERS = ["best-response", "fictitious-play", "geometric-fp-0.3", "geometric-fp-0.1",
                  "geometric-fp-0.05", "jsfp-inertia"]
FP_FAMILY = ["fictitious-play", "geometric-fp-0.3", "geometric-fp-0.1", "geometric-fp-0.05"]
#: The ambiguities of the paper each learner is run under: option -> readings, default first.
AMBIGUITIES = {**{n: ("prior", ("uniform", "random-play")) for n in FP_FAMILY}, "jsfp-inertia": ("t0", (0, 1))}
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
    # the paper's case-2 gaps (31.16%, 22.12%) are relative to 493.2 J: the best allocation of
    # case 1 is also case 2's (a larger m_max only adds actions)
    "case2": {"best": 493.2, "worst": None, "geometric-fp-0.3": (716.4, 0.3116),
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
    traces: dict = field(default_factory=dict)  # (solver, utility, variant, seed) -> per-iteration energies
    accept: dict = field(default_factory=dict)  # (solver, utility, variant, seed) -> per-iteration acceptability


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


def variants(name: str) -> list[tuple[str, dict]]:
    """``(label, options)`` of every reading a learner is run under (``-`` when there is one)."""
    if name not in AMBIGUITIES:
        return [("-", {})]
    option, values = AMBIGUITIES[name]
    return [(f"{option} {v}", {option: v}) for v in values]


def default_variant(name: str) -> str:
    return variants(name)[0][0]


def _cells(seeds: list[int]) -> list[tuple[str, str, str, dict, int]]:
    """``(solver, utility, variant, options, seed)`` of every learner and heuristic run of a case."""
    cells = [(name, u, label, opts, s) for name in PAPER_LEARNERS for u in READINGS
             for label, opts in variants(name) for s in seeds]
    cells += [(name, "marginal", "-", {}, s) for name in OUR_LEARNERS + HEURISTICS for s in seeds
              if not (get_solver(name).is_deterministic() and s != seeds[0])]
    return cells


def run_case(prep: Prepared, seeds: list[int], cells_dir: Path, *, jobs: int = 1, bar=None,
             actions: str = "auto") -> CaseResult:
    """Every learner and heuristic cell of one case, through the bench's cells (resumable, ``jobs``).

    ``actions``: the learners' option of that name (``auto``, ``table``, ``oracle``), given to
    every solver that has it.
    """
    problem = prep.problem
    exact = [n for n in EXACT if n in solver_names()]
    res = CaseResult(prep.instance.name, prep, enumerate_allocations(problem), time_exact(prep, exact))
    groups: dict[tuple, list[tuple[str, str, int]]] = {}
    for name, utility, label, opts, seed in _cells(seeds):
        groups.setdefault((utility, tuple(sorted(opts.items()))), []).append((name, label, seed))
    for (utility, opts), members in groups.items():
        config = RunConfig(solvers=sorted({n for n, _, _ in members}),
                           solver_options={"utility": utility, "actions": actions, **dict(opts)}, time_limit_s=60,
                           jobs=jobs)
        cells = [(0, name, seed) for name, _, seed in members]
        rows, traces = execute_cells(cells, [prep], config, cells_dir, bar=bar)
        for cell, (name, label, seed) in zip(cells, members):
            row = {k: v for k, v in rows[cell].items() if k != "_key"}
            row["utility"] = utility if "utility" in solver_spec(name).defaults else "-"
            row["variant"] = label
            res.rows.append(row)
            trace = traces.get(cell)
            if trace is not None:
                key = (name, row["utility"], label, seed)
                res.traces[key] = np.asarray(trace["energy_j"], dtype=float)
                res.accept[key] = np.asarray(trace["acceptable"], dtype=bool)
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
    for (solver, utility, variant), g in df.groupby(["solver", "utility", "variant"], sort=False):
        acc = g["acceptable"].astype(bool)
        row = {"solver": solver, "utility": utility, "variant": variant, "runs": len(g), "acceptable": int(acc.sum()),
               "energy_med": g["energy_j"].median(), "energy_min": g["energy_j"].min(),
               "energy_max": g["energy_j"].max(),
               "gap_med": g.loc[acc, "gap"].median() if acc.any() else math.nan,
               "gap_q1": g.loc[acc, "gap"].quantile(0.25) if acc.any() else math.nan,
               "gap_q3": g.loc[acc, "gap"].quantile(0.75) if acc.any() else math.nan,
               "conv_med": g["converged_at"].median(), "conv_max": g["converged_at"].max(),
               "converged": int((g["status"] == "converged").sum()),
               "wall_med": g["wall_s"].median(),
               "wall_med_acceptable": g.loc[acc, "wall_s"].median() if acc.any() else math.nan}
        for name, ex in res.exact.items():
            row[f"speedup_{name}"] = ex["wall_s"] / row["wall_med"]
            # the claims compare plans: a speed-up counts only the runs that produced an acceptable one
            row[f"speedup_ok_{name}"] = ex["wall_s"] / row["wall_med_acceptable"]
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
    head = ["learner", "utility", "reading", "acceptable", "energy (J), median [min, max]", "Delta, median [IQR]",
            "converged at, median (max)", "wall, median"] + [f"speed-up vs `{n}`" for n in ex] + ["paper"]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join(["---"] * len(head)) + "|"]
    en = res.enumeration
    p_best, p_worst = paper.get("best"), paper.get("worst")
    lines.append("| best acceptable (enumeration) | - | - | - | " + _j(en["best_j"]) + " | 0 | - | - | "
                 + " | ".join("-" for _ in ex) + f" | {_j(p_best) if p_best else '-'} |")
    lines.append("| worst acceptable, well-ordered tours | - | - | - | " + _j(en["worst_well_ordered_j"]) + " | "
                 + _pct(relative_gap(en["worst_well_ordered_j"], en["best_j"])) + " | - | - | "
                 + " | ".join("-" for _ in ex) + f" | {_j(p_worst) if p_worst else '-'} |")
    lines.append("| worst acceptable, any ordering | - | - | - | " + _j(en["worst_j"]) + " | "
                 + _pct(relative_gap(en["worst_j"], en["best_j"])) + " | - | - | "
                 + " | ".join("-" for _ in ex) + " | - |")
    for name, e in res.exact.items():
        lines.append(f"| `{name}` (exact) | - | - | - | {_j(e['energy_j'])} | {_pct(relative_gap(e['energy_j'], en['best_j']))}"
                     f" | - | {_ms(e['wall_s'])} | " + " | ".join(
                         f"{res.exact[n]['wall_s'] / e['wall_s']:.2f}x" for n in ex) + " | - |")
    for _, r in s.iterrows():
        pn = paper.get(r["solver"]) if r["utility"].startswith("paper") else None
        paper_cell = "-" if pn is None else (f"{pn[0]:.1f} J" + (f", {100 * pn[1]:.2f}%" if pn[1] else ""))
        label = PAPER_LABELS.get(r["solver"])
        name = f"`{r['solver']}`" + (f" ({label})" if label else "")
        lines.append("| " + " | ".join([
            name, r["utility"], r["variant"], f"{r['acceptable']}/{r['runs']}",
            f"{_j(r['energy_med'])} [{_j(r['energy_min'])}, {_j(r['energy_max'])}]",
            f"{_pct(r['gap_med'])} [{_pct(r['gap_q1'])}, {_pct(r['gap_q3'])}]",
            f"{r['conv_med']:.0f} ({r['conv_max']:.0f})" if not math.isnan(r["conv_med"]) else "-",
            _ms(r["wall_med"])] + [f"{r[f'speedup_{n}']:.2f}x" for n in ex] + [paper_cell]) + " |")
    return lines


# -- claims --------------------------------------------------------------------------------


def _get(s: pd.DataFrame, solver: str, utility: str, variant: str | None = None) -> pd.Series:
    variant = default_variant(solver) if variant is None else variant
    return s[(s["solver"] == solver) & (s["utility"] == utility) & (s["variant"] == variant)].iloc[0]


def _runs(df: pd.DataFrame, solver: str, utility: str, variant: str) -> pd.DataFrame:
    return df[(df["solver"] == solver) & (df["utility"] == utility) & (df["variant"] == variant)]


def _readings(prior: bool, t0: bool) -> list[dict]:
    """Every combination of utility reading and the ambiguities a claim depends on."""
    out = []
    for u in READINGS:
        for pv in (AMBIGUITIES["fictitious-play"][1] if prior else (None,)):
            for tv in (AMBIGUITIES["jsfp-inertia"][1] if t0 else (None,)):
                out.append({"utility": u, "prior": pv, "t0": tv})
    return out


def _label(r: dict) -> str:
    parts = [f"`{r['utility']}`"]
    if r["prior"] is not None:
        parts.append(f"prior {r['prior']}")
    if r["t0"] is not None:
        parts.append(f"t0 {r['t0']}")
    return ", ".join(parts)


def _fp_variant(r: dict) -> str:
    return f"prior {r['prior']}" if r["prior"] is not None else default_variant("fictitious-play")


def _jsfp_variant(r: dict) -> str:
    return f"t0 {r['t0']}" if r["t0"] is not None else default_variant("jsfp-inertia")


#: A claim's verdict under one reading: reproduced (True), not reproduced (False), or cannot be judged
#: (None: what it compares has no acceptable run to compare).
VERDICT_WORDS = {True: "**reproduced**", False: "not reproduced", None: "cannot be judged"}


def _claim_table(title: str, paper: str, rows: list[tuple[str, bool | None, str]]) -> list[str]:
    """A claim as a table: one row per reading, its verdict (:data:`VERDICT_WORDS`) and the numbers behind it."""
    hits = [label for label, ok, _ in rows if ok is True]
    open_ = sum(ok is None for _, ok, _ in rows)
    lines = [f"### {title}", "", f"The paper: {paper}", "",
             f"Reproduced under {len(hits)} of {len(rows)} readings" + (f": {'; '.join(hits)}" if hits else "")
             + (f"; {open_} cannot be judged (no acceptable run to compare)" if open_ else "") + ".", "",
             "| reading | verdict | what we measured |", "|---|---|---|"]
    lines += [f"| {label} | {VERDICT_WORDS[ok]} | {text} |" for label, ok, text in rows]
    return lines + [""]


def cheaper_verdict(gap, others) -> bool | None:
    """Whether ``gap`` (a median gap over acceptable runs, NaN when there is none) is below every one of
    ``others``; ``None`` (cannot be judged) when it or any of them has no acceptable run."""
    values = [gap, *others]
    if any(v is None or (isinstance(v, float) and math.isnan(v)) for v in values):
        return None
    return all(gap < o for o in others)


def both(a: bool | None, b: bool | None) -> bool | None:
    """Two parts of one claim: false if either is false, else cannot be judged if either cannot, else true."""
    if a is False or b is False:
        return False
    if a is None or b is None:
        return None
    return True


def speedup_verdict(speedups, at_least: float = 10.0) -> tuple[bool | None, float]:
    """Median of ``speedups`` over runs with an acceptable plan (NaN entries: learners without one) and
    whether it reaches ``at_least``; ``(None, nan)`` when no learner has an acceptable run."""
    values = [float(v) for v in speedups if not math.isnan(float(v))]
    if not values:
        return None, math.nan
    med = float(np.median(values))
    return med >= at_least, med


def claims(results: dict[str, CaseResult], summaries: dict[str, pd.DataFrame],
           frames: dict[str, pd.DataFrame]) -> list[str]:
    """Each of the paper's claims checked under every reading (utility and open choices)."""
    out: list[str] = []
    # 1. BR never reaches an acceptable action (both cases)
    rows = []
    for r in _readings(prior=False, t0=False):
        u, parts, ok = r["utility"], [], True
        for case, s in summaries.items():
            g = _get(s, "best-response", u, "-")
            flags = [f for (n, uu, _, _), f in results[case].accept.items() if n == "best-response" and uu == u]
            ever = sum(bool(np.any(f)) for f in flags)
            parts.append(f"{case}: final plan acceptable in {g['acceptable']}/{g['runs']} runs, "
                         f"an acceptable joint action reached at some iteration in {ever}/{len(flags)}")
            ok &= ever == 0
        rows.append((_label(r), ok, "; ".join(parts)))
    out += _claim_table("1. Best response never reaches an acceptable action", "in both cases.", rows)
    # 2. FP and GFPs settle within 20 iterations on the worst allocation (case 1)
    df1, en = frames["case1"], results["case1"].enumeration
    worst = en["worst_well_ordered_j"]
    rows = []
    for r in _readings(prior=True, t0=False):
        parts, ok = [], True
        for name in FP_FAMILY:
            g = _runs(df1, name, r["utility"], _fp_variant(r))
            within = int(((g["status"] == "converged") & (g["converged_at"] <= 20)).sum())
            at_worst = int((g["acceptable"].astype(bool) & np.isclose(g["energy_j"], worst, rtol=1e-9)).sum())
            parts.append(f"{PAPER_LABELS[name]} settles within 20 iterations in {within}/{len(g)}, on the worst "
                         f"well-ordered allocation in {at_worst}/{len(g)}")
            ok &= within > len(g) / 2 and at_worst > len(g) / 2
        rows.append((_label(r), ok, "; ".join(parts)))
    out += _claim_table("2. FP and the GFPs settle within 20 iterations, on the worst allocation (case 1)",
                        f"all four converge in less than 20 iterations to the worst acceptable allocation, 728.7 J "
                        f"(ours: {worst:.1f} J).", rows)
    # 3. JSFP needs more iterations but finds a cheaper allocation (case 1)
    s1 = summaries["case1"]
    rows = []
    for r in _readings(prior=True, t0=True):
        u = r["utility"]
        j = _get(s1, "jsfp-inertia", u, _jsfp_variant(r))
        fps = [_get(s1, n, u, _fp_variant(r)) for n in FP_FAMILY]
        more = all(j["conv_med"] > f["conv_med"] for f in fps)
        cheaper = cheaper_verdict(float(j["gap_med"]), [float(f["gap_med"]) for f in fps])
        rows.append((_label(r), both(more, cheaper),
                     f"JSFP converges at {j['conv_med']:.0f} (median) against "
                     + ", ".join(f"{PAPER_LABELS[f['solver']]} {f['conv_med']:.0f}" for f in fps)
                     + f"; median gap JSFP {_pct(j['gap_med'])} against "
                     + ", ".join(f"{PAPER_LABELS[f['solver']]} {_pct(f['gap_med'])}" for f in fps)))
    out += _claim_table("3. JSFP needs more iterations than FP and the GFPs, but finds a cheaper allocation (case 1)",
                        "JSFP 660.7 J, a gap of 25.3%, against the FPs' worst allocation (32.3%).", rows)
    # 4. GFP 0.05, FP and BR fail in case 2; GFP 0.3/0.1 succeed; JSFP cheaper than them
    s2 = summaries["case2"]
    rows = []
    for r in _readings(prior=True, t0=True):
        u = r["utility"]
        fail = {"geometric-fp-0.05": _get(s2, "geometric-fp-0.05", u, _fp_variant(r)),
                "fictitious-play": _get(s2, "fictitious-play", u, _fp_variant(r)),
                "best-response": _get(s2, "best-response", u, "-")}
        succ = {"geometric-fp-0.3": _get(s2, "geometric-fp-0.3", u, _fp_variant(r)),
                "geometric-fp-0.1": _get(s2, "geometric-fp-0.1", u, _fp_variant(r)),
                "jsfp-inertia": _get(s2, "jsfp-inertia", u, _jsfp_variant(r))}
        ok_fail = all(g["acceptable"] <= g["runs"] / 2 for g in fail.values())
        ok_succ = all(g["acceptable"] > g["runs"] / 2 for g in succ.values())
        j, g3, g1 = succ["jsfp-inertia"], succ["geometric-fp-0.3"], succ["geometric-fp-0.1"]
        cheaper = cheaper_verdict(float(j["gap_med"]), [float(g3["gap_med"]), float(g1["gap_med"])])
        rows.append((_label(r), both(ok_fail and ok_succ, cheaper),
                     "acceptable runs: " + ", ".join(f"{PAPER_LABELS[n]} {g['acceptable']}/{g['runs']}"
                                                     for n, g in {**fail, **succ}.items())
                     + f"; median gaps JSFP {_pct(j['gap_med'])}, GFP 0.3 {_pct(g3['gap_med'])}, "
                       f"GFP 0.1 {_pct(g1['gap_med'])}"))
    out += _claim_table("4. In case 2, GFP 0.05, FP and BR fail, GFP 0.3 and 0.1 converge, JSFP finds a cheaper plan",
                        "GFP 0.3 and 0.1 716.4 J (31.16%), JSFP 633.3 J (22.12%), both relative to 493.2 J.", rows)
    # 5. about ten times faster than the MILP
    classical = "milp-compact" if "milp-compact" in next(iter(results.values())).exact else "milp-full"
    rows = []
    for case, s in summaries.items():
        paper_rows = s[s["solver"].isin(PAPER_LEARNERS)]
        parts = []
        ok = True
        judged = paper_rows[paper_rows["acceptable"] > 0]
        parts.append(f"over the {len(judged)} of {len(paper_rows)} learner and reading rows with an acceptable run "
                     f"(their acceptable runs' median time)")
        for name in results[case].exact:
            col = judged[f"speedup_ok_{name}"]
            verdict, med = speedup_verdict(col)
            parts.append(f"median speed-up over `{name}` {med:.1f}x" + (
                f" (range {col.min():.1f}-{col.max():.1f}x)" if len(judged) else ""))
            if name == classical:
                ok = verdict
        rows.append((f"{case}, every reading", ok, "; ".join(parts)))
    out += _claim_table("5. The learners are about ten times faster than the classical MILP",
                        f"\"a typical tenfold reduction of time\"; judged against `{classical}`, the route MILP "
                        "closest to the paper's \"classical MILP\".", rows)
    return out


# -- figures -------------------------------------------------------------------------------


def groups_figure(path: Path, seed: int) -> tuple[Path, str]:
    """Fig. 1: a team split into communication groups with generalized Voronoi regions, under both readings
    of "fully connected" (:data:`mes_bench.partition.GROUPINGS`): ``path`` (cliques) and, beside it,
    ``<stem>_component.png`` (connected components)."""

    inst = generate_instance(12, 30, 3, seed=seed, comm_range=9.0, name="fig1_demo")
    parts = {reading: split(inst, groups=reading) for reading in GROUPINGS}
    partition_figure(inst, parts["clique"], path)
    partition_figure(inst, parts["component"], path.with_name(f"{path.stem}_component.png"))
    sizes = {r: ", ".join(str(len(g.robots)) for g in p.groups) for r, p in parts.items()}
    return path, (f"generated instance (12 robots, 30 sensors, communication range 9 m, seed {seed}) split into "
                  f"{len(parts['clique'].groups)} cliques (robots {sizes['clique']}; left, the default) and into "
                  f"{len(parts['component'].groups)} connected components (robots {sizes['component']}; right, "
                  "`--groups component`): the paper's \"communication graph is fully connected\" reads either way")


# -- the whole reproduction ------------------------------------------------------------------


def reproduce(out_dir: str | Path, *, seeds: int = 20, seed0: int = 0,
              instances: str | Path = "instances/paper", progress: bool = True, jobs: int = 1,
              fresh: bool = False, actions: str = "auto") -> Path:
    """Run the reproduction and write ``out_dir/report.md``, ``results.csv`` and ``figures/``.

    ``actions`` (``auto``, ``table``, ``oracle``): how the learners play, over the action
    table's rows or over routes through the route oracle (seeded from the table, so nothing
    is planned twice); the exact models and the enumeration always read the table.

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
        bar.start("cells", 2 * len(_cells(seed_list)), note="both cases")
        for prep in preps:
            results[prep.instance.name] = run_case(prep, seed_list, cells_dir, jobs=jobs, bar=bar, actions=actions)
    frames = {c: case_frame(r) for c, r in results.items()}
    summaries = {c: summary(frames[c], r) for c, r in results.items()}
    figs = out_dir / "figures"
    fig1, fig1_note = groups_figure(figs / "fig1_groups.png", seed0)
    cost_figure(results["case1"], figs / "fig2_case1_cost.png", "Fig. 2: team cost, case 1 (m_max = 2)",
                PAPER_LEARNERS, READINGS, PAPER_LABELS, default_variant)
    cost_figure(results["case2"], figs / "fig3_case2_cost.png", "Fig. 3: team cost, case 2 (m_max = 3)",
                PAPER_LEARNERS, READINGS, PAPER_LABELS, default_variant)
    planner1 = make_planner("continuous", results["case1"].prep.instance)
    planner2 = make_planner("continuous", results["case2"].prep.instance)
    # the paper draws a plan: the first reading (in READINGS' order) and seed whose run is acceptable
    drawn = {4: trajectory_figure(results["case1"], "fictitious-play", READINGS, figs / "fig4_case1_fp.png",
                                  planner1, PAPER_LABELS, default_variant("fictitious-play")),
             5: trajectory_figure(results["case2"], "jsfp-inertia", READINGS, figs / "fig5_case2_jsfp.png",
                                  planner2, PAPER_LABELS, default_variant("jsfp-inertia"))}
    for n, name in ((4, "fig4_case1_fp.png"), (5, "fig5_case2_jsfp.png")):
        if drawn[n] is None:
            (figs / name).unlink(missing_ok=True)  # not an earlier run's figure passed off as this one's
    all_rows = pd.concat(frames.values(), ignore_index=True)
    atomic_write_text(out_dir / "results.csv", to_csv_text(all_rows))
    elapsed = time.perf_counter() - t_start
    text = render(results, summaries, frames, seed_list, fig1_note, elapsed, actions, drawn)
    atomic_write_text(out_dir / "report.md", text)
    return out_dir / "report.md"


def render(results, summaries, frames, seeds, fig1_note: str, elapsed: float, actions: str = "auto",
           drawn: dict | None = None) -> str:
    v = package_versions()
    L = ["# Reproducing the seed paper", ""]
    L.append(f"Generated {now_utc()} by `{command_line()}` in {elapsed:.0f} s; mes-bench {v['mes-bench']}, "
             f"commit `{git_commit()}`; {machine()}; "
             + ", ".join(f"{k} {x}" for k, x in v.items() if k != "mes-bench") + ".")
    L.append("")
    L.append(f"Seeds {seeds[0]}..{seeds[-1]} ({len(seeds)} runs per learner and utility, one run per seed, "
             "no restarts, as the paper). Segment planner `continuous`, energy engine `analytic`. Learners' "
             f"actions: `{actions}` (" + {"auto": "the action table's rows, which these cases have",
                                           "table": "the action table's rows",
                                           "oracle": "routes through the route oracle, no table read; under the paper's "
                                                     "readings FP, GFP and the JSFPs play over every route enumerated "
                                                     "through the oracle, as they have no route best response"}[actions]
             + "; the exact models and the enumeration read the table).")
    L.append("")
    L.append("**The paper gives no coordinates and no motor constants.** Our cases share one layout of our "
             "choosing (`instances/paper/`, 3 robots A1-A3, 4 sensors T1-T4) and the default Pioneer 3-DX-class "
             "constants, so joules differ from the paper's; the relative gaps are what compare. The paper's "
             "gaps are `Delta = |x - y| / max(x, y)`; ours are the same.")
    L.append("")
    L.append("Utility readings (`mes_bench/game/utilities.py`, analysis in `docs/game-analysis.md`): `paper` is "
             "the reward as written (positive when a robot's sensors overlap nobody's); `paper-gated` pays the "
             "positive reward only when the joint action is acceptable; `paper-global` pays every robot the "
             "paper's shared global reward (`-C` unless acceptable, else `sum_i P_i / E_i`); `marginal` is "
             "the wonderful-life utility (an exact potential game). Our learners run under `marginal` only.")
    L.append("")
    L.append("What the paper leaves open, run both ways (`docs/paper-map.md`): fictitious play's initial beliefs, "
             "`prior uniform` (the paper's \"initial weights ... chosen to be equal\": the first move is the best "
             "reply to uniform opponents; the default) or `prior random-play` (no prior weight, a random first "
             "joint action counted as the first observation; the first round's reading); JSFP's averaging start "
             "(Algorithm 1's weight `1/(t+1)` from `r = 0`), `t0 0` (the first update has weight 1: `r` is the "
             "mean of the observed utilities; the default) or `t0 1` (weight 1/2 first: the zero start stays in "
             "the average). JSFP's softmax `exp(r)` is taken literally (temperature 1, `r` in the utility's unit); "
             "the median largest draw probability of each reading is in the tables' notes.")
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
                 f"{en['worst_well_ordered_j']:.1f} J ({_routes(en['worst_routes'])}); Delta between them "
                 f"{_pct(relative_gap(en['worst_well_ordered_j'], en['best_j']))} (the worst is "
                 f"{100 * (en['worst_well_ordered_j'] / en['best_j'] - 1):.1f}% above the best)"
                 + ("; paper: 493.2 J and 728.7 J, Delta 32.3%." if case == "case1" else
                    "; paper: best 493.2 J (its case-2 gaps are relative to it), worst not given."))
        L.append("")
        L.extend(case_table(summaries[case], res, case))
        L.append("")
        L.append("Gap: Delta against the best acceptable allocation, over acceptable runs only (median and "
                 "interquartile range over seeds). Converged at: the iteration at which the final joint action "
                 "was first played. Speed-up: median wall time of the exact model over the learner's.")
        L.append("")
        L.append("JSFP's softmax (`tau = 1`): median over runs of the median largest draw probability, "
                 + "; ".join(_softmax_note(frames[case], u) for u in READINGS) + ".")
        L.append("")
    L.append("## Figures")
    L.append("")
    L.append("![Fig. 1, cliques](figures/fig1_groups.png) ![Fig. 1, connected components](figures/fig1_groups_component.png)")
    L.append("")
    L.append(f"Fig. 1, splitting a team into communication groups and generalized Voronoi regions: {fig1_note}. "
             "The paper's cases have no communication range (one group).")
    L.append("")
    for n, (f, cap) in enumerate([("fig2_case1_cost.png", "team cost against iteration, case 1"),
                                  ("fig3_case2_cost.png", "team cost against iteration, case 2")], start=2):
        L.append(f"![Fig. {n}](figures/{f})")
        L.append("")
        L.append(f"Fig. {n}, {cap}: median (line) and interquartile band over seeds for each of the paper's "
                 "learners (FP and GFPs with the uniform prior, JSFP with t0 0), one panel per utility reading; "
                 "runs that stopped early hold their last value.")
        L.append("")
    drawn = drawn or {}
    order = ", ".join(f"`{u}`" for u in READINGS)
    for n, f, what in ((4, "fig4_case1_fp.png", "case 1 with fictitious play"),
                       (5, "fig5_case2_jsfp.png", "case 2 with joint-strategy fictitious play")):
        got = drawn.get(n)
        if got is not None:
            _, utility, seed, acceptable = got
            L.append(f"![Fig. {n}](figures/{f})")
            L.append("")
            L.append(f"Fig. {n}, trajectories for {what}: the `{utility}` reading, seed {seed}, "
                     + ("the first run with an acceptable plan in the readings' order (" + order + "), then the seeds'."
                        if acceptable else "no run under any reading has an acceptable plan: the first run with a plan."))
        else:
            L.append(f"Fig. {n} (trajectories for {what}) is not drawn: no run of it has a "
                     "plan (every one was skipped; the results table says why).")
        L.append("")
    return "\n".join(L)


def _softmax_note(df: pd.DataFrame, utility: str) -> str:
    g = df[(df["solver"] == "jsfp-inertia") & (df["utility"] == utility)]
    parts = []
    for variant, h in g.groupby("variant"):
        p = [json.loads(i).get("softmax_max_p_median") for i in h["info"]]
        p = [x for x in p if x is not None]
        parts.append(f"{variant} {np.median(p):.4f} ({len(p)} runs with draws)" if p else f"{variant} no draws")
    return f"`{utility}`: " + ", ".join(parts)


def _routes(routes: dict) -> str:
    return ", ".join(f"{r}: {'-'.join(s) if s else 'idle'}" for r, s in routes.items())
