"""Rotor allocation: (6)–(7) solved for the four rotor thrusts, with saturation.

Unsaturated, this is exactly the inverse of (6)–(7) (``vehicle.Allocation.thrusts``); with
a = √2/2 l, X = τ_x/(4a), Y = τ_y/(4a), Z = τ_z/(4κ) and t = m c/4:

    f1 = t + X − Y + Z,  f2 = t − X − Y − Z,  f3 = t − X + Y + Z,  f4 = t + X + Y − Z.

Each rotor can only give thrust in [f_min, f_max] (idle to full). When the request does not
fit, attitude control comes first, in this order of what is given up (Sec. II-C 2 notes that
roll/pitch authority is what matters; yaw is weak and least important for recovery):

1. roll/pitch torque is kept; only if its thrust spread alone exceeds f_max − f_min is it
   scaled down (direction of [τ_x, τ_y] kept), the last resort;
2. the collective t is kept if some fraction of the yaw torque fits with it; otherwise it is
   shifted as little as needed for the roll/pitch part alone to fit (e.g. raised above idle
   so that an upside-down vehicle at idle collective can still turn);
3. the yaw torque is scaled down (0..1) to the largest fraction that fits.

A request that fits is returned unchanged, so unsaturated allocation is exactly (6)–(7)
inverted.

Pairwise collective (``AllocationParams.collective_from_yaw``, beyond the paper, which does
not say how it saturates). Steps 2–3 above shift all four rotors by the same amount. But the
diagonal pairs (1, 3) and (2, 4) can be shifted separately: ``t_13 = t + Z`` and
``t_24 = t − Z`` leave τ_x and τ_y alone (each pair's difference is fixed by X, Y) and change
only the collective (their mean) and the yaw torque (their difference). With the option on,
step 2 becomes: the collective 2 (t_13 + t_24) is the requested one if some pair of shifts
fits, else the nearest that fits; and step 3: the yaw torque is the nearest to the request
that keeps this collective (it may be smaller, zero or even of the other sign; yaw is the
least important axis in recovery). The reachable collective for a given roll/pitch torque
then grows from [4 f_min − 4 lo, 4 f_max − 4 hi] to [2 f_min − 2 lo_13 + 2 f_min − 2 lo_24,
...]: e.g. at the largest diagonal torque (one rotor full, the opposite one idle) the
collective can go down to f_max + 3 f_min instead of 2 (f_max + f_min), and near full thrust
a roll/pitch correction costs half as much collective. Off: the behaviour above, unchanged.

Pure function on floats; ``Mixer`` holds the coefficients derived once from the vehicle. The
maths is compiled (numba, ``allocate_k``) so that the stack's compiled control law
(``law.py``) runs the same code; ``allocate_thrusts`` wraps it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from numba import njit

from ...config import ConfigError, check_nonnegative, check_positive
from ...vehicle import VehicleParams


@dataclass(frozen=True, slots=True)
class AllocationParams:
    """How saturation is resolved (source: control.yaml, ``control.allocation``)."""

    # True: the collective may use the yaw mode of the rotor pairs (module doc, "Pairwise
    # collective"); False: one common shift of all rotors (steps 2–3), the previous behaviour.
    collective_from_yaw: bool

    def __post_init__(self) -> None:
        if not isinstance(self.collective_from_yaw, bool):
            raise ConfigError(f"collective_from_yaw must be true or false, got {self.collective_from_yaw!r}")


@dataclass(frozen=True, slots=True)
class Mixer:
    """Coefficients of (6)–(7) solved for the thrusts, and the rotor thrust limits."""

    mass: float  # kg, m in (6)
    inv_4a: float  # 1/m, 1 / (4 √2/2 l) of (7)
    inv_4k: float  # 1/m, 1 / (4 κ) of (7)
    f_min: float  # N, lowest rotor thrust (idle)
    f_max: float  # N, highest rotor thrust
    pairwise: bool = False  # AllocationParams.collective_from_yaw (module doc)

    def __post_init__(self) -> None:
        check_positive("mass", self.mass)
        check_positive("inv_4a", self.inv_4a)
        check_positive("inv_4k", self.inv_4k)
        check_nonnegative("f_min", self.f_min)
        check_positive("f_max", self.f_max)
        if self.f_min >= self.f_max:
            raise ConfigError(f"f_min ({self.f_min}) must be below f_max ({self.f_max})")

    @staticmethod
    def of(vehicle: VehicleParams, params: AllocationParams | None = None) -> Mixer:
        """The vehicle's mixer; ``params`` None keeps the common-shift saturation (steps 2–3)."""
        a = math.sqrt(2.0) / 2.0 * vehicle.arm_length
        pairwise = bool(params.collective_from_yaw) if params is not None else False
        return Mixer(
            vehicle.mass,
            1.0 / (4.0 * a),
            1.0 / (4.0 * vehicle.kappa),
            vehicle.thrust_min,
            vehicle.thrust_max,
            pairwise,
        )


class Allocated(NamedTuple):
    """Result of ``allocate_thrusts``: rotor thrusts and what saturation did."""

    f1: float  # N, rotor 1 (front-left)
    f2: float  # N, rotor 2 (front-right)
    f3: float  # N, rotor 3 (rear-right)
    f4: float  # N, rotor 4 (rear-left)
    c: float  # m/s², collective actually applied (after the shift of step 2)
    rp_scale: float  # 1 = roll/pitch torque as asked, < 1 = scaled (step 1)
    yaw_scale: (
        float  # applied / asked yaw torque: 1 = as asked, < 1 = scaled (step 3); pairwise may give < 0 or > 1
    )


_new = tuple.__new__  # builds an Allocated without NamedTuple's Python-level __new__ (hot path)


@njit(cache=True)
def _yaw_interval(
    t: float, r: tuple[float, float, float, float], Z: float, f_min: float, f_max: float
) -> tuple[float, float]:
    """Range [s_lo, s_hi] of yaw fractions s in [0, 1] with every rotor t + r_i ± s Z within
    limits (rotors 1, 3 get +Z, rotors 2, 4 get −Z); empty when s_lo > s_hi."""
    s_lo, s_hi = 0.0, 1.0
    for ri, zi in ((r[0], Z), (r[1], -Z), (r[2], Z), (r[3], -Z)):
        base = t + ri
        if zi == 0.0:
            if base < f_min or base > f_max:
                return 1.0, 0.0
            continue
        a = (f_min - base) / zi
        b = (f_max - base) / zi
        if a > b:
            a, b = b, a
        if a > s_lo:
            s_lo = a
        if b < s_hi:
            s_hi = b
    return s_lo, s_hi


def allocate_thrusts(c_des: float, tau_des, mixer: Mixer) -> Allocated:
    """Rotor thrusts f_1..f_4 (N) that realise c_des (m/s², (6)) and τ_des (N m, (7)),
    saturated in [f_min, f_max] with roll/pitch first, then collective, then yaw."""
    m = mixer
    return _new(
        Allocated, allocate_k(c_des, tau_des, m.mass, m.inv_4a, m.inv_4k, m.f_min, m.f_max, m.pairwise)
    )


@njit(cache=True)
def allocate_k(c_des, tau_des, mass, inv_4a, inv_4k, f_min, f_max, pairwise):
    """``allocate_thrusts`` on floats: (f1, f2, f3, f4, c, rp_scale, yaw_scale)."""
    span = f_max - f_min
    X = tau_des[0] * inv_4a
    Y = tau_des[1] * inv_4a
    Z = tau_des[2] * inv_4k
    t = 0.25 * mass * c_des
    # roll/pitch part of each rotor
    r1 = X - Y
    r2 = -X - Y
    r3 = -X + Y
    r4 = X + Y
    f1 = t + r1 + Z
    f2 = t + r2 - Z
    f3 = t + r3 + Z
    f4 = t + r4 - Z
    if (
        f_min <= f1 <= f_max and f_min <= f2 <= f_max and f_min <= f3 <= f_max and f_min <= f4 <= f_max
    ):  # (6)–(7) inverted exactly
        return (f1, f2, f3, f4, c_des, 1.0, 1.0)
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
    if pairwise:
        return _pairwise(t, Z, r1, r2, r3, r4, rp_scale, mass, f_min, f_max)
    r = (r1, r2, r3, r4)
    # keep the collective if some yaw fraction fits with it (steps 2 and 3 in one)
    s_lo, s_hi = _yaw_interval(t, r, Z, f_min, f_max)
    if s_lo > s_hi:
        # step 2: shift the collective into the band where the roll/pitch part alone fits
        t_lo = f_min - lo
        t_hi = f_max - hi
        t = t_lo if t < t_lo else (t_hi if t > t_hi else t)
        s_lo, s_hi = _yaw_interval(t, r, Z, f_min, f_max)
        if s_lo > s_hi:  # only rounding can get here; yaw off
            s_hi = 0.0
    # step 3: the largest yaw fraction that fits
    yaw_scale = s_hi if s_hi > 0.0 else 0.0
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
    return (f1, f2, f3, f4, 4.0 * t / mass, rp_scale, yaw_scale)


@njit(cache=True)
def _pairwise(t, Z, r1, r2, r3, r4, rp_scale, mass, f_min, f_max):
    """Steps 2–3 with separate shifts t_13 = t + z, t_24 = t − z of the diagonal pairs.

    Each pair fits when its shift lies in [f_min − min(r_i, r_j), f_max − max(r_i, r_j)];
    both intervals are non-empty after step 1 (each pair's spread is at most f_max − f_min).
    The sum t_13 + t_24 (collective) is clamped first, then the difference (yaw) is clamped
    within what keeps that sum."""
    lo13 = f_min - (r1 if r1 < r3 else r3)
    hi13 = f_max - (r1 if r1 > r3 else r3)
    lo24 = f_min - (r2 if r2 < r4 else r4)
    hi24 = f_max - (r2 if r2 > r4 else r4)
    s = 2.0 * t  # t_13 + t_24
    s_lo = lo13 + lo24
    s_hi = hi13 + hi24
    s = s_lo if s < s_lo else (s_hi if s > s_hi else s)
    d = 2.0 * Z  # t_13 − t_24 (yaw)
    d_lo = max(2.0 * lo13 - s, s - 2.0 * hi24)
    d_hi = min(2.0 * hi13 - s, s - 2.0 * lo24)
    d = d_lo if d < d_lo else (d_hi if d > d_hi else d)
    t13 = 0.5 * (s + d)
    t24 = 0.5 * (s - d)
    f1 = t13 + r1
    f2 = t24 + r2
    f3 = t13 + r3
    f4 = t24 + r4
    # rounding guard only
    f1 = f_min if f1 < f_min else (f_max if f1 > f_max else f1)
    f2 = f_min if f2 < f_min else (f_max if f2 > f_max else f2)
    f3 = f_min if f3 < f_min else (f_max if f3 > f_max else f3)
    f4 = f_min if f4 < f_min else (f_max if f4 > f_max else f4)
    yaw_scale = d / (2.0 * Z) if Z != 0.0 else 1.0
    return (f1, f2, f3, f4, 2.0 * s / mass, rp_scale, yaw_scale)
