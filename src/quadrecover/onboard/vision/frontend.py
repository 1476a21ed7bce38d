"""One interface to the visual-odometry front-ends (paper Sec. III-B stage 3, Sec. IV-A).

The paper runs SVO [15] on the down-looking camera and hands its unscaled pose to MSF. Here a
``VisualFrontend`` takes ``ImageFrame`` messages and returns ``VisualMeasurement``s; the
back-end is either the original SVO 1.0 (``svo_backend``, through svo-cpp) or the OpenCV VO
written here (``own_vo``). Both back-ends share this adapter: input checks, the frame
conventions below, the metric scale at initialisation, the lost-timeout reset, and logging.

Frames and scale (pinned here, used by the EKF):
- V, the vision frame, is the *body* frame at the first keyframe of the current VO session
  (the camera frame of that keyframe moved to the body origin with the known extrinsics).
  A new session starts at every (re-)initialisation; ``session`` counts them (1, 2, ...) so
  the EKF can re-align V to W and re-estimate the scale.
- ``p_V`` is the position of the body origin in V, ``q_V`` the body attitude in V (q_VB,
  Hamilton [w, x, y, z]); ``q_V`` is None when the back-end gives no rotation (the SVO binding
  cannot convert it). Without a rotation the camera lever arm is removed with the attitude
  hint's rotation since the session started (identity if no hint was given).
- Scale: the map is scaled at initialisation so that the camera's distance to the ground plane
  equals the metric height hint -- the paper's "initial scale corresponding to the current
  height estimate" (Sec. III-B, stage 3). So ``p_V`` is in metres as of initialisation; the
  VO scale then drifts slowly, which the EKF's scale state absorbs. ``scale`` reports the
  factor applied: metres per native VO unit (SVO: median scene depth 1; own VO: distance of
  the first keyframe to the ground plane 1).
- ``height_hint`` (m) is the tilt-compensated height of the *body origin* above the ground from
  the on-board height filter (27)-(28), at the frame's time. ``q_WB_hint`` is the on-board
  attitude estimate (22)-(26), optional. The camera height follows from the lever arm:
  h_C = h_B + (R_WB t_BC)_z. Without a valid height hint initialisation waits.

Use::

    fe = VisualFrontend(load_vision_config(), backend="own")   # or "svo"; default from vision.yaml
    meas = fe.update(frame, height_hint, q_WB_hint)            # VisualMeasurement or None
    fe.state, fe.session, fe.scale, fe.n_features, fe.quality  # after every frame
    fe.t_session_keyframe, fe.q_WB_session                     # time / attitude hint of V's keyframe
    fe.reset()                                                 # drop the map; next init is a new session

A measurement comes only while TRACKING with quality >= ``frontend.min_quality``. LOST for
longer than ``frontend.lost_reset_time`` resets the back-end (a new session follows).
"""

from __future__ import annotations

import dataclasses
import enum
import logging
import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ...config import (
    PARAMS_DIR,
    ConfigError,
    check_binning,
    check_nonnegative,
    check_positive,
    check_range,
    from_mapping,
    load_yaml,
)
from ...geometry import binned_intrinsics, q_to_rot, rot_to_q
from ...messages import ImageFrame

log = logging.getLogger(__name__)

# Body -> camera axes (columns: camera x, y, z in body coordinates): optical axis along body -z,
# image right = body right (-y), image up = body forward (x). Same as the simulated camera.
R_BC = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


class TrackingState(enum.Enum):
    """Where the front-end is in its life cycle."""

    NOT_INITIALIZED = "no map yet; waiting for a first keyframe"
    INITIALIZING = "first keyframe taken; waiting for enough disparity to build the map"
    TRACKING = "pose tracked against the map; measurements are valid"
    LOST = "tracking lost; relocalising against the last keyframe (reset after a timeout)"


@dataclass(frozen=True, slots=True)
class VisualMeasurement:
    """A pose from the VO, emitted only while TRACKING with enough quality."""

    t: float  # s, mid-exposure time of the image it came from (ImageFrame.t)
    p_V: np.ndarray  # m (metric at initialisation, see module doc), body origin in V, shape (3,)
    q_V: np.ndarray | None  # q_VB [w, x, y, z], body attitude in V, shape (4,); None if not given
    n_features: int  # number of features used for this pose (inliers)
    quality: float  # in [0, 1]: tracking quality (inlier ratio x coverage); low = do not trust
    session: int = 0  # increments at every (re-)initialisation: a new V frame and a new scale
    scale: float = 1.0  # metres per native VO unit, fixed at initialisation from the height hint


# --------------------------------------------------------------------------- parameters


@dataclass(frozen=True, slots=True)
class CameraCalibration:
    width: int  # px
    height: int  # px
    fx: float  # px
    fy: float  # px
    cx: float  # px
    cy: float  # px
    k1: float  # 1, radial distortion (r²)
    k2: float  # 1, radial distortion (r⁴)
    t_BC: tuple[float, float, float]  # m, optical centre in the body frame
    # 1, the camera's on-sensor binning: frames are (height/binning, width/binning); every field
    # above is the full-resolution sensor's, and the VO works in sensor pixels (``image()``)
    binning: int = 1

    def __post_init__(self) -> None:
        check_range("calibration.width", self.width, 16, 8192)
        check_range("calibration.height", self.height, 16, 8192)
        check_binning("calibration.binning", self.binning, self.width, self.height)
        for name in ("fx", "fy", "cx", "cy"):
            check_positive(f"calibration.{name}", getattr(self, name))
        check_range("calibration.k1", self.k1, -1.0, 1.0)
        check_range("calibration.k2", self.k2, -1.0, 1.0)
        if len(self.t_BC) != 3:
            raise ConfigError("calibration.t_BC must have 3 elements")

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def dist_coeffs(self) -> np.ndarray:
        """OpenCV distortion vector (k1, k2, p1, p2)."""
        return np.array([self.k1, self.k2, 0.0, 0.0])

    @property
    def image_shape(self) -> tuple[int, int]:
        """(rows, columns) of the frames the camera delivers."""
        image = self.image()
        return image.height, image.width

    def image(self) -> CameraCalibration:
        """The calibration of the delivered (binned) image itself, with binning 1 (for a back-end
        that works in image pixels: SVO)."""
        if self.binning == 1:
            return self
        w, h, fx, fy, cx, cy = binned_intrinsics(
            self.width, self.height, self.fx, self.fy, self.cx, self.cy, self.binning
        )
        return dataclasses.replace(self, width=w, height=h, fx=fx, fy=fy, cx=cx, cy=cy, binning=1)


@dataclass(frozen=True, slots=True)
class FrontendParams:
    backend: str  # "own" or "svo"
    min_init_height: float  # m
    max_init_height: float  # m
    lost_reset_time: float  # s
    min_quality: float  # 1

    def __post_init__(self) -> None:
        if self.backend not in BACKENDS:
            raise ConfigError(f"frontend.backend must be one of {', '.join(BACKENDS)}, got {self.backend!r}")
        check_positive("frontend.min_init_height", self.min_init_height)
        if self.max_init_height <= self.min_init_height:
            raise ConfigError("frontend.max_init_height must exceed frontend.min_init_height")
        check_nonnegative("frontend.lost_reset_time", self.lost_reset_time)
        check_range("frontend.min_quality", self.min_quality, 0.0, 1.0)


@dataclass(frozen=True, slots=True)
class SvoParams:
    max_fts: int
    grid_size: int
    init_min_disparity: float
    init_min_tracked: int
    init_min_inliers: int
    quality_min_fts: int
    quality_max_drop_fts: int
    kfselect_mindist: float
    n_pyr_levels: int
    trust_relocalisation: bool

    def __post_init__(self) -> None:
        check_range("svo.max_fts", self.max_fts, 10, 2000)
        check_range("svo.grid_size", self.grid_size, 5, 200)
        check_positive("svo.init_min_disparity", self.init_min_disparity)
        check_range("svo.init_min_tracked", self.init_min_tracked, 8, 2000)
        check_range("svo.init_min_inliers", self.init_min_inliers, 8, 2000)
        check_range("svo.quality_min_fts", self.quality_min_fts, 1, 2000)
        check_range("svo.quality_max_drop_fts", self.quality_max_drop_fts, 1, 2000)
        check_positive("svo.kfselect_mindist", self.kfselect_mindist)
        check_range("svo.n_pyr_levels", self.n_pyr_levels, 1, 6)


@dataclass(frozen=True, slots=True)
class OwnVoParams:
    grid_cols: int
    grid_rows: int
    corner_quality: float
    min_corner_distance: float  # px
    target_features: int
    track_half_resolution: bool  # KLT, corners on the frame reduced 2x (unbinned camera only)
    klt_window: int  # px of the tracking image
    klt_levels: int
    klt_fb_threshold: float  # px
    klt_predicted_levels: int  # pyramid levels when tracks start at the motion model's prediction
    klt_predicted_min_ok: float  # 1, share of tracks that must succeed that way (else the full pyramid)
    pnp_fast_inliers: float  # 1, inlier share at which the LM-refined prediction is the pose (no RANSAC)
    init_min_features: int
    init_min_disparity: float  # px
    init_min_inliers: int
    init_max_frames: int
    ransac_threshold: float  # px
    pnp_min_inliers: int
    triangulation_min_angle: float  # rad
    max_reprojection_error: float  # px
    ground_plane_prior: bool  # new corners meet the map's ground plane: map points at once
    reloc_min_inliers: int

    def __post_init__(self) -> None:
        check_range("own.grid_cols", self.grid_cols, 1, 64)
        check_range("own.grid_rows", self.grid_rows, 1, 64)
        check_range("own.corner_quality", self.corner_quality, 1e-4, 1.0)
        check_positive("own.min_corner_distance", self.min_corner_distance)
        check_range("own.target_features", self.target_features, 20, 2000)
        check_range("own.klt_window", self.klt_window, 5, 101)
        check_range("own.klt_levels", self.klt_levels, 0, 6)
        check_nonnegative("own.klt_fb_threshold", self.klt_fb_threshold)
        check_range("own.klt_predicted_levels", self.klt_predicted_levels, 0, 6)
        check_range("own.klt_predicted_min_ok", self.klt_predicted_min_ok, 0.0, 1.0)
        check_range("own.pnp_fast_inliers", self.pnp_fast_inliers, 0.5, 1.0)
        check_range("own.init_min_features", self.init_min_features, 8, 2000)
        check_positive("own.init_min_disparity", self.init_min_disparity)
        check_range("own.init_min_inliers", self.init_min_inliers, 8, 2000)
        check_range("own.init_max_frames", self.init_max_frames, 2, 10000)
        check_positive("own.ransac_threshold", self.ransac_threshold)
        check_range("own.pnp_min_inliers", self.pnp_min_inliers, 6, 2000)
        check_range("own.triangulation_min_angle", self.triangulation_min_angle, 1e-4, 0.5)
        check_positive("own.max_reprojection_error", self.max_reprojection_error)
        check_range("own.reloc_min_inliers", self.reloc_min_inliers, 6, 2000)


@dataclass(frozen=True, slots=True)
class VisionConfig:
    calibration: CameraCalibration
    frontend: FrontendParams
    svo: SvoParams
    own: OwnVoParams

    def binned(self, binning: int | None) -> VisionConfig:
        """This configuration with the camera's binning ``binning`` (the camera driver set to
        bin); itself for None."""
        if binning is None:
            return self
        return dataclasses.replace(self, calibration=dataclasses.replace(self.calibration, binning=binning))


def load_vision_config(path=None) -> VisionConfig:
    """``params/vision.yaml`` (or ``path``) as a ``VisionConfig``; a missing key is an error."""
    return from_mapping(VisionConfig, load_yaml(path or PARAMS_DIR / "vision.yaml"), "")


# --------------------------------------------------------------------------- back-end protocol


@dataclass(frozen=True, slots=True)
class GroundHint:
    """What the height filter and attitude estimate say about the ground, in the camera frame."""

    plane_distance: float  # m, perpendicular distance of the optical centre to the ground
    normal_C: (
        np.ndarray | None
    )  # unit vector from the camera toward the ground, camera frame; None if unknown


@dataclass(frozen=True, slots=True)
class BackendResult:
    """One frame's output of a back-end, in its map frame R (= camera frame of the first keyframe)."""

    state: TrackingState
    c_R: np.ndarray | None = None  # m (metric at init), optical centre in R, shape (3,)
    R_RC: np.ndarray | None = None  # camera -> R rotation, (3, 3); None if the back-end gives none
    n_features: int = 0
    quality: float = 0.0
    initialized_now: bool = False  # this frame completed an initialisation (a new map, a new session)
    first_keyframe_now: bool = False  # this frame was taken as the first keyframe (V will be its body frame)


class VoBackend(Protocol):
    name: str
    scale: float  # metres per native unit, set at the last initialisation

    def process(self, image: np.ndarray, t: float, hint: GroundHint | None) -> BackendResult: ...

    def reset(self) -> None: ...


BACKENDS = ("own", "svo")


def make_backend(name: str, config: VisionConfig) -> VoBackend:
    if name == "own":
        from .own_vo import OwnVo

        return OwnVo(config.calibration, config.own)
    if name == "svo":
        from .svo_backend import SvoBackend

        return SvoBackend(config.calibration, config.svo)
    raise ConfigError(f"unknown VO back-end {name!r}; choose one of {', '.join(BACKENDS)}")


# --------------------------------------------------------------------------- the front-end


class VisualFrontend:
    """Feeds images to a VO back-end and turns its output into ``VisualMeasurement``s.

    ``update(frame, height_hint, q_WB_hint)`` returns a measurement or None; ``state``,
    ``session``, ``scale``, ``n_features``, ``quality`` describe the last frame. Never raises on
    bad input: a frame of the wrong size/dtype, a non-finite or repeated time, or an exception
    inside the back-end is logged and dropped (the back-end is reset after an exception).
    """

    def __init__(self, config: VisionConfig | None = None, backend: str | None = None):
        self.config = config or load_vision_config()
        self.backend_name = backend or self.config.frontend.backend
        self.backend = make_backend(self.backend_name, self.config)
        cal = self.config.calibration
        self._t_BC = np.asarray(cal.t_BC, dtype=float)
        self._shape = cal.image_shape
        self.session = 0
        self.events: list[tuple[float, str]] = []  # (t, what) of everything unusual, newest last
        self.reset()

    # -- state ------------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the map; the next frames re-initialise (a new session)."""
        self.backend.reset()
        self.state = TrackingState.NOT_INITIALIZED
        self.n_features = 0
        self.quality = 0.0
        self.last_measurement: VisualMeasurement | None = None
        self._t_last = -math.inf
        self._t_lost: float | None = None
        self._R_WB_session: np.ndarray | None = None  # attitude hint at the session's first keyframe
        self._R_WB_first: np.ndarray | None = None  # attitude hint at the first frame of an init
        self._t_first = math.nan
        self.t_session_keyframe = math.nan  # s, image time of the current session's first keyframe (V)

    @property
    def scale(self) -> float:
        """Metres per native VO unit, fixed at the last initialisation (NaN before)."""
        return self.backend.scale

    @property
    def q_WB_session(self) -> np.ndarray | None:
        """q_WV: the attitude hint at the current session's first keyframe (V's attitude in W), or None."""
        return None if self._R_WB_session is None else rot_to_q(self._R_WB_session)

    def _event(self, t: float, what: str, level: int = logging.INFO) -> None:
        log.log(level, "vision %s t=%.3f: %s", self.backend_name, t, what)
        self.events.append((t, what))
        if len(self.events) > 200:
            del self.events[:100]

    # -- per frame ---------------------------------------------------------------------------
    def update(
        self, frame: ImageFrame, height_hint: float = math.nan, q_WB_hint: np.ndarray | None = None
    ) -> VisualMeasurement | None:
        t = float(getattr(frame, "t", math.nan))
        img = getattr(frame, "image", None)
        if not math.isfinite(t) or t <= self._t_last:
            self._event(t, "frame dropped: time not finite or not increasing", logging.WARNING)
            return None
        if not isinstance(img, np.ndarray) or img.shape != self._shape or img.dtype != np.uint8:
            what = f"{type(img).__name__} {getattr(img, 'shape', None)} {getattr(img, 'dtype', None)}"
            self._event(t, f"frame dropped: expected uint8 {self._shape}, got {what}", logging.WARNING)
            return None
        self._t_last = t
        R_WB = _valid_rotation(q_WB_hint)
        hint = self._ground_hint(height_hint, R_WB)
        if hint is None and self.state in (TrackingState.NOT_INITIALIZED, TrackingState.INITIALIZING):
            return None  # the metric scale needs a height: wait for one (no frame fed)
        try:
            res = self.backend.process(np.ascontiguousarray(img), t, hint)
        except Exception as exc:  # never crash on board: drop the map and start over
            self._event(t, f"back-end raised {type(exc).__name__}: {exc}; reset", logging.ERROR)
            self.reset()
            self._t_last = t
            return None
        if res.first_keyframe_now:
            self._R_WB_first, self._t_first = R_WB, t
        if res.initialized_now:
            self.session += 1
            self._R_WB_session = self._R_WB_first if self._R_WB_first is not None else R_WB
            self.t_session_keyframe = self._t_first
            self._event(t, f"initialised session {self.session}, scale {self.backend.scale:.4g} m/unit")
        if res.state is not self.state:
            self._event(t, f"{self.state.name} -> {res.state.name}")
        self.state = res.state
        self.n_features = res.n_features
        self.quality = res.quality
        if self.state is TrackingState.LOST:
            if self._t_lost is None:
                self._t_lost = t
            elif t - self._t_lost > self.config.frontend.lost_reset_time:
                self._event(t, "lost for too long: reset and re-initialise")
                self.reset()
                self._t_last = t
            return None
        self._t_lost = None
        if self.state is not TrackingState.TRACKING or res.c_R is None:
            return None
        if res.quality < self.config.frontend.min_quality:
            return None
        meas = self._measurement(t, res, R_WB)
        self.last_measurement = meas
        return meas

    def _ground_hint(self, height_hint: float, R_WB: np.ndarray | None) -> GroundHint | None:
        fp = self.config.frontend
        try:
            h = float(height_hint)
        except (TypeError, ValueError):
            return None
        if not (math.isfinite(h) and fp.min_init_height <= h <= fp.max_init_height):
            return None
        if R_WB is None:
            return GroundHint(h + self._t_BC[2], None)  # level assumption for the lever arm
        h_C = h + float(R_WB[2] @ self._t_BC)  # camera height: h_C = h_B + (R_WB t_BC)_z
        if h_C <= 0.0:
            return None
        R_WC = R_WB @ R_BC
        return GroundHint(h_C, R_WC.T @ np.array([0.0, 0.0, -1.0]))

    def _measurement(self, t: float, res: BackendResult, R_WB: np.ndarray | None) -> VisualMeasurement:
        p_VC = R_BC @ res.c_R + self._t_BC  # V is the body frame of the first keyframe: R_VR = R_BC
        if res.R_RC is not None:
            R_VB = R_BC @ res.R_RC @ R_BC.T
            q_V = rot_to_q(R_VB)
        else:
            q_V = None
            if R_WB is not None and self._R_WB_session is not None:
                R_VB = self._R_WB_session.T @ R_WB
            else:
                R_VB = np.eye(3)
        p_V = p_VC - R_VB @ self._t_BC
        return VisualMeasurement(t, p_V, q_V, res.n_features, res.quality, self.session, self.backend.scale)


def _valid_rotation(q: np.ndarray | None) -> np.ndarray | None:
    if q is None:
        return None
    q = np.asarray(q, dtype=float)
    if q.shape != (4,) or not np.all(np.isfinite(q)):
        return None
    n = float(np.linalg.norm(q))
    if not 0.5 < n < 1.5:
        return None
    return q_to_rot(q / n)
