"""Performance and gap profiles (Dolan and More 2002) across the instances of a run."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mes_bench.plotting.figure import new_figure, plain_text, save_figure, solver_colour

_STYLES = ("-", "--", "-.", ":")


@plain_text
def profile_figure(curves: dict[str, tuple[np.ndarray, np.ndarray]], path: str | Path, *, xlabel: str,
                   ylabel: str, title: str, log_x: bool = False, percent_x: bool = False) -> Path:
    """Write one profile figure: a step curve per solver.

    Parameters
    ----------
    curves
        Solver -> ``(x, rho)`` from :func:`mes_bench.report.summary.profile_curve` (legend order).
    path
        The PNG file.
    xlabel, ylabel, title
        Axis labels and title.
    log_x
        Logarithmic x axis (base 2; performance ratios).
    percent_x
        ``x`` is a fraction drawn in percent (gaps).

    Each curve is extended flat to the right edge. Curves drawn first are wider, so a curve
    that another covers still shows as its outline; colours cycle through the tour palette and,
    beyond six solvers, line styles through four. The legend sits outside the axes.
    """
    fig = new_figure(9.5, 4.8)
    ax = fig.add_subplot(111)
    finite = [x[np.isfinite(x)] for x, _ in curves.values()]
    top = max((float(f.max()) for f in finite if f.size), default=1.0)
    lo = 1.0 if log_x else 0.0
    right = max(top * (1.25 if log_x else 1.05), lo * 2 if log_x else 1e-3)
    if not log_x and top == 0:
        right = 0.01
    scale = 100.0 if percent_x else 1.0
    for k, (name, (x, rho)) in enumerate(curves.items()):
        xs = np.append(x, right) * scale
        ys = np.append(rho, rho[-1] if len(rho) else 0.0)
        ax.step(xs, ys, where="post", color=solver_colour(_solver(name)),
                linestyle=_STYLES[k % len(_STYLES)] if len(curves) > 6 else "-",
                linewidth=max(3.2 - 2.0 * k / max(len(curves) - 1, 1), 1.2), label=name, alpha=0.9)
    if log_x:
        ax.set_xscale("log", base=2)
    ax.set_xlim(lo * scale, right * scale)
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.grid(True, which="both", linewidth=0.3, alpha=0.5)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), ncol=1 if len(curves) <= 16 else 2,
              frameon=False)
    return save_figure(fig, path)


def _solver(curve: str) -> str:
    """The solver a curve is named after (``"milp (3/4)"``, ``"greedy (partition) (2/4 with a plan)"``): its
    colour is that solver's in every figure."""
    return curve.split(" (")[0]


@plain_text
def family_profile_figure(panels: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]], path: str | Path, *,
                          xlabel: str, title: str) -> Path:
    """Gap profiles per instance family: one small panel per family (``panels``: family -> solver
    -> ``(x, rho)``, fractions drawn in percent), the same colour for a solver in every panel and
    one legend for all."""
    names = list(dict.fromkeys(n for curves in panels.values() for n in curves))
    colour = {n: solver_colour(_solver(n)) for n in names}
    style = {n: _STYLES[k % len(_STYLES)] if len(names) > 6 else "-" for k, n in enumerate(names)}
    cols = min(4, len(panels))
    rows = -(-len(panels) // cols)
    fig = new_figure(3.2 * cols + (0.0 if rows * cols > len(panels) else 2.6), 2.6 * rows + 0.6)
    top = max((float(x[np.isfinite(x)].max()) for curves in panels.values() for x, _ in curves.values()
               if np.isfinite(x).any()), default=0.01)
    right = max(top * 1.05, 1e-3)
    handles = {}
    for k, (family, curves) in enumerate(panels.items()):
        ax = fig.add_subplot(rows, cols, k + 1)
        for n, (x, rho) in curves.items():
            (line,) = ax.step(np.append(x, right) * 100, np.append(rho, rho[-1] if len(rho) else 0.0), where="post",
                              color=colour[n], linestyle=style[n], linewidth=1.4, alpha=0.9, label=n)
            handles.setdefault(n, line)
        ax.set_xlim(0, right * 100)
        ax.set_ylim(-0.02, 1.02)
        ax.set_title(family, fontsize=9)
        ax.grid(True, linewidth=0.3, alpha=0.5)
        ax.tick_params(labelsize=7)
        if k % cols == 0:
            ax.set_ylabel("fraction within x", fontsize=8)
        if k >= (rows - 1) * cols:
            ax.set_xlabel(xlabel, fontsize=8)
    if rows * cols > len(panels):  # the legend in the first empty panel
        ax = fig.add_subplot(rows, cols, len(panels) + 1)
        ax.axis("off")
        ax.legend([handles[n] for n in names], names, fontsize=8, loc="upper left", frameon=False)
        fig.subplots_adjust(hspace=0.55, wspace=0.3)
    else:  # right of the panels
        fig.legend([handles[n] for n in names], names, fontsize=7, loc="upper left", bbox_to_anchor=(0.80, 0.95),
                   frameon=False)
        fig.subplots_adjust(right=0.78, hspace=0.55, wspace=0.3)
    fig.suptitle(title, fontsize=10)
    return save_figure(fig, path)
