"""The markdown report of a run: it reads the run's files, never a solver or a planner.

:func:`write_report` reads a finished run folder (``results.csv``, ``groups.csv`` and
``run.json``, the record :func:`mes_bench.bench.runner.run_record` wrote: settings, instances,
the planned tours to draw, each split) and :func:`render_report` turns those into the report.

Per instance: its size, the action table's cost, what was proved (the whole team's
optimum, or the best plan within the partition and the best proven bound), and the
solvers ranked by energy with their gap to that proven value, time, and speed-up over the
strongest exact method; a map of the best proven (else best found) tours, titled with
which it is. With at least :data:`~mes_bench.report.summary.MIN_INSTANCES` instances, a
section across instances (:mod:`mes_bench.report.summary`). Over several seeds, medians
with the range.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd

from mes_bench.fileio import atomic_write_text
from mes_bench.instance import parse_instance
from mes_bench.partition import Partition
from mes_bench.provenance import now_utc
from mes_bench.report.load import info_reason, load_results, read_record, record_references
from mes_bench.results import REFERENCE_SOLVER, exact_disagreement, relative_gap
from mes_bench.tours import tours_from_json
from mes_bench.fileio import figure_stems
from mes_bench.report.format import fmt_range, fmt_time, md_code, md_text
from mes_bench.report.summary import RESERVED_FIGURE_STEMS, report_section



def _nash(g: pd.DataFrame) -> str:
    """``k/n`` runs that ended at a pure Nash equilibrium of their game (learners only)."""
    flags = [json.loads(i or "{}").get("nash") for i in g["info"].fillna("")]
    flags = [f for f in flags if f is not None]
    return f"{sum(bool(f) for f in flags)}/{len(flags)}" if flags else "-"


def _variants(g: pd.DataFrame) -> str:
    """The distinct ``info["variant"]`` of a solver's rows (what a solver says it ran, e.g. a cost model)."""
    seen = []
    for text in g["info"].fillna("") if "info" in g else []:
        try:
            v = json.loads(text).get("variant") if text else None
        except (ValueError, AttributeError):
            v = None
        if v and v not in seen:
            seen.append(str(v))
    return ", ".join(seen)


def summarise(df: pd.DataFrame) -> pd.DataFrame:
    """One row per instance x partition x solver: medians over seeds, counts, speed-up.

    The speed-up is over the *strongest exact method* of that instance and partition: the
    exact solver that proved the optimum fastest (median wall time); ``reference_solver``
    names it.
    """
    df = df.copy()
    df["partition"] = df["partition"].fillna("none") if "partition" in df else "none"
    rows = []
    for (inst, part, solver), g in df.groupby(["instance", "partition", "solver"], sort=False):
        plan = g[g["routes"].fillna("") != ""]
        proved = (g["kind"] == "exact") & (g["status"] == "optimal")
        rows.append({
            "instance": inst, "partition": part, "solver": solver, "kind": g["kind"].iloc[0], "runs": len(g),
            "status": ", ".join(f"{k} x{v}" if v > 1 else k for k, v in g["status"].value_counts().items()),
            "energy_med": plan["energy_j"].median() if len(plan) else math.nan,
            "energy": fmt_range(plan["energy_j"]) if len(plan) else "-",
            "bound": fmt_range(g["lower_bound_j"]) if g["kind"].iloc[0] == "bound" else "",
            "gap_med": g["gap"].median(),
            "gap": fmt_range(g["gap"], pct=True),
            "reference": ", ".join(sorted({str(x) for x in g["reference"].dropna() if str(x)}))
                         if "reference" in g else "",
            "acceptable": f"{int(g['acceptable'].sum())}/{len(g)}",
            "iterations": fmt_range(g["iterations"], ".0f") if g["iterations"].notna().any() else "-",
            "wall_med": g["wall_s"].median(),
            "answered": bool((plan.shape[0] > 0) or g["lower_bound_j"].notna().any()),
            "acceptable_rate": float(g["acceptable"].astype(bool).mean()),
            "nash": _nash(g),
            "proved_all": bool(proved.all()),
            "variant": _variants(g),
        })
    out = pd.DataFrame(rows)
    strongest = out[(out["kind"] == "exact") & out["proved_all"]].sort_values("wall_med", kind="stable")
    strongest = strongest.drop_duplicates(["instance", "partition"]).set_index(["instance", "partition"])
    keys = list(zip(out["instance"], out["partition"]))
    out["reference_solver"] = [strongest["solver"].get(k, "") for k in keys]
    base = np.array([strongest["wall_med"].get(k, math.nan) for k in keys], dtype=float)
    out["speedup"] = base / out["wall_med"].to_numpy(dtype=float)
    return out


_KIND_ORDER = {"exact": 0, "local-search": 1, "heuristic": 2, "learner": 3, "bound": 4}


def _rank_key(row) -> tuple:
    """Plans first, the most often acceptable first, then by energy (equal to 1e-9 relative
    counts as a tie), then kind, then time."""
    e = float(row["energy_med"])
    has_plan = math.isfinite(e)
    bound = row["kind"] == "bound"
    return (bound, not has_plan, -row["acceptable_rate"], float(f"{e:.9e}") if has_plan else 0.0,
            _KIND_ORDER.get(row["kind"], 9), row["wall_med"], row["solver"])


def _library_line(ref: dict) -> str:
    """What the library's reference (``references.csv`` beside the instance) says, where the run proved nothing."""
    src = md_code(ref.get('file', 'references.csv'))
    if ref.get("status") == "proven":
        return (f"Library reference ({src}): optimum **{ref['best_known_j']:.2f} J** (proven); gaps are to it.")
    bound = ref.get("lower_bound_j")
    if bound is None or not math.isfinite(bound):
        return (f"Library reference ({src}): best known {ref['best_known_j']:.2f} J, no bound (open): "
                "no gap can be given.")
    return (f"Library reference ({src}): best known {ref['best_known_j']:.2f} J, best bound {bound:.2f} J (open); "
            "gaps are to the bound, (x - bound) / x, upper bounds on the true gaps.")


def _optimum_lines(g: pd.DataFrame, library_reference: dict | None = None) -> list[str]:
    """What was proved about an instance: the team optimum, the best within the partition, the price."""
    part = g["partition"].fillna("none")
    proved = (g["kind"] == "exact") & (g["status"] == "optimal")
    lines = []
    team, within = g[proved & (part == "none")], g[proved & (part == "voronoi")]
    has_team_rows, has_part_rows = bool((part == "none").any()), bool((part == "voronoi").any())
    team_best = team_lb = None
    if len(team):
        team_best = float(team["energy_j"].min())
        who = ", ".join(sorted(team.loc[np.isclose(team["energy_j"], team_best, rtol=1e-9, atol=1e-9), "solver"].unique()))
        lines.append(f"Optimum of the whole team: **{team_best:.2f} J** (proved by {who}).")
        spread = exact_disagreement(team["energy_j"])
        if spread:
            lines.append(f"**Warning: exact solvers disagree by {spread:.6g} J on this instance.**")
    elif has_team_rows:
        plans = g[(part == "none") & g["acceptable"].astype(bool)]
        bounds = g[(part == "none") & g["kind"].isin(["exact", "bound"])]["lower_bound_j"].dropna()
        team_lb = float(bounds.max()) if len(bounds) else None
        if len(plans):
            best = plans.loc[plans["energy_j"].idxmin()]
            text = f"No optimum of the whole team was proved. Best plan: **{best['energy_j']:.2f} J** ({md_code(best['solver'])})"
            if team_lb is not None:
                text += (f"; best proven bound: {team_lb:.2f} J, so the best plan is within "
                         f"{100 * relative_gap(best['energy_j'], team_lb):.2f}% of the optimum")
            lines.append(text + ".")
        else:
            lines.append("**No exact solver proved an optimum of the whole team, and no plan visits every sensor once.**")
    if has_part_rows:
        if len(within):
            w = float(within["energy_j"].min())
            who = ", ".join(sorted(within.loc[np.isclose(within["energy_j"], w, rtol=1e-9, atol=1e-9), "solver"].unique()))
            lines.append(f"Best plan within the partition: **{w:.2f} J** (the sum of the communication groups' optima, "
                         f"proved by {who}); it is not the team's optimum, which the split may exclude.")
            if team_best is not None:
                lines.append(f"Price of partitioning: the partition's best plan is {100 * relative_gap(w, team_best):.2f}% "
                             f"(Delta) from the team's optimum ({w - team_best:+.2f} J).")
            elif team_lb is not None:
                lines.append(f"Price of partitioning: at most {100 * relative_gap(w, team_lb):.2f}% (Delta against the "
                             "whole team's best proven bound).")
        else:
            lines.append("No exact solver proved the optimum of every communication group.")
    if library_reference is not None and not len(team):
        lines.append(_library_line(library_reference))
    if not lines:
        lines.append("**No exact solver proved an optimum here, so gaps are not available.**")
    return lines


_GAP_HEADERS = {"team optimum": "Delta to the team optimum",
                "partition optimum": "Delta to the best plan within the partition",
                "library optimum": "Delta to the library's proven optimum",
                "library bound": "bound gap to the library's best bound"}


def _gap_header(s: pd.DataFrame) -> str:
    """The gap column's header: which gap (docs/running.md) against which proven value."""
    refs = {r for r in s["reference"] if r} if "reference" in s else set()
    if len(refs) == 1:
        return _GAP_HEADERS.get(next(iter(refs)), f"Delta to the {next(iter(refs))}")
    return "Delta (bound gap where only a bound is known)"


def _budget_lines(g: pd.DataFrame) -> list[str]:
    """With battery budgets (v2): whether they bound the best acceptable plan (its tours within 1% of their
    budget, from the row's ``info``); nothing for an instance without budgets."""
    plans = g[g["acceptable"].astype(bool) & g["energy_j"].notna() & (g["partition"].fillna("none") == "none")]
    if not len(plans):
        return []
    best = plans.loc[plans["energy_j"].idxmin()]
    text = best["info"]  # a JSON object or empty: load_results checked
    near = (json.loads(text) if isinstance(text, str) and text.strip() else {}).get("tours_within_1pct_of_budget")
    if near is None:
        return []
    return [f"Battery budgets: {int(near)} of the best plan's tours ({md_code(best['solver'])}) use at least 99% of "
            f"their robot's battery_j" + (" (those budgets bind)." if near else " (none is within 1% of its budget)."), ""]


def instance_section(g: pd.DataFrame, summary: pd.DataFrame, instance, fig_rel: str | None,
                     library_reference: dict | None = None, caption: str | None = None) -> str:
    r0 = g.iloc[0]
    lines = [f"## {md_text(r0['instance'])}", ""]
    cached = r0["table_cached"]
    if isinstance(cached, (bool, np.bool_)) or cached in ("True", "False"):
        table_note = ("action table read from the cache" if str(cached) == "True"
                      else f"action table built in {fmt_time(float(r0['table_build_s']))}")
    else:
        table_note = "no action table (route oracle only)"
    lines.append(f"{md_code(r0['file'])}: {int(r0['n_robots'])} robots, {int(r0['n_sensors'])} sensors, "
                 f"m_max {int(r0['m_max'])}, {int(r0['actions_per_robot']):,} actions per robot; "
                 f"{r0['planner']} planner, {table_note}.")
    lines.append("")
    lines.extend(_optimum_lines(g, library_reference))
    lines.append("")
    lines.extend(_budget_lines(g))
    inst_summary = summary[summary["instance"] == r0["instance"]]
    parts = [p for p in ("none", "voronoi") if (inst_summary["partition"] == p).any()]
    for part in parts:
        s = inst_summary[inst_summary["partition"] == part].copy()
        s = s.iloc[sorted(range(len(s)), key=lambda i: _rank_key(s.iloc[i]))]
        if len(parts) > 1:
            lines.append("Whole team:" if part == "none" else "Within the partition (each group solved alone):")
            lines.append("")
        ref = next((x for x in s["reference_solver"] if x), "")
        head = ["rank", "solver", "kind", "status", "energy (J)", _gap_header(s), "acceptable", "NE", "iterations",
                "wall", f"speed-up vs {md_code(ref)}" if ref else "speed-up"]
        lines.append("| " + " | ".join(head) + " |")
        lines.append("|" + "|".join(["---"] * len(head)) + "|")
        for rank, (_, row) in enumerate(s.iterrows(), start=1):
            energy = row["energy"] if row["kind"] != "bound" else f"bound {row['bound']}"
            speed = (f"{row['speedup']:.2f}x" if ref and row["answered"] and math.isfinite(row["speedup"]) else "-")
            acceptable = "-" if row["kind"] == "bound" else row["acceptable"]
            lines.append("| " + " | ".join([
                str(rank), md_code(row['solver']) + (f" ({md_text(row['variant'])})" if row["variant"] else ""), row["kind"], row["status"], energy, row["gap"],
                acceptable, row["nash"], row["iterations"], fmt_time(row["wall_med"]), speed]) + " |")
        lines.append("")
    errs = g[g["error"].fillna("") != ""]
    for _, e in errs.iterrows():
        lines.append(f"- {md_code(e['solver'])} seed {e['seed']} failed: {md_text(e['error'])}")
    skipped = g[g["status"] == "skipped"]
    for _, e in skipped.drop_duplicates("solver").iterrows():
        reason = info_reason(e["info"])
        lines.append(f"- {md_code(e['solver'])} skipped: {md_text(reason)}")
    if len(errs) or len(skipped):
        lines.append("")
    if fig_rel:
        lines.append(f"![{md_text(r0['instance'])}: tours]({fig_rel})")
        lines.append("")
        if caption:
            lines.append(caption)
            lines.append("")
    return "\n".join(lines)


def _group_result(gr: pd.DataFrame) -> tuple[str, str]:
    """One group's row of the group table: what was proved (or the best plan and bound) and by whom."""
    if gr is None or not len(gr):
        return "-", "-"
    proved = gr[(gr["kind"] == "exact") & (gr["status"] == "optimal")]
    if len(proved):
        best = proved.loc[proved["energy_j"].idxmin()]
        who = ", ".join(sorted(proved.loc[np.isclose(proved["energy_j"], best["energy_j"], rtol=1e-9, atol=1e-9),
                                          "solver"].unique()))
        return f"{best['energy_j']:.2f} (optimum)", who
    plans = gr[gr["acceptable"].fillna(False).astype(bool) & gr["energy_j"].notna()]
    bounds = gr[gr["kind"].isin(["exact", "bound"])]["lower_bound_j"].dropna()
    parts = []
    if len(plans):
        best = plans.loc[plans["energy_j"].idxmin()]
        parts.append(f"best plan {best['energy_j']:.2f} ({md_code(best['solver'])})")
    if len(bounds):
        parts.append(f"bound {bounds.max():.2f}")
    return ("not proved" + (": " + ", ".join(parts) if parts else "")), "-"


def group_section(name: str, part, groups: pd.DataFrame | None, fig_rel: str | None) -> str:
    """The partition of one instance: its groups, moved sensors, what was proved about each group.

    A group's optimum is the optimum of that group's own problem (its robots, its sensors);
    their sum is the best plan within the partition, never the team's optimum.
    """
    how = (f"cliques: every two robots of a group in range; a clique cover, no cover has fewer than "
           f"{part.cover_lower_bound}" if part.reading == "clique" else
           "connected components: robots that reach each other, directly or by relay (`--groups component`)")
    lines = [f"Split into {len(part.groups)} communication groups ({how}); each group with sensors was solved on "
             f"its own. A group's optimum is "
             "that of its own robots and sensors; their sum is the best plan within the partition, not the "
             "whole team's optimum.", ""]
    lines.append("| group | robots | sensors | capacity | the group's optimum (J) | proved by |")
    lines.append("|---|---|---|---|---|---|")
    for g in part.groups:
        gr = None
        if groups is not None and len(groups):
            gr = groups[(groups["parent"] == name) & (groups["group"] == g.index)]
        opt, who = _group_result(gr) if g.sensor_ids else ("no sensors", "-")
        who = who if who == "-" else ", ".join(md_code(w) for w in who.split(", "))
        lines.append(f"| {g.index} | {md_text(', '.join(g.robot_ids))} | {len(g.sensor_ids)} | {g.capacity} | {opt} | {who} |")
    lines.append("")
    if part.moves:
        ids = {i: sid for g in part.groups for i, sid in zip(g.sensors, g.sensor_ids)}
        lines.append("Sensors moved out of an overfull region (nearest group with spare capacity first): "
                     + ", ".join(f"{ids.get(m.sensor, m.sensor)} g{m.from_group}->g{m.to_group} ({m.distance_m:.1f} m)"
                                 for m in part.moves) + ".")
    else:
        lines.append("No region held more sensors than its group can visit; no sensor moved.")
    lines.append("")
    if fig_rel:
        lines.append(f"![{md_text(name)}: groups and generalized Voronoi regions]({fig_rel})")
        lines.append("")
        lines.append(f"{md_text(name)}: each communication group in its own colour (its robots as arrows at their start "
                     "poses, its links as lines, its hull shaded and numbered); sensors as black triangles, the "
                     "generalized Voronoi boundaries dashed grey, and a sensor moved by rebalancing ringed in the "
                     "colour of the group that took it, with a dotted line to that group's hull.")
        lines.append("")
    return "\n".join(lines)


def write_report(out_dir: str | Path, *, figures: bool | None = None) -> Path:
    """Write ``out_dir/report.md`` (and ``figures/*.png``) from a finished run folder's files.

    ``figures`` overrides the run's setting (``None``: draw if the run planned its drawings).

    Raises
    ------
    InputError
        The folder holds no finished run (a missing or damaged ``results.csv`` or ``run.json``).
    """
    out_dir = Path(out_dir)
    df = load_results(out_dir / "results.csv")
    for col in ("error", "routes", "info", "reference", "file", "actions", "oracle"):  # text columns, empty not NaN
        if col in df:
            df[col] = df[col].astype(object).where(df[col].notna(), "")
    record = read_record(out_dir)
    groups = None
    if (out_dir / "groups.csv").is_file():
        from mes_bench.results import from_csv_frame

        groups = from_csv_frame(pd.read_csv(out_dir / "groups.csv", dtype={"instance": str, "solver": str,
                                                                           "parent": str}))
    return render_report(df, out_dir, record, groups=groups, figures=figures)


def render_report(df: pd.DataFrame, out_dir: str | Path, record: dict, *, groups: pd.DataFrame | None = None,
                  figures: bool | None = None) -> Path:
    """Write ``report.md`` (and ``figures/*.png`` where ``record`` holds drawings) from a results
    table and its run record (``run.json``'s content)."""
    out_dir = Path(out_dir)
    stored = record.get("instances", {})
    draw = bool(record.get("figures", False)) if figures is None else bool(figures)
    summary = summarise(df)
    r0 = df.iloc[0]
    seeds = sorted(df["seed"].unique())
    lines = ["# mes-bench run report", ""]
    lines.append(f"Generated {now_utc()} by mes-bench {r0['mes_bench_version']} "
                 f"(commit {md_code(r0['git_commit'])}), Python {r0['python']}, on {r0['machine']}.")
    lines.append("")
    if record.get("command"):
        lines.append(f"Command: {md_code(record['command'])}")
        lines.append("")
    tl = record.get("time_limit_s")
    limit = ("none" if tl is None else "auto (sensors / 50 s, from 1 s to 20 s; column `time_limit_s`)"
             if tl == "auto" else f"{tl:g} s")
    lines.append(f"Seeds: {', '.join(map(str, seeds))} (deterministic solvers run once); "
                 f"time limit per cell: {limit}; segment planner: {md_code(record.get('planner', '?'))}, "
                 f"energy engine: {md_code(record.get('energy_engine', '?'))}"
                 + (f"; route oracle: {record['oracle']} (`--oracle`)" if record.get("oracle") else "") + ".")
    lines.append("")
    lines.append("How to read it: energy is the team's total energy (J) of the returned plan; "
                 "gap is Delta = |x - y| / max(x, y) against a proven value, for plans that visit every sensor "
                 "exactly once (acceptable) and for bounds: the whole team's optimum where an exact solver proved "
                 "it, else, for plans made within the communication groups, the best plan within the partition "
                 "(the sum of the groups' optima, which is not the team's optimum); each table's gap column says "
                 "which, and an instance where nothing was proved has no gaps. Wall is the median wall-clock time "
                 "of `Solver.solve` (the action table, where one is needed, is shared by all solvers and timed "
                 "separately); speed-up is the median wall time of the strongest exact method of that table (the "
                 "exact solver that proved its optimum fastest, named in the column) over the solver's; NE counts "
                 "the learner runs that ended at a pure Nash equilibrium of their own game (utility and final "
                 "penalty). Over several seeds: median [min, max].")
    if record.get("reference_added"):
        lines.append("")
        lines.append(f"{md_code(record.get('reference_solver', REFERENCE_SOLVER))} was added to the selection as the exact "
                     "reference for gaps.")
    lines.append("")
    if "workers" in df and pd.to_numeric(df["workers"], errors="coerce").max() > 1:
        lines.append(f"**Timings were measured in parallel** (up to {int(pd.to_numeric(df['workers']).max())} cells "
                     "at once, column `workers` of results.csv): cells competed for the cores, so times are "
                     "comparable within this run only.")
        lines.append("")
    if "resumed" in df and df["resumed"].fillna(False).astype(bool).any():
        lines.append(f"{int(df['resumed'].fillna(False).astype(bool).sum())} cells were reused from an earlier "
                     "interrupted run in this folder (column `resumed`).")
        lines.append("")
    lines.append(f"Versions: {r0['versions'].replace(';', ', ')}.")
    lines.append("")
    across = report_section(df, out_dir, draw=draw, references=record_references(record))
    if across is not None:
        lines.append(across)
    stems = figure_stems(df["instance"].unique(), reserved=RESERVED_FIGURE_STEMS)
    for inst_name, g in df.groupby("instance", sort=True):
        fig_rel = None
        entry = stored.get(inst_name) or {}
        instance = parse_instance(entry["instance"], source=f"run.json: {inst_name}") if entry.get("instance") else None
        drawn = entry.get("drawn")
        if draw and instance is not None and drawn:
            from mes_bench.plotting.maps import tour_figure

            fig_rel = f"figures/{stems[inst_name]}.png"
            tour_figure(instance, tours_from_json(drawn["tours"]), out_dir / fig_rel,
                        title=f"{inst_name}: {drawn['what']} ({drawn['solver']}, {drawn['energy_j']:.1f} J)")
        caption = None
        if fig_rel:
            caption = (f"{md_text(inst_name)}: robots at their start poses (arrows), sensors (squares) and the "
                       f"{md_text(drawn['what'])} ({md_code(drawn['solver'])}, {drawn['energy_j']:.1f} J), one colour "
                       "per robot, each tour's energy in the legend.")
        lines.append(instance_section(g, summary, instance, fig_rel, entry.get("library_reference"), caption))
        if entry.get("partition") is not None:
            part = Partition.from_dict(entry["partition"])
            gfig = None
            if draw and instance is not None:
                from mes_bench.plotting.partition import partition_figure

                gfig = f"figures/{stems[inst_name]}_groups.png"
                partition_figure(instance, part, out_dir / gfig)
            lines.append(group_section(inst_name, part, groups, gfig))
    path = out_dir / "report.md"
    atomic_write_text(path, "\n".join(lines).rstrip() + "\n")
    return path
