"""The scale study's comparison with branch-price: time to 1%, gaps to the bound, crossings, cold oracles."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mes_bench.bench.cell import run_job
from mes_bench.bench.config import RunConfig
from mes_bench.bench.runner import prepare
from mes_bench.cli import main
from mes_bench.generate import generate_instance
from mes_bench.studies.scale import (GAP_TOL, _run_cold, best_bounds, crossing, large_robots, reference_crossings,
                                     reference_frame, run_scale, time_to_gap,
                                     PAPER_LEARNERS, paper_learners_at_largest)


# -- time to a proven gap, read from the trace ------------------------------------------------------
def test_time_to_gap_first_point_at_or_below_target():
    trace = [[0.1, 100.0, None], [0.5, 100.0, 95.0], [1.2, 99.0, 98.2], [2.0, 98.5, 98.4]]
    assert time_to_gap(trace) == 1.2          # 0.81% at 1.2 s; 5% before; no bound at first
    assert time_to_gap(trace, 0.05) == 0.5    # exactly 5% counts
    assert time_to_gap(trace, 0.0011) == 2.0     # 0.10%
    assert time_to_gap(trace, 0.0001) is None
    assert time_to_gap([]) is None and time_to_gap(None) is None
    assert time_to_gap([[0.3, 100.0, -math.inf], [0.4, 100.0, 100.0]]) == 0.4


# -- crossings --------------------------------------------------------------------------------------
def test_crossing_is_the_size_from_which_the_speed_up_stays_above():
    sizes = [40, 80, 120, 200]
    assert crossing(sizes, [0.5, 2, 5, 12], threshold=1) == 80
    assert crossing(sizes, [0.5, 2, 5, 12], threshold=10) == 200
    assert crossing(sizes, [0.5, 2, 0.8, 3], threshold=1) == 200   # a dip: from 200 only
    assert crossing(sizes, [2, 3, 4, 0.9], threshold=1) is None    # fails at the largest size
    assert crossing(sizes[::-1], [12, 5, 2, 0.5], threshold=1) == 80  # order of the input does not matter
    assert crossing(sizes, [20, 20, 5, 12], threshold=10) == 200
    assert crossing(sizes, [2, 2, np.nan, 2], threshold=1) == 200  # missing: not reached


def _ref_rows():
    rows = []
    # learner a: 0.5x at 40, then 2x, 20x, 30x to 1% (200 censored); to opt. censored (never proved) past 40
    for M, s1, sopt, c1, copt in [(40, 0.5, 0.6, False, False), (80, 2.0, 3.0, False, True),
                                  (120, 20.0, 25.0, False, True), (200, 30.0, 30.0, True, True)]:
        rows.append({"m_max": 3, "n_sensors": M, "solver": "a", "speedup_1pct": s1, "pct_censored": c1,
                     "speedup_opt": sopt, "opt_censored": copt})
        rows.append({"m_max": 3, "n_sensors": M, "solver": "b", "speedup_1pct": 0.1 * s1, "pct_censored": c1,
                     "speedup_opt": 0.1 * sopt, "opt_censored": copt})
    return pd.DataFrame(rows)


def test_reference_crossings_on_a_synthetic_frame():
    cr = reference_crossings(_ref_rows()).set_index("solver")
    assert cr.loc["a", "1pct_1x"] == 80 and cr.loc["a", "1pct_10x"] == 120
    assert cr.loc["a", "opt_1x"] == 80 and cr.loc["a", "opt_10x"] == 120
    assert cr.loc["b", "1pct_1x"] == 120 and cr.loc["b", "1pct_10x"] is None  # 2x, 3x at 120, 200
    assert cr.loc["b", "opt_1x"] == 120 and cr.loc["b", "opt_10x"] is None


def _frame(rows):
    base = {"m_max": 3, "n_sensors": 6, "n_robots": 3, "instance": "i", "acceptable": True, "lower_bound_j": math.nan,
            "info": "{}", "oracle_only": True}
    return pd.DataFrame([{**base, **r} for r in rows])


def test_reference_frame_gap_and_speed_ups_on_a_synthetic_frame():
    trace = [[1.0, 110.0, 90.0], [4.0, 101.0, 100.0], [9.0, 100.5, 100.0]]
    df = _frame([
        {"solver": "branch-price", "kind": "exact", "status": "time_limit", "energy_j": 100.5, "lower_bound_j": 100.0,
         "wall_s": 10.0, "info": json.dumps({"gap_trace": trace})},
        {"solver": "x", "kind": "learner", "status": "converged", "energy_j": 102.0, "wall_s": 0.1},
        {"solver": "x", "kind": "learner", "status": "converged", "energy_j": 104.0, "wall_s": 0.3},
        {"solver": "x", "kind": "learner", "status": "converged", "energy_j": 50.0, "wall_s": 0.2, "acceptable": False},
        {"solver": "y", "kind": "learner", "status": "skipped", "energy_j": math.nan, "wall_s": 0.0},
    ])
    ref = reference_frame(df, ["x", "y"])
    assert list(ref["solver"]) == ["x"]  # a skipped solver is not compared
    r = ref.iloc[0]
    assert r["bound_j"] == 100.0 and r["bp_1pct_s"] == 4.0 and r["bp_s"] == 10.0
    assert r["wall_s"] == pytest.approx(0.2)  # median over the three runs, the unacceptable one included
    # gaps over acceptable plans only: (102 - 100) / 102 and (104 - 100) / 104
    assert r["gap_bound"] == pytest.approx(np.median([2 / 102, 4 / 104]))
    assert r["min_gap_bound"] == pytest.approx(2 / 102) and r["acceptable"] == pytest.approx(2 / 3)
    assert r["speedup_1pct"] == pytest.approx(20.0) and not r["pct_censored"]
    assert r["speedup_opt"] == pytest.approx(50.0) and r["opt_censored"]  # never proved: at least 10 s / 0.2 s


def test_best_bound_prefers_a_proved_optimum_and_ignores_heuristics():
    df = _frame([
        {"solver": "milp", "kind": "exact", "status": "optimal", "energy_j": 100.0, "lower_bound_j": 100.0},
        {"solver": "branch-price", "kind": "exact", "status": "time_limit", "energy_j": 101.0, "lower_bound_j": 98.0},
        {"solver": "lp-bound", "kind": "bound", "status": "done", "energy_j": math.nan, "lower_bound_j": 97.0},
        {"solver": "h", "kind": "heuristic", "status": "done", "energy_j": 120.0, "lower_bound_j": 150.0},
        {"solver": "m", "kind": "exact", "status": "skipped", "energy_j": math.nan, "lower_bound_j": 1e9},
    ])
    assert best_bounds(df)["i"] == 100.0
    # a valid but negative Lagrangian bound (branch-price stopped by its label limit early) is no bound
    weak = _frame([{"solver": "branch-price", "kind": "exact", "status": "time_limit", "energy_j": 101.0,
                    "lower_bound_j": -2e6, "wall_s": 4.0, "info": json.dumps({"gap_trace": [[4.0, 101.0, -2e6]],
                                                                              "stopped_by": "label limit"})},
                   {"solver": "x", "kind": "learner", "status": "converged", "energy_j": 102.0, "wall_s": 1.0}])
    assert math.isnan(best_bounds(weak)["i"])
    r = reference_frame(weak, ["x"]).iloc[0]
    assert math.isnan(r["gap_bound"]) and math.isnan(r["bp_gap"]) and r["bp_stopped_by"] == "label limit"
    assert r["pct_censored"] and r["speedup_1pct"] == pytest.approx(4.0)


def test_paper_learners_at_largest_marks_the_closest_to_the_bound():
    rows = []
    for M, gaps in ((40, {"fictitious-play": 0.01, "jsfp-inertia": 0.20}), (200, {"fictitious-play": 0.08,
                                                                               "jsfp-inertia": 0.05})):
        for name, g in gaps.items():
            rows.append({"m_max": 5, "n_sensors": M, "solver": name, "kind": "learner", "wall_s": 1.0,
                         "gap_bound": g, "speedup_opt": 3.0, "opt_censored": True, "speedup_1pct": 2.0,
                         "pct_censored": False})
    rows.append({"m_max": 5, "n_sensors": 200, "solver": "coalition-rr", "kind": "local-search", "wall_s": 1.0,
                 "gap_bound": 0.001, "speedup_opt": 3.0, "opt_censored": True, "speedup_1pct": 2.0,
                 "pct_censored": False})
    lines = paper_learners_at_largest(pd.DataFrame(rows))
    body = [x for x in lines if x.startswith("| 5 |")]
    assert len(body) == 2 and all("| 200 |" in x for x in body)      # the largest size only, paper learners only
    assert any("`jsfp-inertia` (best)" in x and "5.00%" in x for x in body)
    assert not any("coalition-rr" in x for x in body)


# -- a real tiny study: bounds hold, times read right, each oracle cell cold --------------------------
@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("scale")
    run_scale(out, sizes=(4,), large_sizes=(6,), large_m=(3,), seeds=1, time_limit_s=20, large_time_limit_s=20,
              progress=False)
    return out, pd.read_csv(out / "results.csv")


@pytest.mark.slow
def test_tiny_study_gaps_to_the_bound_are_never_negative(tiny):
    out, df = tiny
    ref = reference_frame(df, ["coalition-br", "jsfp-marden", "log-linear", "fictitious-play", "cbba", "greedy"])
    assert set(ref["n_sensors"]) == {4, 6} and ref["oracle_only"].any() and not ref["oracle_only"].all()
    assert ref["gap_bound"].notna().all()
    assert (ref["min_gap_bound"] >= -GAP_TOL).all()
    bounds = best_bounds(df)
    ok = df[df["acceptable"].astype(bool)]
    assert (ok["energy_j"] >= ok["instance"].map(bounds) * (1 - GAP_TOL)).all()
    text = (out / "report.md").read_text()
    assert "## Against `branch-price`" in text and "What the times include" in text
    assert set(PAPER_LEARNERS) <= set(df["solver"])            # the paper's learners are in the panel
    assert set(df.loc[df["solver"].isin(PAPER_LEARNERS), "kind"]) == {"learner"}
    assert "### The paper's learners at the largest size" in text
    assert (out / "figures" / "reference.png").stat().st_size > 5000


def test_tiny_study_time_to_1pct_matches_branch_price(tiny):
    _, df = tiny
    bp = df[df["solver"] == "branch-price"]
    assert len(bp) == 3  # 4 sensors m_max 2 and 3, 6 sensors m_max 3
    for _, r in bp.iterrows():
        info = json.loads(r["info"])
        t = time_to_gap(info["gap_trace"])
        assert t is not None and info["time_to_1pct_s"] is not None
        assert abs(t - info["time_to_1pct_s"]) <= 1e-4  # the trace's times are rounded to 0.1 ms
        assert t <= r["wall_s"]


def test_tiny_study_oracle_sizes_run_table_free(tiny):
    _, df = tiny
    big = df[df["n_sensors"] == 6]
    assert big["table_build_s"].isna().all() and (big["n_robots"] == large_robots(6, 3)).all()
    skipped = big[big["status"] == "skipped"]
    assert set(skipped["solver"]) == {"milp", "milp-full", "milp-compact", "lp-round", "lp-bound"}
    assert all("no action table" in json.loads(i)["reason"] for i in skipped["info"])
    ran = big[big["status"] != "skipped"]
    assert (ran["actions"] == "oracle").all() and (ran["segments_planned"] > 0).all()
    assert set(ran["instance"]) == {"scale_m3_s06"}
    # branch-price started from an empty oracle: everything its oracle holds, it planned itself
    b = ran[ran["solver"] == "branch-price"].iloc[0]
    assert b["segments_planned"] == json.loads(b["info"])["segments_planned"]
    # at table sizes the table filled the oracle: branch-price planned nothing inside its time
    small = df[(df["n_sensors"] == 4) & (df["solver"] == "branch-price")]
    assert all(json.loads(i)["segments_planned"] == 0 for i in small["info"])


def test_cold_cells_do_not_share_an_oracle(tmp_path):
    inst = generate_instance(3, 6, 3, seed=7, name="cold")
    config = RunConfig(solvers=["greedy", "branch-price"], time_limit_s=20)
    alone = run_job(prepare([(Path("<g>"), inst)], config, need_table=False)[0], "greedy", 0, config)
    rows = _run_cold(inst, [("branch-price", 0), ("greedy", 0)], config, tmp_path, None, None)
    assert [r["instance"] for r in rows] == ["cold", "cold"]
    # with one oracle for both, greedy's would also hold branch-price's segments
    assert rows[1]["segments_planned"] == alone["segments_planned"] < rows[0]["segments_planned"]
    assert rows[1]["energy_j"] == alone["energy_j"]


# -- the command line ---------------------------------------------------------------------------------
@pytest.mark.parametrize("argv, message", [
    (["--sizes", "4,6", "--large-sizes", "6"], "must exceed the largest table size"),
    (["--sizes", "none", "--large-sizes", "none"], "nothing to run"),
    (["--large-sizes", "40,x"], "comma-separated integers"),
    (["--large-m-max", "1"], "at least 2"),
])
def test_scale_cli_rejects_bad_sizes(tmp_path, capsys, argv, message):
    assert main(["scale", "--out", str(tmp_path / "o"), "--quiet", *argv]) == 2
    assert message in capsys.readouterr().err


@pytest.mark.slow
def test_label_budget_reaches_branch_price_at_oracle_sizes_only(tmp_path):
    """``bp_max_labels`` (``mes-bench scale --bp-max-labels``) is branch-price's budget at oracle sizes."""
    run_scale(tmp_path, sizes=(4,), large_sizes=(6,), large_m=(3,), seeds=1, time_limit_s=20, large_time_limit_s=20,
              bp_max_labels=1, progress=False)
    df = pd.read_csv(tmp_path / "results.csv")
    bp = df[df["solver"] == "branch-price"]
    stops = {int(r["n_sensors"]): json.loads(r["info"]).get("stopped_by") for _, r in bp.iterrows()}
    assert str(stops[6]).startswith("label limit")  # one label a level cannot price a 6-sensor instance
    assert not str(stops[4]).startswith("label limit")  # table sizes keep the solver's default
    assert "`max_labels` 1 at oracle sizes" in (tmp_path / "report.md").read_text()
