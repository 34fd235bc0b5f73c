"""Figure plumbing shared by every plot: the Agg canvas, saving, the robot palette."""

from __future__ import annotations

from pathlib import Path

ROBOT_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple",
                 "tab:brown", "tab:pink", "tab:olive", "tab:cyan", "tab:gray")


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
