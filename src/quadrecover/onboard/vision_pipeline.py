"""The paper's vision pipeline: a VO front-end (SVO or ours) fused with the IMU in an EKF.

Paper Sec. III-B stage 3 and Sec. IV-A: the down-looking camera's frames go to the visual
odometry, which initialises while the vehicle drifts at constant height, with an initial
scale from the range/IMU height estimate; its pose is fused with the IMU (SVO + MSF there,
``VisualFrontend`` + ``VisualInertialEkf`` here). This class is what the on-board stack
plugs in as its ``VisionEstimate`` (``onboard/stack.py``).

Initialisation uses the on-board estimates the stack already has: the IMU attitude
(22)–(26) and the range/IMU height and vertical velocity (27)–(28). ``bind`` hands them
over once; they are read, never written.

Sessions: every time the front-end (re-)initialises it starts a new VO frame V and a new
scale. If the EKF is still healthy it is re-aligned to the new session (keeping position,
velocity, attitude and biases); otherwise it is initialised afresh.
"""

from __future__ import annotations

import math

import numpy as np

from ..messages import ImageFrame, ImuSample, RangeSample
from .control._quat import rotate, rotate_inv
from .estimation.vio import VisualInertialEkf, load_vio_params
from .vision.frontend import VisualFrontend, load_vision_config

VO_BACKENDS = ("own", "svo")


def default_vo() -> str:
    """The default back-end: ``frontend.backend`` of params/vision.yaml (chosen by measurement)."""
    return load_vision_config().frontend.backend


class VisionPipeline:
    """VO front-end + visual-inertial EKF behind the stack's ``VisionEstimate`` interface."""

    def __init__(self, frontend: VisualFrontend, ekf: VisualInertialEkf):
        self.frontend = frontend
        self.ekf = ekf
        self._attitude = None  # on-board IMU attitude estimator (read only)
        self._height = None  # on-board height filter (read only)
        self._session: int | None = None
        self.n_init = 0  # EKF (re-)initialisations
        self.n_realign = 0

    def bind(self, attitude, height) -> None:
        """Give read access to the IMU attitude estimator and the height filter of the stack."""
        self._attitude = attitude
        self._height = height

    # ---- VisionEstimate -----------------------------------------------------------------

    def update_imu(self, sample: ImuSample) -> None:
        self.ekf.update_imu(sample)

    def update_range(self, sample: RangeSample) -> None:
        if self.ekf.initialized:
            self.ekf.update_range(sample)

    def update_image(self, frame: ImageFrame, height_hint: float) -> None:
        q_hint = self._imu_attitude()
        meas = self.frontend.update(frame, height_hint, q_hint)
        if meas is None:
            return
        ekf = self.ekf
        if ekf.initialized and not ekf.diverged and meas.session == self._session:
            ekf.update_vision(meas)
            return
        q_WV = self._session_attitude()
        if ekf.initialized and not ekf.diverged:
            if ekf.realign(meas, 1.0, q_WV=q_WV):
                self._session = meas.session
                self.n_realign += 1
            return
        if q_hint is None or self._height is None or not self._height.initialized:
            return
        # the attitude and height handed over are current: anchor them at the newest IMU time
        t0 = ekf.t_imu if ekf.t_imu == ekf.t_imu and ekf.t_imu >= meas.t else meas.t
        # the EKF's gyro bias starts from the IMU attitude estimator's (rest and handled windows)
        b_g = self._attitude.bias_B if self._attitude is not None else None
        if ekf.initialize(t0, q_hint, self._height.z, self._height.z_dot, meas, 1.0, q_WV=q_WV, b_g=b_g):
            self._session = meas.session
            self.n_init += 1

    @property
    def ready(self) -> bool:
        return bool(self.ekf.ready) and not self.ekf.diverged

    @property
    def diverged(self) -> bool:
        return bool(self.ekf.diverged)

    @property
    def p_W(self) -> np.ndarray:
        return self.ekf.p_W

    @property
    def v_W(self) -> np.ndarray:
        return self.ekf.v_W

    @property
    def q_WB(self) -> np.ndarray:
        return self.ekf.q_WB

    def reset(self) -> None:
        self.frontend.reset()
        self.ekf.reset()
        self._session = None

    @property
    def vo_session(self) -> int | None:
        """The VO session the EKF follows (``to_vo``/``from_vo`` are in its frame)."""
        return self._session

    def to_vo(self, p_W) -> tuple[float, float, float] | None:
        """A point of W (m) in the VO frame of the current session: λ R_VW (p − p_WV), as the
        position model of the EKF maps the body; None before initialisation or after divergence."""
        ekf = self.ekf
        if not ekf.initialized or ekf.diverged:
            return None
        lam, (ox, oy, oz) = ekf.scale, ekf.p_WV.tolist()
        x, y, z = rotate_inv(tuple(ekf.q_WV.tolist()), (p_W[0] - ox, p_W[1] - oy, p_W[2] - oz))
        p_V = (lam * x, lam * y, lam * z)
        return p_V if math.isfinite(p_V[0] + p_V[1] + p_V[2]) else None

    def from_vo(self, p_V) -> tuple[float, float, float] | None:
        """The inverse of ``to_vo`` with the current scale and alignment (m, W)."""
        ekf = self.ekf
        lam = ekf.scale
        if not ekf.initialized or ekf.diverged or not lam > 0.0:
            return None
        (ox, oy, oz), (x, y, z) = ekf.p_WV.tolist(), rotate(tuple(ekf.q_WV.tolist()), tuple(p_V))
        p_W = (x / lam + ox, y / lam + oy, z / lam + oz)  # stage 5 calls this every tick (500 Hz)
        return p_W if math.isfinite(p_W[0] + p_W[1] + p_W[2]) else None

    # ---- helpers ------------------------------------------------------------------------

    def _imu_attitude(self) -> np.ndarray | None:
        att = self._attitude
        if att is None or not att.initialized:
            return None
        q = np.asarray(att.q_WB, dtype=float)
        return q if np.all(np.isfinite(q)) else None

    def _session_attitude(self) -> np.ndarray | None:
        """q_WV: V is the body frame at the session's first keyframe; its attitude then."""
        return self.frontend.q_WB_session


def make_vision(vo: str, binning: int | None = None) -> VisionPipeline:
    """The vision pipeline with back-end ``vo`` ("own" or "svo") and default parameters; a
    ``binning`` other than None replaces vision.yaml's ``calibration.binning`` (the camera
    driver configured to bin)."""
    if vo not in VO_BACKENDS:
        raise ValueError(f"vo must be one of {', '.join(VO_BACKENDS)}, got {vo!r}")
    frontend = VisualFrontend(load_vision_config().binned(binning), backend=vo)
    ekf = VisualInertialEkf(load_vio_params())
    return VisionPipeline(frontend, ekf)
