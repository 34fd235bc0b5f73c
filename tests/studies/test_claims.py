"""The reproduction's claim logic on hand-made numbers: a comparison with no acceptable run on one side
cannot be judged (never counted as reproduced), two-part claims combine as stated, speed-ups count
only runs that produced an acceptable plan, and the claim table says how many readings could not be
judged."""

from __future__ import annotations

import math

import pandas as pd
import pytest

from mes_bench.studies.reproduce import _claim_table, both, cheaper_verdict, speedup_verdict, summary

NAN = math.nan


@pytest.mark.parametrize("gap, others, expected", [
    (0.10, [0.20, 0.30], True),
    (0.25, [0.20, 0.30], False),
    (0.20, [0.20], False),               # equal is not cheaper
    (0.10, [NAN, 0.30], None),           # an FP without an acceptable run: nothing to compare with
    (NAN, [0.20, 0.30], None),           # JSFP without one
    (NAN, [NAN], None),
])
def test_cheaper_is_judged_only_between_acceptable_runs(gap, others, expected):
    assert cheaper_verdict(gap, others) is expected


@pytest.mark.parametrize("a, b, expected", [(True, True, True), (True, False, False), (False, None, False),
                                            (None, False, False), (True, None, None), (None, None, None)])
def test_a_two_part_claim(a, b, expected):
    assert both(a, b) is expected


def test_speedups_count_only_learners_with_an_acceptable_run():
    assert speedup_verdict([NAN, NAN]) == (None, pytest.approx(NAN, nan_ok=True))
    verdict, med = speedup_verdict([12.0, NAN, 8.0, 30.0])
    assert verdict is True and med == 12.0
    verdict, med = speedup_verdict([9.0, NAN])
    assert verdict is False and med == 9.0


def test_the_summary_times_acceptable_runs_apart():
    """A learner whose idle runs are fast (no plan) gets its speed-up from its acceptable runs only."""

    class Res:
        exact = {"milp": {"wall_s": 1.0}}

    df = pd.DataFrame({"solver": ["fp"] * 4, "utility": ["u"] * 4, "variant": ["-"] * 4,
                       "acceptable": [True, True, False, False], "energy_j": [10.0, 11.0, 0.0, 0.0],
                       "gap": [0.1, 0.2, NAN, NAN], "converged_at": [3.0, 4.0, 1.0, 1.0],
                       "status": ["converged"] * 4, "wall_s": [0.5, 0.5, 0.001, 0.001]})
    row = summary(df, Res()).iloc[0]
    assert row["wall_med"] == pytest.approx(0.2505) and row["speedup_milp"] == pytest.approx(1 / 0.2505)
    assert row["wall_med_acceptable"] == 0.5 and row["speedup_ok_milp"] == 2.0
    none_ok = summary(df.assign(acceptable=False), Res()).iloc[0]
    assert math.isnan(none_ok["speedup_ok_milp"])


def test_the_claim_table_counts_what_cannot_be_judged():
    lines = _claim_table("x", "y", [("a", True, "t"), ("b", None, "t"), ("c", False, "t")])
    text = "\n".join(lines)
    assert "Reproduced under 1 of 3 readings: a; 1 cannot be judged" in text
    assert "| b | cannot be judged | t |" in text and "| c | not reproduced | t |" in text
    assert "| a | **reproduced** | t |" in text
