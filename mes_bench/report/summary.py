"""Across instances: performance and gap profiles and a table per solver (``mes-bench summary``).

Definitions (the report states them too):

* **Problem.** One per instance. Where the whole team was solved (rows with ``partition =
  none``) the problem is the team's; an instance solved only within its communication groups
  is the partition's problem (its rows' plans are still plans of the team).
* **Entry.** A solver; where an instance was run both ways (``--partition both``) the rows
  within the partition are a separate entry, ``solver (partition)``. Bound solvers (kind
  ``bound``) have no plans: they are not entries and only supply bounds.
* **Best bound** of a problem. The proven optimum (an exact row with status ``optimal`` of that
  problem; the lowest if several) where there is one, else the largest lower bound reported by
  an exact or bound solver on that problem. A partition's bounds (sums over the groups) bound the
  partitioned problem only, so they never serve the team's problem. Without any bound the best
  plan found (the cheapest acceptable plan of any entry) stands in, and the text says so: such
  gaps understate the distance to the optimum.
* **Gap** of a run: Delta = |x - y| / max(x, y) of its energy x and the best bound y, for an
  acceptable plan (every sensor exactly once); infinite for a run without one.
* **Solved.** A run solves its instance when it returns an acceptable plan whose gap is at most
  the target (``target_gap``, default 1%; a proven optimum has gap 0).
* **Over seeds.** An entry's time on a problem is the median over its runs of the wall time of
  runs that solved it, infinite for runs that did not (so it solves when more than half its runs
  do); its gap is the median of its runs' gaps. An entry with no row for an instance did not
  solve it.
* **Performance profile** (Dolan and More 2002). With t the entry's time and t* the smallest
  time of any entry on that problem, rho(tau) is the fraction of all problems with t <= tau t*.
  Wall times below 1 us count as 1 us. **Gap profile**: the fraction of problems whose gap is at
  most x.
* **Reference** (the wall-time ratio's denominator): the strongest exact method of the problem,
  the exact entry that proved its optimum in every run with the smallest median wall time.
  The ratio is the entry's median wall time (all runs) over the reference's; its geometric mean
  is over the problems that have a reference and where the entry returned a plan in some run.
* **Wins**: problems where the entry's median gap is the smallest of all entries (ties, within
  1e-9, are wins for each).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from mes_bench.results import exact_disagreement, relative_gap
from mes_bench.report.format import fmt_time, md_code, md_text
from mes_bench.report.load import info_reason

#: A run's report gets the section across instances from this many instances on.
MIN_INSTANCES = 3
#: Default gap under which an acceptable plan counts as solving its instance.
TARGET_GAP = 0.01
#: Stems of the profile figures (kept free of instance maps in the same folder).
FIGURE_STEMS = ("profile_time", "profile_gap", "profile_gap_by_family")
RESERVED_FIGURE_STEMS = FIGURE_STEMS
#: Shortest wall time (s) a ratio is taken of.
MIN_WALL_S = 1e-6
_TIE = 1e-9


@dataclass
class Across:
    """Everything the section across instances shows.

    Attributes
    ----------
    problems
        One row per instance: ``instance, problem`` (team or partition), ``best_bound``,
        ``bound_kind`` (team optimum, team bound, partition optimum, partition bound, best plan
        found), ``best_plan``, ``reference`` (strongest exact entry, or empty), ``below_bound``
        (entries with a plan cheaper than the best bound: an inconsistency).
    time
        Problems x entries: performance ratio, the time to solve over the fastest solving time of
        any entry on that problem; ``inf`` where not solved.
    gap
        Problems x entries: median gap, ``inf`` without an acceptable plan.
    wall
        Problems x entries: median wall time (s) of all runs, NaN where the entry did not run or
        returned no plan in any run.
    ran
        Problems x entries: whether the entry has rows for the problem.
    entries
        One row per entry: ``entry, solver, kind``, in the order of the table.
    table
        The summary table per entry (numbers), in the same order.
    target_gap
        The gap under which a plan solves its instance.
    """

    problems: pd.DataFrame
    time: pd.DataFrame
    gap: pd.DataFrame
    wall: pd.DataFrame
    ran: pd.DataFrame
    entries: pd.DataFrame
    table: pd.DataFrame
    target_gap: float
    #: solvers skipped on every instance (not installed, too large everywhere): solver -> the first reason;
    #: they are listed under the table, not ranked in it
    not_run: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        return len(self.problems)


def profile_curve(values, *, start: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """A profile as a step function: ``x`` and the fraction of ``values`` at most ``x``.

    Parameters
    ----------
    values
        One value per problem (ratio or gap); ``inf`` or NaN for a problem not solved (it never
        counts, but it stays in the denominator).
    start
        The first ``x`` (1 for ratios, 0 for gaps).

    Returns
    -------
    (x, rho)
        ``x`` starts at ``start`` and holds every distinct finite value; ``rho[k]`` is the fraction
        of all values ``<= x[k]`` (draw with ``where="post"``).
    """
    v = np.asarray(values, dtype=float)
    if v.size == 0:
        return np.array([start]), np.array([0.0])
    finite = np.sort(v[np.isfinite(v)])
    xs = np.unique(np.concatenate([[start], finite[finite >= start]]))
    rho = np.searchsorted(finite, xs, side="right") / v.size
    return xs, rho


def _entry_labels(df: pd.DataFrame) -> pd.Series:
    both = df.groupby("instance")["partition"].agg(lambda p: set(p) >= {"none", "voronoi"})
    inst_both = df["instance"].map(both).fillna(False).astype(bool)
    within = inst_both & (df["partition"] == "voronoi")
    return df["solver"].where(~within, df["solver"] + " (partition)")


def _problem(g: pd.DataFrame, inst: str, reference: dict | None = None) -> dict:
    """The problem of one instance, its best bound and what the bound is (the library's reference,
    ``reference``, where the run proved nothing and its bound is higher than the run's)."""
    team = g[g["partition"] == "none"]
    rows, which = (team, "team") if len(team) else (g, "partition")
    proved = rows[(rows["kind"] == "exact") & (rows["status"] == "optimal") & rows["energy_j"].notna()]
    bounds = rows[rows["kind"].isin(["exact", "bound"])]["lower_bound_j"].dropna()
    plans = g[g["acceptable"] & g["energy_j"].notna()]
    best_plan = float(plans["energy_j"].min()) if len(plans) else math.nan
    lib_bound = math.nan
    if reference is not None and which == "team":
        lib_bound = float(reference["best_known_j"] if reference.get("status") == "proven"
                          else reference.get("lower_bound_j", math.nan))
    if len(proved):
        best, kind = float(proved["energy_j"].min()), f"{which} optimum"
    elif math.isfinite(lib_bound) and not (len(bounds) and float(bounds.max()) > lib_bound):
        best = lib_bound
        kind = "library optimum" if reference.get("status") == "proven" else "library bound"
    elif len(bounds):
        best, kind = float(bounds.max()), f"{which} bound"
    elif len(plans):
        best, kind = best_plan, "best plan found (no bound)"
    else:
        best, kind = math.nan, "nothing"
    return {"instance": inst, "problem": which, "best_bound": best, "bound_kind": kind, "best_plan": best_plan,
            "disagree_j": exact_disagreement(proved["energy_j"]),
            "best_plan_by": ", ".join(sorted(plans.loc[np.isclose(plans["energy_j"], best_plan, rtol=_TIE, atol=0),
                                                       "entry"].unique())) if len(plans) else ""}


def across(df: pd.DataFrame, target_gap: float = TARGET_GAP, references: dict | None = None) -> Across:
    """Profiles and the table per entry of a results table (one row per instance x solver x seed).

    See the module docstring for every definition; ``references`` (instance -> a library's
    ``references.csv`` row) supply the best bound where the run proved nothing.
    """
    if not (target_gap >= 0 and math.isfinite(target_gap)):
        raise ValueError(f"target_gap must be a finite number >= 0, got {target_gap!r}")
    used = ["instance", "partition", "solver", "kind", "seed", "status", "energy_j", "lower_bound_j", "acceptable",
            "wall_s", "info"]
    df = df[[c for c in used if c in df]].copy()  # only what is read: a results table has 40 columns
    # a solver skipped on every instance is not ranked (no plan anywhere would rank it last): it is named
    idle = df.groupby("solver", sort=False)["status"].agg(lambda s: bool((s == "skipped").all()))
    not_run = {str(name): _skip_reason(df.loc[df["solver"] == name]) for name in idle[idle].index}
    if len(not_run) == len(idle):  # nothing ran at all: every solver stays in the table, with no plan
        not_run = {}
    df = df[~df["solver"].isin(list(not_run))]
    df["partition"] = df["partition"].fillna("none") if "partition" in df else "none"
    df["acceptable"] = df["acceptable"].fillna(False).astype(bool)
    df["energy_j"] = pd.to_numeric(df["energy_j"], errors="coerce")
    df["lower_bound_j"] = pd.to_numeric(df.get("lower_bound_j", math.nan), errors="coerce")
    df["wall_s"] = pd.to_numeric(df["wall_s"], errors="coerce")
    df["entry"] = _entry_labels(df)
    probs = []
    for inst, g in df.groupby("instance", sort=True):
        probs.append(_problem(g, inst, (references or {}).get(inst)))
    problems = pd.DataFrame(probs).set_index("instance")
    plans = df[df["kind"] != "bound"].copy()
    best = plans["instance"].map(problems["best_bound"]).to_numpy(dtype=float)
    ok = plans["acceptable"].to_numpy() & np.isfinite(plans["energy_j"].to_numpy(dtype=float))
    gap = np.where(ok, relative_gap(plans["energy_j"].to_numpy(dtype=float), best), np.inf)
    plans["run_gap"] = np.where(np.isnan(gap), np.inf, gap)
    plans["solved"] = plans["run_gap"] <= target_gap + 1e-12
    plans["solve_time"] = np.where(plans["solved"], np.maximum(plans["wall_s"], MIN_WALL_S), np.inf)
    below = plans[ok & (plans["energy_j"].to_numpy(dtype=float) < best * (1 - 1e-6))]
    problems["below_bound"] = [", ".join(sorted(below.loc[below["instance"] == i, "entry"].unique()))
                               for i in problems.index]

    per = plans.groupby(["instance", "entry"], sort=False).agg(
        time=("solve_time", "median"), gap=("run_gap", "median"), wall=("wall_s", "median"),
        answered=("energy_j", lambda e: bool(e.notna().any())),
        kind=("kind", "first"), solver=("solver", "first"),
        proved_all=("status", lambda s: bool((s == "optimal").all())))
    insts = list(problems.index)
    order = list(dict.fromkeys(plans["entry"]))
    time = per["time"].unstack("entry").reindex(index=insts, columns=order).fillna(np.inf)
    gaps = per["gap"].unstack("entry").reindex(index=insts, columns=order).fillna(np.inf)
    wall = per["wall"].where(per["answered"]).unstack("entry").reindex(index=insts, columns=order)
    ran = per["kind"].unstack("entry").reindex(index=insts, columns=order).notna()
    meta = per.reset_index().drop_duplicates("entry").set_index("entry")
    # the reference: the exact entry that proved the problem's optimum fastest
    exact = per[(per["kind"] == "exact") & per["proved_all"]].reset_index()
    if len(problems):
        kinds = problems["problem"]
        is_team = exact["instance"].map(kinds).eq("team")
        exact = exact[~is_team | ~exact["entry"].str.endswith(" (partition)")]
    exact = exact.sort_values(["instance", "wall", "entry"], kind="stable").drop_duplicates("instance")
    problems["reference"] = exact.set_index("instance")["entry"].reindex(problems.index).fillna("")
    ref_wall = exact.set_index("instance")["wall"].reindex(insts)
    ratio = wall.clip(lower=MIN_WALL_S).div(ref_wall.clip(lower=MIN_WALL_S), axis=0)
    fastest = time.min(axis=1)
    perf = time.div(fastest.where(np.isfinite(fastest)), axis=0)
    rows = []
    n = len(insts)
    for e in order:
        g = gaps[e][ran[e]]
        r = ratio[e].dropna()
        best_gap = gaps.min(axis=1)
        wins = int((np.isfinite(gaps[e]) & (gaps[e] <= best_gap + _TIE)).sum())
        rows.append({
            "entry": e, "solver": meta.loc[e, "solver"], "kind": meta.loc[e, "kind"],
            "ran": int(ran[e].sum()), "solved": int(np.isfinite(time[e]).sum()),
            "median_gap": float(np.median(g)) if len(g) else math.nan,
            "worst_gap": float(g.max()) if len(g) else math.nan,
            "no_plan": int((~np.isfinite(g)).sum()),
            "geo_ratio": float(np.exp(np.log(r).mean())) if len(r) else math.nan, "ratio_over": len(r),
            "wins": wins, "fastest": int((perf[e] <= 1 + _TIE).sum()), "n": n})
    table = pd.DataFrame(rows)
    if len(table):
        key = table["median_gap"].fillna(np.inf)
        table = table.assign(_k=key, _r=table["geo_ratio"].fillna(np.inf)).sort_values(
            ["solved", "_k", "_r", "entry"], ascending=[False, True, True, True], kind="stable").drop(columns=["_k", "_r"])
        table = table.reset_index(drop=True)
    entries = table[["entry", "solver", "kind"]] if len(table) else pd.DataFrame(columns=["entry", "solver", "kind"])
    return Across(problems.reset_index(), perf, gaps, wall, ran, entries, table, target_gap, not_run)


def _skip_reason(rows: pd.DataFrame) -> str:
    """The first skip reason recorded in the rows' ``info`` (``"skipped"`` without one)."""
    reasons = [r for r in map(info_reason, rows.get("info", pd.Series(dtype=object))) if r]
    return reasons[0] if reasons else "skipped"


def _pct(x: float) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    return "no plan" if not math.isfinite(x) else f"{100 * x:.2f}%"


def _ratio(x: float) -> str:
    if x is None or not math.isfinite(x):
        return "-"
    return f"{x:.3g}x"


def definitions(a: Across) -> list[str]:
    """The definitions paragraph (what solved, best bound, the profiles and the reference mean)."""
    t = 100 * a.target_gap
    return [
        f"Over {a.n} instances. **Solved**: an acceptable plan (every sensor exactly once) within "
        f"{t:g}% (Delta) of the instance's best bound; a solver solves an instance when the median over its seeds "
        "does (the median of its runs' times, a run that did not solve counting as infinitely slow: more than half "
        "its runs must solve). **Best "
        "bound**: the proven optimum of the instance's problem (an exact solver's `optimal` row), else the library's "
        "reference where the instance has one (`references.csv` beside it: its proven optimum, or its bound where "
        "that is higher than the run's), else the largest lower bound an exact or bound solver reported for it. The problem is the whole team's where the team was "
        "solved, else the partition's (the sum of the communication groups' optima or bounds, which bound only "
        "the partitioned problem and never the team's). Where a run was made both ways, plans made within the "
        "partition are the entry `solver (partition)` and are measured against the team's best bound. Bound "
        "solvers only supply bounds.",
        "",
        "**Performance profile** (Dolan and More 2002): for each solver, the fraction of the instances it solves "
        "within tau times the fastest solving time of any solver on that instance. **Gap profile**: the fraction "
        "of instances where its (median) plan is within a gap x of the best bound. **Wall / reference**: the "
        "solver's median wall time over that of the instance's strongest exact method (the exact solver that "
        "proved the optimum in every run fastest), geometric mean over the instances that have one and where the "
        "solver returned a plan; below 1x is faster. **Wins**: instances where its median gap is the smallest (ties count for each); **fastest**: "
        "instances where it is the fastest to solve (rho(1)).",
    ]


def table_lines(a: Across) -> list[str]:
    """The summary table per solver."""
    head = ["solver", "kind", "solved", "median Delta", "worst Delta", "wall / reference (geo. mean)", "wins",
            "fastest"]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join(["---"] * len(head)) + "|"]
    for _, r in a.table.iterrows():
        solved = f"{r['solved']}/{r['n']}" + (f" (ran on {r['ran']})" if r["ran"] < r["n"] else "")
        worst = f"no plan on {r['no_plan']}" if r["no_plan"] else _pct(r["worst_gap"])
        ratio = _ratio(r["geo_ratio"]) + (f" over {r['ratio_over']}" if r["ratio_over"] and r["ratio_over"] < r["n"]
                                          else "")
        lines.append("| " + " | ".join([md_code(r['entry']), r["kind"], solved, _pct(r["median_gap"]), worst, ratio,
                                         str(r["wins"]), str(r["fastest"])]) + " |")
    return lines


def _families(a: Across) -> tuple[pd.Series, list[str]]:
    """Each instance's family (:func:`mes_bench.families.family_of`) and the families, ``other`` last."""
    from mes_bench.families import family_of

    fam = pd.Series([family_of(i) for i in a.gap.index], index=a.gap.index)
    return fam, sorted(fam.unique(), key=lambda f: (f == "other", f))


def family_lines(a: Across) -> list[str]:
    """Per solver and family: instances solved and the median gap over the family's instances
    (empty when every instance is of one family)."""
    fam, families = _families(a)
    if len(families) < 2:
        return []
    head = ["solver", *[f"{md_text(f)} ({int((fam == f).sum())})" for f in families]]
    lines = ["Per family (instances solved, median Delta over the family's instances):", "",
             "| " + " | ".join(head) + " |", "|" + "|".join(["---"] * len(head)) + "|"]
    for e in a.table["entry"]:
        cells = []
        for f in families:
            idx = fam.index[fam == f]
            solved = int(np.isfinite(a.time.loc[idx, e]).sum())
            cells.append(f"{solved}, {_pct(float(np.median(a.gap.loc[idx, e])))}")
        lines.append("| " + " | ".join([md_code(e), *cells]) + " |")
    return lines


def problem_lines(a: Across) -> list[str]:
    """One row per instance: its problem, best bound and what it is, best plan, reference."""
    lines = ["| instance | problem | best bound (J) | which | best plan (J) | by | reference |",
             "|---|---|---|---|---|---|---|"]
    for _, p in a.problems.iterrows():
        bb = "-" if not math.isfinite(p["best_bound"]) else f"{p['best_bound']:.2f}"
        bp = "-" if not math.isfinite(p["best_plan"]) else f"{p['best_plan']:.2f}"
        ref = md_code(p['reference']) if p["reference"] else "-"
        by = ", ".join(md_code(x) for x in p["best_plan_by"].split(", ")) if p["best_plan_by"] else "-"
        lines.append(f"| {md_text(p['instance'])} | {p['problem']} | {bb} | {p['bound_kind']} | {bp} | {by} | {ref} |")
    return lines


def figures(a: Across, folder: str | Path) -> dict[str, Path]:
    """Draw the two profiles into ``folder`` (``profile_time.png``, ``profile_gap.png``)."""
    from mes_bench.plotting.profiles import profile_figure

    folder = Path(folder)
    entries = list(a.table["entry"])
    t = 100 * a.target_gap
    solved = dict(zip(a.table["entry"], a.table["solved"]))
    planned = dict(zip(a.table["entry"], a.table["ran"] - a.table["no_plan"]))
    time_curves = {f"{e} ({solved[e]}/{a.n})": profile_curve(a.time[e].to_numpy(), start=1.0) for e in entries}
    gap_curves = {f"{e} ({planned[e]}/{a.n} with a plan)": profile_curve(a.gap[e].to_numpy(), start=0.0)
                  for e in entries}
    out = {}
    fam, families = _families(a)
    if len(families) >= 2:
        from mes_bench.plotting.profiles import family_profile_figure

        panels = {f"{f} ({int((fam == f).sum())})": {e: profile_curve(a.gap.loc[fam.index[fam == f], e].to_numpy(),
                                                                      start=0.0) for e in entries}
                  for f in families}
        out["family"] = family_profile_figure(panels, folder / f"{FIGURE_STEMS[2]}.png",
                                              xlabel="gap x to the best bound (%)",
                                              title="Gap profiles per instance family: the fraction of a family's "
                                                    "instances where the solver's plan is within x")
    return {
        **out,
        "time": profile_figure(time_curves, folder / f"{FIGURE_STEMS[0]}.png", log_x=True,
                               xlabel="tau: within this factor of the fastest solving time",
                               ylabel=f"fraction of {a.n} instances solved (gap <= {t:g}%)",
                               title="Performance profile (Dolan and More): time to an acceptable plan "
                                     f"within {t:g}% of the best bound"),
        "gap": profile_figure(gap_curves, folder / f"{FIGURE_STEMS[1]}.png", log_x=False, percent_x=True,
                              xlabel="gap x to the instance's best bound (Delta, %)",
                              ylabel=f"fraction of {a.n} instances within x",
                              title="Gap profile: the (median) plan's gap to the best bound"),
    }


def section(a: Across, fig_rel: dict[str, str] | None, heading: str = "##") -> str:
    """The section across instances as markdown (``fig_rel``: figure paths relative to the file)."""
    lines = [f"{heading} Across instances", ""]
    lines.extend(definitions(a))
    lines.append("")
    nobound = a.problems[a.problems["bound_kind"].str.startswith("best plan")]
    if len(nobound):
        lines.append(f"**{len(nobound)} instance(s) have no bound** ({', '.join(nobound['instance'])}): their gaps "
                     "are to the best plan found, which understates the distance to the optimum.")
        lines.append("")
    bad = a.problems[a.problems["below_bound"] != ""]
    for _, p in bad.iterrows():
        lines.append(f"**Warning: on {md_text(p['instance'])} a plan of {md_text(p['below_bound'])} is cheaper than the best bound "
                     f"({p['bound_kind']}, {p['best_bound']:.6g} J); an optimum or bound is wrong.**")
    if len(bad):
        lines.append("")
    lines.extend(table_lines(a))
    lines.append("")
    if a.not_run:
        lines.append("**Not run** (skipped on every instance, so not ranked): " + "; ".join(
            f"{md_code(name)}: {md_text(reason)}" for name, reason in a.not_run.items()) + ".")
        lines.append("")
    fam = family_lines(a)
    if fam:
        lines.extend(fam)
        lines.append("")
        if fig_rel and fig_rel.get("family"):
            lines.append(f"![gap profiles per family]({fig_rel['family']})")
            lines.append("")
            lines.append("Gap profiles per instance family: for each solver, the fraction of the family's instances "
                         "on which its (median) plan is within x of the instance's best bound (Delta); one colour "
                         "per solver in every panel.")
            lines.append("")
    if fig_rel:
        lines.append(f"![performance profile]({fig_rel['time']})")
        lines.append("")
        lines.append(f"Performance profile (Dolan and More): for each solver, the fraction of the {a.n} instances on "
                     f"which it reaches an acceptable plan within {100 * a.target_gap:g}% of the best bound in at most "
                     "tau times the fastest solver's time (log scale); the legend counts the instances it solved.")
        lines.append("")
        lines.append(f"![gap profile]({fig_rel['gap']})")
        lines.append("")
        lines.append(f"Gap profile: for each solver, the fraction of the {a.n} instances on which its (median) plan "
                     "is within x of the instance's best bound (Delta, in %); the legend counts the instances where "
                     "it returned a plan.")
        lines.append("")
    lines.append("Per instance: the problem, its best bound and the reference for wall-time ratios.")
    lines.append("")
    lines.extend(problem_lines(a))
    odd = a.problems[a.problems["disagree_j"] > 0] if "disagree_j" in a.problems else a.problems.iloc[:0]
    if len(odd):
        lines.append("")
        lines.append("**Warning: exact solvers disagree** (their proven optima differ: a wrong bound or price) on "
                     + ", ".join(f"{md_text(r['instance'])} (by {r['disagree_j']:.6g} J)" for _, r in odd.iterrows())
                     + ".")
    lines.append("")
    return "\n".join(lines)


def report_section(df: pd.DataFrame, out_dir: Path, draw: bool, target_gap: float = TARGET_GAP,
                   references: dict | None = None) -> str | None:
    """The run report's section across instances, or ``None`` under :data:`MIN_INSTANCES` instances."""
    if df["instance"].nunique() < MIN_INSTANCES:
        return None
    a = across(df, target_gap, references)
    rel = None
    if draw and len(a.table):
        paths = figures(a, Path(out_dir) / "figures")
        rel = {k: p.relative_to(out_dir).as_posix() for k, p in paths.items()}
    return section(a, rel)


def write_summary(run_dir: str | Path, out: str | Path | None = None, *, draw: bool = True,
                  target_gap: float = TARGET_GAP, command: str = "") -> Path:
    """``mes-bench summary``: read ``run_dir/results.csv``, write the summary markdown and figures.

    Parameters
    ----------
    run_dir
        A finished run's folder (or its ``results.csv``).
    out
        The markdown file (default ``run_dir/summary.md``); the figures go to ``figures/`` beside it.
    draw
        Draw the profile figures.
    target_gap
        The gap under which a plan solves its instance.
    command
        The command line, stated in the file.

    Raises
    ------
    InputError
        Missing or corrupt ``results.csv`` (file, field, reason).
    """
    from mes_bench.fileio import atomic_write_text
    from mes_bench.provenance import git_commit, now_utc
    from mes_bench.errors import InputError
    from mes_bench.report.load import load_results, read_record, record_references, results_path

    src = results_path(run_dir)
    df = load_results(src)
    out = Path(out) if out is not None else src.parent / "summary.md"
    try:  # the library references the run recorded, where it recorded any
        references = record_references(read_record(src.parent))
    except InputError:
        references = {}
    a = across(df, target_gap, references)
    rel = None
    if draw and len(a.table):
        paths = figures(a, out.parent / "figures")
        rel = {k: Path(_relpath(p, out.parent)).as_posix() for k, p in paths.items()}
    commits = sorted({str(c) for c in df["git_commit"].dropna()}) if "git_commit" in df else []
    lines = ["# mes-bench summary across instances", ""]
    lines.append(f"Generated {now_utc()} by {md_code(command or 'mes-bench summary ' + str(run_dir))} with mes-bench commit "
                 f"{md_code(git_commit())}, from {md_code(src)} ({len(df)} rows; the run's commit: "
                 f"{', '.join(md_code(c) for c in commits) or 'unknown'}).")
    lines.append("")
    if "time_limit_s" in df and df["time_limit_s"].notna().any():
        limits = sorted({float(x) for x in pd.to_numeric(df["time_limit_s"], errors="coerce").dropna()})
        lines.append("Time limit per cell: " + ", ".join(fmt_time(x) for x in limits) + ".")
        lines.append("")
    lines.append(section(a, rel, heading="##"))
    atomic_write_text(out, "\n".join(lines).rstrip() + "\n")
    return out


def _relpath(path: Path, start: Path) -> str:
    import os

    return os.path.relpath(path, start)
