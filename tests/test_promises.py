"""The README's limits and exit-code tables are promises: each value it states is the value of the
constant it names, every exit code the command line has is listed (and no other), and the codes
that no other test reaches are reached here."""

from __future__ import annotations

import importlib
import re
from pathlib import Path

import pytest

import mes_bench.cli as cli

README = Path(__file__).resolve().parents[1] / "README.md"
UNITS = {"MiB": 2 ** 20, "GiB": 2 ** 30}
#: a number (``1,000,000``, ``1.5``, ``2^63 - 1``), an optional unit, words without digits, then the
#: constants in parentheses
_PROMISE = re.compile(r"(?P<num>\d[\d,]*(?:\.\d+)?(?:\^\d+(?: - 1)?)?)\s*(?P<unit>MiB|GiB)?[^(`\d|]*?"
                      r"\((?P<consts>`mes_bench\.[\w.]+`(?:, `mes_bench\.[\w.]+`)*)\)")


def _section() -> list[str]:
    text = README.read_text()
    start = text.index("## Limits and exit codes")
    end = text.index("\n## ", start + 1)
    return text[start:end].splitlines()


def _value(num: str, unit: str | None) -> float:
    if "^" in num:
        base, rest = num.split("^")
        exp, _, minus = rest.partition(" - ")
        return float(int(base) ** int(exp) - (int(minus) if minus else 0))
    return float(num.replace(",", "")) * UNITS.get(unit or "", 1)


def _constant(dotted: str):
    module, name = dotted.rsplit(".", 1)
    return getattr(importlib.import_module(module), name)


def _promises() -> list[tuple[str, float, str]]:
    out = []
    for line in _section():
        if not line.startswith("| ") or line.startswith("| exit code") or line.startswith("| limit"):
            continue
        for m in _PROMISE.finditer(line):
            for const in re.findall(r"`(mes_bench\.[\w.]+)`", m["consts"]):
                out.append((const, _value(m["num"], m["unit"]), line))
    return out


def test_the_tables_state_a_value_for_every_constant_they_name():
    named = {c for line in _section() for c in re.findall(r"`(mes_bench\.[\w.]+)`", line)}
    stated = {c for c, _, _ in _promises()}
    assert named and named == stated, named - stated
    assert len(stated) >= 15


@pytest.mark.parametrize("const, value, line", _promises(), ids=lambda x: x if isinstance(x, str) and x.startswith("mes_bench") else "")
def test_each_stated_value_is_the_constants(const, value, line):
    assert float(_constant(const)) == pytest.approx(value, rel=1e-12), line


def test_every_exit_code_is_listed_and_the_module_says_the_same():
    codes = {name: value for name, value in vars(cli).items() if name.startswith("EXIT_")}
    listed = {c for line in _section() for c in re.findall(r"`mes_bench\.cli\.(EXIT_\w+)`", line)}
    assert listed == set(codes)
    for value in codes.values():
        assert re.search(rf"\b{value} ", cli.__doc__), value


def test_an_interrupt_outside_a_run_is_exit_130_without_a_traceback(monkeypatch, capsys, tmp_path):
    def interrupted(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "cmd_schema", interrupted)
    assert cli.main(["schema", "--out", str(tmp_path / "s.json")]) == cli.EXIT_INTERRUPTED
    err = capsys.readouterr().err
    assert "interrupted" in err and "Traceback" not in err
