"""Bad input of any kind: exit 2 and ``FILE: field: reason``, never a traceback or a hang.

The command line is driven through ``mes_bench.cli.main``; the loader is fuzzed with
hypothesis over mutated instances, random JSON trees and hostile numbers.
"""

from __future__ import annotations

import contextlib
import copy
import json
import math
import os
import re
import signal
import stat
from datetime import timedelta
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from mes_bench import fileio
from mes_bench import generate as generate_module
from mes_bench.cli import main
from mes_bench.errors import InputError
from mes_bench.generate import generate_instance, min_separation, min_side
from mes_bench.instance import COORD_LIMIT_M, MAX_SENSORS, Instance, load_instance, parse_instance
from tests.helpers import PAPER, REPO

VALID = json.loads((PAPER / "case1.json").read_text())


@contextlib.contextmanager
def deadline(seconds: int):
    """Fail instead of hanging."""
    def on_alarm(signum, frame):
        raise TimeoutError(f"did not return within {seconds} s")

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def cli(*args) -> int:
    with deadline(120):
        return main([str(a) for a in args])


def cli_usage_error(capsys, *args) -> str:
    """An argparse rejection: exit status 2 and the message on stderr."""
    with pytest.raises(SystemExit) as info:
        cli(*args)
    assert info.value.code == 2
    return capsys.readouterr().err


def write_json(path: Path, data) -> Path:
    path.write_text(data if isinstance(data, str) else json.dumps(data))
    return path


def bad_files(folder: Path) -> dict[str, str]:
    """One file per kind of hostile content -> the text its message must hold."""
    folder.mkdir(exist_ok=True)
    text = json.dumps(VALID)
    write_json(folder / "deep.json", "[" * 100_000 + "]" * 100_000)
    write_json(folder / "bigint.json", text.replace('"m_max": 2', '"m_max": ' + "9" * 5000))
    write_json(folder / "vmax.json", {**VALID, "energy": {"v_max": 1e300}})
    write_json(folder / "missing.json", {"schema_version": 1})
    (folder / "latin1.JSON").write_bytes(text.replace("case1", "caf\u00e9").encode("latin-1"))
    return {"deep.json": "(file): arrays and objects nested deeper than 64 levels",
            "bigint.json": "m_max: number literal of 5,000 characters",
            "vmax.json": "energy.v_max: input should be less than or equal to 100",
            "missing.json": "robots: missing required field",
            "latin1.JSON": "(file): not UTF-8 text: byte 0xe9"}


# ---------------------------------------------------------------------------------------
# validate and run


def test_validate_reports_every_bad_file_and_exits_2(tmp_path, capsys):
    expected = bad_files(tmp_path / "in")
    write_json(tmp_path / "in" / "good.json", VALID)
    assert cli("validate", tmp_path / "in") == 2
    out, err = capsys.readouterr()
    for name, needle in expected.items():
        assert f"{tmp_path / 'in' / name}: {needle}" in err  # one deep file hides nothing
    assert "Traceback" not in err
    assert f"ok  {tmp_path / 'in' / 'good.json'}" in out
    assert "1 of 6 file(s) valid" in err


def test_run_refuses_bad_input_before_any_work(tmp_path, capsys):
    expected = bad_files(tmp_path / "in")
    out = tmp_path / "run"
    assert cli("run", tmp_path / "in", PAPER / "case1.json", "--out", out, "--quiet", "--no-figures") == 2
    err = capsys.readouterr().err
    assert "invalid input, nothing was run" in err
    for name, needle in expected.items():
        assert f"{tmp_path / 'in' / name}: {needle}" in err
    assert not (out / "results.csv").exists()


@pytest.mark.skipif(not os.path.exists("/dev/zero"), reason="no /dev/zero")
def test_devices_pipes_and_folders_as_files(tmp_path, capsys):
    fifo = tmp_path / "pipe.json"
    os.mkfifo(fifo)
    for path, needle in (("/dev/zero", "is a character device"), (fifo, "is a named pipe"),
                         (tmp_path, "")):
        code = cli("validate", path)
        err = capsys.readouterr().err
        assert code == 2, path
        assert str(path) in err and needle in err and "Traceback" not in err
    assert cli("actions", "/dev/zero") == 2
    assert "/dev/zero: (file): is a character device" in capsys.readouterr().err
    assert cli("run", fifo, "--out", tmp_path / "run", "--quiet") == 2
    assert f"{fifo}: (file): is a named pipe" in capsys.readouterr().err


def test_unreadable_subfolder_fails_validate_and_run(tmp_path, capsys, monkeypatch):
    from mes_bench import instance as instance_module

    write_json(tmp_path / "a.json", VALID)
    locked = tmp_path / "locked"
    locked.mkdir()
    real_scandir = os.scandir

    def scandir(path):
        if os.fspath(path) == os.fspath(locked):
            raise PermissionError(13, "Permission denied", os.fspath(path))
        return real_scandir(path)

    monkeypatch.setattr(instance_module.os, "scandir", scandir)
    assert cli("validate", tmp_path) == 2
    out, err = capsys.readouterr()
    assert f"{locked}: (folder): cannot be read (permission denied)" in err
    assert f"ok  {tmp_path / 'a.json'}" in out
    assert cli("run", tmp_path, "--out", tmp_path / "run", "--quiet", "--no-figures") == 2
    assert f"{locked}: (folder): cannot be read" in capsys.readouterr().err


def test_upper_case_extension_is_validated(tmp_path, capsys):
    write_json(tmp_path / "CASE.JSON", VALID)
    assert cli("validate", tmp_path) == 0
    assert "CASE.JSON" in capsys.readouterr().out


# ---------------------------------------------------------------------------------------
# seeds


@pytest.mark.parametrize("args", [
    ("generate", "--robots", 2, "--sensors", 3, "--m-max", 2, "--seed", -5, "--out", "x.json"),
    ("run", PAPER / "case1.json", "--seed", -1, "--quiet"),
    ("reproduce", "--seed", -1, "--quiet"),
    ("run", PAPER / "case1.json", "--seed", 2**63, "--quiet"),
    ("generate", "--robots", 2, "--sensors", 3, "--m-max", 2, "--seed", "1.5", "--out", "x.json"),
])
def test_bad_seeds_are_rejected_up_front(tmp_path, capsys, monkeypatch, args):
    monkeypatch.chdir(tmp_path)
    err = cli_usage_error(capsys, *args)
    assert "argument --seed: expected" in err and "Traceback" not in err
    assert not list(tmp_path.iterdir())  # nothing was written


def test_generate_instance_checks_its_seed():
    with pytest.raises(InputError, match="--seed: must be an integer >= 0, got -1"):
        generate_instance(2, 3, 2, seed=-1)


# ---------------------------------------------------------------------------------------
# generate: limits, fail fast, output location, permissions


@pytest.mark.parametrize("args, needle", [
    (("--robots", 3, "--sensors", 200_000, "--m-max", 70_000), f"--sensors: must be at most {MAX_SENSORS:,}"),
    (("--robots", 200_000, "--sensors", 3, "--m-max", 1), "--robots: must be at most 100,000"),
    (("--robots", 3, "--sensors", 5, "--m-max", 2, "--side", 1e-4), "--side: 0.0001 m is too small for 8 points"),
    (("--robots", 3, "--sensors", 5, "--m-max", 2, "--side", 1e7), "--side: must be at most 1,000,000 m"),
    (("--robots", 3, "--sensors", 5, "--m-max", 2, "--side", "nan"), "--side: must be a positive number"),
    (("--robots", 3, "--sensors", 5, "--m-max", 2, "--comm-range", 1e300), "--comm-range: must be at most 10,000,000 m"),
])
def test_generate_fails_fast_on_impossible_requests(tmp_path, capsys, args, needle):
    out = tmp_path / "x.json"
    with deadline(10):  # minutes before: 200,000 sensors, or a side too small to hold the points
        assert main([str(a) for a in ("generate", *args, "--seed", 0, "--out", out)]) == 2
    err = capsys.readouterr().err
    assert f"generate arguments: {needle}" in err and not out.exists()


def test_generate_side_at_the_documented_minimum_works():
    """The fail-fast bound is not too strict: at ``min_side`` the points still fit quickly."""
    for n_robots, n_sensors in ((2, 6), (20, 480), (100, 2900)):
        side = min_side(n_robots + n_sensors)
        with deadline(60):
            inst = generate_instance(n_robots, n_sensors, 1 + n_sensors // n_robots, seed=3, side=side)
        xy = np.concatenate([inst.robot_poses()[:, :2], inst.sensor_xy()])
        assert xy.min() >= 0 and xy.max() <= side + 0.0005  # uniform in [0, side], rounded to 1 mm
        assert np.allclose(xy, np.round(xy, 3))
    with pytest.raises(InputError, match="too small"):
        generate_instance(2, 6, 3, seed=3, side=min_side(8) * 0.999)


def _no_generation(*a, **k):
    raise AssertionError("generate_instance ran before the output location was checked")


@pytest.mark.parametrize("target, needle", [
    (lambda t: t / "missing" / "x.json", "does not exist"),
    (lambda t: t, "is a folder; expected a file name"),
    (lambda t: Path("/dev/null"), "exists and is not a regular file"),
    (lambda t: t / "file.txt" / "x.json", "is not a folder"),
])
def test_generate_checks_the_output_before_any_work(tmp_path, capsys, monkeypatch, target, needle):
    (tmp_path / "file.txt").write_text("x")
    out = target(tmp_path)
    monkeypatch.setattr(generate_module, "generate_instance", _no_generation)
    assert cli("generate", "--robots", 2, "--sensors", 3, "--m-max", 2, "--seed", 1, "--out", out) == 2
    err = capsys.readouterr().err
    assert f"{out}: --out: " in err and needle in err and "Traceback" not in err


def test_generate_into_a_folder_that_refuses_files(tmp_path, capsys, monkeypatch):
    """A read-only folder (simulated: root may write anywhere) fails the write probe."""
    ro = tmp_path / "ro"
    ro.mkdir()
    real_mkstemp = fileio.tempfile.mkstemp

    def mkstemp(*args, dir=None, **kw):
        if dir is not None and Path(dir) == ro:
            raise PermissionError(13, "Permission denied")
        return real_mkstemp(*args, dir=dir, **kw)

    monkeypatch.setattr(fileio.tempfile, "mkstemp", mkstemp)
    monkeypatch.setattr(generate_module, "generate_instance", _no_generation)
    assert cli("generate", "--robots", 2, "--sensors", 3, "--m-max", 2, "--seed", 1, "--out", ro / "x.json") == 2
    assert f"{ro / 'x.json'}: --out: cannot write in folder {ro}: permission denied" in capsys.readouterr().err


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_generate_into_a_read_only_folder_for_real(tmp_path, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        assert cli("generate", "--robots", 2, "--sensors", 3, "--m-max", 2, "--seed", 1, "--out", ro / "x.json") == 2
        assert "cannot write in folder" in capsys.readouterr().err
    finally:
        ro.chmod(0o755)


@contextlib.contextmanager
def umask(mask: int):
    old = os.umask(mask)
    try:
        yield
    finally:
        os.umask(old)


@pytest.mark.parametrize("mask", [0o022, 0o077, 0o002])
def test_written_files_respect_the_umask(tmp_path, mask):
    out = tmp_path / "x.json"
    with umask(mask):
        assert fileio.current_umask() == mask
        assert cli("generate", "--robots", 2, "--sensors", 3, "--m-max", 2, "--seed", 1, "--out", out) == 0
        fileio.atomic_write_text(tmp_path / "report.md", "text\n")
    for path in (out, tmp_path / "report.md"):
        assert stat.S_IMODE(os.stat(path).st_mode) == 0o666 & ~mask


def test_a_replaced_file_keeps_its_permissions(tmp_path):
    path = tmp_path / "results.csv"
    path.write_text("old\n")
    path.chmod(0o640)
    with umask(0o000):
        fileio.atomic_write_text(path, "new\n")
    assert path.read_text() == "new\n" and stat.S_IMODE(os.stat(path).st_mode) == 0o640


# ---------------------------------------------------------------------------------------
# The generator: same instances as the all-pairs sampler it replaces


def _reference_generate(n_robots, n_sensors, m_max, seed, side=None, comm_range=None, name=None):
    """The sampler as it was (all pairs, one candidate at a time): the reference."""
    side = float(side) if side is not None else 5.0 * math.sqrt(n_robots + n_sensors)
    rng = np.random.default_rng(seed)
    total = n_robots + n_sensors
    min_sep = 0.5 * side / math.sqrt(total)
    pts = np.empty((0, 2))
    while len(pts) < total:
        p = np.round(rng.uniform(0.0, side, size=2), 3)
        if len(pts) == 0 or np.min(np.hypot(*(pts - p).T)) >= min_sep:
            pts = np.vstack([pts, p])
    theta = np.round(rng.uniform(-math.pi, math.pi, size=n_robots), 4)
    data = {"schema_version": 1, "name": name or f"random_{n_robots}x{n_sensors}_m{m_max}_s{seed}",
            "robots": [{"id": f"A{i + 1}", "x": float(pts[i, 0]), "y": float(pts[i, 1]),
                        "theta": float(theta[i])} for i in range(n_robots)],
            "sensors": [{"id": f"T{j + 1}", "x": float(pts[n_robots + j, 0]), "y": float(pts[n_robots + j, 1])}
                        for j in range(n_sensors)],
            "m_max": m_max}
    if comm_range is not None:
        data["comm_range"] = float(comm_range)
    return parse_instance(data)


@pytest.mark.parametrize("n_robots, n_sensors, m_max, seed, side", [
    (3, 4, 2, 0, None), (10, 20, 3, 3, None), (12, 30, 3, 7, None), (5, 60, 13, 11, 9.0),
    (4, 40, 10, 5, 0.03), (1, 1, 1, 2**40, None), (30, 300, 10, 1, None),
])
def test_generator_matches_the_all_pairs_sampler(n_robots, n_sensors, m_max, seed, side):
    fast = generate_instance(n_robots, n_sensors, m_max, seed, side=side)
    slow = _reference_generate(n_robots, n_sensors, m_max, seed, side=side)
    assert fast.to_json() == slow.to_json()
    xy = np.concatenate([fast.robot_poses()[:, :2], fast.sensor_xy()])
    gaps = np.linalg.norm(xy[:, None] - xy[None], axis=-1)[np.triu_indices(len(xy), 1)]
    used_side = side or 5.0 * math.sqrt(n_robots + n_sensors)
    assert gaps.min(initial=np.inf) >= min_separation(used_side, len(xy))


def test_committed_instances_are_reproduced_by_their_commands():
    """instances/README.md's generate commands give the committed files (robots, sensors, m_max, range)."""
    readme = (REPO / "instances" / "README.md").read_text()
    found = 0
    for text in readme.replace("\n", " ").split("`"):
        if not text.startswith("mes-bench generate --"):
            continue
        words = text.split()
        opts = dict(zip(words[2::2], words[3::2]))
        inst = generate_instance(int(opts["--robots"]), int(opts["--sensors"]), int(opts["--m-max"]),
                                 int(opts["--seed"]), comm_range=float(opts["--comm-range"]) if "--comm-range" in opts
                                 else None, name=opts.get("--name"))
        committed = json.loads((REPO / opts["--out"]).read_text())
        mine = json.loads(inst.to_json())
        for key in ("name", "robots", "sensors", "m_max", "comm_range"):
            assert mine.get(key) == committed.get(key), (opts["--out"], key)
        found += 1
    assert found >= 5


# ---------------------------------------------------------------------------------------
# Fuzz: the loader returns a valid Instance or raises InputError, nothing else


def _check_outcome(load) -> None:
    """Run ``load``; it may return a valid instance or raise InputError, nothing else."""
    try:
        inst = load()
    except InputError as exc:
        text = str(exc)
        assert text and all(": " in line for line in text.splitlines())
        assert len(text.splitlines()) <= 101
        event("input error")
        return
    event("valid instance")
    assert isinstance(inst, Instance)
    xy = np.concatenate([inst.robot_poses()[:, :2], inst.sensor_xy()])
    assert np.isfinite(xy).all() and np.abs(xy).max() <= COORD_LIMIT_M
    assert inst.n_robots * inst.m_max >= inst.n_sensors >= inst.m_max >= 1
    model = inst.energy_model()
    assert all(math.isfinite(getattr(model, k)) for k in ("c1", "c2", "c3", "c4", "v_max"))
    assert parse_instance(json.loads(inst.to_json())) == inst  # what we write, we read back
    assert len(inst.content_hash()) == 64


hostile_numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(10**120), max_value=10**120),
    st.sampled_from([0, -0.0, 1e-300, 5e-324, 1e300, -1e300, 2**53 + 1, 10**99, True, False]),
)
json_values = st.recursive(
    st.none() | st.booleans() | hostile_numbers | st.text(max_size=8),
    lambda kids: st.lists(kids, max_size=3) | st.dictionaries(st.text(max_size=6), kids, max_size=3),
    max_leaves=12,
)


def _paths(d, prefix=()):
    """Every path into a JSON tree (keys and list indices)."""
    yield prefix
    if isinstance(d, dict):
        for k, v in d.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(d, list):
        for i, v in enumerate(d):
            yield from _paths(v, (*prefix, i))


def _set(d, path, value):
    if not path:
        return value
    target = d
    for p in path[:-1]:
        target = target[p]
    target[path[-1]] = value
    return d


def _drop(d, path):
    if not path:
        return d
    target = d
    for p in path[:-1]:
        target = target[p]
    del target[path[-1]]
    return d


@st.composite
def mutated_instances(draw):
    d = copy.deepcopy(VALID)
    d["energy"] = {"c1": 0.3, "c2": 0.5, "c3": 2.0, "c4": 5.0, "v_max": 1.2}
    d["vehicle"] = {"min_turn_radius": 0.5, "max_lateral_accel": 1.0}
    d["comm_range"] = 20.0
    for _ in range(draw(st.integers(0, 4))):
        paths = list(_paths(d))
        path = draw(st.sampled_from(paths))
        kind = draw(st.sampled_from(["drop", "number", "value", "nest", "id", "copy", "extra", "tweak", "tweak"]))
        if kind == "tweak":  # a plausible number where a number is: keeps some instances valid
            d = _set(d, path, draw(st.floats(min_value=-50, max_value=50) | st.integers(0, 6)))
        elif kind == "drop":
            d = _drop(d, path)
        elif kind == "number":
            d = _set(d, path, draw(hostile_numbers))
        elif kind == "value":
            d = _set(d, path, draw(json_values))
        elif kind == "nest":
            value = d
            for p in path:
                value = value[p]
            for _ in range(draw(st.integers(1, 80))):
                value = [value]
            d = _set(d, path, value)
        elif kind == "id":
            d = _set(d, path, draw(st.text(alphabet=st.characters(exclude_categories=()), max_size=70)))
        elif kind == "copy" and isinstance(d, dict) and isinstance(d.get("sensors"), list) and d["sensors"]:
            d["sensors"].append(copy.deepcopy(draw(st.sampled_from(d["sensors"]))))
        elif kind == "extra" and isinstance(d, dict):
            d[draw(st.text(max_size=8))] = draw(json_values)
    return d


@st.composite
def json_texts(draw, data):
    """The JSON text of ``data``, sometimes with a raw edit JSON itself cannot express."""
    text = json.dumps(data, ensure_ascii=draw(st.booleans()))
    edit = draw(st.sampled_from(["none", "none", "long-number", "truncate", "duplicate-key", "bytes"]))
    numbers = list(re.finditer(r"(?<=: )-?[0-9][0-9.eE+-]*", text))
    if edit == "long-number" and numbers:
        m = draw(st.sampled_from(numbers))
        text = text[:m.start()] + draw(st.sampled_from(["9" * 5000, "-1." + "0" * 300, "1e99999"])) + text[m.end():]
    elif edit == "truncate":
        text = text[: draw(st.integers(0, len(text)))]
    elif edit == "duplicate-key" and text.startswith("{") and len(text) > 2:
        text = '{"m_max": 1, ' + text[1:]
    raw = text.encode("utf-8", errors="surrogatepass")
    if edit == "bytes":
        at = draw(st.integers(0, len(raw)))
        raw = raw[:at] + draw(st.binary(min_size=1, max_size=4)) + raw[at:]
    return raw


#: Examples per fuzz test: 120 keeps the default run short; set MES_BENCH_FUZZ_EXAMPLES for a deeper run.
FUZZ = settings(max_examples=int(os.environ.get("MES_BENCH_FUZZ_EXAMPLES", "120")), deadline=timedelta(seconds=5),
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


@pytest.fixture(scope="module")
def fuzz_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz")


@FUZZ
@given(data=mutated_instances())
def test_fuzz_mutated_instances_as_data(data):
    _check_outcome(lambda: parse_instance(data, "fuzz.json"))


@FUZZ
@given(payload=st.data())
def test_fuzz_mutated_instances_as_files(fuzz_dir, payload):
    raw = payload.draw(json_texts(payload.draw(mutated_instances())))
    path = fuzz_dir / "fuzz.json"
    path.write_bytes(raw)
    _check_outcome(lambda: load_instance(path))


@FUZZ
@given(tree=json_values, wrap=st.booleans())
def test_fuzz_random_json_trees(fuzz_dir, tree, wrap):
    data = {"schema_version": 1, "robots": tree, "sensors": tree, "m_max": tree} if wrap else tree
    path = fuzz_dir / "tree.json"
    path.write_text(json.dumps(data))
    _check_outcome(lambda: load_instance(path))
    _check_outcome(lambda: parse_instance(data, "tree.json"))
