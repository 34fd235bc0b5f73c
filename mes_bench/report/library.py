"""The library's reference run as a report: what the exact reference proved, per instance and family.

Reads a finished run of ``mes-bench references update`` (``results.csv``, ``run.json``) and the
library's ``references.csv``, and writes ``report.md`` and a figure: per instance the exact
solver's status, plan, bound and proven gap, how it ended (enumeration closed, tree, or why it
stopped), its plan at 10 s into the run against the best-known value (from its gap trace), and
the targets of the library: every instance of at most 120 sensors proven optimal, at most 250
within 0.5%, 500-1,000 within 2%, no run ending on the label limit, and a plan within 1% of the
best-known value 10 s in. Every figure in it is read from the run's own rows.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pandas as pd

from mes_bench.families import family_of
from mes_bench.fileio import atomic_write_text
from mes_bench.plotting.figure import plain_text
from mes_bench.report.load import load_results, read_record
from mes_bench.verify import read_references

#: The targets: (most sensors, largest proven gap allowed), smallest size first.
GAP_TARGETS = ((120, 0.0), (250, 0.005), (1000, 0.02))
#: Seconds into the run at which the plan is compared with the best-known value, and the share allowed.
EARLY_S, EARLY_SHARE = 10.0, 0.01


def _info(row) -> dict:
    try:
        out = json.loads(row["info"]) if isinstance(row.get("info"), str) else {}
    except ValueError:
        out = {}
    return out if isinstance(out, dict) else {}


def gap_target(n_sensors: int) -> float | None:
    """The largest proven gap the library's targets allow at this size (``None``: above every size)."""
    for most, gap in GAP_TARGETS:
        if n_sensors <= most:
            return gap
    return None


def incumbent_at(trace, seconds: float) -> float | None:
    """The incumbent energy ``seconds`` into a solve, from its ``gap_trace`` (``[t, incumbent, bound]``)."""
    best = None
    for t, inc, _ in trace or ():
        if t is not None and t <= seconds and inc is not None and math.isfinite(inc):
            best = inc
    return best


def library_rows(df: pd.DataFrame, references: dict[str, dict]) -> list[dict]:
    """One row per instance of a run's rows ``df`` (one solver's): its result and the targets it met."""
    rows = []
    for _, r in df.sort_values(["n_sensors", "instance"]).iterrows():
        info = _info(r)
        ref = references.get(r["instance"], {})
        best = ref.get("best_known_j", math.nan)
        energy, lower = float(r["energy_j"]), float(r["lower_bound_j"])
        gap = (energy - lower) / energy if math.isfinite(energy) and math.isfinite(lower) and energy > 0 else math.nan
        gap = max(gap, 0.0) if math.isfinite(gap) else gap
        early = incumbent_at(info.get("gap_trace"), EARLY_S)
        if early is None and float(r.get("build_s", math.inf)) <= EARLY_S:  # before the first node: the start plan
            early = info.get("start_energy_j")
        target = gap_target(int(r["n_sensors"]))
        stopped = str(info.get("stopped_by") or "")
        how = "open"
        enum = str(info.get("enumeration") or "")
        if r["status"] == "optimal":
            how = "enumeration" if enum.startswith("closed") else "tree"
        rows.append({
            "instance": r["instance"], "family": family_of(r["instance"]), "n_robots": int(r["n_robots"]),
            "n_sensors": int(r["n_sensors"]), "m_max": int(r["m_max"]), "status": r["status"], "energy_j": energy,
            "lower_bound_j": lower, "proven_gap": gap, "wall_s": float(r["wall_s"]), "how": how,
            "stopped_by": stopped or None, "enumeration": enum or None, "cuts": info.get("cuts"),
            "nodes": info.get("nodes"), "best_known_j": best,
            "early_j": early, "early_above": (early / best - 1) if early is not None and best > 0 else math.nan,
            "target_gap": target, "label_limit_end": stopped.startswith("label limit"),
            "meets_gap": target is not None and math.isfinite(gap) and gap <= target + 1e-12,
        })
    return rows


def _pct(x) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{100 * x:.2f}%"


def _early(x) -> str:
    return "start plan still running" if x is None or not math.isfinite(x) else _pct(x)


@plain_text
def _figure(rows: list[dict], path: Path) -> Path:
    from mes_bench.plotting.figure import new_figure, save_figure

    fig = new_figure(7.0, 4.2)
    ax = fig.add_subplot(1, 1, 1)
    fams = sorted({r["family"] for r in rows})
    for i, fam in enumerate(fams):
        sel = [r for r in rows if r["family"] == fam and math.isfinite(r["proven_gap"])]
        ax.scatter([r["n_sensors"] for r in sel], [max(100 * r["proven_gap"], 1e-3) for r in sel],
                   label=fam, marker="os^vD<>p"[i % 8], s=28)
    lo = min(r["n_sensors"] for r in rows) * 0.8
    for most, gap in GAP_TARGETS:  # each target over its range of sizes
        ax.hlines(max(100 * gap, 1e-3), lo, most, colors="grey", linestyles="dotted", linewidth=1)
        lo = most
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("sensors")
    ax.set_ylabel("proven gap (%), 0 drawn at 0.001%")
    ax.set_title("branch-price on the library: proven gap at the end of each run")
    ax.legend(fontsize=7, ncol=2)
    return save_figure(fig, path)


def write_library_report(run_dir: str | Path, lib_dir: str | Path, out_dir: str | Path,
                         solver: str = "branch-price") -> Path:
    """Write ``out_dir/report.md`` and ``out_dir/figures/proven_gap.png`` from a reference run."""
    run_dir, lib_dir, out_dir = Path(run_dir), Path(lib_dir), Path(out_dir)
    record = read_record(run_dir)
    refs = read_references(lib_dir / "references.csv")
    res = load_results(run_dir)
    res = res[res["solver"] == solver]
    rows = library_rows(res, refs)
    df = pd.DataFrame(rows)

    def one(col: str) -> str:
        vals = sorted({str(v) for v in res[col].dropna()}) if col in res else []
        return ", ".join(vals) if vals else "unknown"

    workers = int(pd.to_numeric(res["workers"], errors="coerce").max()) if "workers" in res and len(res) else 1
    lines = [
        "# The library's reference run",
        "",
        f"Written by `mes-bench references report` from the run in `{run_dir}` "
        f"(`{record.get('command', 'mes-bench references update')}`, "
        f"`{solver}`), commit `{one('git_commit')}`, {one('machine')}; time limit per cell: "
        f"{record.get('time_limit_s', 'see run.json')} s; cold route oracle per cell; up to {workers} cells at "
        "once (sharing the machine's cores). Every figure below is read from that run's "
        f"rows; the best-known values are those of `{lib_dir / 'references.csv'}` after the run.",
        "",
        "![proven gap per instance](figures/proven_gap.png)",
        "",
        f"Proven gap at the end of each `{solver}` run, (its plan's energy - its lower bound) / its plan's energy, "
        "against the "
        "instance's sensors (log scales, one marker per family; a proven optimum is drawn at 0.001%); the dotted "
        "steps are the library's targets over their ranges of sizes.",
        "",
        "## Targets",
        "",
    ]
    if rows:
        lo = 0
        for most, gap in GAP_TARGETS:
            lo, prev = most, lo
            sel = df[(df["n_sensors"] > prev) & (df["n_sensors"] <= most)]
            if not len(sel):
                continue
            met = int(sel["meets_gap"].sum())
            what = "proven optimal" if gap == 0 else f"proven within {100 * gap:g}%"
            missed = ", ".join(f"`{r.instance}` {_pct(r.proven_gap)}" for r in sel.itertuples() if not r.meets_gap)
            lines.append(f"- {prev + 1}-{most} sensors {what}: {met} of {len(sel)}"
                         + (f" (missed: {missed})" if missed else ""))
        ends = int(df["label_limit_end"].sum())
        lines.append(f"- runs ending on the label limit: {ends} of {len(df)}")
        large = df[df["n_sensors"] >= 160]
        ok = large[large["early_above"] <= EARLY_SHARE + 1e-12]
        missed = ", ".join(f"`{r.instance}` {_early(r.early_above)}" for r in large.itertuples()
                           if not r.early_above <= EARLY_SHARE + 1e-12)
        lines.append(f"- a plan within {100 * EARLY_SHARE:g}% of the best-known value {EARLY_S:g} s into the run, "
                     f"160 sensors and more: {len(ok)} of {len(large)}" + (f" (missed: {missed})" if missed else ""))
    lines += ["", "## Per instance", "",
              "How: `enumeration` (the routes within the root gap, closed by HiGHS), `tree` (branching), `open` "
              "(stopped on the time limit; the column says what the enumeration found). At 10 s: the plan the run "
              "held 10 s in, above the best-known value (read off the run's gap trace; a run with a 10 s limit "
              "differs, since the start plan's share and the MIPs' follow the limit).", "",
              "| instance | N x M, m_max | status | plan (J) | bound (J) | proven bound gap | wall (s) | how | cuts | nodes "
              "| at 10 s, E / best-known - 1 | enumeration |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['instance']} | {r['n_robots']} x {r['n_sensors']}, {r['m_max']} | {r['status']} | "
                     f"{r['energy_j']:.2f} | {r['lower_bound_j']:.2f} | {_pct(r['proven_gap'])} | {r['wall_s']:.1f} | "
                     f"{r['how']} | {r['cuts'] if r['cuts'] is not None else '-'} | "
                     f"{r['nodes'] if r['nodes'] is not None else '-'} | {_early(r['early_above'])} | "
                     f"{r['enumeration'] or '-'} |")
    out_dir.mkdir(parents=True, exist_ok=True)
    if rows:
        _figure(rows, out_dir / "figures" / "proven_gap.png")
    path = out_dir / "report.md"
    atomic_write_text(path, "\n".join(lines) + "\n")
    return path
