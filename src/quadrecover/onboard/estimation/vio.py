"""Visual-inertial EKF: IMU propagation, VO pose and range height updates.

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

Timing and delay. The nominal state is propagated at every IMU sample (the 500 Hz path) and
kept, with the raw sample, in a ring buffer (an (N, 20) float array, columns
``vio_kernels.ROW``). The covariance is propagated
lazily (as MSF does), only up to the time of the next measurement, merging
``covariance_steps`` IMU samples into one step. A VO measurement time-stamped t_m (capture
time, arriving tens of ms later) is applied at the buffered state nearest t_m; the corrected
state is then re-propagated through the buffered IMU samples to now (the posterior at t_m is
the same as without latency; a test checks it). Range samples wait in a queue for
``fusion_lag`` (longer than the camera latency) so that all updates are applied in time
order; those older than a VO measurement are stacked into its update (one covariance step
and one update per camera frame). A VO measurement older than the covariance time (late) is
applied there with its position extrapolated back by v·Δt, and counted. ``initialize``
anchors the first state at the capture time of the first VO measurement, integrating the
given attitude back through the recent raw IMU samples, then re-propagates to now.

Readiness. ``ready`` becomes true (latched) when the velocity std *given the scale* falls
below ``ready_velocity_std``: while the vehicle still drifts fast, the metric velocity is as
uncertain as the scale (|v|·σ_λ/λ), which only acceleration (stage-4 braking) resolves.

Gating and divergence. Each update is gated by the Mahalanobis distance of its innovation
against a chi-square quantile. ``diverged`` (sticky until ``initialize``/``realign``) is set,
with a ``DivergenceReason``, on a non-finite state or covariance, a position or velocity std
above its bound, too many rejected VO measurements in a row, the scale leaving its bounds, or
no accepted VO measurement for ``vision_timeout``.

Bad input never raises: a non-finite or non-monotonic IMU sample, a non-finite or
feature-poor VO measurement and an invalid range reading are dropped, counted and logged in
``events``.

Code. The numeric laws (nominal and covariance propagation, VO residual and Jacobian, the
gated update, the injection) are compiled kernels in ``vio_kernels``, one implementation
each, giving the numbers of the pure-Python filter they replaced bit for bit
(``tests/onboard/test_vio_compiled.py`` replays streams recorded with it). This class keeps
the bookkeeping: the queue, the gating decisions, the counters, events and divergence.
"""

from __future__ import annotations

import copy
import enum
import logging
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from quadrecover import geometry as geo
from quadrecover.config import (
    PARAMS_DIR,
    ConfigError,
    check_finite,
    check_nonnegative,
    check_positive,
    check_range,
    from_mapping,
    load_yaml,
)
from quadrecover.messages import ImuSample, RangeSample
from quadrecover.vehicle import G

from .vio_kernels import (
    C_ACC_VAR,
    C_CHI2_P,
    C_CHI2_POSE,
    C_LEVER,
    C_PBS,
    C_QBS,
    C_QRATE,
    C_ROT_VAR,
    C_RSB,
    C_SIZE,
    C_SKEW,
    C_STEPS,
    E_BA,
    E_BG,
    E_LAM,
    E_P,
    E_PHI,
    E_PWV,
    E_TH,
    E_V,
    N_ERR,
    Q_DT,
    Q_SIZE,
    R_SIZE,
    X_BA,
    X_BG,
    X_LAM,
    X_PWV,
    X_QWV,
    X_SIZE,
    covariance_health,
    imu_step,
    inject,
    innovation_d2,
    propagate_cov,
    propagate_row,
    q_mul_exp,
    repropagate,
    row_at,
    vision_rows,
    vision_update,
    world_acc,
)
from .vio_kernels import kalman_update as _kalman_update

log = logging.getLogger(__name__)

# error-state slices (N_ERR, the dimension, and the offsets E_* are the kernels')
IP, IV, ITH, IBG, IBA, ILAM, IPHI, IPWV = (
    slice(E_P, E_P + 3),
    slice(E_V, E_V + 3),
    slice(E_TH, E_TH + 3),
    slice(E_BG, E_BG + 3),
    slice(E_BA, E_BA + 3),
    E_LAM,
    slice(E_PHI, E_PHI + 3),
    slice(E_PWV, E_PWV + 3),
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
    ready_given_scale: bool  # readiness on the velocity std given the scale (else the full std)

    def __post_init__(self) -> None:
        for name in (
            "gyro_noise_density",
            "acc_noise_density",
            "vision_position_std",
            "vision_rotation_std",
            "range_std",
            "init_position_xy_std",
            "init_height_std",
            "init_velocity_xy_std",
            "init_velocity_z_std",
            "init_tilt_std",
            "init_yaw_std",
            "init_scale_rel_std",
            "init_alignment_tilt_std",
            "init_alignment_yaw_std",
            "init_alignment_position_std",
            "gate_chi2_position",
            "gate_chi2_pose",
            "gate_chi2_range",
            "range_min",
            "range_max",
            "fusion_lag",
            "max_imu_dt",
            "max_position_std",
            "max_velocity_std",
            "vision_timeout",
            "ready_velocity_std",
        ):
            check_positive(name, getattr(self, name))
        for name in (
            "gyro_bias_random_walk",
            "acc_bias_random_walk",
            "scale_random_walk",
            "alignment_rotation_random_walk",
            "alignment_position_random_walk",
            "init_gyro_bias_std",
            "init_acc_bias_std",
            "range_min_period",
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
# Pure laws (compiled, in vio_kernels; these wrap them for Python callers)
# ---------------------------------------------------------------------------------------

_q_mul_exp = q_mul_exp  # normalised q ⊗ Exp(r) for floats
_world_acc = world_acc  # R(q) a + g for floats


def propagate_nominal(row, t1: float, g1, a1, b_g, b_a) -> np.ndarray:
    """One IMU step of the nominal state (``vio_kernels.propagate_row``: (22) and (1), trapezoidal).

    ``row`` holds the 20 columns of ``vio_kernels.ROW``: time, p_W, v_W, q_WB, the raw IMU
    sample at t and the world acceleration a_W at t. Returns the row at ``t1`` for the raw
    sample ``g1`` (rad/s), ``a1`` (m/s²) and the biases ``b_g``, ``b_a``.
    """
    buf = np.empty((2, R_SIZE))
    buf[0] = row
    x = np.zeros(X_SIZE)
    x[X_BG : X_BG + 3] = b_g
    x[X_BA : X_BA + 3] = b_a
    propagate_row(buf[0], buf[1], float(t1), *(float(v) for v in g1), *(float(v) for v in a1), x)
    return buf[1]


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
    """Gated EKF update (``vio_kernels.kalman_update``). Returns ``(accepted, d², δx or None, P⁺)``.

    d² = rᵀ S⁻¹ r with S = H P Hᵀ + R; rejected (P unchanged) when d² > ``chi2`` or S is not
    invertible; P⁺ = P − K (P Hᵀ)ᵀ, symmetrised.
    """
    args = (np.ascontiguousarray(a, dtype=float) for a in (P, r, H, R))
    ok, d2, dx, P_new = _kalman_update(*args, float(chi2))
    return ok, float(d2), (dx if ok else None), (P_new if ok else P)


# ---------------------------------------------------------------------------------------
# The filter
# ---------------------------------------------------------------------------------------


def _as_floats(v) -> np.ndarray:
    """``np.asarray(v, dtype=float)``, without the call for the float arrays the front-end sends."""
    return v if type(v) is np.ndarray and v.dtype == np.float64 else np.asarray(v, dtype=float)


_STATE_FIELDS = (
    "_initialized",
    "_converged",
    "_rows",
    "_seq",
    "_count",
    "_p_seq",
    "_P",
    "_x",
    "_scale0",
    "_queue",
    "_last_imu",
    "_t_last_range",
    "_t_last_vision",
    "_pre",
    "_rejected_in_row",
    "_session",
    "_diverged",
    "_reason",
    "_detail",
    "counters",
    "events",
    "_rows_since_P",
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
        self._dirty: int | None = None
        self._N = p.buffer_length
        self._catchup_rows = self._N // 2
        # constants of the kernels (vio_kernels.CONST); squares taken here, as CPython's pow
        c = np.zeros(C_SIZE)
        c[C_PBS : C_PBS + 3] = self._p_BS
        c[C_QBS : C_QBS + 4] = self._q_BS
        c[C_RSB : C_RSB + 9] = geo.q_to_rot(self._q_BS).T.ravel()
        c[C_SKEW : C_SKEW + 9] = geo.skew(self._p_BS).ravel()
        c[C_LEVER] = float(np.any(self._p_BS != 0.0))
        c[C_ROT_VAR] = p.vision_rotation_std**2
        c[C_CHI2_P], c[C_CHI2_POSE] = p.gate_chi2_position, p.gate_chi2_pose
        # diagonal process-noise rates (the scale entry is passed per step)
        q = c[C_QRATE : C_QRATE + N_ERR]
        q[ITH] = p.gyro_noise_density**2
        q[IBG] = p.gyro_bias_random_walk**2
        q[IBA] = p.acc_bias_random_walk**2
        q[IPHI] = p.alignment_rotation_random_walk**2
        q[IPWV] = p.alignment_position_random_walk**2
        c[C_ACC_VAR] = p.acc_noise_density**2
        c[C_STEPS] = p.covariance_steps
        self._c = c
        self._qpv = np.zeros(Q_SIZE)  # cached p-v block of the process noise (vio_kernels.QPV)
        self._qpv[Q_DT] = -1.0
        self.reset()

    # -- life cycle ------------------------------------------------------------------

    def reset(self) -> None:
        """Forget everything: not initialised, not diverged, counters and events cleared."""
        self._initialized = False
        self._converged = False
        self._rows = np.full((self._N, R_SIZE), np.nan)  # ring buffer, columns vio_kernels.ROW
        self._seq = -1  # sequence number of the newest row
        self._count = 0  # valid rows
        self._p_seq = -1  # row at which the covariance is valid
        self._rows_since_P = 0
        self._P = np.zeros((N_ERR, N_ERR))
        # b_g, b_a, λ, q_WV, p_WV (vio_kernels.EST)
        self._x = np.zeros(X_SIZE)
        self._x[X_LAM] = 1.0
        self._x[X_QWV] = 1.0
        self._scale0 = 1.0
        self._queue: list = []  # pending (t, kind, payload), kind "range"
        self._last_imu: tuple | None = None  # (t, gyro, acc) of the newest accepted sample
        self._pre: deque = deque(maxlen=self._N // 2)  # recent raw samples, to anchor initialize()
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
        """Start the filter (stage 3, Sec. III-B: VO initialised with scale from height).

        ``q_WB`` from the IMU attitude estimator (22)-(26), ``z``, ``z_dot`` (m, m/s) from the
        height filter (27)-(28), all valid at time ``t`` (best: the newest IMU sample's time);
        ``meas`` the first VO measurement, possibly older (camera latency); ``scale`` λ in VO
        units per metre (1 for the front-end, which is metric at its initialisation). The state
        is anchored at ``meas.t`` (attitude integrated back with the buffered gyro samples,
        position moved back with the velocity) and re-propagated to the newest IMU sample.
        ``p_xy`` chooses the world origin, ``v_xy`` is a guess of the horizontal velocity (std
        ``init_velocity_xy_std``). The VO frame in the world: ``q_WV`` if given, else from the
        measured VO rotation (q_WV = q_WB ⊗ q_BS ⊗ q_V⁻¹), else V is taken as the S frame at
        ``meas.t`` (q_WV = q_WB ⊗ q_BS; the front-end's V is the body at the session's first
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
        bg = tuple(float(v) for v in b_g) if b_g is not None else (0.0, 0.0, 0.0)
        ba = tuple(float(v) for v in b_a) if b_a is not None else (0.0, 0.0, 0.0)
        # Anchor the first state at the measurement's capture time when the raw IMU samples
        # since then are at hand: the given attitude is integrated back with the gyro, position
        # moved back with the given velocity, and the state then re-propagated through those
        # samples to now, so the first and later frames are all fused at their own times.
        pre = list(self._pre)
        t0 = min(float(t), float(meas.t))
        i = len(pre) - 1
        while i > 0 and pre[i][0] > t0 + 1e-9:
            i -= 1
        if pre and pre[i][0] <= t0 + 0.5 * prm.max_imu_dt:
            t_a, g0, a0 = pre[i]
            qw, qx, qy, qz = (float(v) for v in q_WB)
            i_t = len(pre) - 1  # the newest sample at or before t, where q_WB holds
            while i_t > i and pre[i_t][0] > t + 1e-9:
                i_t -= 1
            for j in range(i_t, i, -1):  # (22) backwards: q(t_{j-1}) = q(t_j) ⊗ Exp(−ω dt)
                dt = pre[j][0] - pre[j - 1][0]
                gj, gp = pre[j][1], pre[j - 1][1]
                qw, qx, qy, qz = _q_mul_exp(
                    qw, qx, qy, qz, *(-(0.5 * (gj[n] + gp[n]) - bg[n]) * dt for n in range(3))
                )
            q_a = np.array([qw, qx, qy, qz])
            later = pre[i + 1 :]
        else:  # no IMU history: anchor at t0 with the newest sample (or rest) as the first one
            t_a = t0
            last = self._last_imu
            g0, a0 = (last[1], last[2]) if last is not None else ((0.0, 0.0, 0.0), (0.0, 0.0, G))
            q_a = q_WB
            later = []
        back = float(t) - t_a
        v_W = np.array([float(v_xy[0]), float(v_xy[1]), float(z_dot)])
        p_W = np.array([float(p_xy[0]), float(p_xy[1]), float(z)]) - v_W * back
        source = "caller" if q_WV is not None else "VO rotation" if meas.q_V is not None else "attitude"
        if q_WV is not None:
            q_WV = geo.q_normalize(np.asarray(q_WV, dtype=float))
        elif meas.q_V is not None:
            q_WV = geo.q_normalize(
                geo.q_mul(geo.q_mul(q_a, self._q_BS), geo.q_conj(np.asarray(meas.q_V, float)))
            )
        else:
            q_WV = geo.q_normalize(geo.q_mul(q_a, self._q_BS))
        # S origin at the capture time (within a sample of the anchor), and the VO origin from it
        p_S_W = p_W + geo.q_rotate(q_a, self._p_BS) - v_W * (t_a - float(meas.t))
        p_WV = p_S_W - geo.q_rotate(q_WV, np.asarray(meas.p_V, float)) / scale
        qw, qx, qy, qz = (float(v) for v in q_a)
        aw = _world_acc(qw, qx, qy, qz, a0[0] - ba[0], a0[1] - ba[1], a0[2] - ba[2])
        row = (float(t_a), *(float(v) for v in p_W), *(float(v) for v in v_W), qw, qx, qy, qz, *g0, *a0, *aw)

        counters, events, pre_all, last = self.counters, self.events, self._pre, self._last_imu
        self.reset()
        self.counters, self.events, self._pre = counters, events, pre_all  # keep history across re-inits
        self._rows[0] = row
        self._seq = 0
        self._count = 1
        self._p_seq = 0
        x = self._x
        x[X_BG : X_BG + 3], x[X_BA : X_BA + 3] = bg, ba
        x[X_LAM] = self._scale0 = float(scale)
        x[X_QWV : X_QWV + 4] = q_WV
        x[X_PWV : X_PWV + 3] = p_WV
        self._t_last_vision = float(meas.t)
        self._session = getattr(meas, "session", None)
        self._P = self._initial_covariance(q_a, q_WV, scale)
        self._initialized = True
        for t_j, g_j, a_j in later:  # re-propagate through the samples since the anchor
            imu_step(self._rows, self._seq, t_j, *g_j, *a_j, x)
            self._seq += 1
            self._count = min(self._count + 1, self._N)
        self._rows_since_P = self._seq
        row = self._rows[self._seq % self._N].tolist()
        self._last_imu = (
            last if last is not None and last[0] >= row[0] else (row[0], tuple(row[11:14]), tuple(row[14:17]))
        )
        self._event(
            t, "initialized", f"scale {scale:.4g}, q_WV from {source}, anchored {back * 1e3:.0f} ms back"
        )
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
        D = np.diag(
            [prm.init_alignment_tilt_std**2, prm.init_alignment_tilt_std**2, prm.init_alignment_yaw_std**2]
        )
        P[IPHI, IPHI] = R_WV.T @ D @ R_WV
        P[19, 19] = P[20, 20] = prm.init_alignment_position_std**2
        P[21, 21] = prm.init_height_std**2
        return P

    def realign(
        self, meas: VisualMeasurementLike, scale: float = 1.0, *, q_WV: np.ndarray | None = None
    ) -> bool:
        """Re-initialise scale and VO alignment after the VO re-initialised, keeping p, v, q, biases.

        The current nominal IMU state continues (so a locked position stays meaningful); the
        covariance restarts from the initial one. Clears ``diverged``. Returns False if the
        filter was never initialised or its state is not finite.
        """
        if not self._initialized:
            return False
        row = self._rows[self._seq % self._N].tolist()
        if not all(math.isfinite(v) for v in row):
            return False
        return self.initialize(
            row[0],
            np.array(row[7:11]),
            row[3],
            row[6],
            meas,
            scale,
            p_xy=row[1:3],
            v_xy=row[4:6],
            q_WV=q_WV,
            b_g=self._x[X_BG : X_BG + 3].tolist(),
            b_a=self._x[X_BA : X_BA + 3].tolist(),
        )

    # -- sensor inputs ---------------------------------------------------------------

    def update_imu(self, sample: ImuSample) -> None:
        """Propagate the nominal state to the sample time (the 500 Hz path)."""
        t = sample.t
        try:
            g = sample.gyro_B.tolist()
            a = sample.acc_B.tolist()
            ok = (
                len(g) == 3
                and len(a) == 3
                and math.isfinite(t)
                and math.isfinite(g[0] + g[1] + g[2] + a[0] + a[1] + a[2])
            )
        except (AttributeError, TypeError, ValueError):
            ok = False
        last = self._last_imu
        if not ok or (last is not None and t <= last[0]):
            self.counters.imu_dropped += 1
            self._event(t, "imu_dropped", "non-finite sample" if not ok else "time not increasing")
            return
        self._last_imu = (t, g, a)
        self._pre.append((t, g, a))
        if not self._initialized:
            return
        gap, finite = imu_step(self._rows, self._seq, t, g[0], g[1], g[2], a[0], a[1], a[2], self._x)
        if gap > self.params.max_imu_dt:
            self.counters.imu_gaps += 1
            self._event(t, "imu_gap", f"{gap:.3f} s without IMU")
        self._seq += 1
        if self._count < self._N:
            self._count += 1
        self.counters.imu += 1
        self._rows_since_P += 1
        if not finite:
            self._diverge(t, DivergenceReason.NON_FINITE, "nominal state after IMU propagation")
            return
        horizon = t - self.params.fusion_lag
        if self._queue and self._queue[0][0] <= horizon:
            self._fuse(horizon)
        elif self._rows_since_P >= self._catchup_rows:
            # no measurement for a while: keep the covariance inside the buffer
            k = row_at(self._rows, self._seq, self._count, horizon)
            if k > self._p_seq:
                self._propagate_cov(k)
                self._check_health(t)
        if not self._diverged and t - self._t_last_vision > self.params.vision_timeout:
            self._diverge(
                t, DivergenceReason.VISION_TIMEOUT, f"last accepted VO at {self._t_last_vision:.3f} s"
            )

    def update_range(self, sample: RangeSample) -> None:
        """Queue a range reading for a height update (applied ``fusion_lag`` later, in time order)."""
        prm = self.params
        d = sample.distance
        if not self._initialized:
            return
        if not (math.isfinite(sample.t) and math.isfinite(d)) or not prm.range_min <= d <= prm.range_max:
            self.counters.range_dropped += 1
            return
        if (
            sample.t - self._t_last_range < prm.range_min_period
            or sample.t < self._rows[self._p_seq % self._N][0]
        ):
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
            self._event(
                t if isinstance(t, (int, float)) else math.nan, "vision_dropped", "non-finite measurement"
            )
            return False
        session = getattr(meas, "session", None)
        if (
            session is not None
            and self._session is not None
            and session != self._session
            and self.params.auto_realign
        ):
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
        """The velocity std given the scale fell below ``ready_velocity_std`` once (latched).

        "Given the scale": the std the velocity would have if λ were known (the Schur
        complement of P_λλ). Moving at speed |v|, the metric velocity is also uncertain by
        about |v|·σ_λ/λ until the scale converges; braking needs only the former.
        """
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

    def _newest(self) -> np.ndarray | None:
        return self._rows[self._seq % self._N] if self._initialized else None

    @property
    def t_imu(self) -> float:
        """s, time of the newest accepted IMU sample (also before initialisation); NaN if none."""
        return self._last_imu[0] if self._last_imu is not None else math.nan

    @property
    def t(self) -> float:
        """s, time of the current estimate (newest IMU sample); NaN before initialisation."""
        r = self._newest()
        return float(r[0]) if r is not None else math.nan

    @property
    def p_W(self) -> np.ndarray:
        r = self._newest()
        return r[1:4].copy() if r is not None else np.full(3, np.nan)

    @property
    def v_W(self) -> np.ndarray:
        r = self._newest()
        return r[4:7].copy() if r is not None else np.full(3, np.nan)

    @property
    def q_WB(self) -> np.ndarray:
        r = self._newest()
        return r[7:11].copy() if r is not None else np.full(4, np.nan)

    @property
    def omega_B(self) -> np.ndarray:
        """rad/s, bias-corrected body rate of the newest IMU sample."""
        if self._last_imu is None:
            return np.full(3, np.nan)
        g = self._last_imu[1]
        b_g = self._x[X_BG : X_BG + 3].tolist()
        return np.array([g[0] - b_g[0], g[1] - b_g[1], g[2] - b_g[2]])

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
        return r[1:4].copy(), r[4:7].copy(), r[7:11].copy()

    @property
    def b_g(self) -> np.ndarray:
        return self._x[X_BG : X_BG + 3].copy()

    @property
    def b_a(self) -> np.ndarray:
        return self._x[X_BA : X_BA + 3].copy()

    @property
    def scale(self) -> float:
        """VO units per metre (λ)."""
        return self._scale

    @property
    def _scale(self) -> float:
        return float(self._x[X_LAM])

    @property
    def q_WV(self) -> np.ndarray:
        return self._x[X_QWV : X_QWV + 4].copy()

    @property
    def p_WV(self) -> np.ndarray:
        return self._x[X_PWV : X_PWV + 3].copy()

    @property
    def covariance(self) -> np.ndarray:
        """22×22 error-state covariance at ``covariance_time`` (lags ``t`` by up to ``fusion_lag``)."""
        return self._P.copy()

    @property
    def covariance_time(self) -> float:
        return float(self._rows[self._p_seq % self._N][0]) if self._initialized else math.nan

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
            p = _as_floats(meas.p_V)
            ok = math.isfinite(meas.t) and p.shape == (3,) and all(map(math.isfinite, p.tolist()))
            if ok and meas.q_V is not None:
                q = _as_floats(meas.q_V)
                ok = q.shape == (4,) and all(map(math.isfinite, q.tolist())) and float(q @ q) > 0.5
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
        return row_at(self._rows, self._seq, self._count, t)

    def _propagate_cov(self, k_to: int) -> None:
        """Propagate P from row ``_p_seq`` to row ``k_to`` (``vio_kernels.propagate_cov``)."""
        scale_var = (self.params.scale_random_walk * self._scale) ** 2  # CPython's pow, as ever
        propagate_cov(self._rows, self._P, self._p_seq, k_to, self._x, self._c, self._qpv, scale_var)
        self._p_seq = k_to
        self._rows_since_P = self._seq - k_to

    def _fuse(self, t_limit: float) -> None:
        """Apply queued measurements with time <= t_limit in time order, then re-propagate to now.

        Range samples are stacked with the next VO measurement of the batch into one update
        at the VO row (each range residual taken at its own row, its Jacobian carrying the
        −Δt·v_z of the time gap), so one covariance step and one update serve a camera frame.
        """
        queue = self._queue
        n = 0
        while n < len(queue) and queue[n][0] <= t_limit:
            n += 1
        todo, self._queue = queue[:n], queue[n:]
        self._dirty = None  # rows after this one are stale
        ranges: list = []
        for t_m, kind, payload in todo:
            if kind == "range":
                ranges.append((t_m, payload))
                continue
            if self._diverged:
                self.counters.vision_dropped += 1
                continue
            k = self._row_at(t_m)
            late = 0.0
            if k < self._p_seq:
                late = self._rows[self._p_seq % self._N][0] - t_m
                k = self._p_seq
                self.counters.vision_late += 1
            self._update_at(k, ranges, payload, late)
            ranges = []
        if ranges:
            self._update_at(max(self._row_at(ranges[-1][0]), self._p_seq), ranges, None, 0.0)
        if self._dirty is not None and self._dirty < self._seq:
            repropagate(self._rows, self._dirty, self._seq, self._x)

    def _update_at(self, k: int, ranges: list, meas: VisualMeasurementLike | None, late: float) -> None:
        """One stacked, individually gated update at row k: range heights and a VO measurement."""
        prm = self.params
        N, rows = self._N, self._rows
        dirty = self._dirty
        if dirty is not None and dirty < k:
            repropagate(rows, dirty, k, self._x)
            self._dirty = k
        p_seq0 = self._p_seq
        self._propagate_cov(k)
        P = self._P
        t_k = float(rows[k % N][0])
        r_list: list = []
        H_list: list = []
        R_list: list = []
        cos_max = math.cos(prm.range_max_tilt)
        for t_r, d in ranges:
            kr = self._row_at(t_r)
            if kr < p_seq0:  # older than the covariance: use the covariance row
                kr = p_seq0
            row = rows[kr % N].tolist()
            c = tilt_cos(row[7], row[8], row[9], row[10])
            if c < cos_max:
                self.counters.range_dropped += 1
                continue
            # z̃ = d cos(tilt) = p_z(t_r) ≈ p_z(t_k) − v_z(t_k) (t_k − t_r)
            gap = t_k - row[0]
            res = d * c - row[3]
            Rr = (prm.range_std * c) ** 2
            S = P[2, 2] - 2.0 * gap * P[2, 5] + gap * gap * P[5, 5] + Rr
            if not res * res <= prm.gate_chi2_range * S:
                self.counters.range_rejected += 1
                self._event(t_r, "range_rejected", f"d2 {res * res / S:.3g}")
                continue
            H = np.zeros((1, N_ERR))
            H[0, 2] = 1.0
            H[0, 5] = -gap
            r_list.append(np.array([res]))
            H_list.append(H)
            R_list.append(Rr)
            self.counters.range_accepted += 1
        vision_ok = False
        if meas is not None:
            if not r_list:  # the common case: gate, update and inject in one go
                ok, d2, chi2 = vision_update(rows, k, P, self._x, self._c, late, *self._meas_args(meas))
                if ok:
                    self._dirty = k if self._dirty is None else min(self._dirty, k)
            else:
                r_v, H_v, R_v, chi2 = self._vision_rows(rows[k % N], meas, late)
                d2 = innovation_d2(P, r_v, H_v, np.diag(R_v))
            if d2 <= chi2:
                vision_ok = True
                if r_list:
                    r_list.append(r_v)
                    H_list.append(H_v)
                    R_list.extend(R_v.tolist())
                self.counters.vision_accepted += 1
                self._rejected_in_row = 0
                self._t_last_vision = max(self._t_last_vision, meas.t)
            else:
                self.counters.vision_rejected += 1
                self._rejected_in_row += 1
                self._event(meas.t, "vision_rejected", f"d2 {d2:.3g} > {chi2:.3g}")
                if self._rejected_in_row >= prm.max_rejected_in_row:
                    self._diverge(
                        meas.t, DivergenceReason.REJECTED_INNOVATIONS, f"{self._rejected_in_row} in a row"
                    )
        if r_list:
            r = np.concatenate(r_list) if len(r_list) > 1 else r_list[0]
            H = np.vstack(H_list) if len(H_list) > 1 else H_list[0]
            ok, _, dx, P_new = _kalman_update(P, r, H, np.diag(R_list), math.inf)
            if ok:
                self._P = P_new
                inject(rows, k, self._x, dx)
                self._dirty = k if self._dirty is None else min(self._dirty, k)
            elif vision_ok:  # singular innovation covariance: count it as rejected
                self.counters.vision_accepted -= 1
                self.counters.vision_rejected += 1
        self._check_health(meas.t if meas is not None else ranges[-1][0])

    def _meas_args(self, meas: VisualMeasurementLike) -> tuple:
        """The kernels' arguments of a VO measurement: p_V, q_V (and whether given), position noise."""
        m, q = meas.p_V, meas.q_V
        # (λ σ_p)², in VO units; taken here, in Python, like the variances of the constants
        var = (self._scale * self.params.vision_position_std) ** 2
        if q is None:
            return float(m[0]), float(m[1]), float(m[2]), False, 1.0, 0.0, 0.0, 0.0, var
        return (
            float(m[0]),
            float(m[1]),
            float(m[2]),
            True,
            float(q[0]),
            float(q[1]),
            float(q[2]),
            float(q[3]),
            var,
        )

    def _vision_rows(self, row: np.ndarray, meas: VisualMeasurementLike, late: float) -> tuple:
        """Residual, Jacobian (m, 22), noise variances and gate of a VO measurement at ``row``.

        ``vio_kernels.vision_rows``: the models of ``vision_prediction`` (a test checks they agree).
        """
        row = np.ascontiguousarray(row, dtype=float)
        return vision_rows(row, self._x, self._c, float(late), *self._meas_args(meas))

    def _check_health(self, t: float) -> None:
        if self._diverged:
            return
        prm = self.params
        finite, pos_var, vel_var, scale_known, vel_var_given_scale = covariance_health(self._P)
        if not (finite and math.isfinite(self._scale)):
            self._diverge(t, DivergenceReason.NON_FINITE, "covariance or scale")
            return
        if not self._converged:
            # velocity std given the scale (Schur complement): in fast motion the metric velocity
            # stays as uncertain as the scale, which converges only with acceleration, e.g.
            # while braking in stage 4; the velocity in VO units is what must be known first
            cond = vel_var_given_scale if prm.ready_given_scale and scale_known else vel_var
            if cond <= prm.ready_velocity_std**2:
                self._converged = True
                self._event(
                    t,
                    "converged",
                    f"velocity std {math.sqrt(vel_var):.3g} m/s, given the scale {math.sqrt(max(cond, 0.0)):.3g} m/s",
                )
        if pos_var > prm.max_position_std**2 or vel_var > prm.max_velocity_std**2:
            self._diverge(
                t,
                DivergenceReason.COVARIANCE,
                f"position std {math.sqrt(pos_var):.3g} m, velocity std {math.sqrt(vel_var):.3g} m/s",
            )
            return
        r = prm.scale_ratio_bound
        if not self._scale0 / r <= self._scale <= self._scale0 * r:
            self._diverge(
                t, DivergenceReason.SCALE_BOUNDS, f"scale {self._scale:.4g}, initial {self._scale0:.4g}"
            )
