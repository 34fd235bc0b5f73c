"""Each solver has one colour in every figure (the scale study's two, the profiles, the anytime curves)."""

from __future__ import annotations

import matplotlib.colors as mcolors
import pandas as pd

import mes_bench.plotting.scale as plots
from mes_bench.studies.scale import EXACT, PANEL


def test_no_two_solvers_of_the_study_share_a_colour():
    names = list(EXACT) + list(PANEL)
    colours = plots.solver_colours(names)
    assert len(set(colours.values())) == len(names)


def test_the_reference_figure_colours_a_solver_as_the_scale_figure_does(tmp_path, monkeypatch):
    names = list(EXACT) + list(PANEL)
    drawn = {}

    def keep(fig, path):
        for ax in fig.axes:
            for line in ax.get_lines():
                if not line.get_label().startswith("_"):
                    drawn.setdefault(line.get_label(), set()).add(mcolors.to_hex(line.get_color()))
        return path

    monkeypatch.setattr(plots, "save_figure", keep)
    subset = [PANEL[4], PANEL[6]]
    ref = pd.DataFrame([{"m_max": 5, "n_sensors": M, "solver": n, "speedup_1pct": 2.0, "pct_censored": False,
                         "gap_bound": 0.01} for n in subset for M in (40, 80)])
    plots.reference_figure(ref, subset, tmp_path / "r.png", names=names)
    want = plots.solver_colours(names)
    assert drawn == {n: {mcolors.to_hex(want[n])} for n in subset}
    # a solver's colour no longer depends on which others are drawn: the subset alone gives the same
    assert plots.solver_colours(subset) == {n: want[n] for n in subset}


def test_every_registered_solver_has_its_own_colour_in_every_figure():
    from mes_bench.plotting.figure import SOLVER_PALETTE, solver_colour
    from mes_bench.registry import BUILTIN, MAIN_PANEL

    known = list(dict.fromkeys([*MAIN_PANEL, *BUILTIN]))
    colours = [solver_colour(n) for n in known]
    assert len(set(colours)) == len(known) and len(set(SOLVER_PALETTE)) == len(SOLVER_PALETTE)
    assert [solver_colour(n) for n in MAIN_PANEL] == list(SOLVER_PALETTE[:len(MAIN_PANEL)])
    other = solver_colour("my-solver")
    assert other == solver_colour("my-solver") and other not in colours  # stable, and no registered one's
