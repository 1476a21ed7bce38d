"""IMU attitude estimator of Sec. II-E, equations (22)–(26).

Prediction (22): zero-order quaternion integration of the gyro over Δt, i.e. the rate is
held constant over the step, which makes the step exact for a constant rate:

    q_pred = (I₄ cos(|ω|Δt/2) + 2/|ω| Λ(ω) sin(|ω|Δt/2)) q = q ⊗ [cos(|ω|Δt/2), ω/|ω| sin(|ω|Δt/2)]

(Λ(ω) q = ½ q ⊗ [0, ω] for body rates, see ``geometry.q_dot``). At |ω| = 0 the estimate is
kept constant, as the paper says. By default the rate held over [t_{k-1}, t_k] is the mean
of the two gyro samples bounding the step (``gyro_interval_mean``), since each sample is the
rate at its own time stamp; with it off the current sample is used, as written in (22).

Correction (23)–(26): the world z axis seen in body coordinates, ê = q_pred⁻¹ ⊙ e_z^W
(the paper's ê_{z,pred}^B), is rotated towards the measured specific force ã by a fraction
k_corr of the angle β between them, about the body axis h = ã × ê / |ã × ê|, as the
right-multiplied q_corr. It runs only when the vehicle is nearly still:
|ω| < omega_max and | |ã| − g | < acc_tolerance. The first sample that passes the gate
initialises the gravity direction (a full correction, k = 1), so the estimate is globally
valid from any initial attitude, upside down included; before it ``initialized`` is False.

Beyond the paper, each switchable in params/estimation.yaml (``analysis.replay.
paper_attitude_params`` turns all three off), chosen on the real logs of data/real:
- ``acc_lowpass_hz``: a first-order low-pass of ã before the gate and the correction. Raw
  samples with motor vibration (5–7 m/s² per axis) pass the norm gate on biased directions
  (hover in LOG00231: 19° tilt RMSE without it, 1.3° with it); the paper's PX4FMU read a
  low-passed MPU-6000.
- ``bias_gain``: a gyro bias estimate, low-passed from the raw gyro while the vehicle is at
  rest, subtracted before (22). ``rest_gate`` says what "at rest" means: ``raw`` tests the raw
  rate, |ω̃| < ``rest_omega_max``, which a switch-on bias above that gate never passes;
  ``steady`` tests that the rate and the specific force are steady: each raw rate within
  ``rest_omega_max`` of its own low-pass (time constant ``rest_tau``), that low-pass below
  ``rest_bias_max`` (a plausible bias), the low-passed accelerometer's norm within the
  correction's ``acc_tolerance`` of g (an uncalibrated accelerometer reads 9.81 ± 0.35 at rest),
  and its low-passes over ``rest_tau_fast`` and ``rest_tau`` within ``rest_acc_steadiness`` of
  each other, for ``rest_samples`` samples in a row. The first such rest sets the bias to the
  rate's low-pass at once. A slow rotation that tilts the vehicle moves the specific force and
  fails the gate; a slow turn about the vertical passes and is learned as a yaw bias, which
  does not tilt the estimate.
- ``bias_gain_motion``: the bias also learned while handled, from the corrections themselves
  (Mahony's integral term): each gated correction before launch moves the bias by
  −``bias_gain_motion`` β h, since a steady tilt drift about h is a rate error along h. It
  needs no rest, so it works where vibration (idling motors) shuts the steady gate; in flight
  it is off, because there rotor drag and thrust tilt ã away from gravity. Each axis is kept
  within ``rest_bias_max``.
- ``outlier_angle``: once initialised, a gated sample with β above it is not used (a shaken
  IMU passes the norm gate on wild directions); ``outlier_reinit_samples`` such samples in a
  row re-level the estimate with k = 1, so a truly wrong estimate is still corrected.

The update is one compiled kernel (``attitude_update``, numba, no fast-math) on a state
vector (layout ``A_*``), so that the stack's compiled tick runs the same code; the class is
its Python face. No Euler angles anywhere.
Bad input never raises: a sample with a non-finite gyro is skipped (counted), a non-finite
accelerometer only skips the correction (counted), a non-increasing time stamp is skipped
(counted), a gap longer than ``dt_max`` is integrated but counted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ...config import ConfigError, check_nonnegative, check_positive, check_range
from ...messages import ImuSample
from ...statevec import slot, slots


@dataclass(frozen=True, slots=True)
class AttitudeParams:
    """Gains and gates of (22)–(26). Defaults and sources: params/estimation.yaml."""

    k_corr: float  # 1, fraction k_corr of the angle β corrected per gated sample, (25); < 1
    k_corr_flight: float  # 1, the same once launched (``in_flight``); = k_corr is the paper's filter
    omega_max: float  # rad/s, correct only when |ω| below this (paper: 0.5)
    acc_tolerance: float  # m/s², correct only when | |ã| − g | below this (paper: 1.0)
    g: float  # m/s², gravitational acceleration (paper: 9.81)
    gyro_interval_mean: bool  # hold the mean of the two bounding gyro samples over Δt in (22)
    dt_max: float  # s, steps longer than this are counted as gaps (still integrated)
    bias_gain: float  # 1, per-sample low-pass gain of the rest gyro-bias estimate; 0 = off (paper)
    bias_gain_motion: float  # rad/s per rad: bias step −gain·β·h per gated correction before launch; 0 = off
    rest_omega_max: float  # rad/s, rest gate for the bias estimate (raw |ω̃|)
    rest_acc_tolerance: float  # m/s², rest gate for the bias estimate (| |ã| − g |)
    rest_gate: str  # "raw": |ω̃| < rest_omega_max; "steady": the rate and specific force steady (module doc)
    rest_tau: float  # s, time constant of the slow low-passes of the steady gate
    rest_tau_fast: float  # s, time constant of the accelerometer's faster low-pass in the steady gate
    rest_bias_max: float  # rad/s, steady gate: the rate's low-pass below this (largest plausible bias)
    rest_acc_steadiness: float  # m/s², steady gate: the low-passed ã within this of its slow low-pass
    rest_samples: int  # steady gate: consecutive steady samples before the bias is learned
    acc_lowpass_hz: float  # Hz, first-order low-pass of ã before the gate and (23)–(26); 0 = off
    outlier_angle: float  # rad, a gated sample with β above this is an outlier (π = never)
    outlier_reinit_samples: int  # consecutive outliers after which the estimate is re-levelled (k = 1)

    def __post_init__(self) -> None:
        check_range("k_corr", self.k_corr, 0.0, 1.0)
        if self.k_corr >= 1.0:
            raise ConfigError(f"k_corr must be < 1 (paper, (25)), got {self.k_corr!r}")
        check_range("k_corr_flight", self.k_corr_flight, 0.0, self.k_corr)
        check_positive("omega_max", self.omega_max)
        check_positive("acc_tolerance", self.acc_tolerance)
        check_positive("g", self.g)
        check_positive("dt_max", self.dt_max)
        check_range("bias_gain", self.bias_gain, 0.0, 1.0)
        check_range("bias_gain_motion", self.bias_gain_motion, 0.0, 0.1)
        check_positive("rest_omega_max", self.rest_omega_max)
        check_positive("rest_acc_tolerance", self.rest_acc_tolerance)
        if self.rest_gate not in ("raw", "steady"):
            raise ConfigError(f"rest_gate must be 'raw' or 'steady', got {self.rest_gate!r}")
        check_positive("rest_tau", self.rest_tau)
        check_range("rest_tau_fast", self.rest_tau_fast, 0.0, self.rest_tau)
        check_positive("rest_bias_max", self.rest_bias_max)
        check_positive("rest_acc_steadiness", self.rest_acc_steadiness)
        if self.rest_samples < 1:
            raise ConfigError(f"rest_samples must be >= 1, got {self.rest_samples}")
        check_nonnegative("acc_lowpass_hz", self.acc_lowpass_hz)
        check_range("outlier_angle", self.outlier_angle, 0.0, math.pi)
        if self.outlier_reinit_samples < 1:
            raise ConfigError(f"outlier_reinit_samples must be >= 1, got {self.outlier_reinit_samples}")


@dataclass(frozen=True, slots=True)
class AttitudeState:
    """Everything the estimator remembers; ``set_state(get_state())`` resumes bit for bit."""

    q_WB: tuple[float, float, float, float]
    initialized: bool
    t_last: float  # s, time of the last accepted sample (NaN before the first)
    omega_last_B: tuple[float, float, float]  # rad/s, last accepted raw gyro sample
    bias_B: tuple[float, float, float]  # rad/s, gyro bias estimate (zeros if off)
    acc_filtered_B: tuple[float, float, float]  # m/s², low-passed accelerometer
    lowpass_started: bool
    consecutive_outliers: int
    rest_omega_lp_B: tuple[float, float, float]  # rad/s, slow low-pass of the raw gyro (steady gate)
    rest_acc_lp_B: tuple[float, float, float]  # m/s², slow low-pass of the low-passed accelerometer
    rest_acc_fast_lp_B: tuple[float, float, float]  # m/s², its faster low-pass (rest_tau_fast)
    rest_started: bool  # the slow low-passes have their first sample
    rest_count: int  # consecutive steady samples
    rest_seen: bool  # a steady rest has set the bias
    n_samples: int
    n_corrections: int
    n_skipped_nonfinite_gyro: int
    n_skipped_nonfinite_acc: int
    n_skipped_time: int
    n_gaps: int
    n_outliers: int
    n_relevelled: int
    in_flight: bool = False


@njit(cache=True)
def _correction_axis_angle(ex, ey, ez, ax, ay, az):
    """(23)–(24): angle β and unit axis h = â × ê / |â × ê| that turn ê onto â.

    ê and â are unit vectors in body coordinates. When they are parallel the axis is
    arbitrary: β = 0 returns no rotation, β = π (antipodal) a perpendicular axis.
    """
    hx = ay * ez - az * ey
    hy = az * ex - ax * ez
    hz = ax * ey - ay * ex
    s = math.sqrt(hx * hx + hy * hy + hz * hz)  # sin β
    c = ex * ax + ey * ay + ez * az  # cos β, (23)
    beta = math.atan2(s, c)  # = arccos(c), precise near 0 and π
    if s < 1e-12:
        if c > 0.0:
            return 0.0, 1.0, 0.0, 0.0
        # antipodal: any axis perpendicular to ê will do; take ê × e_x, or ê × e_y when
        # ê is close to e_x
        if abs(ex) < 0.9:
            hx, hy, hz = 0.0, ez, -ey
        else:
            hx, hy, hz = -ez, 0.0, ex
        s = math.sqrt(hx * hx + hy * hy + hz * hz)
        return math.pi, hx / s, hy / s, hz / s
    return beta, hx / s, hy / s, hz / s


# Layout of the state vector (floats; flags 0/1, counters exact up to 2^53).
(
    A_Q,  # 4: q_WB [w, x, y, z]
    A_INIT,  # gravity direction found
    A_T_LAST,  # s, last accepted sample (NaN before the first)
    A_W,  # 3: rad/s, last accepted raw gyro sample
    A_B,  # 3: rad/s, gyro bias estimate
    A_FA,  # 3: m/s², low-passed accelerometer
    A_LP_STARTED,
    A_CONSECUTIVE_OUTLIERS,
    A_LAST_CORRECTED,  # the last update applied (23)–(26)
    A_IN_FLIGHT,  # set by the stack at launch (k_corr_flight)
    A_RW,  # 3: rad/s, slow low-pass of the raw gyro (steady rest gate)
    A_RA,  # 3: m/s², slow low-pass of the low-passed accelerometer (steady rest gate)
    A_RF,  # 3: m/s², its faster low-pass (rest_tau_fast)
    A_REST_STARTED,  # the slow low-passes have their first sample
    A_REST_COUNT,  # consecutive steady samples
    A_REST_SEEN,  # a steady rest has set the bias
    A_N,  # 8 counters, in the order of _COUNTERS
    A_SIZE,
) = slots(
    "attitude state",
    q=4,
    init=1,
    t_last=1,
    w=3,
    b=3,
    fa=3,
    lp_started=1,
    consecutive_outliers=1,
    last_corrected=1,
    in_flight=1,
    rest_w=3,
    rest_a=3,
    rest_a_fast=3,
    rest_started=1,
    rest_count=1,
    rest_seen=1,
    n=8,
)
_COUNTERS = (
    "n_samples",
    "n_corrections",
    "n_skipped_nonfinite_gyro",
    "n_skipped_nonfinite_acc",
    "n_skipped_time",
    "n_gaps",
    "n_outliers",
    "n_relevelled",
)
N_SAMPLES, N_CORRECTIONS, N_SKIP_GYRO, N_SKIP_ACC, N_SKIP_TIME, N_GAPS, N_OUTLIERS, N_RELEVELLED = range(
    A_N, A_N + 8
)

# Layout of the parameter vector (``attitude_param_vector``).
P_K_CORR, P_K_CORR_FLIGHT, P_OMEGA_MAX, P_ACC_TOL, P_G, P_MEAN, P_DT_MAX = range(7)
P_BIAS_GAIN, P_REST_OMEGA, P_REST_ACC, P_TAU, P_OUTLIER_ANGLE, P_OUTLIER_N = range(7, 13)
P_REST_STEADY, P_REST_TAU, P_REST_BIAS_MAX, P_REST_N, P_REST_ACC_STEADY, P_REST_TAU_FAST = range(13, 19)
P_BIAS_MOTION = 19
P_SIZE = 20


def attitude_param_vector(p: AttitudeParams) -> np.ndarray:
    """The parameters as the kernel reads them; the low-pass is its time constant 1/(2π f_c), 0 = off."""
    tau = 0.0 if p.acc_lowpass_hz == 0.0 else 1.0 / (2.0 * math.pi * p.acc_lowpass_hz)
    return np.array(
        [
            p.k_corr,
            p.k_corr_flight,
            p.omega_max,
            p.acc_tolerance,
            p.g,
            float(p.gyro_interval_mean),
            p.dt_max,
            p.bias_gain,
            p.rest_omega_max,
            p.rest_acc_tolerance,
            tau,
            p.outlier_angle,
            float(p.outlier_reinit_samples),
            float(p.rest_gate == "steady"),
            p.rest_tau,
            p.rest_bias_max,
            float(p.rest_samples),
            p.rest_acc_steadiness,
            p.rest_tau_fast,
            p.bias_gain_motion,
        ]
    )


def new_attitude_state() -> np.ndarray:
    """The state at power-on: identity attitude, not initialised, no samples."""
    st = np.zeros(A_SIZE)
    st[A_Q] = 1.0
    st[A_T_LAST] = math.nan
    return st


@njit(cache=True)
def attitude_update(st, pp, t, gx, gy, gz, ax, ay, az):
    """Predict with the gyro (22); correct with the accelerometer (23)–(26) when gated (module doc)."""
    st[A_LAST_CORRECTED] = 0.0
    if not math.isfinite(gx + gy + gz):
        st[N_SKIP_GYRO] += 1.0
        return
    t_last = st[A_T_LAST]
    dt = 0.0
    if t_last == t_last:  # not NaN: a previous sample exists
        dt = t - t_last
        if not dt > 0.0:  # also catches NaN t
            st[N_SKIP_TIME] += 1.0
            return
        if dt > pp[P_DT_MAX]:
            st[N_GAPS] += 1.0
        bx, by, bz = st[A_B], st[A_B + 1], st[A_B + 2]
        if pp[P_MEAN] != 0.0:
            wx = 0.5 * (gx + st[A_W]) - bx
            wy = 0.5 * (gy + st[A_W + 1]) - by
            wz = 0.5 * (gz + st[A_W + 2]) - bz
        else:
            wx, wy, wz = gx - bx, gy - by, gz - bz
        wn = math.sqrt(wx * wx + wy * wy + wz * wz)
        if wn > 0.0:  # (22); at |ω| = 0 the prediction keeps q
            half = 0.5 * wn * dt
            c = math.cos(half)
            s = math.sin(half) / wn
            dx, dy, dz = wx * s, wy * s, wz * s
            qw, qx, qy, qz = st[A_Q], st[A_Q + 1], st[A_Q + 2], st[A_Q + 3]
            nw = qw * c - qx * dx - qy * dy - qz * dz  # q ⊗ [c, d]
            nx = qw * dx + qx * c + qy * dz - qz * dy
            ny = qw * dy - qx * dz + qy * c + qz * dx
            nz = qw * dz + qx * dy - qy * dx + qz * c
            inv = 1.0 / math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
            st[A_Q], st[A_Q + 1], st[A_Q + 2], st[A_Q + 3] = nw * inv, nx * inv, ny * inv, nz * inv
    elif not t == t:
        st[N_SKIP_TIME] += 1.0
        return
    st[A_T_LAST] = t
    st[A_W], st[A_W + 1], st[A_W + 2] = gx, gy, gz
    st[N_SAMPLES] += 1.0

    if not math.isfinite(ax + ay + az):
        st[N_SKIP_ACC] += 1.0
        return
    tau = pp[P_TAU]
    if tau > 0.0:  # first-order low-pass of the accelerometer (vibration)
        if st[A_LP_STARTED] != 0.0:
            alpha = dt / (tau + dt)
            st[A_FA] += alpha * (ax - st[A_FA])
            st[A_FA + 1] += alpha * (ay - st[A_FA + 1])
            st[A_FA + 2] += alpha * (az - st[A_FA + 2])
        else:
            st[A_FA], st[A_FA + 1], st[A_FA + 2] = ax, ay, az
            st[A_LP_STARTED] = 1.0
        ax, ay, az = st[A_FA], st[A_FA + 1], st[A_FA + 2]
    an = math.sqrt(ax * ax + ay * ay + az * az)
    acc_err = abs(an - pp[P_G])
    k = pp[P_BIAS_GAIN]
    if k > 0.0:
        if pp[P_REST_STEADY] != 0.0:
            _learn_bias_steady(st, pp, dt, gx, gy, gz, ax, ay, az, acc_err)
        elif acc_err < pp[P_REST_ACC] and gx * gx + gy * gy + gz * gz < pp[P_REST_OMEGA] * pp[P_REST_OMEGA]:
            st[A_B] += k * (gx - st[A_B])
            st[A_B + 1] += k * (gy - st[A_B + 1])
            st[A_B + 2] += k * (gz - st[A_B + 2])
    # gate of Sec. II-E on the current (bias-corrected) rate and the accelerometer norm
    cx, cy, cz = gx - st[A_B], gy - st[A_B + 1], gz - st[A_B + 2]
    if acc_err >= pp[P_ACC_TOL] or cx * cx + cy * cy + cz * cz >= pp[P_OMEGA_MAX] * pp[P_OMEGA_MAX]:
        return
    if not _correct(st, pp, ax / an, ay / an, az / an):
        return
    st[A_INIT] = 1.0
    st[A_LAST_CORRECTED] = 1.0
    st[N_CORRECTIONS] += 1.0


@njit(cache=True)
def _learn_bias_steady(st, pp, dt, gx, gy, gz, ax, ay, az, acc_err):
    """The bias estimate under the steady rest gate (module doc); ã is the low-passed sample."""
    if st[A_REST_STARTED] == 0.0:  # the first sample starts the slow low-passes
        st[A_RW], st[A_RW + 1], st[A_RW + 2] = gx, gy, gz
        st[A_RA], st[A_RA + 1], st[A_RA + 2] = ax, ay, az
        st[A_RF], st[A_RF + 1], st[A_RF + 2] = ax, ay, az
        st[A_REST_STARTED] = 1.0
    else:
        alpha = dt / (pp[P_REST_TAU] + dt)
        st[A_RW] += alpha * (gx - st[A_RW])
        st[A_RW + 1] += alpha * (gy - st[A_RW + 1])
        st[A_RW + 2] += alpha * (gz - st[A_RW + 2])
        st[A_RA] += alpha * (ax - st[A_RA])
        st[A_RA + 1] += alpha * (ay - st[A_RA + 1])
        st[A_RA + 2] += alpha * (az - st[A_RA + 2])
        beta = dt / (pp[P_REST_TAU_FAST] + dt)
        st[A_RF] += beta * (ax - st[A_RF])
        st[A_RF + 1] += beta * (ay - st[A_RF + 1])
        st[A_RF + 2] += beta * (az - st[A_RF + 2])
    wx, wy, wz = st[A_RW], st[A_RW + 1], st[A_RW + 2]
    dx, dy, dz = gx - wx, gy - wy, gz - wz
    ex, ey, ez = st[A_RF] - st[A_RA], st[A_RF + 1] - st[A_RA + 1], st[A_RF + 2] - st[A_RA + 2]
    w_tol, a_tol, b_max, a_steady = (
        pp[P_REST_OMEGA],
        pp[P_ACC_TOL],
        pp[P_REST_BIAS_MAX],
        pp[P_REST_ACC_STEADY],
    )
    steady = (
        acc_err < a_tol
        and abs(dx) < w_tol
        and abs(dy) < w_tol
        and abs(dz) < w_tol
        and wx * wx + wy * wy + wz * wz < b_max * b_max
        and ex * ex + ey * ey + ez * ez < a_steady * a_steady
    )
    if not steady:
        st[A_REST_COUNT] = 0.0
        return
    st[A_REST_COUNT] += 1.0
    if st[A_REST_COUNT] < pp[P_REST_N]:
        return
    if st[A_REST_SEEN] == 0.0:  # the first rest: the rate's mean is the bias
        st[A_B], st[A_B + 1], st[A_B + 2] = wx, wy, wz
        st[A_REST_SEEN] = 1.0
        return
    k = pp[P_BIAS_GAIN]
    st[A_B] += k * (gx - st[A_B])
    st[A_B + 1] += k * (gy - st[A_B + 1])
    st[A_B + 2] += k * (gz - st[A_B + 2])


@njit(cache=True)
def _correct(st, pp, ax, ay, az):
    """(23)–(26) towards the unit vector â; False if the sample was rejected as an outlier."""
    qw, qx, qy, qz = st[A_Q], st[A_Q + 1], st[A_Q + 2], st[A_Q + 3]
    # ê = q_pred⁻¹ ⊙ e_z^W: the third row of R_WB
    ex = 2.0 * (qx * qz - qw * qy)
    ey = 2.0 * (qy * qz + qw * qx)
    ez = 1.0 - 2.0 * (qx * qx + qy * qy)
    # (23), (24) inline (the hot path); parallel vectors go to the helper
    hx = ay * ez - az * ey
    hy = az * ex - ax * ez
    hz = ax * ey - ay * ex
    sb = math.sqrt(hx * hx + hy * hy + hz * hz)  # sin β
    if sb < 1e-12:
        beta, hx, hy, hz = _correction_axis_angle(ex, ey, ez, ax, ay, az)
    else:
        beta = math.atan2(sb, ex * ax + ey * ay + ez * az)
        inv_s = 1.0 / sb
        hx, hy, hz = hx * inv_s, hy * inv_s, hz * inv_s
    in_flight = st[A_IN_FLIGHT] != 0.0
    if st[A_INIT] == 0.0:
        k = 1.0  # the first gated sample gives the gravity direction
    elif beta > pp[P_OUTLIER_ANGLE]:
        # a shaken IMU passes the norm gate on a wild direction; a real attitude error
        # shows on every gated sample, so enough of them in a row re-level the estimate
        st[A_CONSECUTIVE_OUTLIERS] += 1.0
        st[N_OUTLIERS] += 1.0
        # Not in flight: there a sustained offset is thrust tilted to brake or drag, not
        # gravity (a 21 deg braking tilt re-levelled the estimate in outdoor throw 0).
        if st[A_CONSECUTIVE_OUTLIERS] < pp[P_OUTLIER_N] or in_flight:
            return False
        k = 1.0
        st[N_RELEVELLED] += 1.0
        st[A_CONSECUTIVE_OUTLIERS] = 0.0
    else:
        k = pp[P_K_CORR_FLIGHT] if in_flight else pp[P_K_CORR]
        st[A_CONSECUTIVE_OUTLIERS] = 0.0
        ki = pp[P_BIAS_MOTION]
        if ki > 0.0 and not in_flight:  # the integral term: a tilt drift about h is a rate error along h
            b_max, step = pp[P_REST_BIAS_MAX], ki * beta
            st[A_B] = min(max(st[A_B] - step * hx, -b_max), b_max)
            st[A_B + 1] = min(max(st[A_B + 1] - step * hy, -b_max), b_max)
            st[A_B + 2] = min(max(st[A_B + 2] - step * hz, -b_max), b_max)
    if beta == 0.0:
        return True
    half = 0.5 * k * beta
    c = math.cos(half)  # (25)
    s = math.sin(half)
    dx, dy, dz = hx * s, hy * s, hz * s
    nw = qw * c - qx * dx - qy * dy - qz * dz  # (26) q = q_pred ⊗ q_corr
    nx = qw * dx + qx * c + qy * dz - qz * dy
    ny = qw * dy - qx * dz + qy * c + qz * dx
    nz = qw * dz + qx * dy - qy * dx + qz * c
    inv = 1.0 / math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
    st[A_Q], st[A_Q + 1], st[A_Q + 2], st[A_Q + 3] = nw * inv, nx * inv, ny * inv, nz * inv
    return True


class AttitudeEstimator:
    """Quaternion attitude estimate q_WB from gyro and accelerometer, (22)–(26).

    The state is the float vector ``st`` (layout ``A_*``), updated in place by the compiled
    ``attitude_update``; the attributes below read it."""

    __slots__ = ("params", "pp", "st")

    def __init__(self, params: AttitudeParams) -> None:
        self.params = params
        self.pp = attitude_param_vector(params)
        self.st = new_attitude_state()

    def reset(self) -> None:
        self.st[:] = new_attitude_state()

    n_samples = slot(N_SAMPLES, int)
    n_corrections = slot(N_CORRECTIONS, int)
    n_skipped_nonfinite_gyro = slot(N_SKIP_GYRO, int)
    n_skipped_nonfinite_acc = slot(N_SKIP_ACC, int)
    n_skipped_time = slot(N_SKIP_TIME, int)
    n_gaps = slot(N_GAPS, int)
    n_outliers = slot(N_OUTLIERS, int)  # gated samples rejected because β > outlier_angle
    n_relevelled = slot(N_RELEVELLED, int)  # full corrections after outlier_reinit_samples outliers in a row

    last_corrected = slot(A_LAST_CORRECTED, bool, "Whether the last update applied (23)–(26).")
    in_flight = slot(
        A_IN_FLIGHT,
        bool,
        """Set by the stack at launch. In free flight the specific force is thrust plus rotor
        drag, not -g: a drifting vehicle's drag reads as tilt and passes the gate, so the
        correction gain drops to k_corr_flight (beyond the paper; see estimation.yaml).""",
    )

    # ------------------------------------------------------------------ read-outs
    @property
    def q_WB(self) -> np.ndarray:
        """Unit quaternion [w, x, y, z], body → world (heading arbitrary, unobservable)."""
        return self.st[A_Q : A_Q + 4].copy()

    def q_tuple(self) -> tuple[float, float, float, float]:
        """``q_WB`` as 4 floats (cheaper on the 500 Hz paths)."""
        st = self.st
        return (float(st[A_Q]), float(st[A_Q + 1]), float(st[A_Q + 2]), float(st[A_Q + 3]))

    @property
    def initialized(self) -> bool:
        """True once the gravity direction was found (first gated accelerometer sample)."""
        return bool(self.st[A_INIT])

    @property
    def omega_B(self) -> np.ndarray:
        """Last accepted gyro sample minus the bias estimate, rad/s."""
        return self.st[A_W : A_W + 3] - self.st[A_B : A_B + 3]

    @property
    def bias_B(self) -> np.ndarray:
        return self.st[A_B : A_B + 3].copy()

    def tilt(self) -> float:
        """Angle between e_z^B and e_z^W in rad (0 level, π upside down)."""
        qx, qy = self.st[A_Q + 1], self.st[A_Q + 2]
        ez_z = 1.0 - 2.0 * (qx * qx + qy * qy)
        return math.acos(max(-1.0, min(1.0, ez_z)))

    # ------------------------------------------------------------------ update
    def update_imu(self, sample: ImuSample) -> None:
        """Predict with the gyro (22); correct with the accelerometer (23)–(26) when gated."""
        self.update(sample.t, *sample.gyro_B.tolist(), *sample.acc_B.tolist())

    def update(self, t: float, gx: float, gy: float, gz: float, ax: float, ay: float, az: float) -> None:
        """Same as ``update_imu`` on plain floats (the replay's and the benchmark's path)."""
        attitude_update(
            self.st, self.pp, float(t), float(gx), float(gy), float(gz), float(ax), float(ay), float(az)
        )

    # ------------------------------------------------------------------ state
    def get_state(self) -> AttitudeState:
        st = self.st
        c = {name: int(st[A_N + i]) for i, name in enumerate(_COUNTERS)}
        return AttitudeState(
            q_WB=tuple(st[A_Q : A_Q + 4].tolist()),
            initialized=bool(st[A_INIT]),
            t_last=float(st[A_T_LAST]),
            omega_last_B=tuple(st[A_W : A_W + 3].tolist()),
            bias_B=tuple(st[A_B : A_B + 3].tolist()),
            acc_filtered_B=tuple(st[A_FA : A_FA + 3].tolist()),
            lowpass_started=bool(st[A_LP_STARTED]),
            consecutive_outliers=int(st[A_CONSECUTIVE_OUTLIERS]),
            rest_omega_lp_B=tuple(st[A_RW : A_RW + 3].tolist()),
            rest_acc_lp_B=tuple(st[A_RA : A_RA + 3].tolist()),
            rest_acc_fast_lp_B=tuple(st[A_RF : A_RF + 3].tolist()),
            rest_started=bool(st[A_REST_STARTED]),
            rest_count=int(st[A_REST_COUNT]),
            rest_seen=bool(st[A_REST_SEEN]),
            in_flight=bool(st[A_IN_FLIGHT]),
            **c,
        )

    def set_state(self, s: AttitudeState) -> None:
        st = self.st
        st[A_Q : A_Q + 4] = [float(v) for v in s.q_WB]
        st[A_INIT] = float(bool(s.initialized))
        st[A_T_LAST] = float(s.t_last)
        st[A_W : A_W + 3] = [float(v) for v in s.omega_last_B]
        st[A_B : A_B + 3] = [float(v) for v in s.bias_B]
        st[A_FA : A_FA + 3] = [float(v) for v in s.acc_filtered_B]
        st[A_LP_STARTED] = float(bool(s.lowpass_started))
        st[A_CONSECUTIVE_OUTLIERS] = float(s.consecutive_outliers)
        st[A_IN_FLIGHT] = float(bool(s.in_flight))
        st[A_RW : A_RW + 3] = [float(v) for v in s.rest_omega_lp_B]
        st[A_RA : A_RA + 3] = [float(v) for v in s.rest_acc_lp_B]
        st[A_RF : A_RF + 3] = [float(v) for v in s.rest_acc_fast_lp_B]
        st[A_REST_STARTED] = float(bool(s.rest_started))
        st[A_REST_COUNT] = float(s.rest_count)
        st[A_REST_SEEN] = float(bool(s.rest_seen))
        for i, name in enumerate(_COUNTERS):
            st[A_N + i] = float(getattr(s, name))
