"""The quadrotor's physical model and its parameters: the paper's (1)–(7).

Rotor numbering and signs follow the paper's Fig. 3 and (7): X configuration,
rotor 1 front-left, 2 front-right, 3 rear-right, 4 rear-left (body x forward, y left,
z up); rotors 1 and 3 produce +κf yaw torque, 2 and 4 −κf.

Both sides use this module: the world integrates (1)–(4) with the true parameters, the
on-board stack solves (6)–(7) for rotor thrusts with its own (nominal) copy. Neither needs
the other.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .config import (
    PARAMS_DIR,
    ConfigError,
    check_nonnegative,
    check_positive,
    check_range,
    from_mapping,
    load_yaml,
)

G = 9.81  # m/s², the paper's g (Sec. II-B)
GRAVITY_W = np.array([0.0, 0.0, -G])  # the paper's g vector, world z up


@dataclass(frozen=True, slots=True)
class VehicleParams:
    """Rigid body, rotors and aerodynamics. Sources are in params/vehicle.yaml."""

    mass: float  # kg, m in (2), (6)
    inertia: tuple[float, float, float]  # kg m², diag(J_xx, J_yy, J_zz) in (4)
    arm_length: float  # m, l in (7): centre to rotor axis
    kappa: float  # m, κ in (7): rotor drag torque per unit thrust
    thrust_min: float  # N, per-rotor idle thrust (rotors never stop in flight)
    thrust_max: float  # N, per-rotor maximum thrust
    motor_time_constant: float  # s, first-order lag from commanded to actual thrust
    rotor_drag: tuple[float, float]  # kg/s, linear drag on in-plane body velocity (x, y)
    vertical_drag: float  # kg/s, linear drag on body-z velocity (small)
    # The world's truth only (the stack's allocation assumes the nominal 1 and 0): thrust per
    # command of each rotor, and the centre of mass offset from the rotors' centre (m, body)
    thrust_gain: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    com_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        check_positive("mass", self.mass)
        if len(self.inertia) != 3:
            raise ConfigError("inertia must have 3 entries (J_xx, J_yy, J_zz)")
        for i, j in enumerate(self.inertia):
            check_positive(f"inertia[{i}]", j)
        check_positive("arm_length", self.arm_length)
        check_positive("kappa", self.kappa)
        check_nonnegative("thrust_min", self.thrust_min)
        check_positive("thrust_max", self.thrust_max)
        if self.thrust_min >= self.thrust_max:
            raise ConfigError(f"thrust_min ({self.thrust_min}) must be below thrust_max ({self.thrust_max})")
        if 4 * self.thrust_max <= self.mass * G:
            raise ConfigError("4 * thrust_max must exceed the weight mass * g, or the vehicle cannot hover")
        check_nonnegative("motor_time_constant", self.motor_time_constant)
        if len(self.rotor_drag) != 2:
            raise ConfigError("rotor_drag must have 2 entries (x, y)")
        for i, d in enumerate(self.rotor_drag):
            check_nonnegative(f"rotor_drag[{i}]", d)
        check_nonnegative("vertical_drag", self.vertical_drag)
        if len(self.thrust_gain) != 4:
            raise ConfigError("thrust_gain must have 4 entries (rotors 1-4)")
        for i, g in enumerate(self.thrust_gain):
            check_range(f"thrust_gain[{i}]", g, 0.1, 2.0)
        if len(self.com_offset) != 3:
            raise ConfigError("com_offset must have 3 entries (x, y, z)")
        for i, c in enumerate(self.com_offset):
            check_range(f"com_offset[{i}]", c, -0.1, 0.1)

    @property
    def J(self) -> np.ndarray:
        return np.diag(self.inertia)

    @property
    def c_idle(self) -> float:
        """Mass-normalised idle thrust |c_idle| of (29), m/s²."""
        return 4.0 * self.thrust_min / self.mass

    @property
    def hover_thrust(self) -> float:
        """Per-rotor thrust that balances gravity, N."""
        return self.mass * G / 4.0

    @property
    def allocation(self) -> Allocation:
        return Allocation.of(self)


def load_vehicle(path: str | Path | None = None) -> VehicleParams:
    data = load_yaml(path or PARAMS_DIR / "vehicle.yaml")
    return from_mapping(VehicleParams, data.get("vehicle", data), "vehicle")


@dataclass(frozen=True)
class Allocation:
    """The linear map (6)–(7) from rotor thrusts f to [m c, τ_x, τ_y, τ_z], and its inverse."""

    mass: float
    A: np.ndarray = field(repr=False)  # (4, 4): [m c; τ] = A f
    A_inv: np.ndarray = field(repr=False)

    @staticmethod
    def of(params: VehicleParams) -> Allocation:
        a = math.sqrt(2.0) / 2.0 * params.arm_length
        k = params.kappa
        A = np.array(
            [
                [1.0, 1.0, 1.0, 1.0],  # (6) m c = f1 + f2 + f3 + f4
                [a, -a, -a, a],  # (7) τ_x = √2/2 l (f1 − f2 − f3 + f4)
                [-a, -a, a, a],  # (7) τ_y = √2/2 l (−f1 − f2 + f3 + f4)
                [k, -k, k, -k],  # (7) τ_z = κ (f1 − f2 + f3 − f4)
            ]
        )
        return Allocation(params.mass, A, np.linalg.inv(A))

    def wrench(self, thrusts: np.ndarray) -> tuple[float, np.ndarray]:
        """(6)–(7): mass-normalised thrust c (m/s²) and body torque τ (N m) of rotor thrusts f (N)."""
        w = self.A @ thrusts
        return w[0] / self.mass, w[1:]

    def thrusts(self, c: float, tau: np.ndarray) -> np.ndarray:
        """(6)–(7) solved for the rotor thrusts f (N); no saturation here."""
        return self.A_inv @ np.array([self.mass * c, tau[0], tau[1], tau[2]])
