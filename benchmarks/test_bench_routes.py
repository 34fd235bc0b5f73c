"""Timings of the route oracle: best routes under prizes, and cheapest orderings.

On ``instances/random/r10x20_m3.json`` and ``instances/large/big_50x200.json`` (m_max 5,
the whole team, no partition), with the default ``continuous`` planner:

* ``best_routes`` for every robot at once (as column generation prices a round), with
  (a) **dual-like** prizes: each sensor's cheapest single-sensor tour over all robots,
  scaled by ``lambda`` (bisection) so that the best route of the round is worth slightly
  more than 0, ``k = 10``; (b) **marginal-like** prizes: ``+C`` on a random 30% of the
  sensors and ``-C`` on the rest, ``C`` twice the dearest single-sensor tour, ``k = 1``
  (a learner's best response). **Cold**: a new oracle (every segment planned during the
  call); **warm**: the same call again (nothing to plan).
* ``cheapest_orders`` of 1,000 random 5-sets (random robots), cold and warm.

``extra_info`` records the labels, candidate extensions, segments planned, planner
batches and planning seconds of the timed call.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from mes_bench.instance import load_instance
from mes_bench.paths import make_planner
from mes_bench.routes import RouteOracle
from tests.helpers import REPO

#: part of the quick subset (`pytest benchmarks --benchmark-only -m quick`)
pytestmark = pytest.mark.quick

INSTANCES = {"r10x20_m3": REPO / "instances" / "random" / "r10x20_m3.json",
             "big_50x200": REPO / "instances" / "large" / "big_50x200.json"}


def single_tours(oracle: RouteOracle) -> np.ndarray:
    """``(N, M)`` energy of every robot's tour to one sensor and back (one planner batch)."""
    N, M = oracle.n_robots, oracle.n_sensors
    r, s = np.repeat(np.arange(N), M), np.tile(np.arange(M), N)
    return oracle.segment_energy(np.concatenate([r, r]), np.concatenate([np.full(N * M, M), s]),
                                 np.concatenate([s, np.full(N * M, M)]),
                                 np.concatenate([np.full(N * M, M), np.full(N * M, M + 1)])).reshape(2, N, M).sum(0)


@functools.cache
def setup(name: str) -> dict:
    inst = load_instance(INSTANCES[name])
    planner = make_planner("continuous", inst)
    oracle = RouteOracle(inst, planner)
    share = single_tours(oracle).min(axis=0)
    robots = np.arange(inst.n_robots)
    lo, hi = 0.0, 1.0  # best value of the round at lambda = 1 is > 0 (a single tour is worth 0)
    for _ in range(8):
        mid = (lo + hi) / 2
        best = max(r[0].value for r in oracle.best_routes(robots, mid * share, k=1))
        lo, hi = (lo, mid) if best > 0 else (mid, hi)
    rng = np.random.default_rng(0)
    C = 2 * float(share.max())
    sets = np.stack([rng.choice(inst.n_sensors, size=5, replace=False) for _ in range(1000)])
    return {"instance": inst, "planner": planner, "robots": robots, "lambda": hi,
            "prizes": {"dual": hi * share, "marginal": np.where(rng.random(inst.n_sensors) < 0.3, C, -C)},
            "k": {"dual": 10, "marginal": 1}, "sets": sets, "set_robots": rng.integers(inst.n_robots, size=1000)}


def _record(benchmark, oracle: RouteOracle, batches0: int, **extra) -> None:
    last = oracle.last_pricing
    benchmark.extra_info.update(extra)
    for key in ("labels", "candidates", "closings", "seeds", "segments_planned", "planning_s", "max_level_labels"):
        if key in last:
            benchmark.extra_info[key] = last[key]
    benchmark.extra_info["planner_batches"] = oracle.stats()["planner_batches"] - batches0


@pytest.mark.parametrize("memo", ["cold", "warm"])
@pytest.mark.parametrize("kind", ["dual", "marginal"])
@pytest.mark.parametrize("name", list(INSTANCES))
def test_best_routes(benchmark, name, kind, memo):
    d = setup(name)
    prizes, k = d["prizes"][kind], d["k"][kind]
    if memo == "cold":
        state = {}

        def fresh():
            state["oracle"] = RouteOracle(d["instance"], d["planner"])
            return (state["oracle"],), {}

        routes = benchmark.pedantic(lambda o: o.best_routes(d["robots"], prizes, k=k), setup=fresh,
                                    rounds=1 if name == "big_50x200" else 2, iterations=1)
        oracle, batches0 = state["oracle"], 0
    else:
        oracle = RouteOracle(d["instance"], d["planner"])
        oracle.best_routes(d["robots"], prizes, k=k)
        batches0 = oracle.stats()["planner_batches"]
        routes = benchmark.pedantic(oracle.best_routes, args=(d["robots"], prizes), kwargs={"k": k},
                                    rounds=5, iterations=1)
    best = max(r[0].value for r in routes)
    _record(benchmark, oracle, batches0, best_value_j=best, lambda_=d["lambda"] if kind == "dual" else None)
    assert all(len(r) >= 1 for r in routes)
    if kind == "dual":
        assert best > 0


@pytest.mark.parametrize("memo", ["cold", "warm"])
@pytest.mark.parametrize("name", list(INSTANCES))
def test_cheapest_orders_of_1000_five_sets(benchmark, name, memo):
    d = setup(name)
    oracle = RouteOracle(d["instance"], d["planner"])
    if memo == "warm":
        oracle.cheapest_orders(d["set_robots"], d["sets"])
    planned0 = oracle.stats()["segments_planned"]
    energy, orders = benchmark.pedantic(oracle.cheapest_orders, args=(d["set_robots"], d["sets"]),
                                        rounds=1 if memo == "cold" else 5, iterations=1)
    benchmark.extra_info["segments_planned"] = oracle.stats()["segments_planned"] - planned0
    assert np.all(energy > 0) and orders.shape == d["sets"].shape
