"""``mes-bench import cordeau``: mapping, headings, refusals and exit codes on hand-written files."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

from mes_bench.importers.cordeau import import_cordeau, read_cordeau
from mes_bench.instance import load_instance
from tests.importers.conftest import CORDEAU, run_cli

TINY = CORDEAU / "tiny_mdvrp.txt"


def raw_nodes(path):
    """``(number, x, y)`` of every node line of a Cordeau file, read independently of the importer."""
    lines = [ln.split() for ln in path.read_text().splitlines() if ln.strip()]
    _, _, n, t = map(int, lines[0])
    rows = [(int(r[0]), float(r[1]), float(r[2])) for r in lines[1 + t:1 + t + n + t]]
    return rows[:n], rows[n:]


def test_tiny_file_maps_depots_to_robots_and_customers_to_sensors(tmp_path, capsys):
    out = tmp_path / "tiny.json"
    assert run_cli("import", "cordeau", TINY, "--m-max", 2, "--out", out) == 0
    assert "robots per depot: 2 (the file's m)" in capsys.readouterr().out
    inst = load_instance(out)
    customers, depots = raw_nodes(TINY)
    assert inst.name == "tiny_mdvrp" and inst.m_max == 2 and inst.comm_range is None
    assert [(s.id, s.x, s.y) for s in inst.sensors] == [(f"C{i}", x, y) for i, x, y in customers]
    assert [(r.id, r.x, r.y) for r in inst.robots] == [(f"D{i}_{k}", x, y) for i, x, y in depots for k in (1, 2)]
    # customers' centroid: x = (2 + 4 + 3 + 12 + 14 + 13) / 6 = 8, y = (3 + 1 + 5 + 3 + 5 + 1) / 6 = 3
    assert [r.theta for r in inst.robots] == pytest.approx([math.atan2(3, 8)] * 2 + [math.atan2(3, 8 - 16)] * 2)


@pytest.mark.parametrize("rule, expected", [
    ("nearest", [math.atan2(3, 2), math.atan2(1, 13 - 16)]),  # customer 1 (2, 3); customer 6 (13, 1)
    ("east", [0.0, 0.0]),
])
def test_heading_rules(tmp_path, rule, expected):
    out = tmp_path / "h.json"
    assert run_cli("import", "cordeau", TINY, "--m-max", 2, "--heading", rule, "--out", out) == 0
    thetas = [r.theta for r in load_instance(out).robots]
    assert thetas == pytest.approx([expected[0]] * 2 + [expected[1]] * 2)


def test_scale_multiplies_coordinates_and_keeps_headings(tmp_path):
    a, b = import_cordeau(TINY, m_max=2).instance, import_cordeau(TINY, m_max=2, scale=2.5).instance
    assert b.sensor_xy() == pytest.approx(2.5 * a.sensor_xy())
    assert b.robot_poses()[:, :2] == pytest.approx(2.5 * a.robot_poses()[:, :2])
    assert b.robot_poses()[:, 2] == pytest.approx(a.robot_poses()[:, 2])


def test_robots_per_depot_default_is_capped_and_explained_and_an_explicit_value_wins(capsys, tmp_path):
    res = import_cordeau(TINY, m_max=6)  # ceil(6 / 6) = 1 < m = 2
    assert res.instance.n_robots == 2 and any("capped" in n for n in res.notes)
    out = tmp_path / "r.json"
    assert run_cli("import", "cordeau", TINY, "--m-max", 6, "--robots-per-depot", 3, "--out", out) == 0
    assert [r.id for r in load_instance(out).robots] == ["D7_1", "D7_2", "D7_3", "D8_1", "D8_2", "D8_3"]


def test_pr_style_lines_with_decimals_service_times_and_time_windows(tmp_path):
    path = CORDEAU / "tiny_pr_style.txt"
    cf = read_cordeau(path)
    customers, depots = raw_nodes(path)
    assert cf.vehicles_per_depot == 1 and cf.limits == ((500.0, 200.0), (500.0, 200.0))
    assert [(c.number, c.x, c.y) for c in cf.customers] == customers
    assert [(d.number, d.x, d.y) for d in cf.depots] == depots
    inst = import_cordeau(path, m_max=2, name="pr_like").instance
    assert inst.name == "pr_like" and inst.n_robots == 2 and inst.n_sensors == 4


@pytest.mark.parametrize("seed", range(4))
def test_parser_reads_back_what_a_writer_wrote(tmp_path, seed):
    """Random files written in the format (odd spacing, decimals) parse to the written numbers."""
    rng = np.random.default_rng(seed)
    n, t, m = int(rng.integers(1, 30)), int(rng.integers(1, 5)), int(rng.integers(1, 6))
    pts = rng.permutation(np.stack(np.meshgrid(np.arange(-40, 40), np.arange(-40, 40)), -1).reshape(-1, 2))
    xy = pts[:n + t] + np.round(rng.uniform(0, 0.9, size=(n + t, 2)), 3)
    lines = [f"2 {m} {n} {t}"] + [f"{rng.integers(0, 500)} {rng.integers(1, 300)}" for _ in range(t)]
    for i in range(n + t):
        pad = " " * int(rng.integers(1, 4))
        lines.append(f"{pad}{i + 1}{pad}{xy[i, 0]:.3f}\t{xy[i, 1]:.3f} 0 {rng.integers(1, 30)} 1 2 1 2")
    path = tmp_path / "rand.txt"
    path.write_text("\n".join(lines) + "\n\n")
    cf = read_cordeau(path)
    got = np.array([[c.x, c.y] for c in (*cf.customers, *cf.depots)])
    assert got == pytest.approx(xy) and len(cf.customers) == n and len(cf.depots) == t
    m_max = max(1, min(n, math.ceil(n / (t * m))))
    inst = import_cordeau(path, m_max=m_max, robots_per_depot=m).instance
    assert inst.n_robots == t * m and inst.n_sensors == n


@pytest.mark.parametrize("fixture, args, needle", [
    ("type6_mdvrptw.txt", (), "line 1 (header 'type m n t').type: type 6 (MDVRPTW) cannot be mapped"),
    ("truncated.txt", (), "(file): ends at line 10"),
    ("coincident.txt", (), "line 8 (customer 5): at the same point as customer 2 (line 5)"),
    ("customer_on_depot.txt", (), "line 6 (customer 3): on depot 7 (line 10)"),
    ("bad_number.txt", (), "line 5 (customer line 2 of 6).x: must be a finite number, got 'four'"),
    ("bad_number.txt", (), "line 7 (customer line 4 of 6).y: must be a finite number, got 'nan'"),
    ("short_line.txt", (), "line 6 (customer line 3 of 6): expected at least 5 fields"),
    ("trailing_data.txt", (), "line 12: unexpected data after the last depot line"),
    ("duplicate_number.txt", (), "line 6 (customer 2).i: customer number 2 is also used on line 5"),
    ("tiny_mdvrp.txt", ("--robots-per-depot", 1), "--m-max: 2 robots (2 depots x 1 per depot) x m_max 2 = 4"),
    ("tiny_mdvrp.txt", ("--m-max", 7), "--m-max: m_max 7 exceeds the number of customers (6)"),
    ("tiny_mdvrp.txt", ("--scale", 0), "--scale: must be a positive finite number"),
    ("tiny_mdvrp.txt", ("--comm-range", -3), "--comm-range: must be a positive number of metres"),
    ("missing.txt", (), "(file): no such file"),
])
def test_refusals_name_file_field_and_reason_and_write_nothing(tmp_path, capsys, fixture, args, needle):
    out = tmp_path / "out.json"
    argv = ["import", "cordeau", CORDEAU / fixture, *args, "--out", out]
    if "--m-max" not in args:
        argv[3:3] = ["--m-max", 2]
    assert run_cli(*argv) == 2
    err = capsys.readouterr().err
    assert f"{CORDEAU / fixture}: {needle}" in err and "Traceback" not in err
    assert not out.exists()


def test_a_refusal_leaves_an_existing_output_untouched(tmp_path):
    out = tmp_path / "keep.json"
    out.write_text("precious")
    assert run_cli("import", "cordeau", CORDEAU / "coincident.txt", "--m-max", 2, "--out", out) == 2
    assert out.read_text() == "precious"


def test_bad_option_values_exit_2(tmp_path):
    for argv in (("--m-max", 0), ("--m-max", 2, "--heading", "north"), ("--m-max", "two")):
        with pytest.raises(SystemExit) as exc:
            run_cli("import", "cordeau", TINY, *argv, "--out", tmp_path / "x.json")
        assert exc.value.code == 2
    assert not (tmp_path / "x.json").exists()


def test_imported_file_validates_and_runs_with_exact_solvers(tmp_path):
    inst_file = tmp_path / "tiny.json"
    assert run_cli("import", "cordeau", TINY, "--m-max", 2, "--out", inst_file) == 0
    assert run_cli("validate", inst_file) == 0
    out = tmp_path / "run"
    assert run_cli("run", inst_file, "--solvers", "milp,brute-force,coalition-br", "--planner", "turn-line",
                   "--out", out, "--quiet", "--no-figures") == 0
    df = pd.read_csv(out / "results.csv")
    exact = df[df.solver.isin(["milp", "brute-force"])]
    assert (exact.status == "optimal").all() and exact.acceptable.all()
    assert exact.energy_j.max() == pytest.approx(exact.energy_j.min(), rel=1e-9)
    routes = json.loads(exact.iloc[0].routes)
    assert sorted(s for r in routes.values() for s in r) == [f"C{i}" for i in range(1, 7)]
    assert max(len(r) for r in routes.values()) <= 2


def test_cordeau_refuses_a_fifo_or_an_oversized_file_without_reading_and_takes_a_bom(tmp_path, capsys):
    import os

    from mes_bench.instance import MAX_FILE_BYTES

    fifo = tmp_path / "p.txt"
    os.mkfifo(fifo)
    big = tmp_path / "big.txt"
    with open(big, "wb") as f:
        f.truncate(MAX_FILE_BYTES + 1)
    for path, needle in ((fifo, "named pipe"), (big, "MiB")):
        assert run_cli("import", "cordeau", path, "--m-max", 2, "--out", tmp_path / "o.json") == 2
        err = capsys.readouterr().err
        assert str(path) in err and needle in err and "Traceback" not in err
    bom = tmp_path / "bom.txt"
    bom.write_bytes(b"\xef\xbb\xbf" + TINY.read_bytes())
    assert run_cli("import", "cordeau", bom, "--m-max", 2, "--out", tmp_path / "b.json") == 0
