"""Compare two runs cell by cell (``mes-bench compare RUN_A RUN_B``).

Cells are matched on ``instance, partition, solver, seed, options`` (options compared as JSON,
key order aside). Then, from A to B:

* **Errors** (exit status 1): a proven optimum that changed. An exact solver's cell proved
  (status ``optimal``) in both runs with energies that differ by more than ``energy_rtol``
  relative; a problem (instance and partition) whose proven optimum, the lowest over its exact
  solvers, differs between the runs; an acceptable plan in one run cheaper than the other
  run's proven optimum of the same problem. The optimum of a problem does not depend on the
  solver, the seed or the machine, so each is a bug (or a changed energy model, which the
  output then shows in every row).
* **Regressions and improvements**, per solver cell over its matched seeds (medians): fewer or
  more acceptable plans; fewer or more proven optima; a gap change beyond ``gap_band``
  (absolute, in Delta; where neither run has a gap, the relative change of the median energy,
  same band); a wall-time ratio beyond ``time_band`` (and by more than ``min_time_s``); with at
  least :data:`MIN_SEEDS_FOR_RANGE` seeds in both runs, a wall-time change also needs the two
  runs' ranges over seeds not to overlap.

Why a band: timings of identical runs on a loaded machine vary by more than a factor of two
(repeated HiGHS runs of one model, recorded in the shared NOTES), so wall-time changes are
flagged only as hints to re-measure; gaps and energies of seeded runs repeat bit
for bit unless a time limit cut them, so their band is small.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from mes_bench.errors import InputError, Issue
from mes_bench.report.format import fmt_time, md_code, md_text

KEY = ["instance", "partition", "solver", "seed", "options"]
GROUP = ["instance", "partition", "solver", "options"]
#: Default wall-time band: a ratio between 1/2 and 2 is noise.
TIME_BAND = 2.0
#: Wall-time changes smaller than this (s) are noise whatever the ratio.
MIN_TIME_S = 0.05
#: Gap (Delta, absolute) and relative energy changes up to this are noise.
GAP_BAND = 1e-3
#: Two proven optima that differ by more than this (relative) differ.
ENERGY_RTOL = 1e-6
#: With this many seeds in both runs, wall-time changes also need disjoint ranges.
MIN_SEEDS_FOR_RANGE = 3


def _norm_options(text) -> str:
    if text is None or (isinstance(text, float) and math.isnan(text)) or str(text).strip() == "":
        return "{}"
    try:
        return json.dumps(json.loads(text), sort_keys=True)
    except (TypeError, ValueError):
        return str(text)


def _keyed(df: pd.DataFrame, source: str) -> pd.DataFrame:
    df = df.copy()
    df["options"] = df["options"].map(_norm_options)
    df["partition"] = df["partition"].fillna("none")
    dup = df.duplicated(KEY, keep="first")
    if dup.any():
        k = int(np.flatnonzero(dup.to_numpy())[0])
        r = df.iloc[k]
        same = (df[KEY] == r[KEY]).all(axis=1).to_numpy()
        first = int(np.flatnonzero(same)[0])
        raise InputError(source, [Issue(f"line {k + 2}", f"duplicate cell (as line {first + 2}): instance "
                                                         f"{r['instance']!r}, partition {r['partition']!r}, solver "
                                                         f"{r['solver']!r}, seed {r['seed']}, options; a results "
                                                         "table has one row per cell")])
    return df


def _proved(df: pd.DataFrame) -> pd.Series:
    return (df["kind"] == "exact") & (df["status"] == "optimal") & df["energy_j"].notna()


def _differ(x: float, y: float, rtol: float) -> bool:
    return abs(x - y) > rtol * max(abs(x), abs(y), 1e-12)


@dataclass
class Comparison:
    """What changed from run A to run B (see the module docstring)."""

    matched: int
    only_a: pd.DataFrame
    only_b: pd.DataFrame
    errors: list[dict] = field(default_factory=list)
    regressions: list[dict] = field(default_factory=list)
    improvements: list[dict] = field(default_factory=list)
    unchanged: int = 0
    notes: list[str] = field(default_factory=list)
    bands: dict = field(default_factory=dict)

    @property
    def exit_code(self) -> int:
        """1 when a proven optimum changed, else 0."""
        return 1 if self.errors else 0


def changed_instances(a: pd.DataFrame, b: pd.DataFrame) -> set[str]:
    """Instances of both tables whose content hash (column ``instance_hash``) differs: the same name over
    other data, whose optima are expected to differ. Tables without the column (older runs) give none."""
    if "instance_hash" not in a or "instance_hash" not in b:
        return set()
    ha = a.dropna(subset=["instance_hash"]).groupby("instance")["instance_hash"].first()
    hb = b.dropna(subset=["instance_hash"]).groupby("instance")["instance_hash"].first()
    return {i for i in set(ha.index) & set(hb.index) if ha[i] != hb[i]}


def compare(a: pd.DataFrame, b: pd.DataFrame, *, source_a: str = "A", source_b: str = "B",
            time_band: float = TIME_BAND, min_time_s: float = MIN_TIME_S, gap_band: float = GAP_BAND,
            energy_rtol: float = ENERGY_RTOL) -> Comparison:
    """Match the cells of two results tables and classify every change.

    Parameters
    ----------
    a, b
        Results tables (:func:`mes_bench.report.load.load_results`).
    source_a, source_b
        Their names in messages.
    time_band
        Wall-time ratios within ``[1 / time_band, time_band]`` are noise (> 1).
    min_time_s
        Wall-time changes below this many seconds are noise.
    gap_band
        Gap (absolute) and relative energy changes up to this are noise.
    energy_rtol
        Relative tolerance under which two proven optima are the same.
    """
    if not (time_band > 1 and math.isfinite(time_band)):
        raise ValueError(f"time_band must be a finite number > 1, got {time_band!r}")
    for name, v in (("min_time_s", min_time_s), ("gap_band", gap_band), ("energy_rtol", energy_rtol)):
        if not (v >= 0 and math.isfinite(v)):
            raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
    a, b = _keyed(a, source_a), _keyed(b, source_b)
    changed = changed_instances(a, b)
    m = a.merge(b, on=KEY, how="outer", suffixes=("_a", "_b"), indicator=True)
    both = m[m["_merge"] == "both"].copy()
    only_a = m[m["_merge"] == "left_only"][KEY]
    only_b = m[m["_merge"] == "right_only"][KEY]
    out = Comparison(matched=len(both), only_a=only_a, only_b=only_b,
                     bands={"time_band": time_band, "min_time_s": min_time_s, "gap_band": gap_band,
                            "energy_rtol": energy_rtol})

    # -- errors: proven optima -------------------------------------------------------------
    for _, r in both.iterrows():
        if r["instance"] in changed:
            continue
        if (r["kind_a"] == "exact" and r["status_a"] == "optimal" and r["status_b"] == "optimal"
                and np.isfinite(r["energy_j_a"]) and np.isfinite(r["energy_j_b"])
                and _differ(r["energy_j_a"], r["energy_j_b"], energy_rtol)):
            out.errors.append({"instance": r["instance"], "partition": r["partition"], "what":
                               f"{md_code(r['solver'])} seed {r['seed']}: its proven optimum changed",
                               "a": r["energy_j_a"], "b": r["energy_j_b"]})
    opt_a = a[_proved(a)].groupby(["instance", "partition"])["energy_j"].min()
    opt_b = b[_proved(b)].groupby(["instance", "partition"])["energy_j"].min()
    for key in sorted(set(opt_a.index) & set(opt_b.index)):
        if key[0] in changed:
            continue
        if _differ(opt_a[key], opt_b[key], energy_rtol):
            out.errors.append({"instance": key[0], "partition": key[1],
                               "what": "the problem's proven optimum (lowest over its exact solvers) changed",
                               "a": opt_a[key], "b": opt_b[key]})
    flagged = {(e["instance"], e["partition"]) for e in out.errors}
    for plans, opt, label, other in ((a, opt_b, "A", "B"), (b, opt_a, "B", "A")):
        ok = plans[plans["acceptable"] & plans["energy_j"].notna()]
        for key, g in ok.groupby(["instance", "partition"]):
            if key in opt.index and key not in flagged and key[0] not in changed:
                cheap = g[g["energy_j"] < opt[key] * (1 - energy_rtol)]
                if len(cheap):
                    r = cheap.loc[cheap["energy_j"].idxmin()]
                    out.errors.append({"instance": key[0], "partition": key[1],
                                       "what": f"a plan of {md_code(r['solver'])} (seed {r['seed']}) in {label} is cheaper "
                                               f"than {other}'s proven optimum",
                                       "a": r["energy_j"] if label == "A" else opt[key],
                                       "b": opt[key] if label == "A" else r["energy_j"]})
    # -- regressions and improvements per solver cell ------------------------------------------
    for key, g in both.groupby(GROUP, sort=True):
        found = _changes(g, time_band, min_time_s, gap_band)
        base = dict(zip(GROUP, key), seeds=len(g))
        for kind, what, va, vb, change in found:
            (out.regressions if kind == "worse" else out.improvements).append(
                {**base, "what": what, "a": va, "b": vb, "change": change})
        if not found:
            out.unchanged += 1
    out.notes = _notes(a, b) + [f"instance {md_text(inst)} differs between the runs (its content hash changed): its "
                                "optima and plans are not compared as errors" for inst in sorted(changed)]
    return out


def _changes(g: pd.DataFrame, time_band: float, min_time_s: float, gap_band: float) -> list[tuple]:
    """The changes of one solver cell over its matched seeds: ``(worse|better, what, A, B, change)``."""
    found = []
    n = len(g)
    acc_a, acc_b = int(g["acceptable_a"].sum()), int(g["acceptable_b"].sum())
    if acc_a != acc_b:
        found.append(("worse" if acc_b < acc_a else "better", "acceptable plans", f"{acc_a}/{n}", f"{acc_b}/{n}",
                      f"{acc_b - acc_a:+d}"))
    if (g["kind_a"] == "exact").all():
        pa, pb = int((g["status_a"] == "optimal").sum()), int((g["status_b"] == "optimal").sum())
        if pa != pb:
            found.append(("worse" if pb < pa else "better", "proven optima", f"{pa}/{n}", f"{pb}/{n}", f"{pb - pa:+d}"))
    ga, gb = g["gap_a"].median(), g["gap_b"].median()
    if np.isfinite(ga) and np.isfinite(gb):
        if abs(gb - ga) > gap_band:
            found.append(("worse" if gb > ga else "better", "median gap", f"{100 * ga:.2f}%", f"{100 * gb:.2f}%",
                          f"{100 * (gb - ga):+.2f} points"))
    else:
        ea = g.loc[g["acceptable_a"], "energy_j_a"].median()
        eb = g.loc[g["acceptable_b"], "energy_j_b"].median()
        if np.isfinite(ea) and np.isfinite(eb) and ea > 0 and abs(eb - ea) / ea > gap_band:
            found.append(("worse" if eb > ea else "better", "median energy of acceptable plans", f"{ea:.2f} J",
                          f"{eb:.2f} J", f"{100 * (eb - ea) / ea:+.2f}%"))
    wa, wb = g["wall_s_a"].astype(float), g["wall_s_b"].astype(float)
    ma, mb = float(wa.median()), float(wb.median())
    if ma > 0 and mb > 0 and abs(mb - ma) > min_time_s:
        ratio = mb / ma
        apart = True
        if n >= MIN_SEEDS_FOR_RANGE:
            apart = wb.min() > wa.max() if ratio > 1 else wb.max() < wa.min()
        if (ratio > time_band or ratio < 1 / time_band) and apart:
            found.append(("worse" if ratio > 1 else "better", "median wall time", fmt_time(ma), fmt_time(mb),
                          f"{ratio:.2f}x"))
    return found


def _notes(a: pd.DataFrame, b: pd.DataFrame) -> list[str]:
    """Differences of setup that explain changes: commits, machines, time limits, planners."""
    notes = []
    for col, what in (("git_commit", "commit"), ("machine", "machine"), ("time_limit_s", "time limit per cell (s)"),
                      ("planner", "segment planner"), ("energy_engine", "energy engine"), ("workers", "cells at once")):
        if col in a and col in b:
            va = sorted({str(x) for x in a[col].dropna()})
            vb = sorted({str(x) for x in b[col].dropna()})
            if va != vb:
                notes.append(f"{what}: A {', '.join(va) or '-'}; B {', '.join(vb) or '-'}")
    return notes


def _fmt(x) -> str:
    if isinstance(x, (float, np.floating)):
        return "-" if not math.isfinite(x) else f"{x:.6g}"
    return str(x)


def render(c: Comparison, source_a: str, source_b: str, a: pd.DataFrame, b: pd.DataFrame, command: str = "",
           max_listed: int = 20) -> str:
    """The comparison as markdown."""
    from mes_bench.provenance import git_commit, now_utc

    def commits(df):
        return ", ".join(md_code(x) for x in sorted({str(v) for v in df.get("git_commit", pd.Series()).dropna()})) or "?"

    L = ["# mes-bench compare", ""]
    L.append(f"Generated {now_utc()} by {md_code(command or 'mes-bench compare')} with mes-bench commit {md_code(git_commit())}.")
    L.append("")
    L.append(f"- A: {md_code(source_a)}, {len(a)} rows, commit {commits(a)}")
    L.append(f"- B: {md_code(source_b)}, {len(b)} rows, commit {commits(b)}")
    L.append("")
    L.append(f"{c.matched} cells matched on instance, partition, solver, seed and options; {len(c.only_a)} only in A, "
             f"{len(c.only_b)} only in B. Solver cells (over their matched seeds): {len(c.regressions)} regression(s), "
             f"{len(c.improvements)} improvement(s), {c.unchanged} unchanged within the bands.")
    L.append("")
    bands = c.bands
    L.append(f"Noise bands: wall-time ratios of medians over seeds within {1 / bands['time_band']:.3g}x-"
             f"{bands['time_band']:.3g}x, or changes under {fmt_time(bands['min_time_s'])}, are noise (with "
             f"{MIN_SEEDS_FOR_RANGE}+ seeds in both runs a change also needs disjoint ranges over seeds): identical runs "
             "on a loaded machine have differed by more than a factor of two, so a flagged time is a reason to "
             f"re-measure, not a verdict. Gap changes up to {100 * bands['gap_band']:.3g} percentage points (and relative "
             f"energy changes up to {100 * bands['gap_band']:.3g}% where there is no gap) are noise: seeded runs repeat "
             f"unless a time limit cut them. Proven optima must agree to {bands['energy_rtol']:.0e} (relative).")
    L.append("")
    if c.notes:
        L.append("Setup differences: " + "; ".join(c.notes) + ".")
        L.append("")
    L.append("## Errors: proven optima that changed")
    L.append("")
    if c.errors:
        L.append("| instance | partition | what | A (J) | B (J) | change |")
        L.append("|---|---|---|---|---|---|")
        for e in c.errors:
            rel = (e["b"] - e["a"]) / max(abs(e["a"]), 1e-12)
            L.append(f"| {md_text(e['instance'])} | {md_text(e['partition'])} | {e['what']} | {e['a']:.6f} | {e['b']:.6f} | "
                     f"{100 * rel:+.4g}% |")
    else:
        L.append("None: every optimum proved in both runs agrees.")
    L.append("")
    for title, items in (("Regressions", c.regressions), ("Improvements", c.improvements)):
        L.append(f"## {title}")
        L.append("")
        if not items:
            L.append("None beyond the noise bands.")
            L.append("")
            continue
        L.append("| instance | partition | solver | seeds | what | A | B | change |")
        L.append("|---|---|---|---|---|---|---|---|")
        for r in items:
            opts = "" if r["options"] == "{}" else f" {md_code(r['options'])}"
            L.append(f"| {md_text(r['instance'])} | {md_text(r['partition'])} | {md_code(r['solver'])}{opts} | {r['seeds']} | {r['what']} | "
                     f"{r['a']} | {r['b']} | {r['change']} |")
        L.append("")
    for label, frame in (("A", c.only_a), ("B", c.only_b)):
        if len(frame):
            L.append(f"## Cells only in {label}")
            L.append("")
            L.append(", ".join(f"{md_text(r.instance)}/{md_text(r.partition)}/{md_code(r.solver)}/seed {r.seed}"
                               for r in frame.head(max_listed).itertuples())
                     + (f", and {len(frame) - max_listed} more" if len(frame) > max_listed else "") + ".")
            L.append("")
    return "\n".join(L).rstrip() + "\n"


def compare_runs(run_a: str | Path, run_b: str | Path, **bands) -> tuple[Comparison, pd.DataFrame, pd.DataFrame,
                                                                        str, str]:
    """Load both runs' ``results.csv`` and compare them.

    Returns ``(comparison, a, b, source_a, source_b)``.

    Raises
    ------
    InputError
        Either table missing or corrupt, or no cell in common.
    """
    from mes_bench.report.load import load_results, results_path

    fa, fb = results_path(run_a), results_path(run_b)
    a, b = load_results(fa), load_results(fb)
    c = compare(a, b, source_a=str(fa), source_b=str(fb), **bands)
    if c.matched == 0:
        raise InputError(fb, [Issue("(file)", f"no cell matches one of {fa} (instance, partition, solver, seed, "
                                              "options): these runs have nothing to compare")])
    return c, a, b, str(fa), str(fb)
