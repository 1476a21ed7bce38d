"""The autopilot between a companion computer and the motors: a model of the flight controller
that flies the stack's ``rates_thrust`` output (issue 18), as PX4 in offboard mode or ArduPilot
in GUIDED_NOGPS fly ``SET_ATTITUDE_TARGET`` with the attitude ignored.

Per IMU sample (PX4's rate controller runs on every gyro sample) it takes the latest setpoint
(ω_des in rad/s, body FLU, and the collective T ∈ [0, 1]) and the measured body rates, and
returns the four rotor thrust commands (N, the paper's rotor numbering) the world's motors
follow:

- rate PID in angular acceleration, α = P e + ∫ I e − D ω̇_lp (e = ω_des − ω; D on the
  measured rate, its derivative low-passed at ``d_cutoff_hz``; the integrator clamped to
  ``i_max`` and frozen while the mixer saturates), times the configured inertia: τ = J α;
- a mixer with saturation priority (PX4's "airmode" for roll and pitch): per rotor the output
  u_i = T + roll/pitch part + yaw part in [0, 1]; a roll/pitch request wider than the output
  range is scaled down, the collective is shifted (up or down) as little as needed to fit it,
  and the yaw part is scaled to what fits;
- a linear thrust curve from output to thrust: f_i = thrust_min + u_i (thrust_max − thrust_min).

T = 0 is the armed idle setpoint the stack sends before launch: every rotor at output 0 and
the integrator reset (no torque while held in the hand). Its settings (params/autopilot.yaml)
are what its user configured: the nominal vehicle, not the world's truth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config import PARAMS_DIR, ConfigError, check_nonnegative, check_positive, from_mapping, load_yaml

AUTOPILOT_YAML = PARAMS_DIR / "autopilot.yaml"


@dataclass(frozen=True, slots=True)
class AutopilotParams:
    p: tuple[float, float, float]  # 1/s, rate gains roll, pitch, yaw
    i: tuple[float, float, float]  # 1/s², integral gains
    d: tuple[float, float, float]  # 1, derivative gains on the measured rate
    i_max: tuple[float, float, float]  # rad/s², integrator limit
    d_cutoff_hz: float  # Hz, low-pass of the rate derivative
    inertia: tuple[float, float, float]  # kg m², as configured
    arm_length: float  # m
    kappa: float  # m, yaw torque per thrust
    thrust_min: float  # N per rotor at output 0
    thrust_max: float  # N per rotor at output 1

    def __post_init__(self) -> None:
        for name in ("p", "i", "d", "i_max", "inertia"):
            v = getattr(self, name)
            if len(v) != 3:
                raise ConfigError(f"autopilot.{name} must have 3 entries")
            for j, x in enumerate(v):
                check_nonnegative(f"{name}[{j}]", x)
        for j, x in enumerate(self.inertia):
            check_positive(f"inertia[{j}]", x)
        check_positive("d_cutoff_hz", self.d_cutoff_hz)
        check_positive("arm_length", self.arm_length)
        check_positive("kappa", self.kappa)
        check_nonnegative("thrust_min", self.thrust_min)
        if not self.thrust_max > self.thrust_min:
            raise ConfigError("autopilot.thrust_max must be above thrust_min")


def load_autopilot_params(path: str | Path | None = None) -> AutopilotParams:
    return from_mapping(AutopilotParams, load_yaml(path or AUTOPILOT_YAML)["autopilot"], "autopilot")


# rotor signs of (7) per rotor 1..4: roll (τ_x), pitch (τ_y), yaw (τ_z)
_ROLL = np.array([1.0, -1.0, -1.0, 1.0])
_PITCH = np.array([-1.0, -1.0, 1.0, 1.0])
_YAW = np.array([1.0, -1.0, 1.0, -1.0])


def mix(T: float, X: float, Y: float, Z: float) -> tuple[np.ndarray, bool]:
    """Outputs u (4, in [0, 1]) of the collective T and the roll, pitch and yaw parts X, Y, Z
    (output units: a rotor's share of the thrust range), with saturation priority (module doc).
    Returns (u, saturated)."""
    rp = X * _ROLL + Y * _PITCH
    saturated = False
    spread = rp.max() - rp.min()
    if spread > 1.0:  # the last resort: less roll/pitch, direction kept
        rp /= spread
        saturated = True
    lo, hi = -rp.min(), 1.0 - rp.max()  # the collectives that fit the roll/pitch part
    t = min(max(T, lo), hi)
    saturated |= t != T
    base = t + rp
    yaw = Z * _YAW
    k = 1.0
    for b, y in zip(base, yaw):  # the largest yaw fraction that keeps every rotor in [0, 1]
        if y > 0.0 and b + y > 1.0:
            k = min(k, max(0.0, (1.0 - b) / y))
        elif y < 0.0 and b + y < 0.0:
            k = min(k, max(0.0, -b / y))
    saturated |= k < 1.0
    return np.clip(base + k * yaw, 0.0, 1.0), saturated


class Autopilot:
    """The autopilot's rate loop and mixer (module doc). ``update(t, gyro_B, setpoint)``
    per IMU sample: ``setpoint`` = (ω_x, ω_y, ω_z in rad/s, T in [0, 1]); returns the rotor
    thrust commands (N, 4)."""

    def __init__(self, params: AutopilotParams):
        self.params = params
        p = params
        self._P, self._I, self._D = (np.array(v, float) for v in (p.p, p.i, p.d))
        self._i_max = np.array(p.i_max, float)
        self._J = np.array(p.inertia, float)
        a = math.sqrt(2.0) / 2.0 * p.arm_length
        span = p.thrust_max - p.thrust_min
        # τ (N m) -> the roll, pitch, yaw parts of the outputs (f1 = t + X − Y + Z of (7) inverted)
        self._to_parts = np.array(
            [1.0 / (4.0 * a * span), 1.0 / (4.0 * a * span), 1.0 / (4.0 * p.kappa * span)]
        )
        self._f_min, self._span = p.thrust_min, span
        self.reset()

    def reset(self) -> None:
        self._integral = np.zeros(3)
        self._omega_prev: np.ndarray | None = None
        self._t_prev = math.nan
        self._rate_dot = np.zeros(3)
        self.saturated = False

    def idle(self) -> np.ndarray:
        return np.full(4, self._f_min)

    def update(self, t: float, gyro_B: np.ndarray, setpoint) -> np.ndarray:
        sp = np.asarray(setpoint, float)
        omega = np.asarray(gyro_B, float)
        if not (np.isfinite(sp).all() and np.isfinite(omega).all()) or not sp[3] > 0.0:
            self.reset()  # the armed idle setpoint (or nothing sane): no torque
            return self.idle()
        dt = t - self._t_prev
        if self._omega_prev is not None and 0.0 < dt < 0.1:
            alpha = dt / (dt + 1.0 / (2.0 * math.pi * self.params.d_cutoff_hz))  # first-order low-pass
            self._rate_dot += alpha * ((omega - self._omega_prev) / dt - self._rate_dot)
        else:
            dt = 0.0
        self._omega_prev, self._t_prev = omega, t
        e = sp[:3] - omega
        acc = self._P * e + self._integral - self._D * self._rate_dot
        tau = self._J * acc
        X, Y, Z = tau * self._to_parts
        u, self.saturated = mix(min(float(sp[3]), 1.0), float(X), float(Y), float(Z))
        if not self.saturated and dt > 0.0:  # no wind-up against the mixer's limits
            self._integral = np.clip(self._integral + self._I * e * dt, -self._i_max, self._i_max)
        return self._f_min + u * self._span
