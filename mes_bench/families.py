"""Instance families: seeded generators of the shapes a benchmark library needs.

Every family places ``N`` robots and ``M`` sensors with a :class:`numpy.random.Generator`
seeded by the caller, rounds positions to 1 mm and headings to 1e-4 rad, and returns a
validated :class:`~mes_bench.instance.Instance` (the same seed gives the same file). The area
grows with the number of points, so the density (and a tour's length per sensor) stays that
of :func:`mes_bench.generate.default_side`.

* ``uniform``: robots and sensors uniform in a square (:func:`mes_bench.generate.generate_instance`);
* ``clustered``: sensors in Gaussian clusters (about ``sqrt(M)`` of them, spread ``side / 12``),
  robots uniform;
* ``depot``: every robot starts near one point (the square's centre: within ``max(2, 0.35 sqrt(N))``
  m), headings uniform, sensors uniform;
* ``ring``: sensors along a ring road (a circle whose circumference is about ``2 M`` m, a 1 m
  lateral spread), robots inside and around it;
* ``tight``: uniform, with ``N = ceil(M / m_max)`` so that the robots' slots ``N m_max`` are the
  sensors (no slack);
* ``long``: uniform, ``m_max = 8`` with ``N = ceil(M / 6)`` robots (long tours);
* ``budget``: uniform, ``m_max = 6`` with ``N = ceil(M / 3)`` robots, and a battery budget per robot
  (v2) that binds yet leaves a plan: the larger of the robot's tour in a witness plan of 3 sensors
  per robot and the fleet's median witness tour, priced by the continuous planner
  (:func:`witness_budgets`);
* ``mule``: ``budget`` with data to download at every sensor (data mules): log-normal volumes
  (median 10 MB, sigma 1, within 0.5-500 MB) at 4 Mbit/s, a stop of 20 s at the median, costing idle
  power; the witness plan's tours include their stops;
* ``light`` and ``heavy``: uniform, with the energy model of a light (3 kg, faster gear, 2 W idle)
  or heavy (40 kg, 12 W idle) robot from :meth:`~mes_bench.energy.model.EnergyModel.from_dc_motor`
  (the default robot is the Pioneer-class one of ``uniform``).

Points keep a minimum separation (half the uniform family's) so that no two coincide.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from mes_bench.energy.model import DEFAULT_MOTOR, EnergyModel
from mes_bench.errors import InputError, Issue
from mes_bench.generate import check_arguments, default_side, generate_instance, points_instance
from mes_bench.instance import Instance, parse_instance

#: Robots other than the default (Pioneer-class) one: a light and a heavy DC-motor robot.
MOTORS = {
    "light": (replace(DEFAULT_MOTOR, mass_kg=3.0, gear_ratio=19.7, wheel_radius_m=0.05,
                      coulomb_friction_n=0.03 * 3.0 * 9.81, idle_power_w=2.0), 1.5),
    "heavy": (replace(DEFAULT_MOTOR, mass_kg=40.0, gear_ratio=66.0, wheel_radius_m=0.11,
                      viscous_friction_ns_per_m=2.0, coulomb_friction_n=0.04 * 40.0 * 9.81, idle_power_w=12.0),
              0.9),
}


@dataclass(frozen=True)
class Family:
    """A family: its name, what it is, and ``make(n_robots, n_sensors, m_max, rng) -> (robots, sensors, extra)``."""

    name: str
    description: str
    make: Callable
    #: robots for ``(M, m_max)`` where the family fixes them (``tight``, ``long``), else ``None``
    robots_for: Callable | None = None
    #: the family's own ``m_max`` (``long``), else ``None``
    m_max: int | None = None
    #: battery budgets from a witness plan (:func:`witness_budgets`) after ``make``
    budgets: bool = False


def _separated(rng: np.random.Generator, draw: Callable[[int], np.ndarray], n: int, min_sep: float,
               taken: np.ndarray | None = None, max_rounds: int = 200) -> np.ndarray:
    """``n`` points from ``draw(k) -> (k, 2)``, rounded to 1 mm, each ``min_sep`` from the others
    and from ``taken`` (rejection sampling in rounds)."""
    pts = np.zeros((0, 2)) if taken is None else np.asarray(taken, dtype=float).reshape(-1, 2)
    start = len(pts)
    for _ in range(max_rounds):
        need = start + n - len(pts)
        if need <= 0:
            break
        for p in np.round(draw(2 * need + 8), 3):
            if len(pts) and np.min(np.hypot(*(pts - p).T)) < min_sep:
                continue
            pts = np.vstack([pts, p])
            if len(pts) == start + n:
                break
    if len(pts) < start + n:
        raise InputError("generate arguments", [Issue("--family", f"could not place {n} points {min_sep:.3g} m "
                                                                  "apart; use fewer points")])
    return pts[start:]


def _uniform_box(rng, side):
    return lambda k: rng.uniform(0.0, side, size=(k, 2))


def _clustered(N, M, m_max, rng):
    side = default_side(N, M)
    sep = 0.25 * side / math.sqrt(N + M)
    k = max(2, int(round(math.sqrt(M))))
    centres = rng.uniform(0.15 * side, 0.85 * side, size=(k, 2))
    spread = side / 12.0

    def draw(n):
        c = centres[rng.integers(0, k, size=n)]
        return np.clip(c + rng.normal(0.0, spread, size=(n, 2)), 0.0, side)

    sensors = _separated(rng, draw, M, sep)
    robots = _separated(rng, _uniform_box(rng, side), N, sep, taken=sensors)
    return robots, sensors, {}


def _depot(N, M, m_max, rng):
    side = default_side(N, M)
    sep = 0.25 * side / math.sqrt(N + M)
    sensors = _separated(rng, _uniform_box(rng, side), M, sep)
    centre = np.array([side / 2, side / 2])
    radius = max(2.0, 0.35 * math.sqrt(N))

    def near(n):
        r = radius * np.sqrt(rng.uniform(0, 1, n))
        a = rng.uniform(-math.pi, math.pi, n)
        return centre + np.c_[r * np.cos(a), r * np.sin(a)]

    robots = _separated(rng, near, N, min(sep, 0.8 * radius / math.sqrt(N + 1)), taken=sensors)
    return robots, sensors, {}


def _ring(N, M, m_max, rng):
    R = max(2.0 * M / (2 * math.pi), 5.0)
    centre = np.array([R + 5.0, R + 5.0])
    sep = min(0.5, math.pi * R / M)

    def road(n):
        a = rng.uniform(0, 2 * math.pi, n)
        r = R + rng.normal(0.0, 1.0, n)
        return centre + np.c_[r * np.cos(a), r * np.sin(a)]

    sensors = _separated(rng, road, M, sep)

    def around(n):
        a = rng.uniform(0, 2 * math.pi, n)
        r = R * np.sqrt(rng.uniform(0.0, 1.4, n))
        return centre + np.c_[r * np.cos(a), r * np.sin(a)]

    robots = _separated(rng, around, N, sep, taken=sensors)
    return robots, sensors, {}


def _motor(kind):
    def make(N, M, m_max, rng):
        motor, v_max = MOTORS[kind]
        model = EnergyModel.from_dc_motor(motor, v_max)
        side = default_side(N, M)
        sep = 0.5 * side / math.sqrt(N + M)
        pts = _separated(rng, _uniform_box(rng, side), N + M, sep)
        return pts[:N], pts[N:], {"energy": {"c1": model.c1, "c2": model.c2, "c3": model.c3, "c4": model.c4,
                                             "v_max": model.v_max}}
    return make


#: Families are drawn with ``default_rng([seed, index in FAMILIES])``: a new family goes last, or the
#: instances of the families after it change.
#: The ``mule`` family's data volumes (log-normal, MB: median, sigma, clipped range) and link rate (Mbit/s).
MULE_DATA_MB = (10.0, 1.0, (0.5, 500.0))
MULE_RATE_MBPS = 4.0


def _uniform(N, M, m_max, rng):
    side = default_side(N, M)
    pts = _separated(rng, _uniform_box(rng, side), N + M, 0.5 * side / math.sqrt(N + M))
    return pts[:N], pts[N:], {}


def _mule(N, M, m_max, rng):
    robots, sensors, _ = _uniform(N, M, m_max, rng)
    median, sigma, (lo, hi) = MULE_DATA_MB
    data = np.round(np.clip(median * np.exp(sigma * rng.standard_normal(M)), lo, hi), 3)
    return robots, sensors, {"schema_version": 2, "download_mbps": MULE_RATE_MBPS,
                             "sensor_fields": [{"data_mb": float(v)} for v in data]}


FAMILIES: dict[str, Family] = {f.name: f for f in (
    Family("uniform", "robots and sensors uniform in a square", None),
    Family("clustered", "sensors in Gaussian clusters (about sqrt(M), spread side/12), robots uniform", _clustered),
    Family("depot", "every robot starts near the centre (within max(2, 0.35 sqrt(N)) m; headings uniform), "
                    "sensors uniform", _depot),
    Family("ring", "sensors along a ring road (circumference about 2 M m, 1 m spread), robots inside and around",
           _ring),
    Family("tight", "uniform with N = ceil(M / m_max): the robots' slots are the sensors, no slack", None,
           robots_for=lambda M, m: -(-M // m)),
    Family("long", "uniform with m_max 8 and N = ceil(M / 6): long tours", None,
           robots_for=lambda M, m: -(-M // 6), m_max=8),
    Family("light", "uniform, a light robot (3 kg, 2 W idle, 1.5 m/s) from DC-motor constants", _motor("light")),
    Family("heavy", "uniform, a heavy robot (40 kg, 12 W idle, 0.9 m/s) from DC-motor constants", _motor("heavy")),
    Family("budget", "uniform with m_max 6, N = ceil(M / 3) and battery budgets from a 3-a-robot witness plan "
                     "(they bind, and a plan exists)", _uniform, robots_for=lambda M, m: -(-M // 3), m_max=6,
           budgets=True),
    Family("mule", "budget with data to download at each sensor (median 10 MB at 4 Mbit/s: 20 s stops)", _mule,
           robots_for=lambda M, m: -(-M // 3), m_max=6, budgets=True),
)}


#: Witness budgets (:func:`witness_budgets`): sensors per robot in the witness plan.
WITNESS_SLOTS = 3


def witness_budgets(instance, planner: str = "continuous", slots: int = WITNESS_SLOTS):
    """``instance`` with battery budgets that bind yet provably leave a plan: the budget families' rule.

    The witness plan gives each sensor, nearest robot first (:func:`~mes_bench.problem.nearest_sets`),
    to its nearest robot with fewer than ``slots`` sensors, and flies each set in its cheapest order
    under ``planner``. Each robot's budget is the larger of its witness tour's energy and the fleet's
    median witness tour (robots that fly one), rounded up to 0.1 J plus 0.1 J: the witness keeps
    every budget, so a plan exists under that planner, and with ``m_max`` above ``slots`` the
    unbudgeted optimum's long tours break them.
    """
    from mes_bench.paths import make_planner
    from mes_bench.problem import Problem, nearest_sets
    from mes_bench.routes.oracle import RouteOracle

    if not 1 <= slots <= instance.m_max or slots * instance.n_robots < instance.n_sensors:
        raise ValueError(f"witness budgets: {slots} slots a robot cannot hold {instance.n_sensors} sensors "
                         f"on {instance.n_robots} robots with m_max {instance.m_max}")
    narrow = instance.model_copy(update={"m_max": slots})
    oracle = RouteOracle(narrow, make_planner(planner, narrow))
    sets = nearest_sets(Problem(None, narrow.name, oracle=oracle))
    busy = [r for r in range(instance.n_robots) if sets[r]]
    energy = np.zeros(instance.n_robots)
    energy[busy] = oracle.cheapest_orders(np.array(busy), Problem.padded([sets[r] for r in busy]))[0]
    fleet = float(np.median(energy[busy]))
    data = instance.model_dump(mode="json", exclude_none=True)
    data["schema_version"] = 2
    for r, robot in enumerate(data["robots"]):
        robot["battery_j"] = math.ceil(max(energy[r], fleet) * 10.0) / 10.0 + 0.1
    return parse_instance(data, source=f"{instance.name} with witness budgets")


def family_of(name: str) -> str:
    """The family of an instance named as :func:`family_instance` names them (its first word), else ``other``."""
    head = str(name).split("_", 1)[0]
    return head if head in FAMILIES else "other"


def family_instance(family: str, n_sensors: int, m_max: int | None, seed: int, *, n_robots: int | None = None,
                    name: str | None = None) -> Instance:
    """An instance of ``family`` with ``n_sensors`` sensors.

    ``m_max`` defaults to the family's own (``long``: 8) or 4; ``n_robots`` to the family's rule
    (``tight``, ``long``) or ``ceil(M / (m_max - 1))`` (one slot of slack per robot). The name
    says family, size and ``m_max``: ``<family>_<N>x<M>_m<m_max>_s<seed>``.

    Raises
    ------
    InputError
        An unknown family or arguments no instance can have (the message names the field).
    """
    if family not in FAMILIES:
        raise InputError("generate arguments", [Issue("--family", f"unknown family {family!r}; known: "
                                                                  f"{', '.join(FAMILIES)}")])
    fam = FAMILIES[family]
    if fam.m_max is not None and m_max is not None and m_max != fam.m_max:
        raise InputError("generate arguments", [Issue("--m-max", f"the {family} family has m_max {fam.m_max}, "
                                                                 f"got {m_max}")])
    m = int(fam.m_max or m_max or 4)
    if n_robots is None:
        n_robots = fam.robots_for(n_sensors, m) if fam.robots_for else -(-n_sensors // max(m - 1, 1))
    issues = check_arguments(n_robots, n_sensors, m, None, None, seed)
    if issues:
        raise InputError("generate arguments", issues)
    name = name or f"{family}_{n_robots}x{n_sensors}_m{m}_s{seed}"
    if fam.make is None:
        return generate_instance(n_robots, n_sensors, m, seed, name=name)
    rng = np.random.default_rng([seed, list(FAMILIES).index(family)])
    robots, sensors, extra = fam.make(n_robots, n_sensors, m, rng)
    theta = np.round(rng.uniform(-math.pi, math.pi, size=n_robots), 4)
    inst = points_instance(name, robots, theta, sensors, m, source=f"generated {family} instance", **extra)
    if fam.budgets:
        inst = witness_budgets(inst)
    return inst
