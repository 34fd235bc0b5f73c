"""Turn a pytest-benchmark JSON file into a markdown table (``mes-bench bench-report``)."""

from __future__ import annotations

import json
import math
from pathlib import Path

from mes_bench.errors import InputError, Issue
from mes_bench.report.format import fmt_time


def _extra(info: dict) -> str:
    parts = []
    for k, v in sorted(info.items()):
        if isinstance(v, float):
            v = f"{v:.4g}"
        parts.append(f"{k}={v}")
    return ", ".join(parts) or "-"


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


def render(data: dict, source: str = "", out: str | None = None) -> str:
    """Markdown: one table per benchmark group, rows sorted by median time.

    With ``source`` the header states how the file was made: the pytest-benchmark command that
    writes such a JSON file and the ``bench-report`` command that rendered it (to ``out``).
    """
    info = data.get("machine_info", {})
    commit = data.get("commit_info", {})
    lines = ["# Benchmarks", ""]
    cpu = info.get("cpu", {}).get("brand_raw") or info.get("processor") or "?"
    if source:
        render_cmd = f"mes-bench bench-report {source}" + (f" --out {out}" if out else "")
        lines.append(f"From `{source}`, written by `pytest benchmarks --benchmark-only --benchmark-json={source}` "
                     f"and rendered by `{render_cmd}`.")
    else:
        lines.append("")
    lines.append(f"{data.get('datetime', '?')}; Python {info.get('python_version', '?')} on {cpu}; "
                 f"commit `{str(commit.get('id', '?'))[:12]}`{' (dirty)' if commit.get('dirty') else ''}.")
    lines.append("")
    groups: dict[str, list] = {}
    for b in data["benchmarks"]:
        group = b.get("group") or b.get("fullname", b["name"]).split("::")[0]
        groups.setdefault(group, []).append(b)
    for group, items in groups.items():
        lines.append(f"## {group}")
        lines.append("")
        lines.append("| benchmark | median | IQR | min | rounds | extra |")
        lines.append("|---|---|---|---|---|---|")
        for b in sorted(items, key=lambda b: b["stats"].get("median", math.inf)):
            st = b["stats"]
            lines.append(f"| `{b['name']}` | {fmt_time(st.get('median'))} | {fmt_time(st.get('iqr'))} | "
                         f"{fmt_time(st.get('min'))} | {st.get('rounds', '-')} | {_extra(b.get('extra_info', {}))} |")
        lines.append("")
    return "\n".join(lines).rstrip() + "\n"
