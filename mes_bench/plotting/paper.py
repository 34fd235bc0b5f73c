"""Figures of the paper's reproduction: learning curves per utility reading, one run's tours."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from mes_bench.plotting.figure import new_figure, plain_text, save_figure, solver_colour
from mes_bench.plotting.maps import tour_figure
from mes_bench.tours import plan_tours


@plain_text
def cost_figure(res, path: Path, title: str, learners, readings, labels: dict, variant_of=None) -> Path:
    """Team cost against iteration, median and interquartile band over seeds, per reading.

    ``res`` is a :class:`mes_bench.studies.reproduce.CaseResult` (its ``traces``, keyed
    ``(solver, utility, variant, seed)``, and ``enumeration``); ``learners`` and ``readings``
    are drawn, ``labels`` names the learners, ``variant_of(solver)`` picks the variant drawn.
    """
    fig = new_figure(16.0, 4.2)
    en = res.enumeration
    colours = {name: solver_colour(name) for name in learners}
    for k, u in enumerate(readings):
        ax = fig.add_subplot(1, len(readings), k + 1)
        for name in learners:
            want = variant_of(name) if variant_of else None
            traces = [t for (n, uu, v, _), t in res.traces.items()
                      if n == name and uu == u and (want is None or v == want) and len(t)]
            if not traces:
                continue
            L = max(len(t) for t in traces)
            M = np.array([np.concatenate([t, np.full(L - len(t), t[-1])]) for t in traces])
            x = np.arange(1, L + 1)
            med = np.median(M, axis=0)
            ax.plot(x, med, color=colours[name], label=labels[name], linewidth=1.4)
            ax.fill_between(x, np.quantile(M, 0.25, axis=0), np.quantile(M, 0.75, axis=0),
                            color=colours[name], alpha=0.15, linewidth=0)
        ax.axhline(en["best_j"], color="black", linestyle="--", linewidth=0.8, label="best acceptable")
        ax.axhline(en["worst_well_ordered_j"], color="grey", linestyle=":", linewidth=0.8, label="worst acceptable")
        ax.set_title(f"utility: {u}", fontsize=10)
        ax.set_xlabel("iteration")
        ax.set_ylabel("team cost (J)")
        ax.grid(True, linewidth=0.3, alpha=0.5)
        if k == 0:
            ax.legend(fontsize=7, loc="best")
    fig.suptitle(title, fontsize=11)
    return save_figure(fig, path)


def trajectory_figure(res, solver: str, utilities, path: Path, planner, labels: dict,
                      variant: str | None = None) -> tuple[Path, str, int, bool] | None:
    """The tours of one learner run of a case: the first run with an acceptable plan in the order of
    ``utilities`` (readings, a name or a list), then of seeds; if no run is acceptable, the first run
    with a plan at all.

    Returns ``(path, utility, seed, acceptable)`` of the run drawn, or ``None`` (nothing written) when
    no run of it has a plan (every one skipped or failed).
    """
    utilities = [utilities] if isinstance(utilities, str) else list(utilities)
    df = pd.DataFrame(res.rows)
    g = df[(df["solver"] == solver) & df["utility"].isin(utilities)]
    if variant is not None:
        g = g[g["variant"] == variant]
    g = g[g["routes"].astype(str) != ""]  # skipped or failed runs have no plan to draw
    if g.empty:
        return None
    g = g.assign(_u=g["utility"].map(utilities.index), _bad=~g["acceptable"].astype(bool))
    row = g.sort_values(["_bad", "_u", "seed"], kind="stable").iloc[0]
    utility = str(row["utility"])
    routes = json.loads(row["routes"])
    acc = "acceptable" if bool(row["acceptable"]) else "NOT acceptable"
    drawn = tour_figure(res.prep.instance, plan_tours(res.prep.instance, routes, planner), path,
                       title=f"{res.name}: {labels.get(solver, solver)} ({utility}"
                             + (f", {variant}" if variant and variant != "-" else "") + f"), seed {int(row['seed'])}: "
                             f"{row['energy_j']:.1f} J, {acc}")
    return drawn, utility, int(row["seed"]), bool(row["acceptable"])
