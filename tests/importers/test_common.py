"""Heading rules, coincidence search and the atomic, validated write shared by the importers."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from mes_bench.errors import InputError
from mes_bench.importers.common import coincidences, depot_headings, write_instance
from mes_bench.instance import SAME_POINT_M, load_instance, parse_instance


def test_headings_face_the_centroid_the_nearest_customer_or_east():
    depots = np.array([[0.0, 0.0], [10.0, 10.0]])
    customers = np.array([[1.0, 0.0], [4.0, 6.0], [7.0, 3.0]])  # centroid (4, 3)
    c = depot_headings(depots, customers, "centroid")
    assert c == pytest.approx([math.atan2(3, 4), math.atan2(3 - 10, 4 - 10)], abs=1e-12)
    n = depot_headings(depots, customers, "nearest")
    # depot 0: (1, 0) at 1 m; depot 1: (4, 6) at sqrt(52) m, nearer than (7, 3) at sqrt(58) m
    assert math.hypot(4 - 10, 6 - 10) < math.hypot(7 - 10, 3 - 10)
    assert n == pytest.approx([0.0, math.atan2(6 - 10, 4 - 10)], abs=1e-12)
    assert depot_headings(depots, customers, "east").tolist() == [0.0, 0.0]


def test_nearest_ties_go_to_the_customer_listed_first():
    theta = depot_headings(np.array([[0.0, 0.0]]), np.array([[0.0, 2.0], [2.0, 0.0], [0.0, -2.0]]), "nearest")
    assert theta[0] == pytest.approx(math.pi / 2)


def test_a_depot_on_the_centroid_faces_its_nearest_customer():
    customers = np.array([[-1.0, 0.0], [3.0, 0.0], [-2.0, 0.0]])  # centroid (0, 0)
    theta = depot_headings(np.array([[0.0, 0.0]]), customers, "centroid")
    assert theta[0] == pytest.approx(math.pi)


def test_unknown_rule_is_refused():
    with pytest.raises(ValueError, match="unknown heading rule"):
        depot_headings(np.zeros((1, 2)), np.ones((1, 2)), "north")


def test_coincidences_match_brute_force():
    rng = np.random.default_rng(4)
    xy = rng.integers(0, 6, size=(60, 2)).astype(float)  # many exact repeats on a 6 x 6 grid
    xy[::7] += 0.5 * SAME_POINT_M  # closer than the threshold: still the same point
    d = np.linalg.norm(xy[:, None] - xy[None], axis=-1)
    brute = sorted((i, j) for i in range(60) for j in range(i + 1, 60) if d[i, j] < SAME_POINT_M)
    assert brute and coincidences(xy) == brute
    other = rng.integers(0, 6, size=(5, 2)).astype(float)
    d2 = np.linalg.norm(xy[:, None] - other[None], axis=-1)
    assert coincidences(xy, other) == sorted((i, k) for i in range(60) for k in range(5) if d2[i, k] < SAME_POINT_M)


VALID = {"schema_version": 1, "name": "w", "robots": [{"id": "A1", "x": 0.0, "y": 0.0, "theta": 0.0}],
         "sensors": [{"id": "T1", "x": 3.0, "y": 4.0}], "m_max": 1}


def test_write_instance_writes_a_file_that_loads(tmp_path):
    inst = parse_instance(VALID)
    out = write_instance(inst, tmp_path / "sub" / "w.json")
    assert load_instance(out) == inst
    assert [p.name for p in (tmp_path / "sub").iterdir()] == ["w.json"]  # no temporary file left


def test_write_instance_refuses_to_overwrite_its_source(tmp_path):
    src = tmp_path / "p01.json"
    src.write_text("original")
    with pytest.raises(InputError, match="--out: is the file being imported"):
        write_instance(parse_instance(VALID), src, source=src)
    assert src.read_text() == "original"


def test_write_instance_keeps_an_existing_file_when_the_write_fails(tmp_path, monkeypatch):
    out = tmp_path / "w.json"
    out.write_text(json.dumps({"old": True}))

    def boom(fd, mode):  # the temporary file cannot be written
        raise OSError("disk full")

    monkeypatch.setattr("mes_bench.fileio.os.fdopen", boom)
    with pytest.raises(OSError, match="disk full"):
        write_instance(parse_instance(VALID), out)
    assert json.loads(out.read_text()) == {"old": True}
    assert [p.name for p in tmp_path.iterdir()] == ["w.json"]


def test_counts_and_coordinates_past_the_file_limits_are_refused_before_anything_is_built(tmp_path, capsys):
    """``VEHICLES : 100000000`` or ``--robots-per-depot 1e8`` grew to gigabytes before the limit was checked;
    a coordinate (or ``--scale``) of 1e300 overflowed the k-d tree into a traceback."""
    import importlib.util

    from tests.importers.conftest import CORDEAU, VRPLIB, run_cli

    tiny_vrp, tiny_cordeau = VRPLIB / "tiny_cvrp.vrp", CORDEAU / "tiny_mdvrp.txt"
    many = tmp_path / "many.vrp"
    many.write_text(tiny_vrp.read_text().replace("VEHICLES : 2", "VEHICLES : 100000000"))
    far = tmp_path / "far.vrp"
    far.write_text(tiny_vrp.read_text().replace("\n2 3 4\n", "\n2 1e300 4\n"))
    cases = [(["cordeau", tiny_cordeau, "--m-max", 2, "--robots-per-depot", 100_000_000], "exceed the limit"),
             (["cordeau", tiny_cordeau, "--m-max", 2, "--scale", 1e300], "outside |x|, |y| <= 1e+06 m")]
    if importlib.util.find_spec("vrplib") is not None:
        cases += [(["vrplib", many, "--m-max", 3], "VEHICLES: 100,000,000 robots exceed the limit"),
                  (["vrplib", far, "--m-max", 3], "node 2: coordinates (1e+300, 4) m are outside"),
                  (["vrplib", tiny_vrp, "--m-max", 3, "--scale", 1e300], "are outside |x|, |y|")]
    for argv, needle in cases:
        out = tmp_path / "o.json"
        assert run_cli("import", *argv, "--out", out) == 2, argv
        err = capsys.readouterr().err
        assert needle in err and "Traceback" not in err and not out.exists(), (argv, err)
