"""Visual-inertial EKF: IMU propagation, VO pose and range height updates (issue 4).

The paper fuses the unscaled pose of SVO with the IMU in MSF [16] (Sec. IV-A) and uses the
fused position, velocity and attitude in stages 4-5 (Sec. III-B). This module is an
error-state (indirect) EKF in that spirit (Weiss et al., ICRA 2012; Lynen et al., IROS 2013),
written here from the equations, not from MSF's code.

Nominal state (what the filter reports)
    p_W, v_W     m, m/s     body position and velocity in the world W (z up, ground at z = 0)
    q_WB         [w,x,y,z]  body attitude
    b_g, b_a     rad/s, m/s²  gyro and accelerometer biases (measured = true + bias + noise)
    λ            VO units/m  visual scale
    q_WV, p_WV   [w,x,y,z], m  the VO frame V in W: its rotation and its origin (metric)

Error state (22): δp, δv, δθ (local: q_WB = q̂ ⊗ Exp(δθ)), δb_g, δb_a, δλ, δφ (local:
q_WV = q̂_WV ⊗ Exp(δφ)), δp_WV.

Measurement models (the convention chosen here; MSF differs only in where λ multiplies)
    VO position   p_V = λ · R_WVᵀ (p_W + R_WB p_BS − p_WV)        (VO units)
    VO rotation   q_V = q_WV⁻¹ ⊗ q_WB ⊗ q_BS                      (q_VS)
    range height  z̃ = d · cos(tilt) = p_W,z                        (flat ground at z = 0)
So λ converts metres into VO units, and p_WV is where the VO origin lies in the world. S is
the frame whose pose the VO reports, fixed in the body (``sensor_position_B``,
``sensor_rotation_BS``). The front-end (``onboard.vision.frontend``) already reports the body
pose (S = B, V = body frame at the session's first keyframe, p_V metric at initialisation), so
the defaults are zero and identity and λ starts at 1; a camera-pose VO would set the camera
extrinsics here instead. A new VO ``session`` (the front-end re-initialised: a new V and a new
scale) re-aligns the filter automatically (``realign``), keeping p, v, q and the biases.

Gauge. Yaw and horizontal position of the world are arbitrary: the world is pinned to the VO
frame at initialisation (tiny initial std of the yaw of q_WV and of p_WV,xy); z is pinned by
the range sensor and gravity pins roll and pitch. The heading of the body relative to the VO
frame, the scale, the biases and the tilt of V are then observable from motion.

Timing and delay. The nominal state is propagated at every IMU sample (pure float maths, the
500 Hz path) and kept, with the raw sample, in a ring buffer. The covariance is propagated
lazily (as MSF does), only up to the time of the next measurement, merging
``covariance_steps`` IMU samples into one step. A VO measurement time-stamped t_m (capture
time, arriving tens of ms later) is applied at the buffered state nearest t_m; the corrected
state is then re-propagated through the buffered IMU samples to now. Range samples wait in a
queue for ``fusion_lag`` (longer than the camera latency) so that all updates are applied in
time order; a VO measurement older than that (late) is applied at the covariance time with
its position extrapolated back by v·Δt, and counted.

Gating and divergence. Each update is gated by the Mahalanobis distance of its innovation
against a chi-square quantile. ``diverged`` (sticky until ``initialize``/``realign``) is set,
with a ``DivergenceReason``, on a non-finite state or covariance, a position or velocity std
above its bound, too many rejected VO measurements in a row, the scale leaving its bounds, or
no accepted VO measurement for ``vision_timeout``.

Bad input never raises: a non-finite or non-monotonic IMU sample, a non-finite or
feature-poor VO measurement and an invalid range reading are dropped, counted and logged in
``events``.
"""

from __future__ import annotations

import copy
import enum
import logging
import math
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, Sequence

import numpy as np

from quadrecover import geometry as geo
from quadrecover.config import PARAMS_DIR, ConfigError, check_finite, check_nonnegative, check_positive, check_range, from_mapping, load_yaml
from quadrecover.messages import ImuSample, RangeSample
from quadrecover.vehicle import G

log = logging.getLogger(__name__)

N_ERR = 22  # error-state dimension
# error-state slices
IP, IV, ITH, IBG, IBA, ILAM, IPHI, IPWV = (
    slice(0, 3),
    slice(3, 6),
    slice(6, 9),
    slice(9, 12),
    slice(12, 15),
    15,
    slice(16, 19),
    slice(19, 22),
)


# ---------------------------------------------------------------------------------------
# Parameters
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class VioParams:
    """Noise, gates and thresholds of the EKF; units and sources in ``params/vio.yaml``."""

    gyro_noise_density: float  # rad/s/√Hz
    acc_noise_density: float  # m/s²/√Hz
    gyro_bias_random_walk: float  # rad/s²/√Hz
    acc_bias_random_walk: float  # m/s³/√Hz
    scale_random_walk: float  # 1/√s, relative
    alignment_rotation_random_walk: float  # rad/√s
    alignment_position_random_walk: float  # m/√s
    vision_position_std: float  # m (metric)
    vision_rotation_std: float  # rad
    range_std: float  # m
    init_position_xy_std: float  # m
    init_height_std: float  # m
    init_velocity_xy_std: float  # m/s
    init_velocity_z_std: float  # m/s
    init_tilt_std: float  # rad
    init_yaw_std: float  # rad
    init_gyro_bias_std: float  # rad/s
    init_acc_bias_std: float  # m/s²
    init_scale_rel_std: float  # 1
    init_alignment_tilt_std: float  # rad
    init_alignment_yaw_std: float  # rad
    init_alignment_position_std: float  # m
    sensor_position_B: tuple[float, float, float]  # m, p_BS
    sensor_rotation_BS: tuple[float, float, float, float]  # [w, x, y, z], q_BS
    gate_chi2_position: float  # 1
    gate_chi2_pose: float  # 1
    gate_chi2_range: float  # 1
    min_features: int  # 1
    range_min: float  # m
    range_max: float  # m
    range_max_tilt: float  # rad
    range_min_period: float  # s
    buffer_length: int  # 1
    covariance_steps: int  # 1
    fusion_lag: float  # s
    max_imu_dt: float  # s
    max_rejected_in_row: int  # 1
    max_position_std: float  # m
    max_velocity_std: float  # m/s
    vision_timeout: float  # s
    scale_ratio_bound: float  # 1
    ready_velocity_std: float  # m/s
    auto_realign: bool  # re-align on a new VO session

    def __post_init__(self) -> None:
        for name in (
            "gyro_noise_density", "acc_noise_density", "vision_position_std", "vision_rotation_std",
            "range_std", "init_position_xy_std", "init_height_std", "init_velocity_xy_std",
            "init_velocity_z_std", "init_tilt_std", "init_yaw_std", "init_scale_rel_std",
            "init_alignment_tilt_std", "init_alignment_yaw_std", "init_alignment_position_std",
            "gate_chi2_position", "gate_chi2_pose", "gate_chi2_range", "range_min", "range_max",
            "fusion_lag", "max_imu_dt", "max_position_std", "max_velocity_std", "vision_timeout",
            "ready_velocity_std",
        ):
            check_positive(name, getattr(self, name))
        for name in (
            "gyro_bias_random_walk", "acc_bias_random_walk", "scale_random_walk",
            "alignment_rotation_random_walk", "alignment_position_random_walk",
            "init_gyro_bias_std", "init_acc_bias_std", "range_min_period",
        ):
            check_nonnegative(name, getattr(self, name))
        check_range("range_max_tilt", self.range_max_tilt, 0.0, math.pi / 2)
        if self.range_max <= self.range_min:
            raise ConfigError(f"range_max must be > range_min, got {self.range_max} <= {self.range_min}")
        if len(self.sensor_position_B) != 3:
            raise ConfigError(f"sensor_position_B must have 3 entries, got {self.sensor_position_B!r}")
        if len(self.sensor_rotation_BS) != 4:
            raise ConfigError(f"sensor_rotation_BS must have 4 entries, got {self.sensor_rotation_BS!r}")
        for v in self.sensor_position_B + self.sensor_rotation_BS:
            check_finite("sensor extrinsics", v)
        n = math.sqrt(sum(v * v for v in self.sensor_rotation_BS))
        if abs(n - 1.0) > 1e-6:
            raise ConfigError(f"sensor_rotation_BS must be a unit quaternion, norm {n}")
        check_range("min_features", self.min_features, 0, 1_000_000)
        check_range("buffer_length", self.buffer_length, 16, 1_000_000)
        check_range("covariance_steps", self.covariance_steps, 1, 1000)
        check_range("max_rejected_in_row", self.max_rejected_in_row, 1, 1_000_000)
        check_range("scale_ratio_bound", self.scale_ratio_bound, 1.0 + 1e-9, 1e9)
        # the initial covariance must not trip the divergence bounds by itself
        if max(self.init_position_xy_std, self.init_height_std) >= self.max_position_std:
            raise ConfigError("max_position_std must exceed the initial position std")
        if max(self.init_velocity_xy_std, self.init_velocity_z_std) >= self.max_velocity_std:
            raise ConfigError("max_velocity_std must exceed the initial velocity std")


def load_vio_params(path: str | Path | None = None) -> VioParams:
    """``VioParams`` from the ``vio`` section of ``path`` (default ``params/vio.yaml``)."""
    data = load_yaml(path if path is not None else PARAMS_DIR / "vio.yaml")
    if "vio" not in data:
        raise ConfigError("missing section vio")
    return from_mapping(VioParams, data["vio"], "vio")


# ---------------------------------------------------------------------------------------
# Messages and outcomes
# ---------------------------------------------------------------------------------------


class VisualMeasurementLike(Protocol):
    """What the EKF reads from a VO measurement (``onboard.vision.frontend.VisualMeasurement``)."""

    t: float  # s, capture (mid-exposure) time of the image
    p_V: np.ndarray  # VO units (metres at the session's initialisation), S origin in V, shape (3,)
    q_V: np.ndarray | None  # [w,x,y,z] q_VS, S attitude in V, or None (position-only back-end)
    n_features: int  # features used for the pose; fewer than min_features: dropped
    quality: float  # in [0, 1], tracking quality of the front-end (it filters on it; not used here)
    # optional: ``session`` (int), incremented by the front-end at every (re-)initialisation


class DivergenceReason(enum.Enum):
    """Why the fused estimate must not be used any more."""

    NON_FINITE = "the state or covariance became NaN or infinite"
    COVARIANCE = "a position or velocity std exceeded its bound"
    REJECTED_INNOVATIONS = "too many VO measurements in a row failed the innovation gate"
    SCALE_BOUNDS = "the visual scale left its admissible range"
    VISION_TIMEOUT = "no VO measurement was accepted for too long"


@dataclass(frozen=True, slots=True)
class VioEvent:
    t: float  # s
    kind: str  # e.g. "imu_dropped", "vision_rejected", "diverged"
    detail: str


@dataclass(slots=True)
class VioCounters:
    imu: int = 0  # samples propagated
    imu_dropped: int = 0  # non-finite or non-monotonic samples
    imu_gaps: int = 0  # gaps longer than max_imu_dt
    vision_accepted: int = 0
    vision_rejected: int = 0  # failed the gate
    vision_dropped: int = 0  # non-finite, too few features, not ready, older than the buffer
    vision_late: int = 0  # older than the covariance time (applied approximately)
    range_accepted: int = 0
    range_rejected: int = 0  # failed the gate
    range_dropped: int = 0  # invalid, out of range, too tilted, decimated away


# ---------------------------------------------------------------------------------------
# Pure laws
# ---------------------------------------------------------------------------------------


def propagate_nominal(row: tuple, t1: float, g1: tuple, a1: tuple, b_g: tuple, b_a: tuple) -> tuple:
    """One IMU step of the nominal state, trapezoidal in the measured rates and forces.

    ``row`` is ``(t, px, py, pz, vx, vy, vz, qw, qx, qy, qz, gx, gy, gz, ax, ay, az, awx, awy,
    awz)``: time, p_W, v_W, q_WB, the raw IMU sample at t and the world acceleration a_W at t.
    Returns the row at ``t1`` for the raw sample ``g1`` (rad/s), ``a1`` (m/s²). Floats only.
    """
    (t0, px, py, pz, vx, vy, vz, qw, qx, qy, qz, g0x, g0y, g0z, _, _, _, aw0x, aw0y, aw0z) = row
    dt = t1 - t0
    # (22) zeroth-order quaternion integration with the mean bias-corrected rate
    wx = (0.5 * (g0x + g1[0]) - b_g[0]) * dt
    wy = (0.5 * (g0y + g1[1]) - b_g[1]) * dt
    wz = (0.5 * (g0z + g1[2]) - b_g[2]) * dt
    ang = math.sqrt(wx * wx + wy * wy + wz * wz)
    if ang < 1e-12:
        dw, s = 1.0, 0.5
    else:
        dw, s = math.cos(0.5 * ang), math.sin(0.5 * ang) / ang
    dx, dy, dz = wx * s, wy * s, wz * s
    nw = qw * dw - qx * dx - qy * dy - qz * dz
    nx = qw * dx + qx * dw + qy * dz - qz * dy
    ny = qw * dy - qx * dz + qy * dw + qz * dx
    nz = qw * dz + qx * dy - qy * dx + qz * dw
    n = 1.0 / math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
    nw, nx, ny, nz = nw * n, nx * n, ny * n, nz * n
    aw1x, aw1y, aw1z = _world_acc(nw, nx, ny, nz, a1[0] - b_a[0], a1[1] - b_a[1], a1[2] - b_a[2])
    # (1) ṗ = v, v̇ = R (ã − b_a) + g, trapezoidal
    nvx = vx + 0.5 * (aw0x + aw1x) * dt
    nvy = vy + 0.5 * (aw0y + aw1y) * dt
    nvz = vz + 0.5 * (aw0z + aw1z) * dt
    return (
        t1,
        px + 0.5 * (vx + nvx) * dt, py + 0.5 * (vy + nvy) * dt, pz + 0.5 * (vz + nvz) * dt,
        nvx, nvy, nvz,
        nw, nx, ny, nz,
        g1[0], g1[1], g1[2], a1[0], a1[1], a1[2],
        aw1x, aw1y, aw1z,
    )


def _world_acc(w: float, x: float, y: float, z: float, ax: float, ay: float, az: float) -> tuple:
    """R(q) a + g for floats (specific force a in the body frame)."""
    tx = 2.0 * (y * az - z * ay)
    ty = 2.0 * (z * ax - x * az)
    tz = 2.0 * (x * ay - y * ax)
    return (
        ax + w * tx + (y * tz - z * ty),
        ay + w * ty + (z * tx - x * tz),
        az + w * tz + (x * ty - y * tx) - G,
    )


def vision_prediction(
    p_W: np.ndarray,
    q_WB: np.ndarray,
    scale: float,
    q_WV: np.ndarray,
    p_WV: np.ndarray,
    p_BS: np.ndarray,
    q_BS: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Predicted VO pose and its Jacobians on the 22-dim error state.

    Returns ``(p_V, q_VS, H_p (3, 22), H_q (3, 22))`` for the position model
    p_V = λ R_WVᵀ (p_W + R_WB p_BS − p_WV) and the rotation model q_VS = q_WV⁻¹ ⊗ q_WB ⊗ q_BS,
    whose residual is the local rotation vector Log(q̂_VC⁻¹ ⊗ q̃_VC).
    """
    R_WB = geo.q_to_rot(q_WB)
    R_WV = geo.q_to_rot(q_WV)
    R_VW = R_WV.T
    u = p_W + R_WB @ p_BS - p_WV
    w = R_VW @ u
    H_p = np.zeros((3, N_ERR))
    H_p[:, IP] = scale * R_VW
    H_p[:, ITH] = -scale * (R_VW @ R_WB @ geo.skew(p_BS))
    H_p[:, ILAM] = w
    H_p[:, IPHI] = scale * geo.skew(w)
    H_p[:, IPWV] = -scale * R_VW
    q_VS = geo.q_mul(geo.q_mul(geo.q_conj(q_WV), q_WB), q_BS)
    H_q = np.zeros((3, N_ERR))
    H_q[:, ITH] = geo.q_to_rot(q_BS).T  # R_SB
    H_q[:, IPHI] = -geo.q_to_rot(q_VS).T  # −R_CV
    return scale * w, q_VS, H_p, H_q


def tilt_cos(qw: float, qx: float, qy: float, qz: float) -> float:
    """cos of the angle between body z and world z, (q ⊙ e_z)·e_z."""
    return 1.0 - 2.0 * (qx * qx + qy * qy)


def kalman_update(
    P: np.ndarray, r: np.ndarray, H: np.ndarray, R: np.ndarray, chi2: float
) -> tuple[bool, float, np.ndarray | None, np.ndarray]:
    """Gated EKF update. Returns ``(accepted, d², δx or None, P⁺)`` (Joseph form).

    d² = rᵀ S⁻¹ r with S = H P Hᵀ + R; the update is rejected (P unchanged) when
    d² > ``chi2`` or S is singular.
    """
    PHt = P @ H.T
    S = H @ PHt + R
    try:
        S_inv_r = np.linalg.solve(S, r)
    except np.linalg.LinAlgError:
        return False, math.inf, None, P
    d2 = float(r @ S_inv_r)
    if not d2 <= chi2:  # also catches NaN
        return False, d2, None, P
    K = np.linalg.solve(S, PHt.T).T
    dx = K @ r
    IKH = np.eye(P.shape[0]) - K @ H
    P_new = IKH @ P @ IKH.T + K @ R @ K.T
    P_new = 0.5 * (P_new + P_new.T)
    return True, d2, dx, P_new


# ---------------------------------------------------------------------------------------
# The filter
# ---------------------------------------------------------------------------------------

_STATE_FIELDS = (
    "_initialized", "_converged", "_rows", "_seq", "_count", "_p_seq", "_P", "_b_g", "_b_a", "_scale",
    "_scale0", "_q_WV", "_p_WV", "_queue", "_last_imu", "_t_last_range", "_t_last_vision",
    "_rejected_in_row", "_session", "_diverged", "_reason", "_detail", "counters", "events", "_rows_since_P",
)


@dataclass(frozen=True, slots=True)
class VioSnapshot:
    """Whole filter state for replay/resume (``get_state``/``set_state``)."""

    fields: dict


class VisualInertialEkf:
    """Error-state EKF fusing IMU, VO pose (up to scale) and range height; see module doc.

    Typical use by the on-board stack::

        ekf = VisualInertialEkf(load_vio_params())
        ekf.update_imu(imu)            # every IMU sample, from power-up on
        ekf.update_range(rng)          # every range sample
        ekf.initialize(t, q_WB, z, z_dot, first_meas, scale)   # when VO initialised (stage 3)
        ekf.update_vision(meas)        # every VO measurement (capture time stamped)
        if ekf.ready: use ekf.p_W, ekf.v_W, ekf.q_WB
        if ekf.diverged: fall back (ekf.divergence_reason), later ekf.realign(meas, scale)
    """

    def __init__(self, params: VioParams | None = None) -> None:
        self.params = params if params is not None else load_vio_params()
        p = self.params
        self._p_BS = np.array(p.sensor_position_B, dtype=float)
        self._q_BS = geo.q_normalize(np.array(p.sensor_rotation_BS, dtype=float))
        self._N = p.buffer_length
        self._catchup_rows = self._N // 2
        # preallocated covariance-step matrices; only fixed blocks are rewritten
        self._F = np.eye(N_ERR)
        self._Q = np.zeros((N_ERR, N_ERR))
        self.reset()

    # -- life cycle ------------------------------------------------------------------

    def reset(self) -> None:
        """Forget everything: not initialised, not diverged, counters and events cleared."""
        self._initialized = False
        self._converged = False
        self._rows: list = [None] * self._N
        self._seq = -1  # sequence number of the newest row
        self._count = 0  # valid rows
        self._p_seq = -1  # row at which the covariance is valid
        self._rows_since_P = 0
        self._P = np.zeros((N_ERR, N_ERR))
        self._b_g = (0.0, 0.0, 0.0)
        self._b_a = (0.0, 0.0, 0.0)
        self._scale = 1.0
        self._scale0 = 1.0
        self._q_WV = geo.IDENTITY_Q.copy()
        self._p_WV = np.zeros(3)
        self._queue: list = []  # pending (t, kind, payload), kind "range"
        self._last_imu: tuple | None = None  # (t, gyro, acc) of the newest accepted sample
        self._t_last_range = -math.inf
        self._t_last_vision = -math.inf
        self._rejected_in_row = 0
        self._session: int | None = None
        self._diverged = False
        self._reason: DivergenceReason | None = None
        self._detail = ""
        self.counters = VioCounters()
        self.events: deque[VioEvent] = deque(maxlen=200)

    def initialize(
        self,
        t: float,
        q_WB: np.ndarray,
        z: float,
        z_dot: float,
        meas: VisualMeasurementLike,
        scale: float = 1.0,
        *,
        p_xy: Sequence[float] = (0.0, 0.0),
        v_xy: Sequence[float] = (0.0, 0.0),
        q_WV: np.ndarray | None = None,
        b_g: Sequence[float] | None = None,
        b_a: Sequence[float] | None = None,
    ) -> bool:
        """Start the filter at time ``t`` (stage 3, Sec. III-B: VO initialised with scale from height).

        ``q_WB`` from the IMU attitude estimator (22)-(26), ``z``, ``z_dot`` (m, m/s) from the
        height filter (27)-(28), ``meas`` the first VO measurement, ``scale`` λ in VO units per
        metre (e.g. VO depth of the ground over the tilt-compensated height). ``p_xy`` chooses
        the world origin, ``v_xy`` is a guess of the horizontal velocity (std
        ``init_velocity_xy_std``). The VO frame in the world: ``q_WV`` if given, else from the
        measured VO rotation (q_WV = q_WB ⊗ q_BS ⊗ q_V⁻¹), else V is taken as the S frame at
        ``t`` (q_WV = q_WB ⊗ q_BS; the front-end's V is the body at the session's first
        keyframe, so pass the attitude estimate of that time as ``q_WV`` when it is known). p_WV
        follows from the first measurement. Returns False (and stays uninitialised) on
        non-finite or unusable input.
        """
        prm = self.params
        q_WB = np.asarray(q_WB, dtype=float)
        vals = [t, z, z_dot, scale, *q_WB, *p_xy, *v_xy]
        if not all(math.isfinite(float(v)) for v in vals) or scale <= 0.0 or not self._meas_finite(meas):
            self._event(t, "init_refused", "non-finite input or non-positive scale")
            return False
        q_WB = geo.q_normalize(q_WB)
        source = "caller" if q_WV is not None else "VO rotation" if meas.q_V is not None else "attitude"
        if q_WV is not None:
            q_WV = geo.q_normalize(np.asarray(q_WV, dtype=float))
        elif meas.q_V is not None:
            q_WV = geo.q_normalize(geo.q_mul(geo.q_mul(q_WB, self._q_BS), geo.q_conj(np.asarray(meas.q_V, float))))
        else:
            q_WV = geo.q_normalize(geo.q_mul(q_WB, self._q_BS))
        p_W = np.array([float(p_xy[0]), float(p_xy[1]), float(z)])
        v_W = np.array([float(v_xy[0]), float(v_xy[1]), float(z_dot)])
        # S origin at the capture time of the measurement, extrapolated back by v·Δt
        p_S_W = p_W + geo.q_rotate(q_WB, self._p_BS) - v_W * (t - meas.t)
        p_WV = p_S_W - geo.q_rotate(q_WV, np.asarray(meas.p_V, float)) / scale

        last = self._last_imu
        g0, a0 = (last[1], last[2]) if last is not None else ((0.0, 0.0, 0.0), (0.0, 0.0, G))
        bg = tuple(float(v) for v in b_g) if b_g is not None else (0.0, 0.0, 0.0)
        ba = tuple(float(v) for v in b_a) if b_a is not None else (0.0, 0.0, 0.0)
        qw, qx, qy, qz = (float(v) for v in q_WB)
        aw = _world_acc(qw, qx, qy, qz, a0[0] - ba[0], a0[1] - ba[1], a0[2] - ba[2])
        row = (float(t), *(float(v) for v in p_W), *(float(v) for v in v_W), qw, qx, qy, qz, *g0, *a0, *aw)

        counters, events = self.counters, self.events
        self.reset()
        self.counters, self.events = counters, events  # keep the history across re-inits
        self._rows[0] = row
        self._seq = 0
        self._count = 1
        self._p_seq = 0
        self._b_g, self._b_a = bg, ba
        self._scale = self._scale0 = float(scale)
        self._q_WV = q_WV
        self._p_WV = p_WV
        self._last_imu = (float(t), g0, a0) if last is None else (max(float(t), last[0]), g0, a0)
        self._t_last_vision = float(t)
        self._session = getattr(meas, "session", None)
        self._P = self._initial_covariance(q_WB, q_WV, scale)
        self._initialized = True
        self._event(t, "initialized", f"scale {scale:.4g}, q_WV from {source}")
        return True

    def _initial_covariance(self, q_WB: np.ndarray, q_WV: np.ndarray, scale: float) -> np.ndarray:
        prm = self.params
        P = np.zeros((N_ERR, N_ERR))
        P[0, 0] = P[1, 1] = prm.init_position_xy_std**2
        P[2, 2] = prm.init_height_std**2
        P[3, 3] = P[4, 4] = prm.init_velocity_xy_std**2
        P[5, 5] = prm.init_velocity_z_std**2
        # attitude std given about world axes (tilt, yaw), expressed in the local (body) error
        R_WB = geo.q_to_rot(q_WB)
        D = np.diag([prm.init_tilt_std**2, prm.init_tilt_std**2, prm.init_yaw_std**2])
        P[ITH, ITH] = R_WB.T @ D @ R_WB
        P[IBG, IBG] = np.eye(3) * prm.init_gyro_bias_std**2
        P[IBA, IBA] = np.eye(3) * prm.init_acc_bias_std**2
        P[ILAM, ILAM] = (prm.init_scale_rel_std * scale) ** 2
        R_WV = geo.q_to_rot(q_WV)
        D = np.diag([prm.init_alignment_tilt_std**2, prm.init_alignment_tilt_std**2, prm.init_alignment_yaw_std**2])
        P[IPHI, IPHI] = R_WV.T @ D @ R_WV
        P[19, 19] = P[20, 20] = prm.init_alignment_position_std**2
        P[21, 21] = prm.init_height_std**2
        return P

    def realign(self, meas: VisualMeasurementLike, scale: float = 1.0, *, q_WV: np.ndarray | None = None) -> bool:
        """Re-initialise scale and VO alignment after the VO re-initialised, keeping p, v, q, biases.

        The current nominal IMU state continues (so a locked position stays meaningful); the
        covariance restarts from the initial one. Clears ``diverged``. Returns False if the
        filter was never initialised or its state is not finite.
        """
        if not self._initialized:
            return False
        row = self._rows[self._seq % self._N]
        if not all(math.isfinite(v) for v in row):
            return False
        return self.initialize(
            row[0], np.array(row[7:11]), row[3], row[6], meas, scale,
            p_xy=row[1:3], v_xy=row[4:6], q_WV=q_WV, b_g=self._b_g, b_a=self._b_a,
        )

    # -- sensor inputs ---------------------------------------------------------------

    def update_imu(self, sample: ImuSample) -> None:
        """Propagate the nominal state to the sample time (the 500 Hz path)."""
        t = sample.t
        try:
            g = sample.gyro_B.tolist()
            a = sample.acc_B.tolist()
            ok = len(g) == 3 and len(a) == 3 and math.isfinite(t) and math.isfinite(g[0] + g[1] + g[2] + a[0] + a[1] + a[2])
        except (AttributeError, TypeError, ValueError):
            ok = False
        last = self._last_imu
        if not ok or (last is not None and t <= last[0]):
            self.counters.imu_dropped += 1
            self._event(t, "imu_dropped", "non-finite sample" if not ok else "time not increasing")
            return
        self._last_imu = (t, g, a)
        if not self._initialized:
            return
        N = self._N
        row = self._rows[self._seq % N]
        if t - row[0] > self.params.max_imu_dt:
            self.counters.imu_gaps += 1
            self._event(t, "imu_gap", f"{t - row[0]:.3f} s without IMU")
        new = propagate_nominal(row, t, g, a, self._b_g, self._b_a)
        self._seq += 1
        self._rows[self._seq % N] = new
        if self._count < N:
            self._count += 1
        self.counters.imu += 1
        self._rows_since_P += 1
        if not math.isfinite(new[1] + new[2] + new[3] + new[4] + new[5] + new[6]):
            self._diverge(t, DivergenceReason.NON_FINITE, "nominal state after IMU propagation")
            return
        horizon = t - self.params.fusion_lag
        if self._queue and self._queue[0][0] <= horizon:
            self._fuse(horizon)
        elif self._rows_since_P >= self._catchup_rows:
            # no measurement for a while: keep the covariance inside the buffer
            k = self._row_at(horizon)
            if k > self._p_seq:
                self._propagate_cov(k)
                self._check_health(t)
        if not self._diverged and t - self._t_last_vision > self.params.vision_timeout:
            self._diverge(t, DivergenceReason.VISION_TIMEOUT, f"last accepted VO at {self._t_last_vision:.3f} s")

    def update_range(self, sample: RangeSample) -> None:
        """Queue a range reading for a height update (applied ``fusion_lag`` later, in time order)."""
        prm = self.params
        d = sample.distance
        if not self._initialized:
            return
        if not (math.isfinite(sample.t) and math.isfinite(d)) or not prm.range_min <= d <= prm.range_max:
            self.counters.range_dropped += 1
            return
        if sample.t - self._t_last_range < prm.range_min_period or sample.t < self._rows[self._p_seq % self._N][0]:
            self.counters.range_dropped += 1
            return
        self._t_last_range = sample.t
        self._queue.append((sample.t, "range", d))

    def update_vision(self, meas: VisualMeasurementLike) -> bool:
        """Apply a VO measurement at its capture time ``meas.t``; True if it was used.

        A measurement of a new front-end ``session`` re-aligns the filter (``realign`` with
        scale 1, the front-end being metric at initialisation) when ``auto_realign`` is set.
        """
        if not self._initialized:
            self.counters.vision_dropped += 1
            return False
        if not self._meas_finite(meas):
            self.counters.vision_dropped += 1
            t = getattr(meas, "t", math.nan)
            self._event(t if isinstance(t, (int, float)) else math.nan, "vision_dropped", "non-finite measurement")
            return False
        session = getattr(meas, "session", None)
        if session is not None and self._session is not None and session != self._session and self.params.auto_realign:
            old = self._session
            if self.realign(meas, 1.0):
                self._event(meas.t, "realigned", f"VO session {old} -> {session}")
                return True
            self.counters.vision_dropped += 1
            return False
        if self._diverged:
            self.counters.vision_dropped += 1
            return False
        if meas.n_features < self.params.min_features:
            self.counters.vision_dropped += 1
            self._event(meas.t, "vision_dropped", f"{meas.n_features} features")
            return False
        oldest = self._rows[(self._seq - self._count + 1) % self._N][0]
        if meas.t < oldest:
            self.counters.vision_dropped += 1
            self._event(meas.t, "vision_dropped", "older than the state buffer")
            return False
        before = self.counters.vision_accepted
        self._queue.append((meas.t, "vision", meas))
        self._queue.sort(key=lambda m: m[0])
        self._fuse(meas.t)
        return self.counters.vision_accepted > before

    # -- outputs ---------------------------------------------------------------------

    @property
    def initialized(self) -> bool:
        return self._initialized

    @property
    def converged(self) -> bool:
        """The velocity std fell below ``ready_velocity_std`` once since initialisation (latched)."""
        return self._converged

    @property
    def ready(self) -> bool:
        """Initialised, converged and not diverged: the estimate may be used for control."""
        return self._converged and not self._diverged

    @property
    def diverged(self) -> bool:
        return self._diverged

    @property
    def divergence_reason(self) -> DivergenceReason | None:
        return self._reason

    @property
    def divergence_detail(self) -> str:
        return self._detail

    def _newest(self) -> tuple:
        return self._rows[self._seq % self._N] if self._initialized else None

    @property
    def t(self) -> float:
        """s, time of the current estimate (newest IMU sample); NaN before initialisation."""
        r = self._newest()
        return r[0] if r is not None else math.nan

    @property
    def p_W(self) -> np.ndarray:
        r = self._newest()
        return np.array(r[1:4]) if r is not None else np.full(3, np.nan)

    @property
    def v_W(self) -> np.ndarray:
        r = self._newest()
        return np.array(r[4:7]) if r is not None else np.full(3, np.nan)

    @property
    def q_WB(self) -> np.ndarray:
        r = self._newest()
        return np.array(r[7:11]) if r is not None else np.full(4, np.nan)

    @property
    def omega_B(self) -> np.ndarray:
        """rad/s, bias-corrected body rate of the newest IMU sample."""
        if self._last_imu is None:
            return np.full(3, np.nan)
        g = self._last_imu[1]
        return np.array([g[0] - self._b_g[0], g[1] - self._b_g[1], g[2] - self._b_g[2]])

    def state_at(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """``(p_W, v_W, q_WB)`` of the buffered state nearest the past time ``t`` (None outside the buffer).

        After ``update_vision(meas)`` this is the posterior at the capture time ``meas.t``,
        the estimate a filter without latency would have had then.
        """
        if not self._initialized:
            return None
        oldest = self._rows[(self._seq - self._count + 1) % self._N][0]
        if not oldest <= t <= self._rows[self._seq % self._N][0] + 0.5 * self.params.max_imu_dt:
            return None
        r = self._rows[self._row_at(t) % self._N]
        return np.array(r[1:4]), np.array(r[4:7]), np.array(r[7:11])

    @property
    def b_g(self) -> np.ndarray:
        return np.array(self._b_g)

    @property
    def b_a(self) -> np.ndarray:
        return np.array(self._b_a)

    @property
    def scale(self) -> float:
        """VO units per metre (λ)."""
        return self._scale

    @property
    def q_WV(self) -> np.ndarray:
        return self._q_WV.copy()

    @property
    def p_WV(self) -> np.ndarray:
        return self._p_WV.copy()

    @property
    def covariance(self) -> np.ndarray:
        """22×22 error-state covariance at ``covariance_time`` (lags ``t`` by up to ``fusion_lag``)."""
        return self._P.copy()

    @property
    def covariance_time(self) -> float:
        return self._rows[self._p_seq % self._N][0] if self._initialized else math.nan

    @property
    def position_std(self) -> np.ndarray:
        return np.sqrt(np.maximum(np.diag(self._P)[IP], 0.0))

    @property
    def velocity_std(self) -> np.ndarray:
        return np.sqrt(np.maximum(np.diag(self._P)[IV], 0.0))

    def get_state(self) -> VioSnapshot:
        return VioSnapshot({name: copy.deepcopy(getattr(self, name)) for name in _STATE_FIELDS})

    def set_state(self, snapshot: VioSnapshot) -> None:
        for name in _STATE_FIELDS:
            setattr(self, name, copy.deepcopy(snapshot.fields[name]))

    # -- internals -------------------------------------------------------------------

    @staticmethod
    def _meas_finite(meas: VisualMeasurementLike) -> bool:
        try:
            p = np.asarray(meas.p_V, dtype=float)
            ok = math.isfinite(meas.t) and p.shape == (3,) and bool(np.all(np.isfinite(p)))
            if ok and meas.q_V is not None:
                q = np.asarray(meas.q_V, dtype=float)
                ok = q.shape == (4,) and bool(np.all(np.isfinite(q))) and float(q @ q) > 0.5
            return ok
        except (TypeError, ValueError, AttributeError):
            return False

    def _event(self, t: float, kind: str, detail: str) -> None:
        self.events.append(VioEvent(float(t), kind, detail))
        log.debug("vio %s at %.4f: %s", kind, t, detail)

    def _diverge(self, t: float, reason: DivergenceReason, detail: str) -> None:
        if self._diverged:
            return
        self._diverged = True
        self._reason = reason
        self._detail = detail
        self._event(t, "diverged", f"{reason.name}: {detail}")
        log.info("vio diverged at %.3f s: %s (%s)", t, reason.value, detail)

    def _row_at(self, t: float) -> int:
        """Sequence number of the buffered row nearest ``t`` (clamped to the buffer)."""
        N, rows = self._N, self._rows
        k = self._seq
        oldest = self._seq - self._count + 1
        while k > oldest and rows[k % N][0] > t:
            k -= 1
        if k < self._seq and rows[(k + 1) % N][0] - t < t - rows[k % N][0]:
            k += 1
        return k

    def _repropagate(self, k_from: int, k_to: int) -> None:
        """Recompute rows k_from+1 .. k_to from row k_from with the current biases."""
        N, rows, bg, ba = self._N, self._rows, self._b_g, self._b_a
        row = rows[k_from % N]
        for k in range(k_from + 1, k_to + 1):
            old = rows[k % N]
            row = propagate_nominal(row, old[0], old[11:14], old[14:17], bg, ba)
            rows[k % N] = row

    def _propagate_cov(self, k_to: int) -> None:
        """Propagate P from row ``_p_seq`` to row ``k_to`` in steps of ``covariance_steps`` samples."""
        prm = self.params
        N, rows = self._N, self._rows
        F, Q, P = self._F, self._Q, self._P
        k = self._p_seq
        bg, ba = self._b_g, self._b_a
        sg2, sa2 = prm.gyro_noise_density**2, prm.acc_noise_density**2
        sbg2, sba2 = prm.gyro_bias_random_walk**2, prm.acc_bias_random_walk**2
        sl2 = (prm.scale_random_walk * self._scale) ** 2
        sphi2, spwv2 = prm.alignment_rotation_random_walk**2, prm.alignment_position_random_walk**2
        I3 = np.eye(3)
        while k < k_to:
            j = min(k + prm.covariance_steps, k_to)
            r0 = rows[k % N]
            dt = rows[j % N][0] - r0[0]
            # mean bias-corrected rate and force over the step
            gx = gy = gz = ax = ay = az = 0.0
            for i in range(k + 1, j + 1):
                ri = rows[i % N]
                gx += ri[11]
                gy += ri[12]
                gz += ri[13]
                ax += ri[14]
                ay += ri[15]
                az += ri[16]
            m = 1.0 / (j - k)
            omega = np.array([gx * m - bg[0], gy * m - bg[1], gz * m - bg[2]])
            acc = np.array([ax * m - ba[0], ay * m - ba[1], az * m - ba[2]])
            R = geo.q_to_rot(np.array(r0[7:11]))
            RA = R @ geo.skew(acc)
            # error-state transition over dt (first order, exact rotation block)
            F[IP, IV] = I3 * dt
            F[IP, ITH] = -0.5 * dt * dt * RA
            F[IP, IBA] = -0.5 * dt * dt * R
            F[IV, ITH] = -dt * RA
            F[IV, IBA] = -dt * R
            F[ITH, ITH] = geo.q_to_rot(geo.q_exp(omega * dt)).T
            F[ITH, IBG] = -dt * I3
            # discrete process noise of the white accelerations and rates, and random walks
            Q[IP, IP] = I3 * (sa2 * dt**3 / 3.0)
            Q[IP, IV] = Q[IV, IP] = I3 * (sa2 * dt * dt / 2.0)
            Q[IV, IV] = I3 * (sa2 * dt)
            Q[ITH, ITH] = I3 * (sg2 * dt)
            Q[IBG, IBG] = I3 * (sbg2 * dt)
            Q[IBA, IBA] = I3 * (sba2 * dt)
            Q[ILAM, ILAM] = sl2 * dt
            Q[IPHI, IPHI] = I3 * (sphi2 * dt)
            Q[IPWV, IPWV] = I3 * (spwv2 * dt)
            P = F @ P @ F.T + Q
            k = j
        self._P = 0.5 * (P + P.T)
        self._p_seq = k_to
        self._rows_since_P = self._seq - k_to

    def _fuse(self, t_limit: float) -> None:
        """Apply queued measurements with time <= t_limit in time order, then re-propagate to now."""
        queue = self._queue
        n = 0
        while n < len(queue) and queue[n][0] <= t_limit:
            n += 1
        todo, self._queue = queue[:n], queue[n:]
        dirty = None  # rows after this one are stale
        for t_m, kind, payload in todo:
            if self._diverged and kind == "vision":
                self.counters.vision_dropped += 1
                continue
            k = self._row_at(t_m)
            late = 0.0
            if k < self._p_seq:
                late = self._rows[self._p_seq % self._N][0] - t_m
                k = self._p_seq
                if kind == "vision":
                    self.counters.vision_late += 1
            if dirty is not None and dirty < k:
                self._repropagate(dirty, k)
                dirty = k
            self._propagate_cov(k)
            changed = self._vision_update(k, payload, late) if kind == "vision" else self._range_update(k, payload)
            if changed:
                dirty = k if dirty is None else min(dirty, k)
            self._check_health(t_m)
        if dirty is not None and dirty < self._seq:
            self._repropagate(dirty, self._seq)

    def _vision_update(self, k: int, meas: VisualMeasurementLike, late: float) -> bool:
        prm = self.params
        row = self._rows[k % self._N]
        p_W = np.array(row[1:4])
        if late > 0.0:
            p_W = p_W - np.array(row[4:7]) * late
        q_WB = np.array(row[7:11])
        p_hat, q_hat, H_p, H_q = vision_prediction(p_W, q_WB, self._scale, self._q_WV, self._p_WV, self._p_BS, self._q_BS)
        sp = (self._scale * prm.vision_position_std) ** 2
        r_p = np.asarray(meas.p_V, dtype=float) - p_hat
        if meas.q_V is None:
            r, H, R, chi2 = r_p, H_p, np.eye(3) * sp, prm.gate_chi2_position
        else:
            q_meas = geo.q_normalize(np.asarray(meas.q_V, dtype=float))
            r_q = geo.q_log(geo.q_mul(geo.q_conj(q_hat), q_meas))
            r = np.concatenate([r_p, r_q])
            H = np.vstack([H_p, H_q])
            R = np.diag([sp, sp, sp] + [prm.vision_rotation_std**2] * 3)
            chi2 = prm.gate_chi2_pose
        accepted, d2, dx, P = kalman_update(self._P, r, H, R, chi2)
        if not accepted:
            self.counters.vision_rejected += 1
            self._rejected_in_row += 1
            self._event(meas.t, "vision_rejected", f"d2 {d2:.3g} > {chi2:.3g}")
            if self._rejected_in_row >= prm.max_rejected_in_row:
                self._diverge(meas.t, DivergenceReason.REJECTED_INNOVATIONS, f"{self._rejected_in_row} in a row")
            return False
        self._P = P
        self._inject(k, dx)
        self.counters.vision_accepted += 1
        self._rejected_in_row = 0
        self._t_last_vision = max(self._t_last_vision, meas.t)
        return True

    def _range_update(self, k: int, d: float) -> bool:
        prm = self.params
        row = self._rows[k % self._N]
        c = tilt_cos(row[7], row[8], row[9], row[10])
        if c < math.cos(prm.range_max_tilt):
            self.counters.range_dropped += 1
            return False
        z_meas = d * c  # tilt-compensated height (flat ground)
        H = np.zeros((1, N_ERR))
        H[0, 2] = 1.0
        R = np.array([[(prm.range_std * c) ** 2]])
        accepted, d2, dx, P = kalman_update(self._P, np.array([z_meas - row[3]]), H, R, prm.gate_chi2_range)
        if not accepted:
            self.counters.range_rejected += 1
            self._event(row[0], "range_rejected", f"d2 {d2:.3g}")
            return False
        self._P = P
        self._inject(k, dx)
        self.counters.range_accepted += 1
        return True

    def _inject(self, k: int, dx: np.ndarray) -> None:
        """Add the error-state estimate to the nominal state at row k and to the constants."""
        N = self._N
        row = self._rows[k % N]
        d = dx.tolist()
        q = geo.q_normalize(geo.q_mul(np.array(row[7:11]), geo.q_exp(dx[ITH])))
        bg = (self._b_g[0] + d[9], self._b_g[1] + d[10], self._b_g[2] + d[11])
        ba = (self._b_a[0] + d[12], self._b_a[1] + d[13], self._b_a[2] + d[14])
        qw, qx, qy, qz = q.tolist()
        aw = _world_acc(qw, qx, qy, qz, row[14] - ba[0], row[15] - ba[1], row[16] - ba[2])
        self._rows[k % N] = (
            row[0], row[1] + d[0], row[2] + d[1], row[3] + d[2], row[4] + d[3], row[5] + d[4], row[6] + d[5],
            qw, qx, qy, qz, *row[11:17], *aw,
        )
        self._b_g, self._b_a = bg, ba
        self._scale += d[15]
        self._q_WV = geo.q_normalize(geo.q_mul(self._q_WV, geo.q_exp(dx[IPHI])))
        self._p_WV = self._p_WV + dx[IPWV]

    def _check_health(self, t: float) -> None:
        if self._diverged:
            return
        prm = self.params
        diag = np.diag(self._P)
        if not (np.all(np.isfinite(diag)) and math.isfinite(self._scale)):
            self._diverge(t, DivergenceReason.NON_FINITE, "covariance or scale")
            return
        pos_var, vel_var = float(diag[IP].max()), float(diag[IV].max())
        if not self._converged and vel_var <= prm.ready_velocity_std**2:
            self._converged = True
            self._event(t, "converged", f"velocity std {math.sqrt(vel_var):.3g} m/s")
        if pos_var > prm.max_position_std**2 or vel_var > prm.max_velocity_std**2:
            self._diverge(t, DivergenceReason.COVARIANCE,
                          f"position std {math.sqrt(pos_var):.3g} m, velocity std {math.sqrt(vel_var):.3g} m/s")
            return
        r = prm.scale_ratio_bound
        if not self._scale0 / r <= self._scale <= self._scale0 * r:
            self._diverge(t, DivergenceReason.SCALE_BOUNDS, f"scale {self._scale:.4g}, initial {self._scale0:.4g}")
