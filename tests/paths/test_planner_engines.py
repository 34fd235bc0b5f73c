"""Action tables under the two energy engines, and runs with each planner option."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from mes_bench.actions import build_action_table
from mes_bench.cli import main
from mes_bench.instance import load_instance
from mes_bench.paths import make_planner
from tests.helpers import PAPER


@pytest.fixture(scope="module")
def case1():
    return load_instance(PAPER / "case1.json")


@pytest.mark.slow
def test_casadi_and_analytic_tables_agree(case1):
    analytic = build_action_table(case1, make_planner("continuous", case1, "analytic"), use_cache=False)
    casadi = build_action_table(case1, make_planner("continuous", case1, "casadi"), use_cache=False)
    assert analytic.key != casadi.key  # the engine is part of the cache key
    a, c = analytic.energy_j[:, 1:], casadi.energy_j[:, 1:]
    rel = np.abs(c - a) / a
    assert rel.max() < 0.005
    # CasADi optimises over piecewise-linear speeds: never (meaningfully) below the closed form
    assert np.all(c >= a * (1 - 1e-6))


@pytest.mark.slow
def test_run_with_the_casadi_engine_end_to_end(tmp_path):
    out = tmp_path / "run"
    assert main(["run", str(PAPER), "--energy-engine", "casadi", "--solvers", "milp,greedy",
                 "--out", str(out), "--quiet", "--no-cache"]) == 0
    df = pd.read_csv(out / "results.csv")
    assert set(df["energy_engine"]) == {"casadi"}
    assert (df.loc[df["solver"] == "milp", "status"] == "optimal").all()
    assert "energy engine: `casadi`" in (out / "report.md").read_text()


def test_planners_are_selectable_and_honest_about_engines(case1):
    with pytest.raises(ValueError, match="unknown planner"):
        make_planner("nope", case1)
    with pytest.raises(ValueError, match="analytic engine only"):
        make_planner("turn-line", case1, "casadi")


def test_continuous_and_turn_line_agree_on_the_straight_way_home(case1):
    """The last segment of every tour goes home straight; both planners must agree there."""
    cont = make_planner("continuous", case1)
    turn = make_planner("turn-line", case1)
    sxy = case1.sensor_xy()
    for pose in case1.robot_poses():
        for s in sxy:
            heading = np.arctan2(pose[1] - s[1], pose[0] - s[0])
            start, goal = np.array([[*s, heading]]), np.array([[*pose[:2], heading]])
            assert cont.batch(start, goal)[0][0] == pytest.approx(turn.batch(start, goal)[0][0], rel=1e-9)


def test_plan_command(tmp_path, capsys):
    out = tmp_path / "plan.png"
    assert main(["plan", str(PAPER / "case2.json"), "--robot", "A3", "--route", "T1,T3,T4",
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "home -> T1" in text and "T4 -> home" in text and "total" in text
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 10000
    for bad in (["--robot", "ZZ", "--route", "T1"], ["--robot", "A1", "--route", "T1,T9"],
                ["--robot", "A1", "--route", "T1,T1"], ["--robot", "A1", "--route", "T1,T2,T3,T4"]):
        assert main(["plan", str(PAPER / "case2.json"), *bad]) == 2
