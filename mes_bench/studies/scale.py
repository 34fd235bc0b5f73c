"""Scale study: learners against every exact model as the instance grows, past the action table.

``mes-bench scale --out reports/scale`` runs two ranges of generated instances (instance seed 7):

* **table sizes** (``--sizes``, default 4..24 sensors; ``m_max`` 2 and 3, robots
  ``ceil(M / 2)``): the action table is built with the default planner, and the exact models
  (``milp``, ``milp-full``, ``milp-compact``, ``branch-price``), the LP bound and a panel of
  learners and heuristics run on it. ``branch-price`` reads the route oracle, which the table
  has already filled, so no time there includes segment planning (the table's build is
  excluded for all). An exact model that hits the time limit at one size is not run at
  larger sizes of the same ``m_max`` (it would only hit it again); the report says where.
* **oracle sizes** (``--large-sizes``, default 40, 80, 120, 200 sensors; ``--large-m-max``,
  default 3 and 5, robots ``ceil(M / (m_max - 1))``, so 100 x 200 and 50 x 200 at the top):
  no table is built. Only solvers that work through the route oracle run: the learners in
  oracle mode and ``branch-price``, the reference; the table solvers are skipped by the
  runner with the reason. **Every cell there gets its own cold oracle** (nothing planned),
  so each wall time includes the segment planning its own solver caused (branch-price's
  pricing and the learners' best responses alike), and no cell profits from another's
  planning. ``branch-price`` runs at every oracle size whatever happened below (it gives
  the bound), under ``--large-time-limit``.

For each learner the report gives its gap to the best proven lower bound (``branch-price``'s
``lower_bound_j``, or the optimum where one was proved; gap ``(E - LB) / E``, the same
definition as branch-price's proven gap) and its speed-up over ``branch-price`` to
optimality (where proven; else at least its run time over the learner's) and to a 1% proven
gap (the first point of branch-price's ``gap_trace`` at or below 1%; where it never got there,
at least its run time), and the sizes from which each speed-up stays at or above 1x and 10x.

Outputs: ``results.csv`` (one row per run), ``report.md`` and ``figures/`` (time against
size on log axes, gap against size; speed-up over and gap to branch-price's bound).
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
import pandas as pd

from mes_bench.actions import count_actions
from mes_bench.fileio import atomic_write_text
from mes_bench.generate import generate_instance
from mes_bench.provenance import command_line, git_commit, machine, now_utc, package_versions
from mes_bench.registry import get_solver, solver_names
from mes_bench.bench.config import RunConfig
from mes_bench.results import add_gaps, to_csv_text
from mes_bench.bench.runner import execute_cells, prepare
from mes_bench.bench.store import clear_outputs
from mes_bench.progress import Progress
from mes_bench.plotting.scale import reference_figure, scale_figure

DEFAULT_SIZES = (4, 6, 8, 10, 12, 16, 20, 24)
DEFAULT_M = (2, 3)
DEFAULT_LARGE_SIZES = (40, 80, 120, 200)
DEFAULT_LARGE_M = (3, 5)
DEFAULT_LARGE_TIME_LIMIT = 300.0
EXACT = ("milp", "milp-full", "milp-compact", "branch-price")
#: The learners the paper names (best response, FP, the three geometric FPs, JSFP with inertia).
PAPER_LEARNERS = ("best-response", "fictitious-play", "geometric-fp-0.3", "geometric-fp-0.1", "geometric-fp-0.05",
                  "jsfp-inertia")
PANEL = ("coalition-br", "coalition-rr") + PAPER_LEARNERS + ("jsfp-marden", "log-linear", "cbba", "lp-round", "greedy",
                                                              "lp-bound")
REFERENCE = "branch-price"
#: Gaps to a proven bound below ``-GAP_TOL`` mean a wrong bound or a mispriced plan.
GAP_TOL = 1e-9
THRESHOLDS = (1.0, 10.0)


def table_robots(M: int, k: int) -> int:
    return max(2, math.ceil(M / 2))


def large_robots(M: int, k: int) -> int:
    return max(2, math.ceil(M / max(1, k - 1)))


def instances(sizes, m_values=DEFAULT_M, seed: int = 7, robots=table_robots):
    out = []
    for k in m_values:
        for M in sizes:
            if k > M:
                continue
            out.append(generate_instance(robots(M, k), M, k, seed=seed, name=f"scale_m{k}_s{M:02d}"))
    return out


def run_scale(out_dir: str | Path, *, sizes=DEFAULT_SIZES, seeds: int = 3, time_limit_s: float = 60.0,
              large_sizes=DEFAULT_LARGE_SIZES, large_m=DEFAULT_LARGE_M,
              large_time_limit_s: float = DEFAULT_LARGE_TIME_LIMIT, bp_max_labels: int | None = None,
              progress: bool = True, jobs: int = 1, fresh: bool = False) -> Path:
    """Run the scale study; write ``out_dir/report.md``, ``results.csv`` and ``figures/``.

    Table sizes run in increasing order, so an exact model that stopped on the time limit is
    not tried on larger instances of the same ``m_max``. Oracle sizes (``large_sizes`` x
    ``large_m``) run without a table, each cell on a fresh route oracle; ``bp_max_labels`` is
    branch-price's ``max_labels`` there (``None``: its default). Cells are logged in
    ``out_dir/cells/`` (resumable; ``fresh`` discards them); ``jobs`` cells run at once.
    """
    t_start = time.perf_counter()
    out_dir = Path(out_dir)
    sizes, large_sizes = sorted(set(sizes)), sorted(set(large_sizes))
    if sizes and large_sizes and min(large_sizes) <= max(sizes):
        raise ValueError(f"oracle sizes must all exceed the table sizes (largest {max(sizes)}), got {large_sizes}")
    if not sizes and not large_sizes:
        raise ValueError("no sizes to run")
    exact = [n for n in EXACT if n in solver_names()]
    panel = [n for n in PANEL if n in solver_names()]
    names = exact + panel
    single = {name: get_solver(name).is_deterministic() for name in names}
    per_unit = sum(1 if single[n] else seeds for n in names)
    small = instances(sizes)
    large = instances(large_sizes, large_m, robots=large_robots)
    config = RunConfig(solvers=names, time_limit_s=time_limit_s, jobs=jobs)
    large_config = RunConfig(solvers=names, time_limit_s=large_time_limit_s, jobs=jobs, oracle="cold",
                             solver_options={} if bp_max_labels is None else {"max_labels": int(bp_max_labels)})
    cells_dir = out_dir / "cells"
    if fresh:
        clear_outputs(cells_dir, cells=True)
    rows = []
    dropped: dict[tuple[str, int], int] = {}
    with Progress(enabled=progress) as bar:
        preps = []
        if small:
            preps = prepare([(Path(f"<generated {i.name}>"), i) for i in small], config,
                            on_table=lambda name: bar.advance(name),
                            on_units=lambda n: bar.start("action tables", n))
        bar.start("cells", per_unit * (len(preps) + len(large)))
        not_run = 0
        for M in sorted({p.instance.n_sensors for p in preps}):
            cells = []
            for i, prep in enumerate(preps):
                if prep.instance.n_sensors != M:
                    continue
                k = prep.instance.m_max
                for name in names:
                    run_seeds = [0] if single[name] else range(seeds)
                    stop = dropped.get((name, k))
                    if stop is not None and M > stop:
                        for _ in run_seeds:
                            not_run += 1
                            bar.advance(f"{prep.instance.name} / {name}: not run")
                        bar.note(f"{not_run} not run (timed out smaller)")
                        continue
                    cells.extend((i, name, s) for s in run_seeds)
            done, _ = execute_cells(cells, preps, config, cells_dir, bar=bar)
            for cell in cells:
                row = {k: v for k, v in done[cell].items() if k != "_key"}
                rows.append(row)
                name = cell[1]
                if name in exact and row["status"] in ("time_limit", "no_solution"):
                    k = preps[cell[0]].instance.m_max
                    dropped[(name, k)] = min(M, dropped.get((name, k), M))
        largest_table = max(sizes) if sizes else None
        for inst in sorted(large, key=lambda i: (i.n_sensors, i.m_max)):
            todo = [(name, s) for name in names for s in ([0] if single[name] else range(seeds))]
            for start in range(0, len(todo), max(1, jobs)):
                rows.extend(_run_cold(inst, todo[start:start + max(1, jobs)], large_config, cells_dir, bar,
                                      largest_table))
    df = pd.DataFrame(rows)
    for col in ("m_max", "n_sensors", "n_robots"):
        df[col] = df[col].astype(int)
    df["wall_s"] = df["wall_s"].astype(float)
    df["oracle_only"] = df["table_build_s"].isna() if "table_build_s" in df else True
    df = add_gaps(df)
    out_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out_dir / "results.csv", to_csv_text(df))
    compared = [n for n in panel if get_solver(n).kind != "bound"]
    ref = reference_frame(df, compared)
    scale_figure(_median_table(df, "wall_s"), _median_table(df, "gap"), sorted(df["n_sensors"].unique()),
                 exact, panel, out_dir / "figures" / "scale.png")
    learners = [n for n in panel if n in set(ref["solver"])] if len(ref) else []
    if learners:
        reference_figure(ref, learners, out_dir / "figures" / "reference.png", names=exact + panel)
    limits = {"table": time_limit_s, "oracle": large_time_limit_s, "bp_max_labels": bp_max_labels}
    atomic_write_text(out_dir / "report.md", render(df, exact, panel, dropped, seeds, limits,
                                                    time.perf_counter() - t_start, ref=ref))
    return out_dir / "report.md"


def _run_cold(inst, todo, config: RunConfig, cells_dir: Path, bar, largest_table) -> list[dict]:
    """Run ``(solver, seed)`` cells of ``inst`` without a table, each on its own cold route oracle
    (``config.oracle == "cold"``: no cell reuses a segment another cell planned)."""
    why = (f"no action table: the scale study runs sizes past the table sizes"
           + (f" (largest {largest_table} sensors)" if largest_table else "")
           + f" through the route oracle only ({count_actions(inst.n_sensors, inst.m_max):,} actions per robot)")
    prep = prepare([(Path(f"<generated {inst.name}>"), inst)], config, need_table=False)[0]
    prep.no_table_reason = why
    cells = [(0, name, seed) for name, seed in todo]
    done, _ = execute_cells(cells, [prep], config, cells_dir, bar=bar)
    return [{k: v for k, v in done[cell].items() if k != "_key"} for cell in cells]


#: Statuses of runs that produced nothing to time or price.
NOT_RUN = ("skipped", "error", "no_solution", "infeasible")


def _median_table(df: pd.DataFrame, value: str) -> pd.DataFrame:
    """Medians over seeds of ``value`` by ``(m_max, n_sensors)`` and solver; runs that did not run are NaN."""
    values = df[value].astype(float).where(~df["status"].isin(NOT_RUN))
    return values.groupby([df["m_max"], df["n_sensors"], df["solver"]]).median().unstack("solver")


# -- branch-price as the reference ------------------------------------------------------------------
def _info(value) -> dict:
    if isinstance(value, dict):
        return value
    if isinstance(value, str) and value:
        try:
            out = json.loads(value)
        except json.JSONDecodeError:
            return {}
        return out if isinstance(out, dict) else {}
    return {}


def time_to_gap(trace, target: float = 0.01) -> float | None:
    """Seconds until the proven gap ``(incumbent - bound) / incumbent`` first reaches ``target``.

    ``trace`` is branch-price's ``info["gap_trace"]``: ``[[t, incumbent, bound], ...]`` in
    time order (bound ``None`` before the first one is proved). ``None`` when no point gets there.
    """
    for t, inc, lb in trace or []:
        if inc is None or lb is None or not (math.isfinite(inc) and math.isfinite(lb)) or inc <= 0:
            continue
        if (inc - lb) / inc <= target + 1e-12:
            return float(t)
    return None


def best_bounds(df: pd.DataFrame) -> pd.Series:
    """Best proven lower bound per instance: a proved optimum, or the largest exact or LP bound.

    NaN where no run proved a positive bound (branch-price stopped by its label limit early can
    return a valid but negative Lagrangian bound).
    """
    kind = df["kind"].astype(str)
    proved = (kind == "exact") & (df["status"] == "optimal")
    values = np.where(proved, df["energy_j"].astype(float),
                      np.where(kind.isin(["exact", "bound"]) & ~df["status"].isin(NOT_RUN),
                               df["lower_bound_j"].astype(float), np.nan))
    best = pd.Series(values, index=df.index).groupby(df["instance"]).max()
    return best.where(best > 0)  # a bound at or below 0 J is valid but says nothing: none


def reference_frame(df: pd.DataFrame, learners) -> pd.DataFrame:
    """One row per instance and learner (and heuristic) measured against ``branch-price``.

    Columns: ``m_max, n_sensors, n_robots, instance, oracle_only, solver``, the reference's
    ``bp_status, bp_energy_j, bound_j`` (best proven bound), ``bp_gap`` (its proven gap),
    ``bp_s`` (its wall time), ``bp_1pct_s`` (time to a 1% proven gap, NaN if never),
    then the learner's median ``wall_s``, median ``gap_bound`` (``(E - LB) / E`` over its
    acceptable plans), ``acceptable`` (share of seeds), ``speedup_opt`` and ``speedup_1pct``
    (branch-price's time over the learner's median) with ``opt_censored`` / ``pct_censored``
    (True: branch-price never got there, so the speed-up is at least the value given).
    Instances where branch-price did not run (or found nothing) are left out.
    """
    cols = ["m_max", "n_sensors", "n_robots", "instance", "oracle_only", "solver", "kind", "bp_status", "bp_stopped_by", "bp_energy_j",
            "bound_j", "bp_gap", "bp_s", "bp_1pct_s", "bp_segments", "bp_planning_s", "wall_s", "gap_bound", "acceptable",
            "speedup_opt", "opt_censored", "speedup_1pct", "pct_censored", "min_gap_bound"]
    bp = df[(df["solver"] == REFERENCE) & df["status"].isin(["optimal", "time_limit"])]
    if bp.empty:
        return pd.DataFrame(columns=cols)
    bounds = best_bounds(df)
    out = []
    for _, b in bp.iterrows():
        inst = b["instance"]
        info = _info(b.get("info"))
        lb = bounds.get(inst, math.nan)
        bp_s = float(b["wall_s"])
        t1 = time_to_gap(info.get("gap_trace"))
        optimal = b["status"] == "optimal"
        e_bp = float(b["energy_j"])
        gap_bp = (e_bp - lb) / e_bp if e_bp > 0 and math.isfinite(lb) else math.nan
        for name in learners:
            runs = df[(df["instance"] == inst) & (df["solver"] == name)
                      & ~df["status"].isin(NOT_RUN)]
            if runs.empty:
                continue
            ok = runs[runs["acceptable"].astype(bool)]
            e = ok["energy_j"].astype(float)
            g = (e - lb) / e if math.isfinite(lb) else pd.Series(np.nan, index=e.index)
            w = float(runs["wall_s"].median())
            out.append({
                "m_max": int(b["m_max"]), "n_sensors": int(b["n_sensors"]), "n_robots": int(b["n_robots"]),
                "instance": inst, "oracle_only": bool(b.get("oracle_only", False)), "solver": name,
                "kind": str(runs["kind"].iloc[0]),
                "bp_status": b["status"], "bp_stopped_by": info.get("stopped_by") or "", "bp_energy_j": e_bp, "bound_j": lb, "bp_gap": gap_bp, "bp_s": bp_s,
                "bp_1pct_s": t1 if t1 is not None else math.nan,
                "bp_segments": info.get("segments_planned", math.nan),
                "bp_planning_s": info.get("planning_s", math.nan),
                "wall_s": w, "gap_bound": float(g.median()) if len(g) else math.nan,
                "min_gap_bound": float(g.min()) if len(g) else math.nan,
                "acceptable": len(ok) / len(runs),
                "speedup_opt": bp_s / w if w > 0 else math.inf, "opt_censored": not optimal,
                "speedup_1pct": (t1 if t1 is not None else bp_s) / w if w > 0 else math.inf,
                "pct_censored": t1 is None,
            })
    return pd.DataFrame(out, columns=cols)


def crossing(sizes, values, threshold: float = 1.0):
    """Smallest size from which the speed-up stays at or above ``threshold`` at every larger size.

    ``values`` are speed-ups at ``sizes`` (any order). A value that is only a lower bound (the
    reference never got there) needs no flag: at or above the threshold it proves the
    threshold is reached; below it, whether it is reached is unknown, and it counts as not.
    NaN never reaches it. ``None`` when the largest size does not reach it.
    """
    order = np.argsort(np.asarray(sizes))
    sizes = np.asarray(sizes)[order]
    values = np.asarray(values, dtype=float)[order]
    ok = np.where(np.isnan(values), False, values >= threshold)
    first = None
    for M, good in zip(sizes[::-1], ok[::-1]):
        if not good:
            break
        first = int(M)
    return first


def reference_crossings(ref: pd.DataFrame) -> pd.DataFrame:
    """Per ``m_max`` and learner: the sizes from which each speed-up over branch-price stays >= 1x and 10x."""
    out = []
    for (k, name), g in ref.groupby(["m_max", "solver"], sort=True):
        row = {"m_max": int(k), "solver": name}
        for key in ("opt", "1pct"):
            for t in THRESHOLDS:
                row[f"{key}_{t:g}x"] = crossing(g["n_sensors"], g[f"speedup_{key}"], t)
        out.append(row)
    return pd.DataFrame(out, dtype=object)  # object: "never" stays None, sizes stay ints


def crossings(df: pd.DataFrame, exact, panel) -> list[str]:
    """For each learner and exact model: the size from which the median speed-up stays >= 1x and >= 10x."""
    wall = _median_table(df, "wall_s")
    lines = ["| learner | exact model | m_max | speed-up >= 1x from M = | speed-up >= 10x from M = |",
             "|---|---|---|---|---|"]
    for k in sorted(df["m_max"].unique()):
        w = wall.loc[k]
        for name in panel:
            for ex in exact:
                if name not in w or ex not in w:
                    continue
                s = (w[ex] / w[name]).dropna()
                if s.empty:
                    continue
                first = {t: crossing(list(s.index), list(s.values), t) for t in THRESHOLDS}
                fmt = {t: ("never" if first[t] is None else str(first[t])) for t in first}
                lines.append(f"| `{name}` | `{ex}` | {k} | {fmt[1.0]} | {fmt[10.0]} |")
    return lines


def _fmt_s(x) -> str:
    return "-" if x is None or not np.isfinite(x) else f"{x:.3g}"


def _fmt_x(x, censored) -> str:
    if x is None or not np.isfinite(x):
        return "-"
    return (">=" if censored else "") + (f"{x:.2g}" if x < 10 else f"{x:.0f}") + "x"


def _fmt_pct(x) -> str:
    if x is None or not np.isfinite(x):
        return "-"
    return f"{100 * (0.0 if -GAP_TOL <= x < 0 else x):.2f}%"  # rounding noise below a proved optimum is 0


def render_reference(ref: pd.DataFrame, limits) -> list[str]:
    L = ["## Against `branch-price`: gap to its bound and speed-up", ""]
    if ref.empty:
        L += ["`branch-price` did not run (or found no plan) on any instance.", ""]
        return L
    labels = limits.get("bp_max_labels")
    L.append(f"Reference: `branch-price` on every instance (time limit {limits['table']:g} s at table sizes, "
             f"{limits['oracle']:g} s at oracle sizes; pricing label budget `max_labels` "
             f"{'its default' if labels is None else f'{int(labels):,} at oracle sizes'}). **Bound**: the best proven lower bound (the optimum where "
             "one was proved, else branch-price's `lower_bound_j`); a learner's **gap** is `(E - bound) / E` over its "
             "plans that visit every sensor (median over seeds; the same definition as branch-price's proven gap, "
             "and an upper bound on the gap to the optimum). **To opt.**: branch-price's wall time to a proved "
             "optimum over the learner's median wall time; **to 1%**: the time of the first point of its "
             "`gap_trace` with `(incumbent - bound) / incumbent <= 1%` (from the start of its solve) over the "
             "learner's. `>=` marks a speed-up where branch-price never got there within its limit: its whole run "
             "time is used, so the true speed-up is at least that.")
    L.append("")
    L.append("**What the times include.** At table sizes the action table is built first (excluded from every "
             "time) and fills the route oracle, so neither branch-price nor the learners (in table mode) plan a "
             "segment inside their times. At oracle sizes (no table) every cell starts from its own cold route "
             "oracle: each time includes the planning of every segment that solver asked for (branch-price's "
             "pricing, the learners' best responses and plan evaluations), through the same oracle and planner; "
             "only the planner's compiled kernels are loaded beforehand. `segments planned` and `planning` are "
             "branch-price's own (inside its time; 0 at table sizes).")
    L.append("")
    cr = reference_crossings(ref)
    L.append("### Where the speed-up over `branch-price` crosses 1x and 10x")
    L.append("")
    L.append("Smallest size from which the median speed-up stays at or above the threshold at every larger size "
             "measured (a `>=` value counts only if its bound does; `never`: not at the largest size).")
    L.append("")
    kinds = dict(zip(ref["solver"], ref["kind"]))
    L.append("| solver | kind | m_max | to opt. >= 1x from M = | to opt. >= 10x from M = | to 1% >= 1x from M = | "
             "to 1% >= 10x from M = |")
    L.append("|---|---|---|---|---|---|---|")
    for _, r in cr.iterrows():
        f = ["never" if (v is None or (isinstance(v, float) and not np.isfinite(v))) else str(int(v))
             for v in (r["opt_1x"], r["opt_10x"], r["1pct_1x"], r["1pct_10x"])]
        L.append(f"| `{r['solver']}` | {kinds.get(r['solver'], '')} | {r['m_max']} | " + " | ".join(f) + " |")
    L.append("")
    for k in sorted(ref["m_max"].unique()):
        part = ref[ref["m_max"] == k]
        L.append(f"### m_max = {k}")
        L.append("")
        L.append("| sensors | robots | oracle only | `branch-price` | bound (J) | proven bound gap | time (s) | "
                 "to 1% (s) | segments planned | planning (s) |")
        L.append("|---|---|---|---|---|---|---|---|---|---|")
        for M, g in part.groupby("n_sensors"):
            b = g.iloc[0]
            seg = b["bp_segments"]
            why = str(b["bp_stopped_by"]).split(":")[0]  # "label limit: best_routes: ..." -> "label limit"
            status = b["bp_status"] + (f" ({why})" if b["bp_status"] != "optimal" and why else "")
            bound = f"{b['bound_j']:.1f}" if np.isfinite(b["bound_j"]) else "none"
            L.append(f"| {M} | {b['n_robots']} | {'yes' if b['oracle_only'] else 'no'} | {status}, "
                     f"{b['bp_energy_j']:.1f} J | {bound} | {_fmt_pct(b['bp_gap'])} | {_fmt_s(b['bp_s'])} | "
                     f"{_fmt_s(b['bp_1pct_s']) if np.isfinite(b['bp_1pct_s']) else 'not reached'} | "
                     f"{'-' if not np.isfinite(float(seg)) else f'{int(seg):,}'} | {_fmt_s(b['bp_planning_s'])} |")
        L.append("")
        names = list(dict.fromkeys(part["solver"]))
        L.append("| sensors | " + " | ".join(f"`{n}`" for n in names) + " |")
        L.append("|" + "|".join(["---"] * (1 + len(names))) + "|")
        for M, g in part.groupby("n_sensors"):
            cells = []
            for n in names:
                r = g[g["solver"] == n]
                if r.empty:
                    cells.append("-")
                    continue
                r = r.iloc[0]
                cells.append(f"{_fmt_s(r['wall_s'])} s, {_fmt_pct(r['gap_bound'])}, "
                             f"{_fmt_x(r['speedup_opt'], r['opt_censored'])} / {_fmt_x(r['speedup_1pct'], r['pct_censored'])}")
            L.append(f"| {M} | " + " | ".join(cells) + " |")
        L.append("")
        L.append("Cells: median wall time, median bound gap (E - bound) / E, speed-up to optimality / to a 1% proven gap.")
        L.append("")
    L.extend(best_learners(ref))
    L.extend(paper_learners_at_largest(ref))
    worst = ref["min_gap_bound"].min()
    if np.isfinite(worst) and worst < -GAP_TOL:
        L.append(f"**Warning**: a plan is below the proven bound (gap {100 * worst:.3g}%): a bound or a price is wrong.")
        L.append("")
    return L


def best_learners(ref: pd.DataFrame, within: float = 0.02) -> list[str]:
    """Per size: the learner closest to the bound, and the fastest one within ``within`` of it (the issue's target)."""
    L = [f"### Best solver per size (the target: within {100 * within:g}% of the bound, 10x faster than "
         "`branch-price` to 1%)", "",
         "Each solver is named with its kind: `learner` (game-theoretic, as in the paper), `local-search`, "
         "`heuristic`.", "",
         f"| m_max | sensors | closest to the bound | its speed-up to 1% | fastest within {100 * within:g}% | "
         "its bound gap, speed-up to 1% |", "|---|---|---|---|---|---|"]
    for (k, M), g in ref.groupby(["m_max", "n_sensors"], sort=True):
        g = g[np.isfinite(g["gap_bound"])]
        if g.empty:
            L.append(f"| {k} | {M} | no bound | - | - | - |")
            continue
        best = g.loc[g["gap_bound"].idxmin()]
        near = g[g["gap_bound"] <= within + GAP_TOL]
        fast = near.loc[near["speedup_1pct"].idxmax()] if len(near) else None
        L.append(f"| {k} | {M} | `{best['solver']}` ({best['kind']}) {_fmt_pct(best['gap_bound'])} | "
                 f"{_fmt_x(best['speedup_1pct'], best['pct_censored'])} | "
                 + (f"`{fast['solver']}` ({fast['kind']}) | {_fmt_pct(fast['gap_bound'])}, "
                    f"{_fmt_x(fast['speedup_1pct'], fast['pct_censored'])} |"
                    if fast is not None else "none | - |"))
    L.append("")
    return L


def paper_learners_at_largest(ref: pd.DataFrame) -> list[str]:
    """The paper's learners at the largest size of each ``m_max``: gap to the bound and speed-ups, and the best of them."""
    part = ref[ref["solver"].isin(PAPER_LEARNERS)]
    if part.empty:
        return []
    L = ["### The paper's learners at the largest size", "",
         "The learners the paper names (`kind` learner), at the largest size of each `m_max`: median wall time, "
         "median gap to the bound, speed-up over `branch-price` to optimality and to a 1% proven gap. **Best**: "
         "the one closest to the bound.", "",
         "| m_max | sensors | learner | wall (s) | bound gap | speed-up to opt. | speed-up to 1% |",
         "|---|---|---|---|---|---|---|"]
    for k, g in part.groupby("m_max", sort=True):
        top = g[g["n_sensors"] == g["n_sensors"].max()]
        finite = top[np.isfinite(top["gap_bound"])]
        best = finite.loc[finite["gap_bound"].idxmin(), "solver"] if len(finite) else None
        for _, r in top.iterrows():
            mark = " (best)" if r["solver"] == best else ""
            L.append(f"| {k} | {r['n_sensors']} | `{r['solver']}`{mark} | {_fmt_s(r['wall_s'])} | "
                     f"{_fmt_pct(r['gap_bound'])} | {_fmt_x(r['speedup_opt'], r['opt_censored'])} | "
                     f"{_fmt_x(r['speedup_1pct'], r['pct_censored'])} |")
    L.append("")
    return L


def render(df, exact, panel, dropped, seeds, limits, elapsed, ref=None) -> str:
    if not isinstance(limits, dict):
        limits = {"table": limits, "oracle": limits}
    v = package_versions()
    L = ["# Scale study", ""]
    L.append(f"Generated {now_utc()} by `{command_line()}` in {elapsed:.0f} s; mes-bench {v['mes-bench']}, commit "
             f"`{git_commit()}`; {machine()}; " + ", ".join(f"{k} {x}" for k, x in v.items() if k != "mes-bench") + ".")
    L.append("")
    only = df["oracle_only"] if "oracle_only" in df else pd.Series(False, index=df.index)
    table_sizes = sorted(df.loc[~only, "n_sensors"].unique())
    oracle = df[only]
    L.append(f"One generated instance per size and `m_max` (instance seed 7, continuous planner); randomised solvers "
             f"over {seeds} seeds (medians). **Table sizes** ({', '.join(map(str, table_sizes)) or 'none'} sensors; "
             f"robots `ceil(M / 2)`; time limit {limits['table']:g} s per run): the action table is built and "
             "excluded from every time; speed-up: the exact model's median wall time over the solver's.")
    if len(oracle):
        fam = sorted({(int(r.m_max), int(r.n_sensors), int(r.n_robots)) for r in oracle.itertuples()})
        L.append(f"**Oracle sizes** ({', '.join(f'{M} x {N} robots, m_max {k}' for k, M, N in fam)}; robots "
                 f"`ceil(M / (m_max - 1))`; time limit {limits['oracle']:g} s per run): no table; only the solvers "
                 "that work through the route oracle run (learners in oracle mode, `branch-price`), each cell on a cold "
                 "oracle of its own.")
        skipped = oracle[oracle["status"] == "skipped"]
        if len(skipped):
            names = ", ".join(f"`{n}`" for n in dict.fromkeys(skipped["solver"]))
            reason = _info(skipped.iloc[0]["info"]).get("reason", "")
            L.append(f"Skipped there by the runner: {names} (\"{reason}\").")
    L.append("")
    if dropped:
        L.append("Exact models stopped at their time limit (not run at larger table sizes): "
                 + ", ".join(f"`{n}` (m_max {k}) from {M} sensors" for (n, k), M in sorted(dropped.items())) + ".")
        L.append("")
    L.append("![scale](figures/scale.png)")
    L.append("")
    L.append("Against the number of sensors (one column per m_max): the median wall time of each solver (top, log "
             "scale; solid lines the exact models, dashed the others) and the median gap Delta of its acceptable "
             "plans to the proven optimum (bottom), at the sizes where an exact model proved one. A solver has one "
             "colour in every figure.")
    L.append("")
    if ref is not None and len(ref):
        L.append("![reference](figures/reference.png)")
        L.append("")
        L.append("Past the action table, against `branch-price`: each learner's speed-up over branch-price's time to "
                 "a 1% proven gap (top; hollow markers: branch-price did not reach 1% within its limit, so the "
                 "speed-up is at least this) and its median gap (E - bound) / E to the best proven bound (bottom).")
        L.append("")
        L.extend(render_reference(ref, limits))
    L.append("## Where the speed-up over each exact model crosses 1x and 10x")
    L.append("")
    L.append("Smallest size from which the median speed-up stays at or above the threshold at every larger size "
             "where both ran (`never`: not at the largest).")
    L.append("")
    L.extend(crossings(df, exact, panel))
    L.append("")
    wall = _median_table(df, "wall_s")
    gap = _median_table(df, "gap")
    robots = df.groupby(["m_max", "n_sensors"])["n_robots"].first()
    for k in sorted(df["m_max"].unique()):
        L.append(f"## m_max = {k}: median wall time (s) and gap")
        L.append("")
        cols = [c for c in list(exact) + list(panel) if c in wall.loc[k] and wall.loc[k][c].notna().any()]
        L.append("| sensors | robots | actions/robot | " + " | ".join(f"`{c}`" for c in cols) + " |")
        L.append("|" + "|".join(["---"] * (3 + len(cols))) + "|")
        for M in wall.loc[k].index:
            cells = []
            for c in cols:
                t = wall.loc[k].loc[M, c]
                g = gap.loc[k].loc[M, c] if c in gap.loc[k] else math.nan
                if not np.isfinite(t):
                    cells.append("-")
                else:
                    cells.append(f"{t:.3g}" + (f" ({100 * g:.1f}%)" if c not in exact and np.isfinite(g) else ""))
            L.append(f"| {M} | {robots.loc[(k, M)]} | {count_actions(int(M), int(k)):,} | " + " | ".join(cells) + " |")
        L.append("")
    L.append("Cells: median wall time in seconds, and for learners, heuristics and the bound the median gap to the "
             "optimum in parentheses (bound: how far below; plans that miss a sensor have no gap; where no optimum "
             "was proved there is none: see the `branch-price` section for gaps to its bound). Skipped solvers: `-`.")
    L.append("")
    return "\n".join(L)
