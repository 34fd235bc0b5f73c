"""The tidy results table: its schema, gaps against the best proven optimum, team rows.

The one owner of what a results table means: the bench writes it, the report, the studies
and ``mes-bench compare`` read it.

One row per instance x solver x seed. A partitioned instance's groups are solved as
separate units; :func:`team_rows` merges each solver's and seed's group rows into the
team's row (energies and times add up; the plan is acceptable when the union of the
groups' plans visits every sensor of the team exactly once).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd

from mes_bench.partition import combine_plans
from mes_bench.provenance import provenance

#: The exact solver added as the gap reference when the selection has none.
REFERENCE_SOLVER = "milp"

RESULT_COLUMNS = [
    "instance", "file", "instance_hash", "partition", "solver", "kind", "seed", "status", "energy_j", "lower_bound_j",
    "acceptable", "gap", "reference", "actions", "oracle", "iterations", "converged_at", "build_s", "solve_s", "wall_s",
    "routes", "options", "n_robots", "n_sensors", "m_max", "actions_per_robot", "planner", "energy_engine",
    "table_build_s", "table_cached", "segments_planned", "time_limit_s", "groups", "workers", "isolated", "resumed",
    "info",
    "error",
    "mes_bench_version", "git_commit", "python", "machine", "versions",
]


def relative_gap(x, y):
    """``Delta = |x - y| / max(x, y)`` (the paper's relative difference), elementwise."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        d = np.abs(x - y) / np.maximum(x, y)
    return np.where((x == y), 0.0, d)


def add_gaps(df: pd.DataFrame, references: dict | None = None) -> pd.DataFrame:
    """Fill ``gap`` against each instance's best proven optimum, and say which optimum (``reference``).

    The reference is the whole team's optimum (exact rows with status optimal and
    ``partition = none``) where one was proved; partitioned rows without it are compared with
    the best plan within the partition (the sum of the groups' optima); ``reference`` names
    which, and is empty where nothing was proved. The gap of a plan that does not visit every sensor
    exactly once is left empty: it would compare the energy of a different task. A bound's
    gap is that of its value, and a partitioned bound is not compared with the team optimum
    (it bounds the partitioned problem only).

    ``references`` (instance -> a row of a library's ``references.csv``: ``best_known_j``,
    ``lower_bound_j``, ``status``) serve where the run proved nothing itself: a ``proven``
    reference is the optimum (``library optimum``); an open one gives the gap to its lower bound,
    ``(x - LB) / x``, a proven upper bound on the true gap (``library bound``).
    """
    df = df.copy()
    part = df["partition"].fillna("none") if "partition" in df else pd.Series("none", index=df.index)
    proved = (df["kind"] == "exact") & (df["status"] == "optimal")
    team = df[proved & (part == "none")].groupby("instance")["energy_j"].min()
    within = df[proved & (part == "voronoi")].groupby("instance")["energy_j"].min()
    ref = df["instance"].map(team)
    label = pd.Series(np.where(ref.notna(), "team optimum", ""), index=df.index)
    fallback = df["instance"].map(within)
    use_within = ref.isna() & fallback.notna() & (part == "voronoi")
    ref = ref.where(~use_within, fallback)
    label = label.where(~use_within, "partition optimum")
    bound_rows = df["kind"] == "bound"
    value = np.where(bound_rows, df["lower_bound_j"],
                     np.where(df["acceptable"].astype(bool), df["energy_j"], np.nan))
    value = np.where(bound_rows & (part == "voronoi") & (label == "team optimum"), np.nan, value)
    if references:
        lib = df["instance"].map(lambda n: references.get(n))
        missing = ref.isna() & lib.notna() & (part == "none")
        proven = missing & lib.map(lambda r: r is not None and r.get("status") == "proven")
        bound = missing & ~proven & lib.map(lambda r: r is not None and np.isfinite(r.get("lower_bound_j", np.nan)))
        ref = ref.where(~proven, lib.map(lambda r: r["best_known_j"] if r is not None else np.nan))
        label = label.where(~proven, "library optimum")
        ref = ref.where(~bound, lib.map(lambda r: r["lower_bound_j"] if r is not None else np.nan))
        label = label.where(~bound, "library bound")
    df["gap"] = relative_gap(value, ref.to_numpy(dtype=float))
    df["reference"] = label
    return df


#: A text cell starting with one of these is read as a formula by spreadsheets (``=``, ``+``, ``-``,
#: ``@``, tab, carriage return); ``'`` is the escape itself. Such cells are written with a leading ``'``.
FORMULA_START = ("=", "+", "-", "@", "\t", "\r", "'")


def to_csv_text(df: pd.DataFrame) -> str:
    """``df`` as CSV text with every text cell that a spreadsheet would run as a formula prefixed with
    ``'`` (names come from files: an instance named ``=HYPERLINK(...)``); :func:`from_csv_frame` undoes it."""
    out = df.copy()
    for col in out.columns:
        if out[col].dtype == object or pd.api.types.is_string_dtype(out[col]):
            out[col] = out[col].map(lambda v: "'" + v if isinstance(v, str) and v.startswith(FORMULA_START) else v)
    return out.to_csv(index=False)


def from_csv_frame(df: pd.DataFrame) -> pd.DataFrame:
    """Undo :func:`to_csv_text`'s escape on a table read back (a leading ``'`` of a text cell dropped)."""
    for col in df.columns:
        if df[col].dtype == object or pd.api.types.is_string_dtype(df[col]):
            hit = df[col].map(lambda v: isinstance(v, str) and v.startswith("'")).astype(bool)
            if hit.any():  # only the escaped cells change: the column keeps its dtype
                df.loc[hit, col] = df.loc[hit, col].str[1:]
    return df


def exact_disagreement(proved_energies) -> float:
    """How far apart the optima that exact solvers proved for one problem are (J): 0 when they agree
    within ``1e-6`` relative (round-off), else the spread, which means a wrong bound or price."""
    e = pd.Series(proved_energies, dtype=float).dropna()
    if len(e) < 2:
        return 0.0
    spread = float(e.max() - e.min())
    return spread if spread > 1e-6 * max(float(e.min()), 1.0) else 0.0


def finish_table(rows: list[dict], references: dict | None = None) -> pd.DataFrame:
    """Rows -> the results table: provenance columns, gaps (:func:`add_gaps`), the fixed column
    order, sorted."""
    prov = provenance()
    df = pd.DataFrame(rows)
    for k, v in prov.items():  # rows that carry their own (the runner stamps each cell as it runs) keep it
        df[k] = df[k].fillna(v) if k in df else v
    if "lower_bound_j" in df:
        # energies are never negative, so 0 bounds every plan: a negative bound (an early Lagrangian
        # bound of column generation) says less than 0 and is stored as 0
        lb = pd.to_numeric(df["lower_bound_j"], errors="coerce")
        df["lower_bound_j"] = lb.where(~(lb < 0), 0.0)
    df = add_gaps(df, references)
    for col in RESULT_COLUMNS:
        if col not in df:
            df[col] = None
    df = df[RESULT_COLUMNS]
    order = {name: i for i, name in enumerate(dict.fromkeys(df["solver"]))}
    df["partition"] = df["partition"].fillna("none")
    df = df.assign(_o=df["solver"].map(order)).sort_values(["instance", "partition", "_o", "seed"], kind="stable")
    return df.drop(columns="_o").reset_index(drop=True)


def drawn_plan(g: pd.DataFrame) -> tuple[str, dict, float, str] | None:
    """The plan a report draws for one instance's rows: the proven team optimum, else the best
    acceptable plan (whole team first).

    Returns ``(solver, routes, energy, what)`` with ``what`` saying which it is, or ``None``.
    """
    part = g["partition"].fillna("none")
    planned = g[(g["routes"].fillna("") != "") & g["acceptable"].astype(bool)]
    for p, label in (("none", "optimal tours of the whole team"), ("voronoi", "best tours within the partition")):
        exact = planned[(planned["kind"] == "exact") & (planned["status"] == "optimal") & (part[planned.index] == p)]
        if len(exact):
            best = exact.loc[exact["energy_j"].idxmin()]
            return best["solver"], json.loads(best["routes"]), float(best["energy_j"]), label
    if len(planned):
        best = planned.loc[planned["energy_j"].idxmin()]
        return best["solver"], json.loads(best["routes"]), float(best["energy_j"]), "best plan found (not proven optimal)"
    return None


def _team_info(parts: list[dict], groups: int, moved: int) -> dict:
    """The first group's solver info, with the partition's size; ``nash`` only if every group's is."""
    infos = [json.loads(r.get("info") or "{}") for r in parts]
    info = {**infos[0], "groups": groups, "moved_sensors": moved}
    flags = [i.get("nash") for i in infos]
    info.pop("nash", None)
    if all(f is not None for f in flags):
        info["nash"] = all(flags)
    return info


def _is_missing(value) -> bool:
    return value is None or (isinstance(value, float) and math.isnan(value))


def team_rows(rows: list[dict], units: dict[str, list], parents: dict) -> tuple[list[dict], list[dict]]:
    """Merge the rows of partitioned instances' groups into one team row per solver and seed.

    Parameters
    ----------
    rows
        Every cell's row.
    units
        Parent instance name -> its prepared units (:class:`~mes_bench.bench.cell.Prepared`).
    parents
        Parent instance name -> its :class:`~mes_bench.instance.Instance`.

    Returns ``(team rows, group rows)``; unpartitioned rows pass through unchanged.
    """
    out, groups = [], []
    merged: dict[tuple, list[dict]] = {}
    for row in rows:
        if _is_missing(row.get("group")):
            out.append({**row, "groups": 1})
            continue
        groups.append(row)
        merged.setdefault((row["parent"], row["solver"], row["seed"]), []).append(row)
    for (parent, solver, seed), parts in merged.items():
        prepared = units[parent]
        if len(parts) != len(prepared):  # a deterministic solver's single seed, or a failed cell
            continue
        part = prepared[0].partition
        first = parts[0]
        planned = all(bool(r.get("routes")) for r in parts)
        plans = [json.loads(r["routes"]) for r in parts if r.get("routes")]
        routes, issues = combine_plans(parents[parent], plans)
        acceptable = planned and not issues and all(bool(r["acceptable"]) for r in parts)
        statuses = {r["status"] for r in parts}
        status = next((s for s in ("error", "no_solution", "infeasible", "time_limit", "max_iter", "skipped")
                       if s in statuses), first["status"])
        lb = [r["lower_bound_j"] for r in parts]
        team = {**first, "instance": parent, "group": None, "partition": "voronoi", "status": status,
                "groups": len(prepared),
                "energy_j": float(sum(r["energy_j"] for r in parts)) if planned else math.nan,
                "lower_bound_j": float(sum(lb)) if all(x is not None and np.isfinite(x) for x in lb) else math.nan,
                "acceptable": acceptable,
                "iterations": max((r["iterations"] or 0) for r in parts) if any(r["iterations"] for r in parts) else None,
                "converged_at": None,
                "build_s": float(sum(r["build_s"] for r in parts)), "solve_s": float(sum(r["solve_s"] for r in parts)),
                "wall_s": float(sum(r["wall_s"] for r in parts)),
                "routes": json.dumps(routes) if planned else "",
                "n_robots": parents[parent].n_robots, "n_sensors": parents[parent].n_sensors,
                "m_max": parents[parent].m_max,
                "actions_per_robot": max(r["actions_per_robot"] for r in parts),
                "table_build_s": float(sum(r["table_build_s"] for r in parts)),
                "table_cached": all(bool(r["table_cached"]) for r in parts),
                "resumed": all(bool(r.get("resumed")) for r in parts),
                "error": "; ".join(r["error"] for r in parts if r.get("error")),
                "info": json.dumps(_team_info(parts, len(prepared), len(part.moves)), sort_keys=True)}
        out.append(team)
    return out, groups
