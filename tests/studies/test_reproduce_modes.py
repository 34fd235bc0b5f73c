"""The reproduction with the learners over the action table and over the route oracle: the same report."""

from __future__ import annotations

import json
import math
import re

import pandas as pd
import pytest

from mes_bench.cli import main
from mes_bench.registry import solver_spec
from tests.helpers import PAPER

KEY = ["instance", "solver", "utility", "variant", "seed"]


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


#: Measured times and what is read from them (speed-ups), and the lines naming the run and the mode.
TIMES = re.compile(r"\d+(\.\d+)?(-\d+(\.\d+)?)? ?(ms|s|x)\b")


def _results(report: str) -> str:
    """A report without its times, speed-ups and header: what the runs found."""
    keep = [ln for ln in report.splitlines() if not ln.startswith("Generated ") and "Learners' actions" not in ln]
    return TIMES.sub("T", "\n".join(keep))


@pytest.mark.slow
def test_table_and_oracle_reproductions_agree_run_by_run(tmp_path):
    frames, reports = {}, {}
    for mode in ("table", "oracle"):
        out = tmp_path / mode
        assert main(["reproduce", "--out", str(out), "--seeds", "2", "--instances", str(PAPER), "--quiet",
                     "--actions", mode]) == 0
        reports[mode] = (out / "report.md").read_text()
        assert f"Learners' actions: `{mode}`" in reports[mode]
        frames[mode] = pd.read_csv(out / "results.csv")
    t, o = frames["table"], frames["oracle"]
    assert len(t) == len(o) and not (t["status"] == "skipped").any() and not (o["status"] == "skipped").any()
    m = t.merge(o, on=KEY, suffixes=("_t", "_o"))
    assert len(m) == len(t)
    assert _results(reports["table"]) == _results(reports["oracle"])  # the same report, times aside
    enumerated = o["info"].map(lambda s: bool(json.loads(s).get("enumerated")))
    assert enumerated.any() and not enumerated.all()  # the paper's readings of FP and the JSFPs only
    with_option = m["solver"].map(lambda n: "actions" in solver_spec(n).defaults)
    assert with_option.sum() > 0 and (m.loc[with_option, "actions_o"] == "oracle").all()
    assert (m.loc[~with_option, "actions_o"] == "table").all()  # the heuristics without the option
    for col in ("status", "energy_j", "acceptable", "iterations", "converged_at"):
        differ = [tuple(r[KEY]) for _, r in m.iterrows() if not _same(r[f"{col}_t"], r[f"{col}_o"])]
        assert not differ, (col, differ[:5])
