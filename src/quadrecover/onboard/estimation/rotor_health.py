"""A rotor that stops, detected from the gyro (beyond the paper; issue 17).

The stack commands four rotor thrusts and believes the vehicle's geometry and inertia. A rotor
that stops (a motor or ESC failure, a broken propeller) takes its thrust away, and with it the
torque of its column of (7): about 0.12 N m per newton lost at this arm length, the largest
torque disturbance the vehicle can meet. The detector compares the torque the vehicle shows
with the torque the commands should give:

- the rotors' thrusts now are the commands through the motors' first-order lag (at both ends
  of the time constants the stack allows, below), times η, the thrust per command learned in
  flight (thrust_gain.py);
- the torque they should give is (7) on those thrusts;
- a momentum observer (the standard residual of robot fault detection: no derivative of the
  gyro) gives the torque the vehicle's rates show beyond that: r = K (J ω − ∫ (τ − ω × J ω + r)),
  which follows the unexplained torque with time constant 1/K.

The stack does not know its vehicle exactly, and a residual also holds what it gets wrong: a
motor lag of 60 ms against the believed 30 gives, while the commands ramp, residuals as large
as a stopped rotor's. So the residual is computed at the four corners of what the stack allows
(``motor_time_constant_range`` × ``inertia_scale_range``, its own declared uncertainty): the
residual is linear in the inertia, and the true lag lies between the two, so a model error
inside the range leaves residuals of (roughly) both signs at the corners, while a stopped rotor
leaves the same one at all four.

A stopped rotor i leaves r = −ΔT_i (a s_x,i, a s_y,i, κ s_z,i), ΔT_i its lost thrust: in the
roll/pitch plane the diagonal of its arm, one of four distinct directions. The floor of a loss is
``min_lost`` more than what a centre-of-mass offset of ``com_offset_max`` could fake at the
present collective. At a corner, rotor i fits while the residual points within
acos(``cos_min``) of its diagonal and the loss ΔT_i it shows (the residual's projection) is
above the floor and below the rotor's thrust plus the floor (a rotor cannot lose more than it
gives). Rotor i is suspect while it fits at every corner and its loss, the mean over the
corners (``R_LOST_NOW``), is at least ``min_lost_fraction`` of its thrust. A rotor
suspect for ``confirm_time`` is failed: logged once, kept for the rest of the run. The
stack's control is unchanged (flying on three rotors is not built).

The detector runs from stage ``from_stage`` (3) on. In stages 1–2 the rotors saturate and
switch between idle and full within tens of milliseconds, and what the stack does not know
of its vehicle (a motor lag of 15–60 ms against the believed 30, inertia ±30 %) gives
residuals as large as a stopped rotor's: with detection from stage 1 (and the first version,
one believed model), 49 of 200 outdoor throws of a realistic vehicle spread (seed 0, no fault)
blamed a rotor, all within 1.5 s of release.
A rotor that stops in stages 1–2 is detected in stage 3, if the vehicle gets there.

State ``st`` (layout ``R_*``) and parameters ``pp`` (``RP_*``) are float vectors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ...config import ConfigError
from ...statevec import slots

(
    R_INIT,  # 1.0 once the observers have a first sample
    R_I,  # (4, 3): N m s, each corner's observer integral (module doc)
    R_R,  # (4, 3): N m, each corner's residual torque r
    R_F,  # (2, 4): N, the rotors' thrusts through the fast and the slow motor lag
    R_LOST_NOW,  # 4: N, each rotor's loss that every corner explains (0: none)
    R_SUSPECT,  # the rotor that fits now (−1: none)
    R_T_SUSPECT,  # s, since when
    R_FAILED,  # the rotor detected as failed (−1: none)
    R_T_FAILED,  # s, when
    R_LOST,  # N, its lost thrust at detection
    R_SIZE,
) = slots(
    "rotor health state",
    init=1,
    i=(4, 3),
    r=(4, 3),
    f=(2, 4),
    lost_now=4,
    suspect=1,
    t_suspect=1,
    failed=1,
    t_failed=1,
    lost=1,
)
(
    RP_ON,  # 1.0: detect; 0.0: never
    RP_K,  # 1/s, the observers' gain
    RP_A,  # m, √2/2 l of (7)
    RP_KAPPA,  # m, κ of (7)
    RP_J,  # 3: kg m², the stack's belief of the inertia
    RP_TAU,  # 2: s, the motors' time constant, lowest and highest the stack allows
    RP_J_SCALE,  # 2: 1, the inertia's factor, lowest and highest the stack allows
    RP_COM_MAX,  # m, the largest centre-of-mass offset (horizontal) the stack allows
    RP_COS_MIN,  # 1, smallest cosine between a residual and the rotor's diagonal
    RP_MIN_LOST,  # N, smallest lost thrust that counts
    RP_MIN_FRACTION,  # 1, smallest fraction of the rotor's thrust that counts
    RP_CONFIRM,  # s, how long a rotor must stay suspect
    RP_FROM_STAGE,  # the first stage that detects
    RP_SIZE,
) = slots(
    "rotor health parameters",
    on=1,
    k=1,
    a=1,
    kappa=1,
    j=3,
    tau=2,
    j_scale=2,
    com_max=1,
    cos_min=1,
    min_lost=1,
    min_fraction=1,
    confirm=1,
    from_stage=1,
)

# (7): the signs of each rotor's column, τ_x = a Σ SX f, τ_y = a Σ SY f, τ_z = κ Σ SZ f
SX = (1.0, -1.0, -1.0, 1.0)
SY = (-1.0, -1.0, 1.0, 1.0)
SZ = (1.0, -1.0, 1.0, -1.0)


@dataclass(frozen=True, slots=True)
class RotorHealthParams:
    """control.yaml ``control.rotor_failure``; what each value is and why, there."""

    enabled: bool
    observer_gain: float  # 1/s
    motor_time_constant_range: tuple[float, float]  # s
    inertia_scale_range: tuple[float, float]  # 1
    com_offset_max: float  # m
    cos_min: float
    min_lost_thrust: float  # N
    min_lost_fraction: float
    confirm_time: float  # s
    from_stage: int

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            raise ConfigError(f"rotor_failure.enabled must be true or false, got {self.enabled!r}")
        if self.from_stage not in (1, 2, 3, 4, 5):
            raise ConfigError(f"rotor_failure.from_stage must be 1..5, got {self.from_stage!r}")
        checks = (
            ("observer_gain", self.observer_gain, 0.0, 500.0),
            ("cos_min", self.cos_min, 0.0, 1.0),
            ("com_offset_max", self.com_offset_max, -1e-12, 0.1),
            ("min_lost_thrust", self.min_lost_thrust, 0.0, 100.0),
            ("min_lost_fraction", self.min_lost_fraction, 0.0, 1.0),
            ("confirm_time", self.confirm_time, 0.0, 1.0),
        )
        for name, v, lo, hi in checks:
            if not (isinstance(v, (int, float)) and lo < v <= hi):
                raise ConfigError(f"rotor_failure.{name} must be in ({lo}, {hi}], got {v!r}")
        for name, lo_max, hi_max in (
            ("motor_time_constant_range", 1.0, 1.0),
            ("inertia_scale_range", 1.0, 10.0),
        ):
            r = getattr(self, name)
            if not (len(r) == 2 and 0.0 < r[0] <= r[1] and r[0] <= lo_max and r[1] <= hi_max):
                raise ConfigError(f"rotor_failure.{name} must be [low, high] with 0 < low <= high, got {r!r}")


def rotor_health_params(p: RotorHealthParams, vehicle) -> np.ndarray:
    """The parameter vector (layout ``RP_*``) from the settings and the stack's vehicle belief."""
    pp = np.zeros(RP_SIZE)
    pp[RP_ON], pp[RP_K] = float(p.enabled), p.observer_gain
    pp[RP_A], pp[RP_KAPPA] = math.sqrt(2.0) / 2.0 * vehicle.arm_length, vehicle.kappa
    pp[RP_J : RP_J + 3] = np.asarray(vehicle.inertia, dtype=float)
    pp[RP_TAU : RP_TAU + 2] = p.motor_time_constant_range
    pp[RP_J_SCALE : RP_J_SCALE + 2] = p.inertia_scale_range
    pp[RP_COM_MAX] = p.com_offset_max
    pp[RP_COS_MIN], pp[RP_MIN_LOST], pp[RP_MIN_FRACTION], pp[RP_CONFIRM] = (
        p.cos_min,
        p.min_lost_thrust,
        p.min_lost_fraction,
        p.confirm_time,
    )
    pp[RP_FROM_STAGE] = p.from_stage
    return pp


def new_rotor_health_state() -> np.ndarray:
    st = np.zeros(R_SIZE)
    st[R_SUSPECT], st[R_FAILED] = -1.0, -1.0
    st[R_T_SUSPECT], st[R_T_FAILED], st[R_LOST] = math.nan, math.nan, math.nan
    return st


@njit(cache=True)
def rotor_health_update(st, pp, t, dt, stage, wx, wy, wz, eta, cmd):
    """One IMU sample at ``t``, ``dt`` after the last: the supervisor's ``stage`` (below
    ``RP_FROM_STAGE``, and after a gap, the observers restart), body rates ω (rad/s,
    bias-corrected), η, the rotor commands in effect since the last sample ``cmd`` (N, 4).
    Returns True on the sample that detects a failed rotor (``R_FAILED``)."""
    if pp[RP_ON] == 0.0 or st[R_FAILED] >= 0.0:
        return False
    first = st[R_INIT] == 0.0
    restart = first or stage < pp[RP_FROM_STAGE] or not (dt > 0.0 and dt < 0.05)
    a, kap, K = pp[RP_A], pp[RP_KAPPA], pp[RP_K]
    # no arrays on the 500 Hz path: bit i of `unfit` is set once rotor i fails to fit at a
    # corner, and R_LOST_NOW holds each rotor's loss summed over the corners until the end
    unfit = 0
    for i in range(4):
        st[R_LOST_NOW + i] = 0.0
    # the loss a centre-of-mass offset of the allowed size could fake: its torque is the
    # offset times the collective, at most com_max Σ f; a rotor's loss ΔT gives l ΔT
    l_arm = math.sqrt(2.0) * a
    f_sum = max(
        st[R_F] + st[R_F + 1] + st[R_F + 2] + st[R_F + 3],
        st[R_F + 4] + st[R_F + 5] + st[R_F + 6] + st[R_F + 7],
    )
    lost_floor = pp[RP_MIN_LOST] + pp[RP_COM_MAX] * eta * f_sum / l_arm
    for m in range(2):  # the torque (7) of the rotors' thrusts through each motor lag
        # the thrusts follow from power-on (an observer restarting mid-manoeuvre needs the
        # rotors' lag behind their commands, not the commands)
        k_lag = 1.0 if first else (1.0 - math.exp(-dt / pp[RP_TAU + m]) if dt > 0.0 else 0.0)
        tx = ty = tz = 0.0
        for i in range(4):
            o = R_F + 4 * m + i
            f = st[o] + k_lag * (cmd[i] - st[o])
            st[o] = f
            tx += SX[i] * f
            ty += SY[i] * f
            tz += SZ[i] * f
        tx, ty, tz = eta * a * tx, eta * a * ty, eta * kap * tz
        for j in range(2):  # each corner's momentum observer: r = K (J ω − ∫ (τ − ω × J ω + r))
            js = pp[RP_J_SCALE + j]
            hx, hy, hz = js * pp[RP_J] * wx, js * pp[RP_J + 1] * wy, js * pp[RP_J + 2] * wz  # J ω
            o = 3 * (2 * m + j)
            if restart:
                st[R_I + o], st[R_I + o + 1], st[R_I + o + 2] = hx, hy, hz
                st[R_R + o], st[R_R + o + 1], st[R_R + o + 2] = 0.0, 0.0, 0.0
                continue
            cx, cy, cz = wy * hz - wz * hy, wz * hx - wx * hz, wx * hy - wy * hx
            st[R_I + o] += dt * (tx - cx + st[R_R + o])
            st[R_I + o + 1] += dt * (ty - cy + st[R_R + o + 1])
            st[R_I + o + 2] += dt * (tz - cz + st[R_R + o + 2])
            rx, ry = K * (hx - st[R_I + o]), K * (hy - st[R_I + o + 1])
            st[R_R + o], st[R_R + o + 1], st[R_R + o + 2] = rx, ry, K * (hz - st[R_I + o + 2])
            n = math.sqrt(rx * rx + ry * ry)
            for i in range(4):  # the loss of rotor i that gives this residual, if it fits
                p = -(rx * SX[i] + ry * SY[i])  # |(SX, SY)| = √2
                lost = p / (2.0 * a)
                f_hi = eta * max(st[R_F + i], st[R_F + 4 + i])
                fits = (
                    n > 0.0
                    and p >= pp[RP_COS_MIN] * math.sqrt(2.0) * n
                    and lost >= lost_floor
                    and lost <= f_hi + lost_floor
                )
                if not fits:
                    unfit |= 1 << i
                st[R_LOST_NOW + i] += lost
    st[R_INIT] = 1.0
    best, best_lost = -1, 0.0
    for i in range(4):
        # the mean over the corners: the loss at the believed inertia and a middle lag
        lost = 0.0 if restart else 0.25 * st[R_LOST_NOW + i]
        f_lo = eta * min(st[R_F + i], st[R_F + 4 + i])
        ok = (
            not restart and not (unfit >> i) & 1 and lost >= lost_floor and lost >= pp[RP_MIN_FRACTION] * f_lo
        )
        st[R_LOST_NOW + i] = lost if ok else 0.0
        if ok and lost > best_lost:
            best, best_lost = i, lost
    if best < 0:
        st[R_SUSPECT], st[R_T_SUSPECT] = -1.0, math.nan
        return False
    if st[R_SUSPECT] != best:
        st[R_SUSPECT], st[R_T_SUSPECT] = float(best), t
    if t - st[R_T_SUSPECT] >= pp[RP_CONFIRM]:
        st[R_FAILED], st[R_T_FAILED], st[R_LOST] = float(best), t, best_lost
        return True
    return False
