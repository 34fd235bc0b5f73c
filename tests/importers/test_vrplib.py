"""``mes-bench import vrplib``: mapping, robots, headings, refusals, exit codes, the missing extra."""

from __future__ import annotations

import importlib.util
import math
import sys

import numpy as np
import pytest

from mes_bench.importers.common import MissingDependencyError
from mes_bench.importers.vrplib_files import import_vrplib
from mes_bench.instance import load_instance
from tests.importers.conftest import VRPLIB, run_cli

needs_vrplib = pytest.mark.skipif(importlib.util.find_spec("vrplib") is None,
                                  reason="the vrplib importer needs the 'peers' extra")

TINY = VRPLIB / "tiny_cvrp.vrp"
# tiny_cvrp.vrp's customers, nodes 2..6 (the depot is node 1 at the origin)
TINY_CUSTOMERS = [(2, 3.0, 4.0), (3, -2.0, 5.0), (4, 6.0, -1.0), (5, -4.0, -3.0), (6, 1.0, 7.0)]


@needs_vrplib
def test_tiny_cvrp_maps_the_depot_to_robots_and_the_rest_to_sensors(tmp_path, capsys):
    out = tmp_path / "t.json"
    assert run_cli("import", "vrplib", TINY, "--m-max", 3, "--out", out) == 0
    assert "robots: 2 (the VEHICLES field)" in capsys.readouterr().out
    inst = load_instance(out)
    assert inst.name == "tiny_cvrp" and inst.m_max == 3
    assert [(s.id, s.x, s.y) for s in inst.sensors] == [(f"C{i}", x, y) for i, x, y in TINY_CUSTOMERS]
    assert [(r.id, r.x, r.y) for r in inst.robots] == [("D1_1", 0.0, 0.0), ("D1_2", 0.0, 0.0)]
    # centroid: ((3 - 2 + 6 - 4 + 1) / 5, (4 + 5 - 1 - 3 + 7) / 5) = (0.8, 2.4)
    assert [r.theta for r in inst.robots] == pytest.approx([math.atan2(2.4, 0.8)] * 2)


@needs_vrplib
def test_nearest_and_east_headings_and_scale():
    near = import_vrplib(TINY, m_max=3, heading="nearest").instance
    assert near.robots[0].theta == pytest.approx(math.atan2(4, 3))  # node 2 at 5 m is the nearest
    east = import_vrplib(TINY, m_max=3, heading="east", scale=0.25).instance
    assert {r.theta for r in east.robots} == {0.0}
    assert east.sensor_xy() == pytest.approx(0.25 * np.array([[x, y] for _, x, y in TINY_CUSTOMERS]))


@needs_vrplib
def test_without_vehicles_the_team_is_just_big_enough():
    res = import_vrplib(VRPLIB / "no_vehicles.vrp", m_max=2)
    assert res.instance.n_robots == math.ceil(5 / 2) and "no VEHICLES field" in res.notes[0]
    assert import_vrplib(VRPLIB / "no_vehicles.vrp", m_max=5).instance.n_robots == 1


@needs_vrplib
def test_two_depots_get_robots_in_turn_each_facing_from_its_own_depot():
    inst = import_vrplib(VRPLIB / "two_depots.vrp", m_max=2, robots=4).instance
    assert [(r.id, r.x, r.y) for r in inst.robots] == [("D1_1", 0.0, 0.0), ("D6_1", 20.0, 0.0),
                                                        ("D1_2", 0.0, 0.0), ("D6_2", 20.0, 0.0)]
    assert [s.id for s in inst.sensors] == ["C2", "C3", "C4", "C5", "C7"]
    # customers (3, 4), (-2, 5), (6, -1), (-4, -3), (22, 3): centroid (5, 1.6)
    assert [r.theta for r in inst.robots] == pytest.approx([math.atan2(1.6, 5), math.atan2(1.6, 5 - 20)] * 2)
    # default: ceil(5 / 5) = 1 robot, raised to one per depot
    res = import_vrplib(VRPLIB / "two_depots.vrp", m_max=5)
    assert res.instance.n_robots == 2 and "raised to one per depot" in res.notes[0]


@needs_vrplib
def test_a_file_written_by_vrplib_reads_back(tmp_path):
    """An independent writer (``vrplib.write_instance``) and our reader agree on every node."""
    import vrplib

    rng = np.random.default_rng(7)
    xy = rng.permutation(np.stack(np.meshgrid(np.arange(50), np.arange(50)), -1).reshape(-1, 2))[:40].astype(float)
    path = tmp_path / "rand.vrp"
    vrplib.write_instance(path, {"NAME": "rand", "TYPE": "CVRP", "DIMENSION": 40, "EDGE_WEIGHT_TYPE": "EUC_2D",
                                 "CAPACITY": 5, "NODE_COORD_SECTION": xy, "DEMAND_SECTION": np.ones(40, int),
                                 "DEPOT_SECTION": np.array([1, 17, -1])})
    inst = import_vrplib(path, m_max=4, robots=10).instance
    customers = [j for j in range(40) if j not in (0, 16)]
    assert inst.sensor_xy() == pytest.approx(xy[customers])
    assert [s.id for s in inst.sensors] == [f"C{j + 1}" for j in customers]
    assert inst.robot_poses()[:, :2] == pytest.approx(xy[[0, 16] * 5])


@needs_vrplib
@pytest.mark.parametrize("fixture, args, needle", [
    ("explicit_only.vrp", (), "NODE_COORD_SECTION: missing: the file gives only an explicit distance matrix"),
    ("geo.vrp", (), "EDGE_WEIGHT_TYPE: GEO coordinates are latitude/longitude"),
    ("coincident.vrp", (), "NODE_COORD_SECTION: node 5 is at the same point as node 3"),
    ("customer_on_depot.vrp", (), "NODE_COORD_SECTION: node 4 is on depot node 1"),
    ("dimension_mismatch.vrp", (), "DIMENSION: says 7 nodes, NODE_COORD_SECTION has 6"),
    ("no_depot.vrp", (), "DEPOT_SECTION: missing"),
    ("not_vrplib.vrp", (), "(file): not a readable VRPLIB file"),
    ("tiny_cvrp.vrp", ("--m-max", 2), "--m-max: 2 robots (the VEHICLES field) x m_max 2 = 4 sensor visits < 5"),
    ("tiny_cvrp.vrp", ("--m-max", 6), "--m-max: m_max 6 exceeds the number of customers (5)"),
    ("two_depots.vrp", ("--robots", 1), "--robots: 1 robot cannot start at 2 depots"),
    ("missing.vrp", (), "(file): no such file"),
])
def test_refusals_name_file_field_and_reason_and_write_nothing(tmp_path, capsys, fixture, args, needle):
    out = tmp_path / "out.json"
    argv = ["import", "vrplib", VRPLIB / fixture, *args, "--out", out]
    if "--m-max" not in args:
        argv[3:3] = ["--m-max", 5]
    assert run_cli(*argv) == 2
    err = capsys.readouterr().err
    assert f"{VRPLIB / fixture}: {needle}" in err and "Traceback" not in err
    assert not out.exists()


def test_missing_vrplib_names_the_extra_and_exits_2(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "vrplib", None)  # import vrplib now raises ImportError
    with pytest.raises(MissingDependencyError, match=r'mes-bench\[peers\]'):
        import_vrplib(TINY, m_max=3)
    out = tmp_path / "t.json"
    assert run_cli("import", "vrplib", TINY, "--m-max", 3, "--out", out) == 2
    err = capsys.readouterr().err
    assert "optional package 'vrplib'" in err and 'pip install "mes-bench[peers]"' in err and "Traceback" not in err
    assert not out.exists()


def _tiny_rows():
    text = TINY.read_text()
    head, rest = text.split("NODE_COORD_SECTION\n")
    rows, tail = rest.split("DEMAND_SECTION\n")
    return head, rows.strip().splitlines(), "DEMAND_SECTION\n" + tail


@needs_vrplib
@pytest.mark.parametrize("order", [[2, 0, 5, 1, 4, 3], [5, 4, 3, 2, 1, 0]])
def test_node_numbers_not_row_order_say_which_node_is_which(tmp_path, order):
    """Rows listed in any order give the instance of the ordered file: node 1 stays the depot."""
    head, rows, tail = _tiny_rows()
    shuffled = tmp_path / "shuffled.vrp"
    shuffled.write_text(head + "NODE_COORD_SECTION\n" + "\n".join(rows[i] for i in order) + "\n" + tail)
    a = import_vrplib(TINY, m_max=3).instance
    b = import_vrplib(shuffled, m_max=3).instance
    assert [(r.x, r.y) for r in b.robots] == [(r.x, r.y) for r in a.robots] == [(0.0, 0.0)] * 2
    assert sorted((t.id, t.x, t.y) for t in b.sensors) == sorted((t.id, t.x, t.y) for t in a.sensors)


@needs_vrplib
@pytest.mark.parametrize("bad, needle", [
    ({2: "2 8 8"}, "node 2 is listed twice (rows 2 and 3)"),
    ({5: "9 1 7"}, "node number(s) [9] outside 1..6"),
    ({0: "x 0 0"}, "row 1: node number 'x' is not an integer"),
])
def test_node_numbers_that_are_not_one_to_n_once_each_are_refused(tmp_path, capsys, bad, needle):
    head, rows, tail = _tiny_rows()
    rows = [bad.get(i, r) for i, r in enumerate(rows)]
    path = tmp_path / "bad.vrp"
    path.write_text(head + "NODE_COORD_SECTION\n" + "\n".join(rows) + "\n" + tail)
    out = tmp_path / "out.json"
    assert run_cli("import", "vrplib", path, "--m-max", 3, "--out", out) == 2
    err = capsys.readouterr().err
    assert f"{path}: NODE_COORD_SECTION: {needle}" in err and "Traceback" not in err and not out.exists()


@needs_vrplib
def test_a_comment_mentioning_eof_does_not_cut_the_file(tmp_path):
    path = tmp_path / "c.vrp"
    path.write_text(TINY.read_text().replace("hand-written fixture", "ends at EOF; hand-written fixture"))
    assert import_vrplib(path, m_max=3).instance.n_sensors == 5


@needs_vrplib
def test_a_fifo_or_an_oversized_file_is_refused_without_reading(tmp_path, capsys):
    import os

    from mes_bench.instance import MAX_FILE_BYTES

    fifo = tmp_path / "p.vrp"
    os.mkfifo(fifo)
    big = tmp_path / "big.vrp"
    with open(big, "wb") as f:
        f.truncate(MAX_FILE_BYTES + 1)  # sparse: nothing to read if the size is checked first
    for path, needle in ((fifo, "named pipe"), (big, "MiB")):
        assert run_cli("import", "vrplib", path, "--m-max", 3, "--out", tmp_path / "o.json") == 2
        err = capsys.readouterr().err
        assert str(path) in err and needle in err and "Traceback" not in err
