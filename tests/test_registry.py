"""The registry: the explicit table, presets, registration rules."""

from __future__ import annotations

import pytest

from mes_bench.registry import BUILTIN, get_solver, register, solver_class, solver_names, solver_spec
from mes_bench.solving.base import SolverBase
from mes_bench.solvers.fictitious_play import FictitiousPlay
from mes_bench.solvers.jsfp_marden import JsfpMarden


def test_registry_lists_the_foundation_solvers():
    names = set(solver_names())
    assert {"milp", "milp-full", "brute-force", "lp-bound", "greedy"} <= names
    assert set(BUILTIN) <= names
    assert solver_class("milp").kind == solver_class("milp-full").kind == "exact"
    assert solver_class("lp-bound").kind == "bound"
    assert set(solver_names("bound")) == {n for n in names if solver_spec(n).kind == "bound"}
    with pytest.raises(KeyError, match="registered"):
        get_solver("no-such-solver")
    with pytest.raises(ValueError, match="unknown option"):
        get_solver("milp", bogus=1)


def test_variants_are_presets_of_one_class():
    for name, gamma in (("geometric-fp-0.3", 0.3), ("geometric-fp-0.1", 0.1), ("geometric-fp-0.05", 0.05)):
        solver = get_solver(name)
        assert type(solver) is FictitiousPlay and solver.name == name and solver.options["gamma"] == gamma
        assert f"gamma = {gamma}" in solver_spec(name).description
    plain = get_solver("fictitious-play")
    assert type(plain) is FictitiousPlay and plain.options["gamma"] is None
    fading = get_solver("jsfp-marden-fading")
    assert type(fading) is JsfpMarden and fading.options["rho"] == 0.1
    assert get_solver("jsfp-marden").options["rho"] is None
    # options given by the caller win over the preset
    assert get_solver("geometric-fp-0.3", gamma=0.2).options["gamma"] == 0.2
    with pytest.raises(ValueError, match="gamma"):
        get_solver("fictitious-play", gamma=1.5)


def test_register_checks_kind_presets_and_duplicates(monkeypatch):
    import mes_bench.registry as registry

    solver_names()  # load the built-ins, then register into a copy that is thrown away afterwards
    monkeypatch.setattr(registry, "_SPECS", dict(registry._SPECS))

    class Bad(SolverBase):
        name, kind = "bad-kind", "oracle"

    with pytest.raises(ValueError, match="kind"):
        register(Bad)

    class Good(SolverBase):
        name, kind, defaults = "good-test-solver", "heuristic", {"x": 1}

    with pytest.raises(ValueError, match="unknown option"):
        register(Good, "good-preset", y=2)
    register(Good)
    register(Good)  # the same registration twice is harmless
    assert get_solver("good-test-solver").options == {"x": 1}

    class Other(SolverBase):
        name, kind = "good-test-solver", "heuristic"

    with pytest.raises(ValueError, match="registered twice"):
        register(Other)


def test_default_run_and_determinism_flags():
    assert not solver_spec("milp-compact").in_default_run
    assert solver_spec("milp").in_default_run
    assert get_solver("cbba").is_deterministic() and not get_solver("cbba", restarts=3).is_deterministic()
    assert get_solver("milp").is_deterministic() and not get_solver("fictitious-play").is_deterministic()


def test_kind_tells_the_papers_learners_from_local_search():
    paper = ("best-response", "fictitious-play", "geometric-fp-0.3", "geometric-fp-0.1", "geometric-fp-0.05",
             "jsfp-inertia")
    assert {solver_spec(n).kind for n in paper} == {"learner"}
    assert {solver_spec(n).kind for n in ("coalition-br", "coalition-rr")} == {"local-search"}
    assert solver_spec("greedy").kind == "heuristic"
