"""Collective-thrust settings: the limit on c_des and the stage-1 thrust (paper Sec. III-B 1).

In stage 1 there is no height or vertical-velocity information, and the paper applies a fixed
mass-normalised thrust c = g. While the thrust axis points below the horizon that thrust
accelerates the vehicle towards the ground. ``stage1_thrust`` offers, as a configurable
alternative, a tilt-shaped thrust

    c = min(c_max_recovery, max(c_idle, g · cos^k θ)) for cos θ > 0, c_idle otherwise,

θ = tilt (angle between e_z^B and e_z^W). It is g when level and idle whenever the thrust
axis points down (θ >= 90°); above the horizon k sets the shape: k = 1 follows the vertical
component of the thrust axis, k = 0 is g (the paper's value) and k = −1 is g / cos θ, the
thrust whose vertical part holds the vertical speed. Torque authority is unaffected: the allocation
raises the collective above idle as far as the roll/pitch torque needs (allocation.py, step 2).

"brake" (beyond the paper): idle while the thrust axis points down, and as soon as it has an
upward component, the thrust whose vertical part is stage 2's braking law (8) on the
vertical velocity,

    c = clip((g − k_b v̂_z) / cos θ, c_idle, c_max_recovery)  for cos θ > 0,  c_idle otherwise,

with k_b = ``stage1_brake_gain`` and v̂_z the vertical velocity the stack dead-reckons from
the IMU since the vehicle was last still in the hand (its ``height_init_velocity`` "imu").
Without a velocity (v̂_z NaN, the stack does not pass one) the vehicle is taken to be falling,
c = c_max_recovery above the horizon: after a throw stage 1 lasts a few tenths of a second, and the
lowest throws are the ones that fall while being uprighted. The horizontal part of that thrust
is not controlled in stage 1 either way (the paper's c = g has one as well).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from numba import njit

from ...config import ConfigError, check_nonnegative, check_positive, check_range
from ...vehicle import G

STAGE1_MODES = ("paper", "tilt_shaped", "brake")


@dataclass(frozen=True, slots=True)
class ThrustParams:
    """Collective limit and stage-1 thrust (source: control.yaml)."""

    c_max: float  # m/s², upper limit of the mass-normalised collective c_des
    # m/s², the limit in stages 1–2, where braking the fall needs all the thrust there is
    # (the allocation keeps roll/pitch torque first either way)
    c_max_recovery: float
    stage1_thrust: str  # "paper" (c = g, Sec. III-B 1), "tilt_shaped" or "brake" (see module doc)
    stage1_tilt_exponent: float  # 1, k of the tilt-shaped law in [-1, 10] (only "tilt_shaped")
    stage1_brake_gain: float  # 1/s, k_b of the "brake" law on the vertical velocity (only "brake")

    def __post_init__(self) -> None:
        check_positive("c_max", self.c_max)
        check_positive("c_max_recovery", self.c_max_recovery)
        check_nonnegative("stage1_brake_gain", self.stage1_brake_gain)
        if self.stage1_thrust not in STAGE1_MODES:
            raise ConfigError(
                f"stage1_thrust must be one of {', '.join(STAGE1_MODES)}, got {self.stage1_thrust!r}"
            )
        check_range("stage1_tilt_exponent", self.stage1_tilt_exponent, -1.0, 10.0)


def stage1_thrust(cos_tilt: float, params: ThrustParams, c_idle: float, vz_hat: float = math.nan) -> float:
    """Mass-normalised collective in stage 1 (m/s²) for the current cos θ = e_z^B · e_z^W.

    "paper": c = g (Sec. III-B 1). "tilt_shaped", "brake": see the module doc; ``vz_hat``
    (m/s, world z up, NaN = unknown) is only read by "brake"."""
    p = params
    mode = STAGE1_MODES.index(p.stage1_thrust)
    return stage1_thrust_k(
        cos_tilt, mode, p.c_max_recovery, p.stage1_brake_gain, p.stage1_tilt_exponent, c_idle, vz_hat
    )


@njit(cache=True)
def stage1_thrust_k(cos_tilt, mode, c_max_recovery, brake_gain, tilt_exponent, c_idle, vz_hat):
    """``stage1_thrust`` on scalars; ``mode`` is the index of the law in ``STAGE1_MODES``."""
    if mode == 0:  # "paper"
        return G
    if cos_tilt <= 0.0:
        return c_idle
    if mode == 2:  # "brake"
        if vz_hat != vz_hat:  # unknown: assume falling
            return c_max_recovery
        c = (G - brake_gain * vz_hat) / cos_tilt
        if c > c_max_recovery:
            return c_max_recovery
        return c if c > c_idle else c_idle
    c = G * cos_tilt**tilt_exponent  # "tilt_shaped"
    if c > c_max_recovery:
        c = c_max_recovery
    return c if c > c_idle else c_idle
