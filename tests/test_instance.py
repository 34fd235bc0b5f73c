"""Instance format v1: every bad-input case names the file, the field and the reason."""

from __future__ import annotations

import contextlib
import copy
import itertools
import json
import math
import os
import signal
import socket
import stat as stat_module
import tracemalloc

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mes_bench import instance as instance_module
from mes_bench.errors import InputError, InputErrors
from mes_bench.instance import (
    MAX_ISSUES_SHOWN,
    MAX_NESTING_DEPTH,
    MAX_NUMBER_CHARS,
    MAX_SENSORS,
    SAME_POINT_M,
    Instance,
    find_instance_files,
    json_schema,
    load_instance,
    nesting_overflow,
    parse_instance,
    scan_instance_files,
)
from tests.helpers import REPO

VALID = {
    "schema_version": 1,
    "name": "tiny",
    "robots": [{"id": "A1", "x": 0.0, "y": 0.0, "theta": 0.0},
               {"id": "A2", "x": 10.0, "y": 0.0, "theta": 3.14}],
    "sensors": [{"id": "T1", "x": 5.0, "y": 5.0}, {"id": "T2", "x": 2.0, "y": 8.0},
                {"id": "T3", "x": 8.0, "y": 8.0}],
    "m_max": 2,
}


def write(tmp_path, data, name="inst.json") -> str:
    path = tmp_path / name
    path.write_text(data if isinstance(data, str) else json.dumps(data))
    return path


def errors_of(tmp_path, data, name="inst.json") -> str:
    path = write(tmp_path, data, name)
    with pytest.raises(InputError) as info:
        load_instance(path)
    msg = str(info.value)
    assert str(path) in msg  # every line names the file
    assert all(line.startswith(str(path) + ": ") for line in msg.splitlines())
    return msg


def mutate(**changes):
    d = copy.deepcopy(VALID)
    for path, value in changes.items():
        target = d
        keys = path.split("__")
        for k in keys[:-1]:
            target = target[int(k)] if k.isdigit() else target[k]
        last = keys[-1]
        if value is _DELETE:
            del target[int(last) if last.isdigit() else last]
        elif last.isdigit():
            target[int(last)] = value
        else:
            target[last] = value
    return d


_DELETE = object()


def test_valid_instance_loads_with_defaults(tmp_path):
    inst = load_instance(write(tmp_path, VALID))
    assert inst.n_robots == 2 and inst.n_sensors == 3 and inst.m_max == 2
    assert inst.energy.c1 > 0 and inst.vehicle.min_turn_radius > 0
    assert inst.comm_range is None


def test_name_defaults_to_file_stem(tmp_path):
    d = mutate(name=_DELETE)
    assert load_instance(write(tmp_path, d, "my_case.json")).name == "my_case"


@pytest.mark.parametrize("text, needle", [
    ('{"schema_version": 1, "robots": [', "malformed JSON at line 1"),
    ("", "malformed JSON"),
    ("[1, 2]", "must be a JSON object"),
])
def test_malformed_json(tmp_path, text, needle):
    assert needle in errors_of(tmp_path, text)


def test_duplicate_json_key(tmp_path):
    text = json.dumps(VALID)[:-1] + ', "m_max": 3}'
    msg = errors_of(tmp_path, text)
    assert "m_max: duplicate key" in msg


@pytest.mark.parametrize("field, path", [
    ("schema_version", "schema_version"), ("robots", "robots"), ("sensors", "sensors"),
    ("m_max", "m_max"), ("robots__0__theta", "robots[0].theta"), ("sensors__1__y", "sensors[1].y"),
    ("robots__1__id", "robots[1].id"),
])
def test_missing_field(tmp_path, field, path):
    msg = errors_of(tmp_path, mutate(**{field: _DELETE}))
    assert f"{path}: missing required field" in msg


@pytest.mark.parametrize("field, path, allowed", [
    ("colour", "colour", "schema_version"),
    ("robots__0__speed", "robots[0].speed", "id, x, y, theta"),
    ("sensors__2__z", "sensors[2].z", "id, x, y"),
    ("energy", None, None),
])
def test_unknown_field(tmp_path, field, path, allowed):
    if field == "energy":
        d = mutate(energy={"c1": 1.0, "c5": 2.0})
        path, allowed = "energy.c5", "c1, c2, c3, c4, v_max"
    else:
        d = mutate(**{field: 1})
    msg = errors_of(tmp_path, d)
    assert f"{path}: unknown field" in msg and allowed in msg


@pytest.mark.parametrize("field, value, path", [
    ("robots__0__x", "1.0", "robots[0].x"),          # string is not coerced
    ("m_max", 2.5, "m_max"),
    ("m_max", True, "m_max"),
    ("robots", {"id": "A1"}, "robots"),
    ("sensors__0__id", 7, "sensors[0].id"),
    ("energy", [1, 2], "energy"),
])
def test_wrong_type(tmp_path, field, value, path):
    msg = errors_of(tmp_path, mutate(**{field: value}))
    assert f"{path}: " in msg


@pytest.mark.parametrize("literal", ["NaN", "Infinity", "-Infinity", "1e999"])
def test_non_finite_numbers(tmp_path, literal):
    text = json.dumps(VALID).replace('"x": 5.0', f'"x": {literal}', 1)
    msg = errors_of(tmp_path, text)
    assert "sensors[0].x: must be a finite number" in msg


@pytest.mark.parametrize("energy, path", [
    ({"c1": -1.0}, "energy.c1"), ({"c1": 0.0}, "energy.c1"), ({"c2": -0.1}, "energy.c2"),
    ({"c3": -2.0}, "energy.c3"), ({"c4": -5.0}, "energy.c4"), ({"v_max": 0.0}, "energy.v_max"),
    ({"c4": 0.0}, "energy.c4"), ({"c4": 1e-300}, "energy.c4"),   # no cost of time: segments would never end
    ({"c2": 0.0, "c3": 0.0, "c4": 0.0}, "energy.c4"),             # an "optimum" of 0 J
])
def test_negative_or_zero_constants(tmp_path, energy, path):
    msg = errors_of(tmp_path, mutate(energy=energy))
    assert f"{path}: input should be greater than" in msg


def test_vehicle_and_comm_range_ranges(tmp_path):
    msg = errors_of(tmp_path, mutate(vehicle={"min_turn_radius": -1.0}, comm_range=0.0))
    assert "vehicle.min_turn_radius" in msg and "comm_range" in msg


@pytest.mark.parametrize("m_max, needle", [
    (0, "m_max: input should be greater than or equal to 1"),
    (4, "m_max: m_max 4 exceeds the number of sensors (3)"),
    (1, "m_max: infeasible instance: 2 robots x m_max 1 = 2 sensor visits < 3 sensors"),
])
def test_m_max_out_of_range(tmp_path, m_max, needle):
    assert needle in errors_of(tmp_path, mutate(m_max=m_max))


def test_duplicate_ids(tmp_path):
    d = mutate(robots__1__id="A1", sensors__2__id="T1")
    msg = errors_of(tmp_path, d)
    assert "robots[1].id: duplicate id 'A1' (first used by robots[0])" in msg
    assert "sensors[2].id: duplicate id 'T1' (first used by sensors[0])" in msg


def test_two_sensors_at_the_same_point(tmp_path):
    d = mutate(sensors__2__x=5.0, sensors__2__y=5.0)
    assert "sensors[2]: sensor 'T3' is at the same point as sensor 'T1'" in errors_of(tmp_path, d)


def test_sensor_on_a_robot_start(tmp_path):
    d = mutate(sensors__1__x=10.0, sensors__1__y=0.0)
    assert "sensors[1]: sensor 'T2' is on the start of robot 'A2'" in errors_of(tmp_path, d)


def test_theta_in_degrees_is_caught(tmp_path):
    msg = errors_of(tmp_path, mutate(robots__0__theta=90.0))
    assert "robots[0].theta" in msg and "radians" in msg


@pytest.mark.parametrize("bad_id", ["T-1", "", "T 1", "a,b"])
def test_bad_ids(tmp_path, bad_id):
    assert "sensors[0].id" in errors_of(tmp_path, mutate(sensors__0__id=bad_id))


def test_unsupported_schema_version(tmp_path):
    assert "unsupported schema_version 3; this version of mes-bench reads 1 and 2" in errors_of(
        tmp_path, mutate(schema_version=3))


def test_empty_lists(tmp_path):
    msg = errors_of(tmp_path, mutate(robots=[], sensors=[]))
    assert "robots: " in msg and "sensors: " in msg


def test_all_issues_reported_at_once(tmp_path):
    d = mutate(robots__0__x=float("nan"), sensors__0__y="a", m_max=0)
    msg = errors_of(tmp_path, json.dumps(d))  # json writes NaN as the NaN literal
    assert "robots[0].x" in msg and "sensors[0].y" in msg and "m_max" in msg


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        load_instance(tmp_path / "nope.json")


def test_folder_expansion_skips_schema(tmp_path):
    write(tmp_path, VALID, "a.json")
    (tmp_path / "sub").mkdir()
    write(tmp_path / "sub", VALID, "b.json")
    (tmp_path / "schema.json").write_text("{}")
    files = find_instance_files([tmp_path])
    assert [f.name for f in files] == ["a.json", "b.json"]
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="holds no instance"):
        find_instance_files([tmp_path / "empty"])
    with pytest.raises(InputError, match="no such file or folder"):
        find_instance_files([tmp_path / "missing"])


def test_committed_schema_is_current():
    committed = json.loads((REPO / "instances" / "schema.json").read_text())
    assert committed == json.loads(json.dumps(json_schema()))


def test_every_committed_instance_is_valid():
    files = find_instance_files([REPO / "instances"])
    assert len(files) >= 5
    for f in files:
        inst = load_instance(f)
        assert isinstance(inst, Instance)


def test_content_hash_ignores_name_but_not_geometry():
    a = Instance.model_validate(VALID)
    b = Instance.model_validate(mutate(name="other"))
    c = Instance.model_validate(mutate(sensors__0__x=5.5))
    assert a.content_hash() == b.content_hash() != c.content_hash()
    assert math.isfinite(a.energy.c4)


# ---------------------------------------------------------------------------------------
# Bounded reading: size, file kind, encoding, nesting depth, number length



@contextlib.contextmanager
def deadline(seconds: int):
    """Fail instead of hanging (the loader must never block on a pipe or device)."""
    def on_alarm(signum, frame):
        raise TimeoutError(f"did not return within {seconds} s")

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def issue_of(path) -> str:
    with deadline(30), pytest.raises(InputError) as info:
        load_instance(path)
    msg = str(info.value)
    assert all(line.startswith(f"{path}: ") for line in msg.splitlines())
    return msg


def test_deep_nesting_is_reported_not_recursed(tmp_path):
    path = tmp_path / "deep.json"
    path.write_text("[" * 100_000 + "]" * 100_000)
    msg = issue_of(path)
    assert f"(file): arrays and objects nested deeper than {MAX_NESTING_DEPTH} levels at line 1, column 65" in msg
    # inside an instance, on a later line: the position points at the offending bracket
    text = json.dumps(VALID, indent=1).replace('"m_max": 2', '"m_max": ' + "[" * 70 + "]" * 70)
    path.write_text(text)
    line = next(i for i, t in enumerate(text.splitlines(), 1) if "[[[" in t)
    # the top object is level 1, so the 64th "[" opens level 65: 0-based index + 63, 1-based + 64
    col = text.splitlines()[line - 1].index("[") + MAX_NESTING_DEPTH
    assert f"at line {line}, column {col}" in issue_of(path)


def test_nesting_up_to_the_limit_is_parsed(tmp_path):
    path = tmp_path / "ok_depth.json"
    path.write_text(json.dumps(mutate(name=None)).replace('"name": null', '"colour": '
                                                           + "[" * (MAX_NESTING_DEPTH - 1) + "]" * (MAX_NESTING_DEPTH - 1)))
    msg = issue_of(path)  # one level for the top object + 63 for the value: allowed, so pydantic sees it
    assert "colour: unknown field" in msg and "nested" not in msg


def test_brackets_in_strings_do_not_count_as_nesting(tmp_path):
    name = '[{"\\' + "[" * 150
    inst = load_instance(write(tmp_path, mutate(name=name)))
    assert inst.name == name


def _depth(obj) -> int:
    if isinstance(obj, list):
        return 1 + max((_depth(v) for v in obj), default=0)
    if isinstance(obj, dict):
        return 1 + max((_depth(v) for v in obj.values()), default=0)
    return 0


json_trees = st.recursive(st.none() | st.booleans() | st.integers() | st.text(alphabet='ab[]{}"\\ \u00e9'),
                          lambda kids: st.lists(kids, max_size=3)
                          | st.dictionaries(st.text(alphabet='k[]"\\{', max_size=3), kids, max_size=3),
                          max_leaves=40)


@settings(max_examples=150, deadline=None)
@given(tree=json_trees, limit=st.integers(0, 8), chunk=st.integers(1, 9))
def test_nesting_scan_agrees_with_the_parsed_depth(tree, limit, chunk):
    """Vectorised chunked scan against the depth of the tree json.loads builds."""
    data = json.dumps(tree, ensure_ascii=False).encode()
    over = nesting_overflow(data, limit, chunk_bytes=chunk)
    assert (over is None) == (_depth(tree) <= limit)
    if over is not None:
        assert data[over:over + 1] in (b"[", b"{")


def _reference_overflow(data: bytes, limit: int) -> int | None:
    """Byte-by-byte: a quote after an even run of backslashes toggles the string state."""
    depth, in_string, run = 0, False, 0
    for i, c in enumerate(data):
        if c == 0x22 and run % 2 == 0:
            in_string = not in_string
        elif not in_string and c in b"[{":
            depth += 1
            if depth > limit:
                return i
        elif not in_string and c in b"]}":
            depth -= 1
        run = run + 1 if c == 0x5C else 0
    return None


@settings(max_examples=200, deadline=None)
@given(text=st.text(alphabet='[]{}"\\a', max_size=200), limit=st.integers(0, 6), chunk=st.integers(1, 17))
def test_nesting_scan_agrees_with_a_byte_loop_on_any_text(text, limit, chunk):
    data = text.encode()
    assert nesting_overflow(data, limit, chunk_bytes=chunk) == _reference_overflow(data, limit)


@pytest.mark.parametrize("old, new, field, n_chars", [
    ('"m_max": 2', '"m_max": ' + "9" * 5000, "m_max", 5000),
    ('"x": 5.0', '"x": -' + "1" * 300 + ".5", "sensors[0].x", 303),
    ('"x": 5.0', '"x": 1.' + "0" * 200 + "e1", "sensors[0].x", 204),
    ('"schema_version": 1', '"schema_version": ' + "1" * 101, "schema_version", 101),
    ('"name": "tiny"', '"name": ' + "2" * 101, "name", 101),
    ('"m_max": 2', '"m_max": 2, "comm_range": ' + "3" * 200, "comm_range", 200),
    ('"robots": [', '"robots": [' + "4" * 101 + ", ", "robots[0]", 101),
])
def test_over_long_number_literals(tmp_path, old, new, field, n_chars):
    text = json.dumps(mutate(robots__0__theta=90.0)).replace(old, new, 1)
    lines = issue_of(write(tmp_path, text)).splitlines()
    assert any(f"{field}: number literal of {n_chars:,} characters; at most {MAX_NUMBER_CHARS} are allowed" in line
               for line in lines)
    # the other issue is still listed, and the long number is reported once, not also as a type error
    assert len(lines) == 2 and any(".theta: " in line for line in lines)


def test_over_long_number_at_the_top_level(tmp_path):
    assert "(top level): number literal of 5,000 characters" in issue_of(write(tmp_path, "7" * 5000))


def test_a_number_of_the_allowed_length_goes_on_to_the_range_check(tmp_path):
    literal = "1" + "0" * (MAX_NUMBER_CHARS - 1)
    text = json.dumps(VALID).replace('"x": 5.0', f'"x": {literal}', 1)
    assert "sensors[0].x: input should be less than or equal to 1000000" in issue_of(write(tmp_path, text))


@pytest.mark.parametrize("changes, field", [
    ({"energy": {"v_max": 1e300}}, "energy.v_max"),
    ({"energy": {"c4": 1e300}}, "energy.c4"),
    ({"energy": {"c1": 1e-300}}, "energy.c1"),
    ({"energy": {"v_max": 1e-300}}, "energy.v_max"),
    ({"sensors__0__x": 1e300}, "sensors[0].x"),
    ({"robots__1__y": -2e6}, "robots[1].y"),
    ({"vehicle": {"min_turn_radius": 1e300}}, "vehicle.min_turn_radius"),
    ({"vehicle": {"max_lateral_accel": 1e-300}}, "vehicle.max_lateral_accel"),
    ({"comm_range": 1e300}, "comm_range"),
    ({"m_max": 10**50}, "m_max"),
])
def test_values_that_would_overflow_later_are_rejected(tmp_path, changes, field):
    msg = errors_of(tmp_path, mutate(**changes))
    assert f"{field}: input should be" in msg
    assert "(" in msg.split(f"{field}: ")[1]  # the unit and the documented range follow


def _numeric_properties(schema: dict):
    for model in [*schema["$defs"].values(), schema]:
        for name, prop in model["properties"].items():
            for option in prop.get("anyOf", [prop]):
                if option.get("type") in ("number", "integer"):
                    yield f"{model['title']}.{name}", option


def test_every_numeric_field_has_a_documented_range():
    schema = json_schema()
    props = dict(_numeric_properties(schema))
    assert {"Robot.x", "Sensor.y", "Robot.theta", "EnergyParams.c1", "EnergyParams.v_max",
            "VehicleParams.min_turn_radius", "VehicleParams.max_lateral_accel", "Instance.comm_range",
            "Instance.m_max"} <= set(props)
    assert {"Robot.battery_j", "Sensor.dwell_s", "Sensor.data_mb", "Instance.download_mbps"} <= set(props)
    for name, prop in props.items():
        if name == "Instance.schema_version":
            continue
        assert "minimum" in prop or "exclusiveMinimum" in prop, name
        assert "maximum" in prop, name
        if name == "Robot.battery_j":
            # a budget is only compared with tour energies, which reach about 1e16 J at the corners of the
            # box: its top must lie above them (else a large instance could not state a loose budget)
            assert 1e16 <= prop["maximum"] <= 1e18, name
            continue
        assert prop.get("maximum") < 1e8, name
    for items in ("robots", "sensors"):
        assert schema["properties"][items]["maxItems"] == MAX_SENSORS


def _corner_instance(corner: dict, scale: float) -> Instance:
    return Instance.model_validate({
        "schema_version": 1,
        "robots": [{"id": "A1", "x": -scale, "y": -scale, "theta": 0.5},
                   {"id": "A2", "x": scale, "y": scale, "theta": -3.0}],
        "sensors": [{"id": "T1", "x": scale, "y": -scale}, {"id": "T2", "x": -scale, "y": scale},
                    {"id": "T3", "x": -scale + 2 * SAME_POINT_M, "y": -scale}],
        "m_max": 2,
        "energy": {k: corner[k] for k in ("c1", "c2", "c3", "c4", "v_max")},
        "vehicle": {"min_turn_radius": corner["R"], "max_lateral_accel": corner["a"]},
    })


_BOX = {"c1": instance_module.C1_RANGE, "c2": (0.0, instance_module.C234_MAX),
        "c3": (0.0, instance_module.C234_MAX), "c4": instance_module.C4_RANGE,
        "v_max": instance_module.V_MAX_RANGE_M_S, "R": instance_module.TURN_RADIUS_RANGE_M,
        "a": instance_module.LATERAL_ACCEL_RANGE_M_S2}
_CORNERS = [dict(zip(_BOX, (_BOX[k][b] for k, b in zip(_BOX, bits))))
            for bits in itertools.product((0, 1), repeat=len(_BOX))]


def _table_energies(inst: Instance, planner: str) -> np.ndarray:
    from mes_bench.actions import build_action_table
    from mes_bench.paths import make_planner

    return np.asarray(build_action_table(inst, make_planner(planner, inst), use_cache=False).energy_j)


@pytest.mark.parametrize("scale", [1.0, instance_module.COORD_LIMIT_M])
def test_energies_stay_finite_at_every_corner_of_the_ranges(scale):
    """The documented ranges keep the action table finite (turn-line planner, all 128 corners)."""
    for corner in _CORNERS:
        e = _table_energies(_corner_instance(corner, scale), "turn-line")
        assert np.isfinite(e).all() and (e >= 0).all(), corner


def test_continuous_planner_energies_stay_finite_at_sampled_corners():
    rng = np.random.default_rng(12)
    for k in rng.choice(len(_CORNERS), size=4, replace=False):
        for scale in (1.0, instance_module.COORD_LIMIT_M):
            e = _table_energies(_corner_instance(_CORNERS[k], scale), "continuous")
            assert np.isfinite(e).all() and (e >= 0).all(), (_CORNERS[k], scale)


def test_bad_values_are_shown_short(tmp_path):
    d = mutate(colour="x" * 1_000_000, sensors__0__x=[list(range(10_000))] * 3)
    msg = errors_of(tmp_path, d)
    assert "colour: unknown field" in msg and "sensors[0].x" in msg
    assert max(len(line) for line in msg.splitlines()) < 400


def test_many_issues_are_capped(tmp_path):
    d = mutate(sensors=[{"id": f"T {i}", "x": float(i), "y": 1.0} for i in range(500)], m_max=500)
    lines = errors_of(tmp_path, d).splitlines()
    assert len(lines) == MAX_ISSUES_SHOWN + 1
    assert lines[-1].endswith("(file): 400 more issue(s) not shown")


@pytest.mark.parametrize("bad, needle", [
    ("T\x00", "holds the control character \\u0000"),
    ("T\x1b[31m", "holds the control character \\u001b"),
])
def test_control_characters_in_ids(tmp_path, bad, needle):
    assert f"sensors[0].id: {needle}" in errors_of(tmp_path, mutate(sensors__0__id=bad))


def test_lone_surrogate_in_a_name(tmp_path):
    text = json.dumps(VALID).replace('"tiny"', '"ti\\ud800ny"')
    assert "name: is not valid Unicode text" in errors_of(tmp_path, text)


def test_unicode_ids_are_fine(tmp_path):
    inst = load_instance(write(tmp_path, mutate(sensors__0__id="Capteur\u00e9\u4e2d\U0001f600")))
    assert inst.sensor_ids[0] == "Capteur\u00e9\u4e2d\U0001f600"


def test_file_size_is_checked_before_reading(tmp_path, monkeypatch):
    path = tmp_path / "huge.json"
    with open(path, "wb") as f:
        f.truncate(instance_module.MAX_FILE_BYTES + 1)  # sparse: nothing is written
    assert "is 67,108,865 bytes; instance files are limited to 64 MiB" in issue_of(path)
    small = write(tmp_path, VALID, "small.json")
    monkeypatch.setattr(instance_module, "MAX_FILE_BYTES", 100)
    assert "instance files are limited to 100 bytes" in issue_of(small)


@pytest.mark.skipif(not os.path.exists("/dev/zero"), reason="no /dev/zero")
def test_character_device_is_refused():
    assert "/dev/zero: (file): is a character device, not a regular file" in issue_of("/dev/zero")


def test_named_pipe_is_refused_without_blocking(tmp_path):
    fifo = tmp_path / "pipe.json"
    os.mkfifo(fifo)
    assert "is a named pipe, not a regular file" in issue_of(fifo)


def test_socket_is_refused(tmp_path):
    path = tmp_path / "s.json"
    with socket.socket(socket.AF_UNIX) as s:
        s.bind(str(path))
        assert stat_module.S_ISSOCK(os.stat(path).st_mode)
        assert "is a socket, not a regular file" in issue_of(path)


def test_directory_given_as_a_file(tmp_path):
    assert "(file): is a directory, expected a JSON file" in issue_of(tmp_path)


def test_a_file_swapped_after_the_check_is_still_refused(tmp_path, monkeypatch):
    """The open file is checked again (fstat), so a FIFO slipped in after stat is caught."""
    fifo = tmp_path / "later.json"
    os.mkfifo(fifo)
    real_stat = os.stat
    reg = real_stat(write(tmp_path, VALID, "reg.json"))  # what stat reports: a regular file
    monkeypatch.setattr(instance_module.os, "stat",
                        lambda p, *a, **k: reg if str(p) == str(fifo) else real_stat(p, *a, **k))
    assert "is a named pipe, not a regular file" in issue_of(fifo)


def test_non_utf8_bytes_name_the_file_and_the_place(tmp_path):
    path = tmp_path / "latin1.json"
    path.write_bytes(json.dumps(VALID).replace("tiny", "caf\u00e9").encode("latin-1"))
    col = json.dumps(VALID).index("tiny") + 4
    msg = issue_of(path)
    assert f"(file): not UTF-8 text: byte 0xe9 at line 1, column {col} cannot be decoded" in msg


def test_byte_order_mark_is_accepted(tmp_path):
    path = tmp_path / "bom.json"
    path.write_bytes(b"\xef\xbb\xbf" + json.dumps(VALID).encode())
    assert load_instance(path).name == "tiny"


# ---------------------------------------------------------------------------------------
# Coincident points by a k-d tree: same answers as all pairs, bounded memory


def _all_pairs(a, b=None):
    if b is None:
        d = np.linalg.norm(a[:, None, :] - a[None, :, :], axis=-1)
        return sorted(zip(*map(list, np.nonzero(np.triu(d < SAME_POINT_M, k=1)))))
    d = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=-1)
    return sorted(zip(*map(list, np.nonzero(d < SAME_POINT_M))))


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 40), n_b=st.integers(1, 8),
       scale=st.sampled_from([1.0, 1e3, 1e6]))
def test_coincidence_check_agrees_with_all_pairs(seed, n, n_b, scale):
    rng = np.random.default_rng(seed)
    a = np.round(rng.uniform(-scale, scale, size=(n, 2)), 2)
    # copies, near copies and points right at the threshold
    k = rng.integers(0, n, size=n // 2)
    offsets = rng.choice([0.0, 0.3, 0.999999, 1.0, 1.000001, 3.0], size=(len(k), 1)) * SAME_POINT_M
    direction = rng.normal(size=(len(k), 2))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    a[: len(k)] = a[k] + offsets * direction
    b = np.concatenate([a[rng.integers(0, n, size=n_b // 2)], rng.uniform(-scale, scale, size=(n_b - n_b // 2, 2))])
    pairs, total = instance_module.coincident_pairs(a, None)
    assert [tuple(p) for p in pairs.tolist()] == _all_pairs(a) and total == len(pairs)
    pairs, total = instance_module.coincident_pairs(a, b)
    assert [tuple(p) for p in pairs.tolist()] == _all_pairs(a, b) and total == len(pairs)


def _grid_instance(n_sensors: int) -> dict:
    side = int(np.ceil(np.sqrt(n_sensors)))
    return {"schema_version": 1, "name": "grid",
            "robots": [{"id": "A1", "x": -1.0, "y": -1.0, "theta": 0.0}],
            "sensors": [{"id": f"T{j}", "x": float(j % side), "y": float(j // side)} for j in range(n_sensors)],
            "m_max": n_sensors}


def test_twenty_thousand_sensors_are_checked_in_bounded_memory():
    d = _grid_instance(20_000)
    d["sensors"][-1] = {"id": "T19999", "x": 3.0, "y": 0.0}  # on T3
    d["sensors"][-2] = {"id": "T19998", "x": -1.0, "y": -1.0}  # on the robot
    tracemalloc.start()
    try:
        with pytest.raises(InputError) as info:
            parse_instance(d, "grid.json")
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    msg = str(info.value)
    assert "sensors[19999]: sensor 'T19999' is at the same point as sensor 'T3' (sensors[3])" in msg
    assert "sensors[19998]: sensor 'T19998' is on the start of robot 'A1'" in msg
    assert len(msg.splitlines()) == 2
    assert peak < 300 * 2**20  # all pairs would need 2 x 3.2 GB


def test_a_cluster_of_coincident_sensors_is_summarised():
    d = _grid_instance(3000)
    for s in d["sensors"]:
        s["x"], s["y"] = 7.0, 7.0
    with deadline(60), pytest.raises(InputError) as info:
        parse_instance(d, "cluster.json")
    lines = str(info.value).splitlines()
    assert len(lines) <= MAX_ISSUES_SHOWN + 1
    assert "sensors[1]: sensor 'T1' is at the same point as sensor 'T0' (sensors[0])" in lines[0]


def test_too_many_sensors(tmp_path):
    d = _grid_instance(3 * MAX_SENSORS)
    d["sensors"][5]["id"] = "T 5"
    d["m_max"] = 7
    with pytest.raises(InputError) as info:
        parse_instance(d, "many.json")
    lines = str(info.value).splitlines()
    assert lines[0] == f"many.json: sensors: has {3 * MAX_SENSORS:,} items; at most {MAX_SENSORS:,} are allowed"
    assert "sensors[5].id: invalid id 'T 5'" in lines[1]  # the first items are still checked
    assert len(lines) == 2  # and the list is not checked any further (nor are cross-field rules)


# ---------------------------------------------------------------------------------------
# Finding instance files: any letter case, nothing skipped in silence


def test_upper_case_extension_is_found(tmp_path):
    write(tmp_path, VALID, "A.JSON")
    write(tmp_path, VALID, "b.Json")
    (tmp_path / "SCHEMA.JSON").write_text("{}")
    (tmp_path / "notes.txt").write_text("x")
    assert [f.name for f in find_instance_files([tmp_path])] == ["A.JSON", "b.Json"]


def test_unreadable_subfolder_is_reported(tmp_path, monkeypatch):
    write(tmp_path, VALID, "a.json")
    locked = tmp_path / "locked"
    locked.mkdir()
    write(locked, VALID, "hidden.json")
    real_scandir = os.scandir

    def scandir(path):
        if os.fspath(path) == os.fspath(locked):
            raise PermissionError(13, "Permission denied", os.fspath(path))
        return real_scandir(path)

    monkeypatch.setattr(instance_module.os, "scandir", scandir)
    files, problems = scan_instance_files([tmp_path])
    assert [f.name for f in files] == ["a.json"]
    assert [str(p) for p in problems] == [(f"{locked}: (folder): cannot be read (permission denied); "
                                           "its files were not checked")]
    with pytest.raises(InputError, match="cannot be read"):
        find_instance_files([tmp_path])
    with pytest.raises(InputErrors) as info:
        find_instance_files([tmp_path, tmp_path / "missing"])
    assert "cannot be read" in str(info.value) and "no such file or folder" in str(info.value)


@pytest.mark.skipif(os.geteuid() == 0, reason="root reads every folder")
def test_unreadable_subfolder_for_real(tmp_path):
    write(tmp_path, VALID, "a.json")
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0)
    try:
        assert len(scan_instance_files([tmp_path])[1]) == 1
    finally:
        locked.chmod(0o755)


def test_special_files_in_a_folder_are_not_skipped(tmp_path):
    write(tmp_path, VALID, "a.json")
    os.mkfifo(tmp_path / "pipe.json")
    os.symlink(tmp_path / "gone.json", tmp_path / "dangling.json")
    os.symlink(tmp_path, tmp_path / "loop")  # a folder link is not followed: no endless walk
    files = find_instance_files([tmp_path])
    assert sorted(f.name for f in files) == ["a.json", "dangling.json", "pipe.json"]
    assert "no such file" in issue_of(tmp_path / "dangling.json")


@pytest.mark.parametrize("key, shown", [
    ("a\nb", '["a\\nb"]'), ("\x1e", '["\\u001e"]'), ("", '[""]'), ("k" * 1000, '["' + "k" * 64 + '..."]'),
    ("with space", '["with space"]'),
])
def test_every_issue_stays_on_one_line(tmp_path, key, shown):
    msg = errors_of(tmp_path, mutate(robots__0={**VALID["robots"][0], key: 1}))
    assert f"robots[0]{shown}: unknown field" in msg
    assert len(msg.splitlines()) == 1
    name = tmp_path / "new\nline.json"
    name.write_text("{")
    with pytest.raises(InputError) as info:
        load_instance(name)
    assert str(info.value).startswith(f"{tmp_path}/new\\nline.json: (file): malformed JSON")


def test_a_long_run_of_digits_inside_a_string_is_no_number(tmp_path):
    name = "1" * 150 + "e" + "2" * 40
    assert load_instance(write(tmp_path, mutate(name=name))).name == name
