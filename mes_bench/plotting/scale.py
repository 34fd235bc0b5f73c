"""The scale study's figures: wall time and gap as instances grow; speed-up over and gap to branch-price."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from mes_bench.plotting.figure import new_figure, plain_text, save_figure, solver_colour


def solver_colours(names) -> dict:
    """Each solver's colour (:func:`~mes_bench.plotting.figure.solver_colour`): the same in every figure."""
    return {n: solver_colour(n) for n in names}


def _size_axis(ax, sizes) -> None:
    from matplotlib.ticker import NullFormatter

    ax.set_xscale("log")
    ax.set_xticks(list(sizes))
    ax.set_xticklabels([str(m) for m in sizes], fontsize=7)
    ax.xaxis.set_minor_formatter(NullFormatter())


@plain_text
def scale_figure(wall: pd.DataFrame, gap: pd.DataFrame, sizes, exact, panel, path: Path) -> Path:
    """Median wall time and gap against the number of sensors, one column per ``m_max``.

    ``wall`` and ``gap`` are indexed by ``(m_max, n_sensors)`` with one column per solver.
    """
    names = list(exact) + list(panel)
    colour = solver_colours(names)
    ms = sorted(wall.index.get_level_values(0).unique())
    fig = new_figure(6.0 * max(2, len(ms)), 9.5)
    for col, k in enumerate(ms):
        ax = fig.add_subplot(2, len(ms), col + 1)
        w = wall.loc[k]
        for name in names:
            if name in w and w[name].notna().any():
                ax.plot(w.index, w[name], "-" if name in exact else "--", marker="o", markersize=3,
                        color=colour[name], label=name)
        ax.set_yscale("log")
        _size_axis(ax, [m for m in sizes if m in w.index])
        ax.set_title(f"wall time, m_max = {k} (solid: exact models)", fontsize=10)
        ax.set_xlabel("sensors")
        ax.set_ylabel("median wall time (s)")
        ax.grid(True, which="both", linewidth=0.3, alpha=0.5)
        if col == 0:
            ax.legend(fontsize=7, ncol=2)
        ax2 = fig.add_subplot(2, len(ms), col + 1 + len(ms))
        g = gap.loc[k] if k in gap.index.get_level_values(0) else pd.DataFrame()
        for name in panel:
            if name in g and g[name].notna().any():
                ax2.plot(g.index, 100 * g[name], "--", marker="o", markersize=3, color=colour[name], label=name)
        _size_axis(ax2, [m for m in sizes if m in w.index])
        ax2.set_title(f"gap to the optimum (where proved), m_max = {k}", fontsize=10)
        ax2.set_xlabel("sensors")
        ax2.set_ylabel("median gap (%)")
        ax2.grid(True, linewidth=0.3, alpha=0.5)
        if col == 0:
            ax2.legend(fontsize=7, ncol=2)
    return save_figure(fig, path)


@plain_text
def reference_figure(ref: pd.DataFrame, learners, path: Path, names=None) -> Path:
    """Speed-up over ``branch-price`` to a 1% proven gap and gap to its bound, one column per ``m_max``.

    ``ref`` is :func:`mes_bench.studies.scale.reference_frame`; hollow markers are lower bounds
    on the speed-up (branch-price never reached 1% within its limit). ``names``: the study's full
    list of solvers, which fixes the colours (as in :func:`scale_figure`); default ``learners``.
    """
    colour = solver_colours(list(names) if names is not None else list(learners))
    ms = sorted(ref["m_max"].unique())
    fig = new_figure(6.0 * max(2, len(ms)), 9.5)
    for col, k in enumerate(ms):
        part = ref[ref["m_max"] == k]
        sizes = sorted(part["n_sensors"].unique())
        ax = fig.add_subplot(2, len(ms), col + 1)
        ax2 = fig.add_subplot(2, len(ms), col + 1 + len(ms))
        for name in learners:
            r = part[part["solver"] == name].sort_values("n_sensors")
            if r.empty:
                continue
            ax.plot(r["n_sensors"], r["speedup_1pct"], "--", color=colour[name], label=name, linewidth=1)
            cens = r["pct_censored"].astype(bool).to_numpy()
            ax.scatter(r["n_sensors"][~cens], r["speedup_1pct"][~cens], color=colour[name], s=14)
            ax.scatter(r["n_sensors"][cens], r["speedup_1pct"][cens], facecolors="none", edgecolors=colour[name], s=18)
            ax2.plot(r["n_sensors"], 100 * r["gap_bound"], "--", marker="o", markersize=3, color=colour[name],
                     label=name)
        for t in (1, 10):
            ax.axhline(t, color="grey", linewidth=0.8, linestyle=":")
        ax.set_yscale("log")
        _size_axis(ax, sizes)
        ax.set_title(f"speed-up over branch-price to a 1% proven gap, m_max = {k}\n(hollow: at least)", fontsize=9)
        ax.set_xlabel("sensors")
        ax.set_ylabel("branch-price time to 1% / learner time")
        ax.grid(True, which="both", linewidth=0.3, alpha=0.5)
        _size_axis(ax2, sizes)
        ax2.set_title(f"gap to branch-price's proven bound, m_max = {k}", fontsize=9)
        ax2.set_xlabel("sensors")
        ax2.set_ylabel("median (E - bound) / E (%)")
        ax2.grid(True, linewidth=0.3, alpha=0.5)
        if np.isfinite(part["gap_bound"]).any():
            ax2.set_ylim(bottom=min(0.0, float(np.nanmin(100 * part["gap_bound"]))))
        if col == 0:
            ax.legend(fontsize=7, ncol=2)
    return save_figure(fig, path)
