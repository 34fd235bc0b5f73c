"""Number, time and name formatting shared by every report (file-name stems: :mod:`mes_bench.fileio`).

Names come from files a user may not have written (instance names, robot and sensor ids, solver
names and errors read back from a run): :func:`md_code` and :func:`md_text` put them into markdown
so that they show as written and can neither break a table (``|``), open raw HTML (``<``) nor
link or embed anything (``](http://...)``).
"""

from __future__ import annotations

import math
import re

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


#: What markdown (GitHub's, with its math) or HTML could read in a name: escaped. ``_`` and ``-``, common
#: in names and inert inside words, are left alone.
_MD_SPECIAL = re.compile(r"([\\`*\[\]<>|~$])")


def _one_line(x) -> str:
    return " ".join(str(x).split())  # line breaks and tabs fold to single spaces: a cell stays one line


def md_text(x) -> str:
    """``x`` as markdown text that shows as written: every character markdown or HTML could read
    escaped with a backslash, on one line."""
    return _MD_SPECIAL.sub(r"\\\1", _one_line(x))


def md_code(x) -> str:
    """``x`` as an inline code span (nothing inside is markup), on one line: a fence longer than any
    run of backticks in it, and ``|`` escaped so that a table cell stays one cell."""
    s = _one_line(x).replace("|", "\\|")
    longest = max((len(m) for m in re.findall("`+", s)), default=0)
    fence = "`" * (longest + 1)
    pad = " " if longest else ""
    return f"{fence}{pad}{s}{pad}{fence}"
