"""Rotor allocation: (6)–(7) solved for the four rotor thrusts, with saturation.

Unsaturated, this is exactly the inverse of (6)–(7) (``vehicle.Allocation.thrusts``); with
a = √2/2 l, X = τ_x/(4a), Y = τ_y/(4a), Z = τ_z/(4κ) and t = m c/4:

    f1 = t + X − Y + Z,  f2 = t − X − Y − Z,  f3 = t − X + Y + Z,  f4 = t + X + Y − Z.

Each rotor can only give thrust in [f_min, f_max] (idle to full). When the request does not
fit, attitude control comes first, in this order of what is given up (Sec. II-C 2 notes that
roll/pitch authority is what matters; yaw is weak and least important for recovery):

1. roll/pitch torque is kept; only if its thrust spread alone exceeds f_max − f_min is it
   scaled down (direction of [τ_x, τ_y] kept), the last resort;
2. the collective t is shifted as little as needed so that the roll/pitch part fits
   (e.g. raised above idle so that an upside-down vehicle at idle can still turn);
3. the yaw torque is scaled down (0..1) until every rotor is within its limits.

Pure function on floats; ``Mixer`` holds the coefficients derived once from the vehicle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from ...config import ConfigError, check_nonnegative, check_positive
from ...vehicle import VehicleParams


@dataclass(frozen=True, slots=True)
class Mixer:
    """Coefficients of (6)–(7) solved for the thrusts, and the rotor thrust limits."""

    mass: float  # kg, m in (6)
    inv_4a: float  # 1/m, 1 / (4 √2/2 l) of (7)
    inv_4k: float  # 1/m, 1 / (4 κ) of (7)
    f_min: float  # N, lowest rotor thrust (idle)
    f_max: float  # N, highest rotor thrust

    def __post_init__(self) -> None:
        check_positive("mass", self.mass)
        check_positive("inv_4a", self.inv_4a)
        check_positive("inv_4k", self.inv_4k)
        check_nonnegative("f_min", self.f_min)
        check_positive("f_max", self.f_max)
        if self.f_min >= self.f_max:
            raise ConfigError(f"f_min ({self.f_min}) must be below f_max ({self.f_max})")

    @staticmethod
    def of(vehicle: VehicleParams) -> "Mixer":
        a = math.sqrt(2.0) / 2.0 * vehicle.arm_length
        return Mixer(vehicle.mass, 1.0 / (4.0 * a), 1.0 / (4.0 * vehicle.kappa), vehicle.thrust_min, vehicle.thrust_max)


class Allocated(NamedTuple):
    """Result of ``allocate_thrusts``: rotor thrusts and what saturation did."""

    f1: float  # N, rotor 1 (front-left)
    f2: float  # N, rotor 2 (front-right)
    f3: float  # N, rotor 3 (rear-right)
    f4: float  # N, rotor 4 (rear-left)
    c: float  # m/s², collective actually applied (after the shift of step 2)
    rp_scale: float  # 1 = roll/pitch torque as asked, < 1 = scaled (step 1)
    yaw_scale: float  # 1 = yaw torque as asked, < 1 = scaled (step 3)


def allocate_thrusts(c_des: float, tau_des, mixer: Mixer) -> Allocated:
    """Rotor thrusts f_1..f_4 (N) that realise c_des (m/s², (6)) and τ_des (N m, (7)),
    saturated in [f_min, f_max] with roll/pitch first, then collective, then yaw."""
    f_min = mixer.f_min
    f_max = mixer.f_max
    span = f_max - f_min
    X = tau_des[0] * mixer.inv_4a
    Y = tau_des[1] * mixer.inv_4a
    Z = tau_des[2] * mixer.inv_4k
    # roll/pitch part of each rotor
    r1 = X - Y
    r2 = -X - Y
    r3 = -X + Y
    r4 = X + Y
    lo = min(r1, r2, r3, r4)
    hi = max(r1, r2, r3, r4)
    rp_scale = 1.0
    if hi - lo > span:  # step 1, last resort: the roll/pitch spread alone does not fit
        rp_scale = span / (hi - lo)
        r1 *= rp_scale
        r2 *= rp_scale
        r3 *= rp_scale
        r4 *= rp_scale
        lo *= rp_scale
        hi *= rp_scale
    # step 2: collective per rotor, shifted into the band where the roll/pitch part fits
    t = 0.25 * mixer.mass * c_des
    t_lo = f_min - lo
    t_hi = f_max - hi
    if t < t_lo:
        t = t_lo
    elif t > t_hi:
        t = t_hi
    # step 3: largest yaw fraction s in [0, 1] with every rotor within limits
    yaw_scale = 1.0
    if Z > 0.0:  # rotors 1, 3 gain Z, rotors 2, 4 lose it
        room = min(f_max - t - max(r1, r3), t + min(r2, r4) - f_min)
    else:
        room = min(f_max - t - max(r2, r4), t + min(r1, r3) - f_min)
    az = abs(Z)
    if az > room:
        yaw_scale = room / az if room > 0.0 else 0.0
        Z *= yaw_scale
    f1 = t + r1 + Z
    f2 = t + r2 - Z
    f3 = t + r3 + Z
    f4 = t + r4 - Z
    # rounding guard only: the steps above keep every rotor within limits
    f1 = f_min if f1 < f_min else (f_max if f1 > f_max else f1)
    f2 = f_min if f2 < f_min else (f_max if f2 > f_max else f2)
    f3 = f_min if f3 < f_min else (f_max if f3 > f_max else f3)
    f4 = f_min if f4 < f_min else (f_max if f4 > f_max else f4)
    return Allocated(f1, f2, f3, f4, 4.0 * t / mixer.mass, rp_scale, yaw_scale)
