"""The reproduction with the learners over the action table and over the route oracle."""

from __future__ import annotations

import math

import pandas as pd

from mes_bench.cli import main
from mes_bench.registry import solver_spec
from tests.helpers import PAPER

KEY = ["instance", "solver", "utility", "variant", "seed"]


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def test_table_and_oracle_reproductions_agree_run_by_run(tmp_path):
    frames = {}
    for mode in ("table", "oracle"):
        out = tmp_path / mode
        assert main(["reproduce", "--out", str(out), "--seeds", "2", "--instances", str(PAPER), "--quiet",
                     "--actions", mode]) == 0
        assert f"Learners' actions: `{mode}`" in (out / "report.md").read_text()
        frames[mode] = pd.read_csv(out / "results.csv")
    t, o = frames["table"], frames["oracle"]
    assert len(t) == len(o) and not (t["status"] == "skipped").any()
    m = t.merge(o, on=KEY, suffixes=("_t", "_o"))
    assert len(m) == len(t)
    ran = m[m["status_o"] != "skipped"]
    assert len(ran) > len(m) / 3
    with_option = ran["solver"].map(lambda n: "actions" in solver_spec(n).defaults)
    assert with_option.sum() > 0 and (ran.loc[with_option, "actions_o"] == "oracle").all()
    assert (ran.loc[~with_option, "actions_o"] == "table").all()  # the heuristics without the option
    for col in ("status", "energy_j", "acceptable", "iterations", "converged_at"):
        differ = [tuple(r[KEY]) for _, r in ran.iterrows() if not _same(r[f"{col}_t"], r[f"{col}_o"])]
        assert not differ, (col, differ[:5])
