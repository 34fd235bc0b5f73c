"""Turn a pytest-benchmark JSON file into a markdown table (``mes-bench bench-report``)."""

from __future__ import annotations

import json
import math
from pathlib import Path

from mes_bench.errors import InputError, Issue
from mes_bench.report.format import fmt_time


#: ``extra_info`` keys shown as columns, in this order of preference (at most :data:`EXTRA_COLUMNS` per
#: group, those most of its benchmarks have); the JSON file keeps every key.
EXTRA_PREFERENCE = ("solver", "sizes", "time_limit_s", "status", "delta", "above_opt", "proven_gap",
                    "above_best_known", "median_above_opt", "max_above_opt", "energy_j", "acceptable", "segments_planned", "peak_bytes", "estimate_bytes", "peak_rss_mb",
                    "stopped_by", "meets_target")
EXTRA_COLUMNS = 5
#: Column headers of the gap keys, each naming its gap (docs/running.md: Delta, bound gap, ratio); other keys
#: are their own header.
EXTRA_HEADERS = {"delta": "Delta to opt.", "above_opt": "E / opt - 1", "proven_gap": "bound gap (proven)",
                 "above_best_known": "E / best-known - 1", "median_above_opt": "median E / opt - 1",
                 "max_above_opt": "max E / opt - 1"}
#: The solver's own time, where a benchmark times a whole process (one round): shown as the headline.
OWN_TIME_KEYS = ("wall_s", "solve_s")


def _cell(v) -> str:
    """An ``extra_info`` value in a table cell: floats to 4 digits, anything longer than 40 characters cut."""
    if isinstance(v, float):
        return "-" if math.isnan(v) else f"{v:.4g}"
    text = json.dumps(v, separators=(",", ":")) if isinstance(v, (list, dict)) else str(v)
    return text if len(text) <= 40 else text[:37] + "..."


def _extra_columns(items: list) -> list[str]:
    counts: dict[str, int] = {}
    for b in items:
        for k in b.get("extra_info", {}):
            counts[k] = counts.get(k, 0) + 1
    common = [k for k in EXTRA_PREFERENCE if counts.get(k, 0) * 2 >= len(items)]
    return common[:EXTRA_COLUMNS]


def _own_time(b: dict) -> float | None:
    """The solver's own time of a one-round benchmark that recorded it (a timed subprocess), else ``None``."""
    if b["stats"].get("rounds", 0) != 1:
        return None
    info = b.get("extra_info", {})
    for key in OWN_TIME_KEYS:
        v = info.get(key)
        if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v):
            return float(v)
    return None


def _group(b: dict) -> str:
    """The benchmark's group, or for one without: its file and test function."""
    if b.get("group"):
        return str(b["group"])
    full = b.get("fullname", b["name"])
    file, _, test = full.partition("::")
    stem = Path(file).stem.removeprefix("test_bench_")
    return f"{stem}: {test.split('[')[0]}" if test else stem


def load_benchmarks(path: str | Path) -> dict:
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(path, [Issue("(file)", "no such file")]) from None
    except json.JSONDecodeError as exc:
        raise InputError(path, [Issue("(file)", f"malformed JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}")]) from None
    if not isinstance(data, dict) or not isinstance(data.get("benchmarks"), list):
        raise InputError(path, [Issue("benchmarks", "not a pytest-benchmark JSON file (no 'benchmarks' list)")])
    for k, b in enumerate(data["benchmarks"]):
        if not isinstance(b, dict) or "stats" not in b or "name" not in b:
            raise InputError(path, [Issue(f"benchmarks[{k}]", "missing 'name' or 'stats'")])
    return data


def _provenance(data: dict) -> str:
    info, commit = data.get("machine_info", {}), data.get("commit_info", {})
    cpu = info.get("cpu", {}).get("brand_raw") or info.get("processor") or "?"
    return (f"{data.get('datetime', '?')}; Python {info.get('python_version', '?')} on {cpu}; "
            f"commit `{str(commit.get('id', '?'))[:12]}`{' (dirty)' if commit.get('dirty') else ''}")


def _key(b: dict) -> str:
    return str(b.get("fullname") or b["name"])


def merge(parts: list[dict]) -> tuple[list[dict], list[int]]:
    """The benchmarks of several runs' files, a later file's benchmark replacing an earlier one of the
    same test (``fullname``), in the first file's order with the new ones after; and for each, the index
    of the file it comes from."""
    where: dict[str, tuple[int, dict]] = {}
    order: list[str] = []
    for k, data in enumerate(parts):
        for b in data["benchmarks"]:
            key = _key(b)
            if key not in where:
                order.append(key)
            where[key] = (k, b)
    return [where[key][1] for key in order], [where[key][0] for key in order]


def render(data: dict | list[dict], source: str | list[str] = "", out: str | None = None,
           written_by: str | list[str | None] | None = None) -> str:
    """Markdown: one table per benchmark group, rows sorted by their headline time (:func:`_own_time`,
    else the median).

    With ``source`` the header states how the file was made: the pytest-benchmark command that
    wrote it (``written_by``; default the whole benchmark run) and the ``bench-report`` command that
    rendered it (to ``out``). Several files (lists of data, sources and commands, in order) are
    merged by :func:`merge`: a later file's run of a benchmark replaces an earlier one, and each
    group says which file (commit, date) its rows come from.
    """
    parts = data if isinstance(data, list) else [data]
    sources = source if isinstance(source, list) else [source]
    wrote_by = written_by if isinstance(written_by, list) else [written_by] * len(parts)
    lines = ["# Benchmarks", ""]
    if sources and sources[0]:
        render_cmd = "mes-bench bench-report " + " ".join(sources) + (f" --out {out}" if out else "") + "".join(
            f" --written-by '{w}'" for w in wrote_by if w)
        wrote = [w or f"pytest benchmarks --benchmark-only --benchmark-json={src}" for src, w in zip(sources, wrote_by)]
        made = [f"`{src}`, written by `{w}` ({_provenance(d)})" for src, d, w in zip(sources, parts, wrote)]
        if len(parts) == 1:
            lines.append(f"From `{sources[0]}`, written by `{wrote[0]}` and rendered by `{render_cmd}`.")
            lines.append(_provenance(parts[0]) + ".")
        else:
            lines.append(f"Rendered by `{render_cmd}` from {len(parts)} files, a later file's run of a benchmark "
                         "replacing an earlier one (each group names its file):")
            lines.append("")
            lines += [f"{k + 1}. {m}" for k, m in enumerate(made)]
    else:
        lines.append("")
        lines.append(_provenance(parts[0]) + ".")
    lines.append("")
    benchmarks, origin = merge(parts)
    groups: dict[str, list] = {}
    for b, k in zip(benchmarks, origin):
        groups.setdefault(_group(b), []).append((b, k))
    lines.append("`time` is the solver's own time where a benchmark times a whole process in one round (its "
                 "`wall_s` or `solve_s`; the process's time is in `process`), else pytest-benchmark's median. "
                 "A few `extra_info` keys are columns; the JSON file holds every one.")
    lines.append("")
    for group, tagged in groups.items():
        items = [b for b, _ in tagged]
        extra = _extra_columns(items)
        own = any(_own_time(b) is not None for b in items)
        lines.append(f"## {group}")
        lines.append("")
        if len(parts) > 1:
            files = sorted({k for _, k in tagged})
            lines.append("From " + ", ".join(f"file {k + 1} (`{sources[k]}`)" if sources and sources[0]
                                             else f"file {k + 1}" for k in files) + ".")
            lines.append("")
        head = ["benchmark", "time"] + (["process"] if own else []) + ["IQR", "min", "rounds"] + [EXTRA_HEADERS.get(k, k) for k in extra]
        lines.append("| " + " | ".join(head) + " |")
        lines.append("|" + "---|" * len(head))

        def headline(b):
            t = _own_time(b)
            return t if t is not None else b["stats"].get("median", math.inf)

        for b in sorted(items, key=headline):
            st, info = b["stats"], b.get("extra_info", {})
            row = [f"`{b['name']}`", fmt_time(headline(b))]
            if own:
                row.append(fmt_time(st.get("median")) if _own_time(b) is not None else "-")
            row += [fmt_time(st.get("iqr")), fmt_time(st.get("min")), str(st.get("rounds", "-"))]
            row += [_cell(info[k]) if k in info else "-" for k in extra]
            lines.append("| " + " | ".join(row) + " |")
        lines.append("")
    return "\n".join(lines).rstrip() + "\n"
