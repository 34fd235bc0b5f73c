"""Number and time formatting shared by every report (file-name stems: :mod:`mes_bench.fileio`)."""

from __future__ import annotations

import math

import pandas as pd


def fmt_time(s: float) -> str:
    """Seconds as us, ms or s, 3-4 significant digits; ``-`` for missing."""
    if s is None or not math.isfinite(s):
        return "-"
    if s < 1e-3:
        return f"{s * 1e6:.0f} us"
    if s < 1:
        return f"{s * 1e3:.1f} ms"
    return f"{s:.2f} s"


def fmt_range(values: pd.Series, spec: str = ".2f", pct: bool = False) -> str:
    """``median [min, max]`` of the values (one value alone when they agree)."""
    v = values.dropna().astype(float)
    if v.empty:
        return "-"
    f = (lambda x: f"{100 * x:.2f}%") if pct else (lambda x: format(x, spec))
    if len(v) == 1 or v.min() == v.max():
        return f(v.iloc[0])
    return f"{f(v.median())} [{f(v.min())}, {f(v.max())}]"


