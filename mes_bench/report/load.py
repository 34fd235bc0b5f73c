"""Read a run's ``results.csv`` back for the reports that work on finished runs (summary, compare).

Every problem found is an :class:`~mes_bench.errors.InputError` naming the file, the field
(``line N: column``) and the reason, so a corrupt or foreign table is refused with a clear
message instead of a traceback or a silently wrong summary.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pandas as pd

from mes_bench.errors import InputError, Issue
from mes_bench.solving.contract import KINDS

#: Columns every results table must have.
REQUIRED = ("instance", "solver", "kind", "seed", "status", "energy_j", "acceptable", "wall_s")
_TRUE, _FALSE = {"true", "1", "1.0", "yes"}, {"false", "0", "0.0", "no", ""}
#: At most this many issues are listed (the rest are counted).
MAX_ISSUES = 20


def results_path(path: str | Path) -> Path:
    """``path`` itself if it is a file, else ``path/results.csv``."""
    path = Path(path)
    return path if path.suffix == ".csv" or path.is_file() else path / "results.csv"


def _bool(value) -> bool | None:
    if isinstance(value, bool):
        return value
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return False
    text = str(value).strip().lower()
    if text in _TRUE:
        return True
    if text in _FALSE or text == "nan":
        return False
    return None


def load_results(path: str | Path) -> pd.DataFrame:
    """A run's results table, checked: the columns it needs and the type of every value.

    Parameters
    ----------
    path
        A run folder (its ``results.csv`` is read) or the CSV file itself.

    Returns
    -------
    pandas.DataFrame
        The table, with ``partition`` (``none`` where missing), ``options`` (``{}`` where
        missing), ``acceptable`` as booleans and the numeric columns as floats.

    Raises
    ------
    InputError
        No such file, unreadable or empty CSV, a missing column, a value of the wrong type.
    """
    f = results_path(path)
    if not f.exists():
        raise InputError(f, [Issue("(file)", "no such file" + ("" if Path(path).suffix == ".csv" else
                                                                " (is this a finished mes-bench run folder?)"))])
    if not f.is_file():
        raise InputError(f, [Issue("(file)", "not a regular file")])
    try:
        df = pd.read_csv(f, dtype={"instance": str, "solver": str, "kind": str, "status": str,
                                   "partition": str, "options": str}, keep_default_na=True)
    except pd.errors.EmptyDataError:
        raise InputError(f, [Issue("(file)", "empty file, not a results table")]) from None
    except (pd.errors.ParserError, UnicodeDecodeError, ValueError) as exc:
        raise InputError(f, [Issue("(file)", f"not a readable CSV table: {str(exc).strip().splitlines()[0]}")]) from None
    from mes_bench.results import from_csv_frame

    df = from_csv_frame(df)  # the formula escape of text cells (results.to_csv_text) undone
    missing = [c for c in REQUIRED if c not in df.columns]
    if missing:
        raise InputError(f, [Issue(c, "missing column (a results.csv written by `mes-bench run` has it)")
                             for c in missing])
    if df.empty:
        raise InputError(f, [Issue("(file)", "the table has no rows")])
    issues: list[Issue] = []

    def bad(k: int, column: str, reason: str) -> None:
        issues.append(Issue(f"line {k + 2}: {column}", reason))

    for col in ("instance", "solver"):
        for k in df.index[df[col].isna() | (df[col].astype(str).str.strip() == "")]:
            bad(k, col, "empty")
    for k, kind in df["kind"].items():
        if kind not in KINDS:
            bad(k, "kind", f"unknown solver kind {kind!r}; expected one of {', '.join(KINDS)}")
    for col, allow_empty in (("energy_j", True), ("wall_s", False), ("lower_bound_j", True), ("gap", True)):
        if col not in df:
            continue
        num = pd.to_numeric(df[col], errors="coerce")
        for k in df.index[num.isna() & df[col].notna()]:
            bad(k, col, f"not a number: {df[col][k]!r}")
        if not allow_empty:
            for k in df.index[df[col].isna()]:
                bad(k, col, "empty; expected a number")
        neg = num < 0
        for k in df.index[neg.fillna(False)]:
            bad(k, col, f"negative: {num[k]!r}")
        df[col] = num.astype(float)
    seeds = pd.to_numeric(df["seed"], errors="coerce")
    for k in df.index[seeds.isna() | (seeds != seeds.round())]:
        bad(k, "seed", f"not an integer: {df['seed'][k]!r}")
    acc = [_bool(v) for v in df["acceptable"]]
    for k, v in zip(df.index, acc):
        if v is None:
            bad(k, "acceptable", f"not true or false: {df['acceptable'][k]!r}")
    for k in df.index[df["acceptable"].map(_bool).fillna(False).astype(bool) & df["energy_j"].isna()]:
        bad(k, "energy_j", "empty for an acceptable plan")
    for col in ("info", "options"):  # JSON objects that the reports read (empty: none)
        for k, text in (df[col].items() if col in df else ()):
            if isinstance(text, str) and text.strip():
                try:
                    ok = isinstance(json.loads(text), dict)
                except ValueError:
                    ok = False
                if not ok:
                    bad(k, col, f"not a JSON object: {text[:60]!r}")
            elif not (text is None or isinstance(text, float) and math.isnan(text) or isinstance(text, str)):
                bad(k, col, f"not a JSON object: {text!r}")
    if issues:
        more = len(issues) - MAX_ISSUES
        issues = issues[:MAX_ISSUES] + ([Issue("(file)", f"and {more} more issue(s)")] if more > 0 else [])
        raise InputError(f, issues)
    df["acceptable"] = [bool(v) for v in acc]
    df["seed"] = seeds.astype("int64")
    df["partition"] = df["partition"].fillna("none") if "partition" in df else "none"
    df["options"] = df["options"].fillna("{}") if "options" in df else "{}"
    for col in ("lower_bound_j", "gap"):
        if col not in df:
            df[col] = math.nan
    return df


def read_record(out_dir: Path) -> dict:
    """A run folder's ``run.json`` (the run's settings, instances, drawings and splits), checked."""
    path = Path(out_dir) / "run.json"
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(path, [Issue("(file)", "no such file (is this a finished mes-bench run folder?)")]) from None
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise InputError(path, [Issue("(file)", f"not a run record: {exc}")]) from None
    if not isinstance(record, dict) or not isinstance(record.get("instances"), dict):
        raise InputError(path, [Issue("instances", "missing: a run.json written by `mes-bench run` has it")])
    return record


def record_references(record: dict) -> dict[str, dict]:
    """Instance -> the library reference a run record (``run.json``) holds for it, where it holds one."""
    return {name: e["library_reference"] for name, e in record.get("instances", {}).items()
            if isinstance(e, dict) and e.get("library_reference")}


def info_reason(info) -> str:
    """The ``reason`` a row's ``info`` (JSON text) records, e.g. why a solver was skipped; ``""`` without one
    or for text that is not a JSON object."""
    try:
        reason = json.loads(info).get("reason") if isinstance(info, str) else None
    except (ValueError, AttributeError):
        reason = None
    return str(reason) if reason else ""
