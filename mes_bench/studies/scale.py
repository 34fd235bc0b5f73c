"""Scale study: learners against every exact model as the instance grows.

``mes-bench scale --out reports/scale`` generates one instance per size (sensors ``M`` from
4 up, ``m_max`` 2 and 3, robots ``ceil(M / 2)``, seed fixed), builds its action table with
the default planner, and runs the exact models (``milp``, ``milp-full``, ``milp-compact``,
``branch-price``, when registered; ``branch-price`` reads the route oracle, which the table
has already filled, so its time excludes segment planning as the others' does), the LP bound, and a panel of learners and heuristics over a few seeds.
An exact model that hits the time limit at one size is not run at larger sizes of the same
``m_max`` (it would only hit it again); the report says where that happened.

Outputs: ``results.csv`` (one row per run), ``report.md`` (time and gap per size, the size at
which each learner's speed-up over each exact model first reaches 1x and 10x) and
``figures/`` (time against size on log axes, gap against size).
"""

from __future__ import annotations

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
from mes_bench.bench.results import add_gaps
from mes_bench.bench.runner import execute_cells, prepare
from mes_bench.bench.store import clear_outputs
from mes_bench.progress import Progress
from mes_bench.plotting.scale import scale_figure

DEFAULT_SIZES = (4, 6, 8, 10, 12, 16, 20, 24)
EXACT = ("milp", "milp-full", "milp-compact", "branch-price")
PANEL = ("coalition-br", "jsfp-marden", "log-linear", "fictitious-play", "cbba", "lp-round", "greedy", "lp-bound")


def instances(sizes, m_values=(2, 3), seed: int = 7):
    out = []
    for k in m_values:
        for M in sizes:
            N = max(2, math.ceil(M / 2))
            if k > M:
                continue
            out.append(generate_instance(N, M, k, seed=seed, name=f"scale_m{k}_s{M:02d}"))
    return out


def run_scale(out_dir: str | Path, *, sizes=DEFAULT_SIZES, seeds: int = 3, time_limit_s: float = 60.0,
              progress: bool = True, jobs: int = 1, fresh: bool = False) -> Path:
    """Run the scale study; write ``out_dir/report.md``, ``results.csv`` and ``figures/``.

    Sizes run in increasing order, so an exact model that stopped on the time limit is not
    tried on larger instances of the same ``m_max``. Cells are logged in ``out_dir/cells/``
    (resumable; ``fresh`` discards them); ``jobs`` cells of one size run at once.
    """
    t_start = time.perf_counter()
    out_dir = Path(out_dir)
    exact = [n for n in EXACT if n in solver_names()]
    panel = [n for n in PANEL if n in solver_names()]
    insts = instances(sizes)
    config = RunConfig(solvers=exact + panel, time_limit_s=time_limit_s, jobs=jobs)
    cells_dir = out_dir / "cells"
    if fresh:
        clear_outputs(cells_dir, cells=True)
    rows = []
    dropped: dict[tuple[str, int], int] = {}
    with Progress(enabled=progress) as bar:
        preps = prepare([(Path(f"<generated {i.name}>"), i) for i in insts], config,
                        on_table=lambda name: bar.advance(name), on_units=lambda n: bar.start("action tables", n))
        single = {name: get_solver(name).is_deterministic() for name in exact + panel}
        n_cells = sum(1 if single[n] else seeds for n in exact + panel) * len(preps)
        bar.start("cells", n_cells)
        not_run = 0
        for M in sorted({p.instance.n_sensors for p in preps}):
            cells = []
            for i, prep in enumerate(preps):
                if prep.instance.n_sensors != M:
                    continue
                k = prep.instance.m_max
                for name in exact + panel:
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
    df = pd.DataFrame(rows)
    for col in ("m_max", "n_sensors", "n_robots"):
        df[col] = df[col].astype(int)
    df["wall_s"] = df["wall_s"].astype(float)
    df = add_gaps(df)
    out_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out_dir / "results.csv", df.to_csv(index=False))
    scale_figure(_median_table(df, "wall_s"), _median_table(df, "gap"), sorted(df["n_sensors"].unique()),
                 exact, panel, out_dir / "figures" / "scale.png")
    atomic_write_text(out_dir / "report.md", render(df, exact, panel, dropped, seeds, time_limit_s,
                                                    time.perf_counter() - t_start))
    return out_dir / "report.md"


def _median_table(df: pd.DataFrame, value: str) -> pd.DataFrame:
    return df.groupby(["m_max", "n_sensors", "solver"])[value].median().unstack("solver")


def crossings(df: pd.DataFrame, exact, panel) -> list[str]:
    """For each learner and exact model: the smallest size with median speed-up >= 1x and >= 10x."""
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
                first = {t: next((int(M) for M, v in s.items() if v >= t), None) for t in (1, 10)}
                fmt = {t: ("never" if first[t] is None else str(first[t])) for t in first}
                lines.append(f"| `{name}` | `{ex}` | {k} | {fmt[1]} | {fmt[10]} |")
    return lines


def render(df, exact, panel, dropped, seeds, limit, elapsed) -> str:
    v = package_versions()
    L = ["# Scale study", ""]
    L.append(f"Generated {now_utc()} by `{command_line()}` in {elapsed:.0f} s; mes-bench {v['mes-bench']}, commit "
             f"`{git_commit()}`; {machine()}; " + ", ".join(f"{k} {x}" for k, x in v.items() if k != "mes-bench") + ".")
    L.append("")
    L.append(f"One generated instance per size (robots `ceil(M / 2)`, instance seed 7, continuous planner); "
             f"randomised solvers over {seeds} seeds (medians); time limit {limit:g} s per run. Speed-up: the exact "
             "model's median wall time over the solver's (the action table, shared by all, is excluded).")
    L.append("")
    if dropped:
        L.append("Exact models stopped at their time limit (not run at larger sizes): "
                 + ", ".join(f"`{n}` (m_max {k}) from {M} sensors" for (n, k), M in sorted(dropped.items())) + ".")
        L.append("")
    L.append("![scale](figures/scale.png)")
    L.append("")
    L.append("## Where the speed-up crosses 1x and 10x")
    L.append("")
    L.extend(crossings(df, exact, panel))
    L.append("")
    wall = _median_table(df, "wall_s")
    gap = _median_table(df, "gap")
    for k in sorted(df["m_max"].unique()):
        L.append(f"## m_max = {k}: median wall time (s) and gap")
        L.append("")
        cols = [c for c in list(exact) + list(panel) if c in wall.loc[k]]
        L.append("| sensors | robots | actions/robot | " + " | ".join(f"`{c}`" for c in cols) + " |")
        L.append("|" + "|".join(["---"] * (3 + len(cols))) + "|")
        for M in wall.loc[k].index:
            N = max(2, math.ceil(M / 2))
            cells = []
            for c in cols:
                t = wall.loc[k].loc[M, c]
                g = gap.loc[k].loc[M, c] if c in gap.loc[k] else math.nan
                if not np.isfinite(t):
                    cells.append("-")
                else:
                    cells.append(f"{t:.3g}" + (f" ({100 * g:.1f}%)" if c not in exact and np.isfinite(g) else ""))
            L.append(f"| {M} | {N} | {count_actions(M, k):,} | " + " | ".join(cells) + " |")
        L.append("")
    L.append("Cells: median wall time in seconds, and for learners, heuristics and the bound the median gap to the "
             "optimum in parentheses (bound: how far below; plans that miss a sensor have no gap).")
    L.append("")
    return "\n".join(L)
