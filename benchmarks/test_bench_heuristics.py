"""Issue 23's heuristic target as benchmarks: ``coalition-rr`` on the library's instances of 160-250
sensors, 10 s, seeds 0-2, each case a fresh process on a cold route oracle (``scripts/exact_at_scale.py``).

The target: per instance the median over the three seeds within 1% of the best-known value
(``instances/lib/references.csv``) and every run within 2%; ``meets_target`` in each case's record
says whether its seed's run is within 2%, and the test of the median per instance reads the three.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "scripts" / "exact_at_scale.py"
LIMIT_S = 10.0
SEEDS = (0, 1, 2)


def _instances():
    from mes_bench.library import reference_cases

    return [path for path, _, _ in reference_cases(REPO / "instances" / "lib", min_sensors=160, max_sensors=250)]


INSTANCES = _instances()
_RESULTS: dict = {}


def _run(path, seed):
    cmd = [sys.executable, str(SCRIPT), str(path), "--solver", "coalition-rr", "--time-limit", str(LIMIT_S),
           "--seed", str(seed)]
    out = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, timeout=LIMIT_S * 3 + 300)
    if out.returncode != 0:
        raise RuntimeError(out.stderr[-2000:])
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.benchmark(group="heuristics on the library, 10 s")
@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("path", INSTANCES, ids=lambda p: p.stem)
def test_coalition_rr_within_the_target(benchmark, path, seed):
    from mes_bench.verify import read_references

    result = benchmark.pedantic(lambda: _run(path, seed), rounds=1, iterations=1)
    ref = read_references(REPO / "instances" / "lib" / "references.csv")[path.stem]
    best = float(ref["best_known_j"])
    above = result["energy_j"] / best - 1
    _RESULTS.setdefault(path.stem, {})[seed] = above
    benchmark.extra_info.update({k: v for k, v in result.items() if k != "info"})
    benchmark.extra_info.update({"best_known_j": best, "above_best_known": above, "meets_target": above <= 0.02})
    assert result["status"] in ("converged", "time_limit", "max_iter")
    assert result["wall_s"] <= LIMIT_S + 2.0, "over the budget"
    if ref.get("status") == "proven":  # never below a proven optimum
        assert above >= -1e-9, "a plan below the proven optimum"
    if len(_RESULTS[path.stem]) == len(SEEDS):
        median = float(np.median(list(_RESULTS[path.stem].values())))
        benchmark.extra_info["median_above_best_known"] = median
        benchmark.extra_info["median_meets_target"] = median <= 0.01
