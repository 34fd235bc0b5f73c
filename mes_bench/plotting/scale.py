"""The scale study's figure: wall time and gap as instances grow."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from mes_bench.plotting.figure import new_figure, save_figure


def scale_figure(wall: pd.DataFrame, gap: pd.DataFrame, sizes, exact, panel, path: Path) -> Path:
    """Median wall time and gap against the number of sensors, one column per ``m_max``.

    ``wall`` and ``gap`` are indexed by ``(m_max, n_sensors)`` with one column per solver.
    """
    from matplotlib.ticker import NullFormatter

    names = list(exact) + list(panel)
    palette = ["tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink",
               "tab:gray", "tab:olive", "tab:cyan", "black", "gold"]
    colour = {n: palette[i % len(palette)] for i, n in enumerate(names)}
    fig = new_figure(12.0, 9.5)
    for col, k in enumerate(sorted(wall.index.get_level_values(0).unique())):
        ax = fig.add_subplot(2, 2, col + 1)
        w = wall.loc[k]
        for name in names:
            if name in w:
                ax.plot(w.index, w[name], "-" if name in exact else "--", marker="o", markersize=3,
                        color=colour[name], label=name)
        ax.set_yscale("log")
        ax.set_xscale("log")
        ax.set_xticks(sizes)
        ax.set_xticklabels([str(m) for m in sizes])
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_title(f"wall time, m_max = {k} (solid: exact models)", fontsize=10)
        ax.set_xlabel("sensors (robots = ceil(M / 2))")
        ax.set_ylabel("median wall time (s)")
        ax.grid(True, which="both", linewidth=0.3, alpha=0.5)
        if col == 0:
            ax.legend(fontsize=7, ncol=2)
        ax2 = fig.add_subplot(2, 2, col + 3)
        g = gap.loc[k]
        for name in panel:
            if name in g:
                ax2.plot(g.index, 100 * g[name], "--", marker="o", markersize=3, color=colour[name], label=name)
        ax2.set_xticks(sizes)
        ax2.set_title(f"gap to the optimum, m_max = {k}", fontsize=10)
        ax2.set_xlabel("sensors")
        ax2.set_ylabel("median gap (%)")
        ax2.grid(True, linewidth=0.3, alpha=0.5)
        if col == 0:
            ax2.legend(fontsize=7, ncol=2)
    return save_figure(fig, path)
