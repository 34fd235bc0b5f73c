"""Number, time and name formatting shared by every report."""

from __future__ import annotations

import math
import re

import pandas as pd


def safe_name(name: str) -> str:
    """``name`` as a file-name stem (runs of other characters become ``_``)."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("._") or "instance"


def unique_stems(names) -> dict[str, str]:
    """A file-name stem for each of ``names``, no two alike (figures of one report).

    :func:`safe_name`, except that names whose stems would clash (``x/evil`` and ``x_evil``;
    ``a_groups`` and the ``_groups`` figure of ``a``) get 8 hex digits of their SHA-256 appended.
    """
    import hashlib
    from collections import Counter

    stems = {n: safe_name(n) for n in dict.fromkeys(names)}
    counts = Counter(stems.values())
    taken = set(stems.values())
    out = {}
    for n, stem in stems.items():
        if counts[stem] > 1 or (stem.endswith("_groups") and stem[:-len("_groups")] in taken):
            stem = f"{stem}-{hashlib.sha256(n.encode('utf-8', 'surrogatepass')).hexdigest()[:8]}"
        out[n] = stem
    return out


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
