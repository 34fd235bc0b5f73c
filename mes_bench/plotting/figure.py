"""Figure plumbing shared by every plot: the Agg canvas, saving, the robot palette."""

from __future__ import annotations

import functools
from pathlib import Path

ROBOT_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple",
                 "tab:brown", "tab:pink", "tab:olive", "tab:cyan", "tab:gray")


#: Solver colours: the main panel first (the ten tab10 colours), then the other registered solvers,
#: then a few for names no registry knows (third-party solvers), all distinct.
SOLVER_PALETTE = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink",
                  "tab:gray", "tab:olive", "tab:cyan", "black", "gold", "navy", "lime", "magenta", "teal",
                  "darkred", "slateblue", "sandybrown", "darkgreen", "dodgerblue", "crimson", "orchid",
                  "saddlebrown", "darkkhaki", "lightcoral", "mediumaquamarine", "indigo", "peru", "steelblue")


def solver_colour(name: str) -> str:
    """The colour of solver ``name`` in every figure of every report: the main panel's solvers and then
    the other registered ones in the registry's order each have their own; another name one of the
    remaining colours, chosen by a stable hash of the name."""
    import zlib

    from mes_bench.registry import BUILTIN, MAIN_PANEL

    known = list(dict.fromkeys([*MAIN_PANEL, *BUILTIN]))
    if name in known:
        return SOLVER_PALETTE[known.index(name)]
    spare = SOLVER_PALETTE[len(known):]
    return spare[zlib.crc32(str(name).encode()) % len(spare)]


def save_figure(fig, path: str | Path) -> Path:
    """Lay out and write a figure (PNG), creating the folder."""
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    return path


def new_figure(width: float = 6.0, height: float = 6.0):
    """A matplotlib figure on the Agg canvas (no pyplot state), inches, 110 dpi."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=110)
    FigureCanvasAgg(fig)
    return fig


def plain_text(draw):
    """Decorator: every text the figure function creates is drawn as written.

    Names come from files (instance, robot and sensor ids, solver names read back from a run); with
    matplotlib's default a name holding dollar signs is parsed as mathtext, and ``$\\frac{$`` made
    every figure of a run fail. Text objects keep the setting they were created with, so the
    figure can be saved after the function returns.
    """

    @functools.wraps(draw)
    def wrapper(*args, **kwargs):
        import matplotlib

        with matplotlib.rc_context({"text.parse_math": False}):
            return draw(*args, **kwargs)

    return wrapper
