"""Report formatting: times in us / ms / s, median-and-range strings, file-name stems."""

from __future__ import annotations

import math

import pandas as pd
import pytest

from mes_bench.fileio import safe_name
from mes_bench.report.format import fmt_range, fmt_time


@pytest.mark.parametrize("seconds, text", [
    (2.5e-5, "25 us"),
    (4.0e-4, "400 us"),
    (9.994e-4, "999 us"),
    (1.0e-3, "1.0 ms"),        # the unit changes at 1 ms
    (0.0123, "12.3 ms"),
    (0.5, "500.0 ms"),
    (1.0, "1.00 s"),           # and at 1 s
    (1.5, "1.50 s"),
    (61.234, "61.23 s"),
    (0.0, "0 us"),
])
def test_fmt_time_units(seconds, text):
    assert fmt_time(seconds) == text


@pytest.mark.parametrize("missing", [None, math.nan, math.inf])
def test_fmt_time_missing(missing):
    assert fmt_time(missing) == "-"


def test_fmt_range_median_min_max():
    assert fmt_range(pd.Series([3.0, 1.0, 2.0])) == "2.00 [1.00, 3.00]"
    assert fmt_range(pd.Series([1.0, 2.0, 10.0, 4.0])) == "3.00 [1.00, 10.00]"  # median of an even count


def test_fmt_range_single_values_and_agreement():
    assert fmt_range(pd.Series([7.25])) == "7.25"
    assert fmt_range(pd.Series([2.5, 2.5, 2.5])) == "2.50"
    assert fmt_range(pd.Series([4.0, math.nan])) == "4.00"  # missing values are dropped


def test_fmt_range_empty_or_all_missing():
    assert fmt_range(pd.Series([], dtype=float)) == "-"
    assert fmt_range(pd.Series([math.nan, None])) == "-"


def test_fmt_range_percent_and_spec():
    assert fmt_range(pd.Series([0.1, 0.2, 0.3]), pct=True) == "20.00% [10.00%, 30.00%]"
    assert fmt_range(pd.Series([0.0]), pct=True) == "0.00%"
    assert fmt_range(pd.Series([12.0, 40.0, 18.0]), ".0f") == "18 [12, 40]"


@pytest.mark.parametrize("name, stem", [
    ("case1", "case1"),
    ("paper/case1", "paper_case1"),
    ("split8/g0", "split8_g0"),
    ("a b  c", "a_b_c"),             # a run of other characters is one underscore
    ("r10x20_m3.v2", "r10x20_m3.v2"),  # dots, dashes and underscores stay inside
    ("..hidden..", "hidden"),          # but not at either end
    ("_x_", "x"),
    ("///", "instance"),               # nothing left: a fixed stem
    ("", "instance"),
    ("é-1", "-1"),
])
def test_safe_name(name, stem):
    assert safe_name(name) == stem


# -- figure file names -----------------------------------------------------------------------

from hypothesis import given, settings, strategies as st  # noqa: E402

from mes_bench.fileio import figure_stems  # noqa: E402


def _files(stems: dict, suffixes=("", "_groups")) -> list[str]:
    return [(stem + s + ".png").casefold() for stem in stems.values() for s in suffixes]


def test_figure_stems_never_collide_where_safe_name_does():
    names = ["x/evil", "x_evil", "x?evil", "x evil", "X_EVIL", "a", "a_groups", "é-1", "-1", "..x_evil.."]
    assert len({safe_name(n) for n in names}) < len(names)  # safe_name alone collides
    stems = figure_stems(names)
    files = _files(stems)
    assert len(files) == len(set(files)) == 2 * len(names)
    assert all(safe_name(s) == s for s in stems.values())  # every stem is a safe file name
    assert stems["x_evil"] == "x_evil" and stems["a"] == "a"  # safe names keep their own stem
    assert stems["x/evil"].startswith("x_evil-") and stems["a_groups"] != "a_groups"


def test_figure_stems_depend_only_on_the_set_of_names():
    names = ["x/evil", "x_evil", "b", "a_groups", "a"]
    assert figure_stems(names) == figure_stems(list(reversed(names))) == figure_stems(names + names)


def test_figure_stems_keep_clear_of_reserved_stems():
    stems = figure_stems(["profile_time", "Profile_Gap", "z"], reserved=("profile_time", "profile_gap"))
    assert stems["profile_time"] != "profile_time" and stems["Profile_Gap"].casefold() != "profile_gap"
    assert not {"profile_time.png", "profile_gap.png"} & set(_files(stems))


@settings(max_examples=60, deadline=None)
@given(st.lists(st.text(alphabet="aA_/. -?é1", min_size=0, max_size=6), min_size=1, max_size=12))
def test_figure_stems_are_unique_for_any_names(names):
    stems = figure_stems(names)
    files = _files(stems)
    assert len(files) == len(set(files))
    assert set(stems) == set(names)
