"""Number, time and name formatting shared by every report."""

from __future__ import annotations

import math
import re

import pandas as pd


def safe_name(name: str) -> str:
    """``name`` as a file-name stem (runs of other characters become ``_``)."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("._") or "instance"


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


def figure_stems(names, suffixes=("", "_groups"), reserved=()) -> dict[str, str]:
    """A file-name stem per name such that no two figure files can be the same file.

    ``safe_name`` alone maps ``x/evil``, ``x_evil`` and ``x?evil`` to one stem, and an instance
    ``a``'s ``a_groups.png`` is the map of an instance named ``a_groups``. Here a name that
    ``safe_name`` changes gets a short hash of the name itself (``x_evil-3f2a9c1b``); and if any
    ``stem + suffix`` would still meet another (compared case-insensitively, as on macOS and
    Windows file systems) or a ``reserved`` stem, ``-2``, ``-3``, ... is appended. Names that
    ``safe_name`` keeps are served first (they keep their own stem where they can), lower case
    before upper case among names equal up to case; the result depends only on the set of names.

    Parameters
    ----------
    names
        Instance names (duplicates are one name).
    suffixes
        Every file stem derived from a name (``<stem><suffix>.png``).
    reserved
        Stems used by other figures in the same folder.

    Returns
    -------
    dict
        Name -> stem.
    """
    import hashlib

    taken = {r.casefold() for r in reserved}
    out: dict[str, str] = {}
    order = sorted(set(names), key=lambda n: (safe_name(n) != n, n.casefold(), n.swapcase()))
    for name in order:
        stem = safe_name(name)
        if stem != name:
            stem = f"{stem}-{hashlib.sha1(name.encode('utf-8')).hexdigest()[:8]}"
        candidate, k = stem, 1
        while any((candidate + s).casefold() in taken for s in suffixes):
            k += 1
            candidate = f"{stem}-{k}"
        taken.update((candidate + s).casefold() for s in suffixes)
        out[name] = candidate
    return out
