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
  rest (stricter gate ``rest_omega_max``/``rest_acc_tolerance``), subtracted before (22).
- ``outlier_angle``: once initialised, a gated sample with β above it is not used (a shaken
  IMU passes the norm gate on wild directions); ``outlier_reinit_samples`` such samples in a
  row re-level the estimate with k = 1, so a truly wrong estimate is still corrected.

The 500 Hz path works on Python floats (no numpy temporaries); no Euler angles anywhere.
Bad input never raises: a sample with a non-finite gyro is skipped (counted), a non-finite
accelerometer only skips the correction (counted), a non-increasing time stamp is skipped
(counted), a gap longer than ``dt_max`` is integrated but counted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ...config import ConfigError, check_nonnegative, check_positive, check_range
from ...messages import ImuSample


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
    rest_omega_max: float  # rad/s, rest gate for the bias estimate (raw |ω̃|)
    rest_acc_tolerance: float  # m/s², rest gate for the bias estimate (| |ã| − g |)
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
        check_positive("rest_omega_max", self.rest_omega_max)
        check_positive("rest_acc_tolerance", self.rest_acc_tolerance)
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
    n_samples: int
    n_corrections: int
    n_skipped_nonfinite_gyro: int
    n_skipped_nonfinite_acc: int
    n_skipped_time: int
    n_gaps: int
    n_outliers: int
    n_relevelled: int
    in_flight: bool = False


def _correction_axis_angle(
    ex: float, ey: float, ez: float, ax: float, ay: float, az: float
) -> tuple[float, float, float, float]:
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


class AttitudeEstimator:
    """Quaternion attitude estimate q_WB from gyro and accelerometer, (22)–(26)."""

    __slots__ = (
        "params",
        "_qw",
        "_qx",
        "_qy",
        "_qz",
        "_initialized",
        "_t_last",
        "_wx",
        "_wy",
        "_wz",
        "_bx",
        "_by",
        "_bz",
        "_tau",
        "_fax",
        "_fay",
        "_faz",
        "_lp_started",
        "_consecutive_outliers",
        "n_samples",
        "n_corrections",
        "n_skipped_nonfinite_gyro",
        "n_skipped_nonfinite_acc",
        "n_skipped_time",
        "n_gaps",
        "n_outliers",
        "n_relevelled",
        "last_corrected",
        "in_flight",
    )

    def __init__(self, params: AttitudeParams) -> None:
        self.params = params
        # time constant 1/(2π f_c) of the accelerometer low-pass, 0 when off
        self._tau = 0.0 if params.acc_lowpass_hz == 0.0 else 1.0 / (2.0 * math.pi * params.acc_lowpass_hz)
        self.reset()

    def reset(self) -> None:
        self._qw, self._qx, self._qy, self._qz = 1.0, 0.0, 0.0, 0.0
        self._initialized = False
        self._t_last = math.nan
        self._wx = self._wy = self._wz = 0.0
        self._bx = self._by = self._bz = 0.0
        self._fax = self._fay = self._faz = 0.0
        self._lp_started = False
        self._consecutive_outliers = 0
        self.n_samples = 0
        self.n_corrections = 0
        self.n_skipped_nonfinite_gyro = 0
        self.n_skipped_nonfinite_acc = 0
        self.n_skipped_time = 0
        self.n_gaps = 0
        self.n_outliers = 0  # gated samples rejected because β > outlier_angle
        self.n_relevelled = 0  # full corrections after outlier_reinit_samples outliers in a row
        self.last_corrected = False  # whether the last update applied (23)–(26)
        # Set by the stack at launch. In free flight the specific force is thrust plus rotor
        # drag, not -g: a drifting vehicle's drag reads as tilt and passes the gate, so the
        # correction gain drops to k_corr_flight (beyond the paper; see estimation.yaml).
        self.in_flight = False

    # ------------------------------------------------------------------ read-outs
    @property
    def q_WB(self) -> np.ndarray:
        """Unit quaternion [w, x, y, z], body → world (heading arbitrary, unobservable)."""
        return np.array([self._qw, self._qx, self._qy, self._qz])

    @property
    def initialized(self) -> bool:
        """True once the gravity direction was found (first gated accelerometer sample)."""
        return self._initialized

    @property
    def omega_B(self) -> np.ndarray:
        """Last accepted gyro sample minus the bias estimate, rad/s."""
        return np.array([self._wx - self._bx, self._wy - self._by, self._wz - self._bz])

    @property
    def bias_B(self) -> np.ndarray:
        return np.array([self._bx, self._by, self._bz])

    def tilt(self) -> float:
        """Angle between e_z^B and e_z^W in rad (0 level, π upside down)."""
        ez_z = 1.0 - 2.0 * (self._qx * self._qx + self._qy * self._qy)
        return math.acos(max(-1.0, min(1.0, ez_z)))

    # ------------------------------------------------------------------ update
    def update_imu(self, sample: ImuSample) -> None:
        """Predict with the gyro (22); correct with the accelerometer (23)–(26) when gated."""
        self.update(sample.t, *sample.gyro_B.tolist(), *sample.acc_B.tolist())

    def update(self, t: float, gx: float, gy: float, gz: float, ax: float, ay: float, az: float) -> None:
        """Same as ``update_imu`` on plain floats (the replay's and the benchmark's path)."""
        p = self.params
        self.last_corrected = False
        if not math.isfinite(gx + gy + gz):
            self.n_skipped_nonfinite_gyro += 1
            return
        t_last = self._t_last
        dt = 0.0
        if t_last == t_last:  # not NaN: a previous sample exists
            dt = t - t_last
            if not dt > 0.0:  # also catches NaN t
                self.n_skipped_time += 1
                return
            if dt > p.dt_max:
                self.n_gaps += 1
            bx, by, bz = self._bx, self._by, self._bz
            if p.gyro_interval_mean:
                wx = 0.5 * (gx + self._wx) - bx
                wy = 0.5 * (gy + self._wy) - by
                wz = 0.5 * (gz + self._wz) - bz
            else:
                wx, wy, wz = gx - bx, gy - by, gz - bz
            wn = math.sqrt(wx * wx + wy * wy + wz * wz)
            if wn > 0.0:  # (22); at |ω| = 0 the prediction keeps q
                half = 0.5 * wn * dt
                c = math.cos(half)
                s = math.sin(half) / wn
                dx, dy, dz = wx * s, wy * s, wz * s
                qw, qx, qy, qz = self._qw, self._qx, self._qy, self._qz
                nw = qw * c - qx * dx - qy * dy - qz * dz  # q ⊗ [c, d]
                nx = qw * dx + qx * c + qy * dz - qz * dy
                ny = qw * dy - qx * dz + qy * c + qz * dx
                nz = qw * dz + qx * dy - qy * dx + qz * c
                inv = 1.0 / math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
                self._qw, self._qx, self._qy, self._qz = nw * inv, nx * inv, ny * inv, nz * inv
        elif not t == t:
            self.n_skipped_time += 1
            return
        self._t_last = t
        self._wx, self._wy, self._wz = gx, gy, gz
        self.n_samples += 1

        if not math.isfinite(ax + ay + az):
            self.n_skipped_nonfinite_acc += 1
            return
        if self._tau > 0.0:  # first-order low-pass of the accelerometer (vibration)
            if self._lp_started:
                alpha = dt / (self._tau + dt)
                self._fax += alpha * (ax - self._fax)
                self._fay += alpha * (ay - self._fay)
                self._faz += alpha * (az - self._faz)
            else:
                self._fax, self._fay, self._faz = ax, ay, az
                self._lp_started = True
            ax, ay, az = self._fax, self._fay, self._faz
        an = math.sqrt(ax * ax + ay * ay + az * az)
        acc_err = abs(an - p.g)
        if p.bias_gain > 0.0 and acc_err < p.rest_acc_tolerance:
            if gx * gx + gy * gy + gz * gz < p.rest_omega_max * p.rest_omega_max:
                k = p.bias_gain
                self._bx += k * (gx - self._bx)
                self._by += k * (gy - self._by)
                self._bz += k * (gz - self._bz)
        # gate of Sec. II-E on the current (bias-corrected) rate and the accelerometer norm
        cx, cy, cz = gx - self._bx, gy - self._by, gz - self._bz
        if acc_err >= p.acc_tolerance or cx * cx + cy * cy + cz * cz >= p.omega_max * p.omega_max:
            return
        if not self._correct(ax / an, ay / an, az / an):
            return
        self._initialized = True
        self.last_corrected = True
        self.n_corrections += 1

    def _correct(self, ax: float, ay: float, az: float) -> bool:
        """(23)–(26) towards the unit vector â; False if the sample was rejected as an outlier."""
        qw, qx, qy, qz = self._qw, self._qx, self._qy, self._qz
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
        p = self.params
        if not self._initialized:
            k = 1.0  # the first gated sample gives the gravity direction
        elif beta > p.outlier_angle:
            # a shaken IMU passes the norm gate on a wild direction; a real attitude error
            # shows on every gated sample, so enough of them in a row re-level the estimate
            self._consecutive_outliers += 1
            self.n_outliers += 1
            # Not in flight: there a sustained offset is thrust tilted to brake or drag, not
            # gravity (a 21 deg braking tilt re-levelled the estimate in outdoor throw 0).
            if self._consecutive_outliers < p.outlier_reinit_samples or self.in_flight:
                return False
            k = 1.0
            self.n_relevelled += 1
            self._consecutive_outliers = 0
        else:
            k = p.k_corr_flight if self.in_flight else p.k_corr
            self._consecutive_outliers = 0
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
        self._qw, self._qx, self._qy, self._qz = nw * inv, nx * inv, ny * inv, nz * inv
        return True

    # ------------------------------------------------------------------ state
    def get_state(self) -> AttitudeState:
        return AttitudeState(
            q_WB=(self._qw, self._qx, self._qy, self._qz),
            initialized=self._initialized,
            t_last=self._t_last,
            omega_last_B=(self._wx, self._wy, self._wz),
            bias_B=(self._bx, self._by, self._bz),
            acc_filtered_B=(self._fax, self._fay, self._faz),
            lowpass_started=self._lp_started,
            consecutive_outliers=self._consecutive_outliers,
            n_samples=self.n_samples,
            n_corrections=self.n_corrections,
            n_skipped_nonfinite_gyro=self.n_skipped_nonfinite_gyro,
            n_skipped_nonfinite_acc=self.n_skipped_nonfinite_acc,
            n_skipped_time=self.n_skipped_time,
            n_gaps=self.n_gaps,
            n_outliers=self.n_outliers,
            n_relevelled=self.n_relevelled,
            in_flight=self.in_flight,
        )

    def set_state(self, s: AttitudeState) -> None:
        self._qw, self._qx, self._qy, self._qz = (float(v) for v in s.q_WB)
        self._initialized = bool(s.initialized)
        self._t_last = float(s.t_last)
        self._wx, self._wy, self._wz = (float(v) for v in s.omega_last_B)
        self._bx, self._by, self._bz = (float(v) for v in s.bias_B)
        self._fax, self._fay, self._faz = (float(v) for v in s.acc_filtered_B)
        self._lp_started = bool(s.lowpass_started)
        self._consecutive_outliers = s.consecutive_outliers
        self.n_samples = s.n_samples
        self.n_corrections = s.n_corrections
        self.n_skipped_nonfinite_gyro = s.n_skipped_nonfinite_gyro
        self.n_skipped_nonfinite_acc = s.n_skipped_nonfinite_acc
        self.n_skipped_time = s.n_skipped_time
        self.n_gaps = s.n_gaps
        self.n_outliers = s.n_outliers
        self.n_relevelled = s.n_relevelled
        self.in_flight = bool(s.in_flight)
