"""The solver base: options, name override, presets' descriptions, the skip hook, capabilities."""

from __future__ import annotations

import pytest

import mes_bench.registry as registry
from mes_bench.solving.base import SolverBase
from tests.helpers import make_problem


class Toy(SolverBase):
    name, kind = "toy", "heuristic"
    defaults = {"speed": 1, "mode": "plain"}
    description = "A toy heuristic"


class Sure(Toy):
    name, deterministic = "sure", True


def test_options_are_the_defaults_updated_by_the_caller():
    assert Toy().options == {"speed": 1, "mode": "plain"}
    assert Toy(speed=3).options == {"speed": 3, "mode": "plain"}
    assert Toy.defaults == {"speed": 1, "mode": "plain"}  # the class's defaults are not touched


def test_unknown_options_raise_naming_them_and_the_known_ones():
    with pytest.raises(ValueError) as err:
        Toy(sped=3, colour="red")
    msg = str(err.value)
    assert "'toy'" in msg and "colour, sped" in msg and "known: mode, speed" in msg


def test_a_solver_without_options_says_so():
    class Bare(SolverBase):
        name, kind = "bare", "heuristic"

    assert Bare().options == {}
    with pytest.raises(ValueError, match="known: none"):
        Bare(x=1)


def test_the_name_given_to_the_constructor_wins():
    assert Toy().name == "toy"
    assert Toy(name="toy-fast", speed=2).name == "toy-fast"
    assert Toy.name == "toy"  # an instance's name does not rename the class
    assert Toy(name=None).name == "toy"


def test_the_registry_passes_its_name_and_preset(monkeypatch):
    registry.solver_names()  # built-ins first; register into a copy thrown away afterwards
    monkeypatch.setattr(registry, "_SPECS", dict(registry._SPECS))
    registry.register(Toy)
    registry.register(Toy, "toy-fast", speed=9)
    fast = registry.get_solver("toy-fast")
    assert type(fast) is Toy and fast.name == "toy-fast" and fast.options == {"speed": 9, "mode": "plain"}
    assert registry.get_solver("toy").name == "toy" and registry.get_solver("toy").options["speed"] == 1
    assert registry.get_solver("toy-fast", speed=4).options["speed"] == 4  # the caller wins over the preset
    assert registry.solver_spec("toy-fast").description == "A toy heuristic (speed = 9)"
    assert registry.solver_spec("toy").description == "A toy heuristic"


def test_describe_with_and_without_a_preset():
    assert Toy.describe() == "A toy heuristic"
    assert Toy.describe({}) == "A toy heuristic"
    assert Toy.describe({"speed": 2, "mode": "fast"}) == "A toy heuristic (speed = 2, mode = fast)"


def test_skip_by_default_declines_nothing():
    problem = make_problem(2, 3, 2, seed=0)
    assert Toy().skip(problem) is None


def test_capabilities_defaults_and_determinism():
    toy = Toy()
    assert toy.in_default_run is True and toy.needs_table is True
    assert toy.is_deterministic() is False
    assert Sure().is_deterministic() is True


def test_solve_is_abstract():
    problem = make_problem(2, 3, 2, seed=0)
    with pytest.raises(NotImplementedError):
        Toy().solve(problem, seed=0, budget=None)
