"""The vehicle's thrust per command, learned in flight (beyond the paper).

The controllers turn a collective acceleration c (m/s²) into rotor thrusts with the mass the
stack believes (allocation (6)–(7)). A vehicle heavier or lighter than believed, or a battery
that gives less thrust per command, then accelerates by η c with η ≠ 1, and the stage-3
height hold, a PD law, settles at an offset g (1 − η) / (η p_z): 0.13 m for a vehicle 20 %
heavier, more than the 0.1 m a hold may miss by (README, "What recovered means").

The accelerometer measures the specific force along body z, which in flight is η times the
collective the rotors give (plus rotor drag, small along z). This module estimates η with a
one-state Kalman filter (the idea of PX4's hover-thrust estimator, which does the same with
the vertical acceleration): the collective the rotors give now is the last applied command
through the motors' first-order lag (the stack's belief of the time constant), the measurement
is the accelerometer's z. The law divides its collective by η. The filter learns from the stage
given (control.yaml: stage 2; the measured collective is the applied, saturated one, so a
saturated command does not bias it) and keeps its estimate into stages 4–5 and across
fall-backs.

State ``st`` (layout ``T_*``) and parameters ``pp`` (``TP_*``) are float vectors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ...config import ConfigError
from ...statevec import slots

T_ETA, T_VAR, T_C_ROTORS, T_SIZE = slots("thrust gain state", eta=1, var=1, c_rotors=1)
(
    TP_ON,  # 1.0: estimate and use η; 0.0: η = 1 (the paper)
    TP_VAR0,  # 1, prior variance of η
    TP_VAR_RATE,  # 1/s, process variance per second (η drifts with the battery)
    TP_R,  # (m/s²)², measurement variance of the accelerometer's z
    TP_TAU,  # s, the motors' time constant (the stack's belief)
    TP_LO,  # bounds of η
    TP_HI,
    TP_C_MIN,  # m/s², no update below this collective (nothing to learn from near idle)
    TP_FROM_STAGE,  # the first stage whose samples update η
    TP_SIZE,
) = slots(
    "thrust gain parameters",
    on=1,
    var0=1,
    var_rate=1,
    r=1,
    tau=1,
    lo=1,
    hi=1,
    c_min=1,
    from_stage=1,
)


@dataclass(frozen=True, slots=True)
class ThrustGainParams:
    """control.yaml ``control.thrust_adaptation``; what each value is and why, there."""

    enabled: bool
    initial_std: float
    drift_std: float  # 1/√s
    measurement_std: float  # m/s²
    min_gain: float
    max_gain: float
    min_collective: float  # m/s²
    from_stage: int

    def __post_init__(self) -> None:
        for name in ("initial_std", "drift_std", "measurement_std"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ConfigError(f"thrust_adaptation.{name} must be a finite number > 0, got {v!r}")
        if not (0.0 < self.min_gain < 1.0 < self.max_gain < math.inf):
            raise ConfigError("thrust_adaptation: need 0 < min_gain < 1 < max_gain")
        if not (math.isfinite(self.min_collective) and self.min_collective >= 0.0):
            raise ConfigError("thrust_adaptation.min_collective must be >= 0")
        if self.from_stage not in (2, 3, 4, 5):
            raise ConfigError(f"thrust_adaptation.from_stage must be 2..5, got {self.from_stage!r}")


def thrust_gain_params(p: ThrustGainParams, motor_time_constant: float) -> np.ndarray:
    """The parameter vector (layout ``TP_*``)."""
    pp = np.zeros(TP_SIZE)
    pp[TP_ON] = float(p.enabled)
    pp[TP_VAR0], pp[TP_VAR_RATE], pp[TP_R] = p.initial_std**2, p.drift_std**2, p.measurement_std**2
    pp[TP_TAU] = motor_time_constant
    pp[TP_LO], pp[TP_HI], pp[TP_C_MIN], pp[TP_FROM_STAGE] = (
        p.min_gain,
        p.max_gain,
        p.min_collective,
        p.from_stage,
    )
    return pp


def new_thrust_gain_state(pp: np.ndarray) -> np.ndarray:
    """η = 1 (the belief) with the prior variance; the rotors' collective unknown (NaN)."""
    st = np.zeros(T_SIZE)
    st[T_ETA], st[T_VAR], st[T_C_ROTORS] = 1.0, pp[TP_VAR0], math.nan
    return st


@njit(cache=True)
def thrust_gain_update(st, pp, dt, stage, acc_z, c_commanded):
    """One IMU sample: the rotors' collective follows the last command ``c_commanded`` (m/s²,
    the allocation's applied collective; NaN: none yet) through the motors' lag over ``dt``;
    in ``stage`` ≥ TP_FROM_STAGE, the Kalman update of η on the accelerometer's z ``acc_z``."""
    if pp[TP_ON] == 0.0 or not (c_commanded == c_commanded):
        return
    c = st[T_C_ROTORS]
    if c != c:
        c = c_commanded
    elif dt > 0.0:
        tau = pp[TP_TAU]
        c += ((1.0 - math.exp(-dt / tau)) if tau > 0.0 else 1.0) * (c_commanded - c)
    st[T_C_ROTORS] = c
    if stage < pp[TP_FROM_STAGE] or c < pp[TP_C_MIN] or not (acc_z - acc_z == 0.0):
        return
    var = st[T_VAR] + pp[TP_VAR_RATE] * dt
    s = c * c * var + pp[TP_R]
    k = var * c / s
    eta = st[T_ETA] + k * (acc_z - st[T_ETA] * c)
    st[T_ETA] = min(max(eta, pp[TP_LO]), pp[TP_HI])
    st[T_VAR] = (1.0 - k * c) * var
