"""The DC-motor energy model of Tokekar, Karnad and Isler (Autonomous Robots, 2014).

A car-like robot driven by DC motors draws, along a path travelled at speed ``v(t)``
with acceleration ``a(t)``, the energy

    E = integral_0^T (c1 a^2 + c2 v^2 + c3 v + c4) dt        [J]

This module holds the constants and their derivation from motor parameters, as plain
data: it imports no engine. The optimal velocity profiles are computed by the engines
(:mod:`mes_bench.energy.engines`: ``solve(model, lengths, bounds, engine=...)``).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass


@dataclass(frozen=True)
class DCMotorParams:
    """Physical parameters of a robot driven by identical DC gear-motors.

    Attributes
    ----------
    armature_resistance_ohm
        Armature (winding) resistance R of one motor.
    torque_constant_nm_per_a
        Torque constant k of one motor; in SI units it equals the back-EMF constant
        (V s / rad).
    gear_ratio
        Motor revolutions per wheel revolution, n.
    wheel_radius_m
        Driven wheel radius r.
    mass_kg
        Robot mass m.
    viscous_friction_ns_per_m
        Viscous friction coefficient b (force b v opposing motion).
    coulomb_friction_n
        Coulomb (rolling) friction force f_c, constant while moving.
    idle_power_w
        Power drawn by electronics and sensors whatever the motion, P_0.
    n_motors
        Number of driving motors sharing the traction force equally.
    """

    armature_resistance_ohm: float
    torque_constant_nm_per_a: float
    gear_ratio: float
    wheel_radius_m: float
    mass_kg: float
    viscous_friction_ns_per_m: float
    coulomb_friction_n: float
    idle_power_w: float
    n_motors: int = 2


#: Default robot: a Pioneer 3-DX-class differential drive. Mass (9 kg), wheel radius
#: (0.0975 m, 195 mm wheels) and top speed (1.2 m/s) follow the Pioneer 3-DX data
#: sheet (Adept MobileRobots); the gear ratio (38.3:1) and motor constants are
#: representative of its 12 V Pittman gear-motors; the friction terms (rolling
#: resistance 0.03 m g, viscous 0.5 N s/m) and the 5 W idle draw are our
#: illustrative choices. The seed paper publishes no constants, so absolute joules
#: are not comparable with its figures; relative gaps are.
DEFAULT_MOTOR = DCMotorParams(
    armature_resistance_ohm=0.71,
    torque_constant_nm_per_a=0.0229,
    gear_ratio=38.3,
    wheel_radius_m=0.0975,
    mass_kg=9.0,
    viscous_friction_ns_per_m=0.5,
    coulomb_friction_n=0.03 * 9.0 * 9.81,
    idle_power_w=5.0,
    n_motors=2,
)

#: Default top speed in m/s (Pioneer 3-DX data sheet).
DEFAULT_V_MAX = 1.2


@dataclass(frozen=True)
class EnergyModel:
    """Energy model ``E = integral (c1 a^2 + c2 v^2 + c3 v + c4) dt``.

    Parameters
    ----------
    c1
        Weight of the squared acceleration, J s^3 / m^2 (> 0).
    c2
        Weight of the squared speed, J s / m^2 (>= 0).
    c3
        Weight of the speed, J / m (>= 0).
    c4
        Constant power, W (>= 0). With ``c4 = 0`` the free-time optimum is not
        attained: energy decreases towards ``c3 L`` as the duration grows without
        bound; the closed forms then report that infimum with an infinite duration.
    v_max
        Speed bound, m/s (> 0). The robot cannot reverse, so ``0 <= v <= v_max``.
    """

    c1: float
    c2: float
    c3: float
    c4: float
    v_max: float

    def __post_init__(self) -> None:
        for name in ("c1", "c2", "c3", "c4", "v_max"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"EnergyModel.{name} must be a finite number, got {value!r}")
        if self.c1 <= 0:
            raise ValueError(f"EnergyModel.c1 must be > 0, got {self.c1}")
        for name in ("c2", "c3", "c4"):
            if getattr(self, name) < 0:
                raise ValueError(f"EnergyModel.{name} must be >= 0, got {getattr(self, name)}")
        if self.v_max <= 0:
            raise ValueError(f"EnergyModel.v_max must be > 0, got {self.v_max}")

    @classmethod
    def from_dc_motor(cls, motor: DCMotorParams, v_max: float) -> "EnergyModel":
        """Derive ``c1..c4`` from DC-motor parameters.

        Derivation (Tokekar et al. 2014, Sec. 3). The robot needs the traction force
        ``F = m a + b v + f_c``. Each of the ``N`` motors supplies ``F / N`` at the
        wheel, i.e. motor torque ``F r / (N n)`` and current ``i = F r / (N n k)``;
        the motor turns at ``w = n v / r``. The electrical power drawn by all motors
        is copper loss plus mechanical power:

            P = N i^2 R + N k w i = alpha F^2 + v F,   alpha = R r^2 / (N n^2 k^2).

        Adding the idle power ``P_0`` and expanding ``F``:

            P = alpha m^2 a^2 + (alpha b^2 + b) v^2 + (2 alpha b f_c + f_c) v
                + (alpha f_c^2 + P_0) + (2 alpha m b + m) a v + 2 alpha m f_c a.

        The last two terms are dropped: ``integral a v dt = [v^2 / 2]`` and
        ``integral a dt = [v]`` depend only on the boundary speeds and vanish between
        rest states, which is how every tour segment starts and ends (this credits
        regenerative braking, as the model does). Hence

            c1 = alpha m^2,  c2 = alpha b^2 + b,  c3 = f_c (1 + 2 alpha b),
            c4 = alpha f_c^2 + P_0.
        """
        m = motor
        for name, value in asdict(m).items():
            if not math.isfinite(value):
                raise ValueError(f"DCMotorParams.{name} must be finite, got {value!r}")
        positive = ("armature_resistance_ohm", "torque_constant_nm_per_a", "gear_ratio",
                    "wheel_radius_m", "mass_kg", "n_motors")
        for name in positive:
            if getattr(m, name) <= 0:
                raise ValueError(f"DCMotorParams.{name} must be > 0, got {getattr(m, name)}")
        for name in ("viscous_friction_ns_per_m", "coulomb_friction_n", "idle_power_w"):
            if getattr(m, name) < 0:
                raise ValueError(f"DCMotorParams.{name} must be >= 0, got {getattr(m, name)}")
        alpha = (m.armature_resistance_ohm * m.wheel_radius_m ** 2
                 / (m.n_motors * m.gear_ratio ** 2 * m.torque_constant_nm_per_a ** 2))
        b, fc = m.viscous_friction_ns_per_m, m.coulomb_friction_n
        return cls(
            c1=alpha * m.mass_kg ** 2,
            c2=alpha * b ** 2 + b,
            c3=fc * (1.0 + 2.0 * alpha * b),
            c4=alpha * fc ** 2 + m.idle_power_w,
            v_max=v_max,
        )

    @classmethod
    def default(cls) -> "EnergyModel":
        """The documented default model: :data:`DEFAULT_MOTOR` at :data:`DEFAULT_V_MAX`."""
        return cls.from_dc_motor(DEFAULT_MOTOR, DEFAULT_V_MAX)

    def power_w(self, v, a):
        """Instantaneous power ``c1 a^2 + c2 v^2 + c3 v + c4`` in W (array-friendly)."""
        return self.c1 * a * a + self.c2 * v * v + self.c3 * v + self.c4

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


DEFAULT_ENERGY = EnergyModel.default()
