"""Instance families: deterministic for a seed, valid, and of the shape each family promises."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mes_bench.energy import DEFAULT_ENERGY
from mes_bench.errors import InputError
from mes_bench.families import FAMILIES, family_instance
from mes_bench.instance import parse_instance


def nearest_neighbour(xy: np.ndarray) -> np.ndarray:
    d = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1))
    np.fill_diagonal(d, np.inf)
    return d.min(axis=1)


@pytest.mark.parametrize("family", list(FAMILIES))
def test_every_family_is_deterministic_valid_and_named_by_family_size_and_m_max(family):
    a = family_instance(family, 60, None, 7)
    b = family_instance(family, 60, None, 7)
    c = family_instance(family, 60, None, 8)
    assert a.to_json() == b.to_json() and a.to_json() != c.to_json()
    again = parse_instance(a.model_dump(mode="json", exclude_none=True), source="round trip")
    assert again.to_json() == a.to_json()
    assert a.name == f"{family}_{a.n_robots}x60_m{a.m_max}_s7"
    assert a.n_robots * a.m_max >= a.n_sensors  # every family can visit every sensor
    pts = np.vstack([a.sensor_xy(), a.robot_poses()[:, :2]])
    assert nearest_neighbour(pts).min() > 0  # no two points coincide


def test_the_families_have_their_shapes():
    M = 150
    uniform = family_instance("uniform", M, None, 2)
    clustered = family_instance("clustered", M, None, 2)
    # clustered sensors are closer to their nearest neighbours than uniform ones
    assert np.median(nearest_neighbour(clustered.sensor_xy())) < 0.7 * np.median(nearest_neighbour(uniform.sensor_xy()))
    depot = family_instance("depot", M, None, 2)
    xy = depot.robot_poses()[:, :2]
    centre = xy.mean(axis=0)
    assert np.max(np.hypot(*(xy - centre).T)) <= 2 * max(2.0, 0.35 * math.sqrt(depot.n_robots))
    assert np.std(depot.robot_poses()[:, 2]) > 1.0  # headings varied
    ring = family_instance("ring", M, None, 2)
    s = ring.sensor_xy()
    r = np.hypot(*(s - s.mean(axis=0)).T)
    assert np.std(r) < 0.1 * np.mean(r)  # on a road around a centre, not spread over a disc
    tight = family_instance("tight", M, 5, 2)
    assert tight.n_robots * 5 >= M > (tight.n_robots - 1) * 5
    long = family_instance("long", M, None, 2)
    assert long.m_max == 8
    light, heavy = family_instance("light", M, None, 2), family_instance("heavy", M, None, 2)
    assert light.energy_model().c4 < DEFAULT_ENERGY.c4 < heavy.energy_model().c4
    assert light.energy_model().c1 < DEFAULT_ENERGY.c1 < heavy.energy_model().c1


def test_bad_family_arguments_name_the_field():
    with pytest.raises(InputError, match="--family"):
        family_instance("nope", 10, 3, 1)
    with pytest.raises(InputError, match="--m-max"):
        family_instance("long", 10, 5, 1)
    with pytest.raises(InputError, match="infeasible"):
        family_instance("uniform", 10, 3, 1, n_robots=2)  # 2 x 3 slots < 10 sensors
    with pytest.raises(InputError, match="--sensors"):
        family_instance("ring", 0, 3, 1)


def test_the_budget_families_have_budgets_that_bind_yet_leave_a_plan():
    """budget and mule: every robot has a battery budget, mule sensors have data to download; the witness
    plan (3 sensors a robot, nearest first) keeps every budget when priced by a fresh oracle, so a plan
    exists, and the unbudgeted optimum (branch-price, proven) breaks some budget: the budgets bind."""
    from mes_bench.paths import make_planner
    from mes_bench.problem import Problem, nearest_sets
    from mes_bench.registry import get_solver
    from mes_bench.routes import RouteOracle
    from mes_bench.solving.contract import Budget

    for family in ("budget", "mule"):
        inst = family_instance(family, 16, None, 3)
        assert inst.m_max == 6 and inst.n_robots == 6 and inst.has_budgets
        B = inst.batteries_j()
        assert np.all(np.isfinite(B)) and np.all(B > 0)
        if family == "mule":
            stops = inst.dwell_s()
            assert np.all(stops > 0) and 5.0 < float(np.median(stops)) < 80.0
        else:
            assert not inst.has_dwell
        narrow = inst.model_copy(update={"m_max": 3})
        oracle = RouteOracle(narrow, make_planner("continuous", narrow))
        sets = nearest_sets(Problem(None, narrow.name, oracle=oracle))
        assert max(len(s) for s in sets) <= 3
        witness = [oracle.cheapest_order(r, s)[0] if s else 0.0 for r, s in enumerate(sets)]
        assert np.all(np.array(witness) <= B)
        data = inst.model_dump(mode="json", exclude_none=True)
        for r in data["robots"]:
            del r["battery_j"]
        free = parse_instance(data)
        p = Problem(None, free.name, oracle=RouteOracle(free, make_planner("continuous", free)))
        opt = get_solver("branch-price").solve(p, seed=0, budget=Budget(time_limit_s=60))
        assert opt.status == "optimal"
        assert np.any(p.tour_energies(opt.tours) > B)
    with pytest.raises(InputError, match="--m-max"):
        family_instance("budget", 16, 4, 1)
