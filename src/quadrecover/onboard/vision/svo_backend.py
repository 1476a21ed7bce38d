"""SVO 1.0 [15], the paper's own visual odometry, through the ``svo-cpp`` binding (pinned 1.5.0).

The binding (DESIGN.md, verified again here) gives ``SVO(PinholeCamera(w, h, fx, fy, cx, cy))``,
``start()``, ``addImage(img_u8, t)``, ``stage()``, ``lastFrame().T_f_w`` (SE3: ``translation()``,
``inverse()``; ``unit_quaternion()`` raises, so no rotation), ``lastNumObservations()``,
``lastProcessingTime()`` and ``reset()``. What this adapter adds:

- Silence: SVO writes log lines for every frame to the C++ streams. Every call into it runs
  with file descriptors 1 and 2 pointed at /dev/null (``os.dup2``) and restored afterwards.
- Config: SVO's ``Config`` is a process-wide singleton. Each adapter keeps its own settings
  and writes all of them, under a module lock, right before each of its calls, so several
  adapters (or tests) in one process never see each other's values.
- Scale: SVO scales its first map so that the median depth of the triangulated points in the
  second keyframe equals ``map_scale`` (rpg_svo initialization.cpp). Over a flat ground seen
  by a camera whose optical axis makes the angle θ with the ground normal, that median is
  about d / cos θ with d the camera's distance to the plane; so before every frame of the
  initialisation ``map_scale`` is set from the height hint: d / n_z (n the ground normal in
  the camera frame, n_z = cos θ). The paper initialises SVO the same way (Sec. III-B, stage 3).
- Stages: PAUSED and FIRST_FRAME -> NOT_INITIALIZED (PAUSED also calls ``start()``),
  SECOND_FRAME -> INITIALIZING, DEFAULT_FRAME -> TRACKING, RELOCALIZING -> LOST. SVO itself
  relocalises against the nearest keyframe while RELOCALIZING; ``reset()`` + ``start()``
  re-initialises.

Known limits: SVO's depth filter runs in its own thread, so two identical runs can differ
slightly (sub-millimetre here); a frame of the wrong size or dtype raises inside SVO (the
front-end checks frames first).
"""

from __future__ import annotations

import ctypes
import contextlib
import math
import os
import sys
import threading

import numpy as np

from .frontend import BackendResult, CameraCalibration, GroundHint, SvoParams, TrackingState

SVO_CPP_VERSION = "1.5.0"  # pinned in pyproject.toml; the API above was verified against it

_LOCK = threading.RLock()  # guards the global svo::Config and the redirected file descriptors
try:
    _LIBC = ctypes.CDLL(None)
except OSError:  # pragma: no cover - always present on Linux
    _LIBC = None


@contextlib.contextmanager
def _silenced():
    """Point fd 1 and fd 2 at /dev/null for the duration (C/C++ output included)."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = (os.dup(1), os.dup(2))
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        if _LIBC is not None:
            _LIBC.fflush(None)  # C stdio buffers belong to the silenced window
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        os.close(saved[0])
        os.close(saved[1])
        os.close(devnull)


def _import_svo():
    import svo_cpp

    if svo_cpp.__version__ != SVO_CPP_VERSION:
        raise ImportError(f"svo-cpp {SVO_CPP_VERSION} required, found {svo_cpp.__version__}")
    return svo_cpp


class SvoBackend:
    """``VoBackend`` over svo-cpp. Position only (``R_RC`` is None)."""

    name = "svo"

    def __init__(self, calibration: CameraCalibration, params: SvoParams):
        self._svo_cpp = _import_svo()
        self.calibration = calibration
        self.params = params
        self._config = {
            "max_fts": params.max_fts,
            "grid_size": params.grid_size,
            "init_min_disparity": params.init_min_disparity,
            "init_min_tracked": params.init_min_tracked,
            "init_min_inliers": params.init_min_inliers,
            "quality_min_fts": params.quality_min_fts,
            "quality_max_drop_fts": params.quality_max_drop_fts,
            "kfselect_mindist": params.kfselect_mindist,
            "n_pyr_levels": params.n_pyr_levels,
            "map_scale": 1.0,
        }
        c = calibration
        with _LOCK, _silenced():
            self._svo_cpp.set_svo_config(self._config)
            self._cam = self._svo_cpp.PinholeCamera(c.width, c.height, c.fx, c.fy, c.cx, c.cy)
            self._svo = self._svo_cpp.SVO(self._cam)
            self._svo.start()
        self._stage_map = {
            self._svo_cpp.Stage.PAUSED: TrackingState.NOT_INITIALIZED,
            self._svo_cpp.Stage.FIRST_FRAME: TrackingState.NOT_INITIALIZED,
            self._svo_cpp.Stage.SECOND_FRAME: TrackingState.INITIALIZING,
            self._svo_cpp.Stage.DEFAULT_FRAME: TrackingState.TRACKING,
            self._svo_cpp.Stage.RELOCALIZING: TrackingState.LOST,
        }
        self.scale = math.nan
        self.last_processing_time = 0.0  # s, SVO's own timing of the last frame
        self._prev_state = TrackingState.NOT_INITIALIZED

    def reset(self) -> None:
        with _LOCK, _silenced():
            self._svo.reset()
            self._svo.start()
        self.scale = math.nan
        self._prev_state = TrackingState.NOT_INITIALIZED

    def process(self, image: np.ndarray, t: float, hint: GroundHint | None) -> BackendResult:
        if self._prev_state in (TrackingState.NOT_INITIALIZED, TrackingState.INITIALIZING) and hint is not None:
            n_z = float(hint.normal_C[2]) if hint.normal_C is not None else 1.0
            self._config["map_scale"] = hint.plane_distance / max(n_z, 0.2)
        with _LOCK, _silenced():
            self._svo_cpp.set_svo_config(self._config)
            if self._svo.stage() == self._svo_cpp.Stage.PAUSED:
                self._svo.start()
            self._svo.addImage(image, float(t))
            stage = self._svo.stage()
            n_obs = int(self._svo.lastNumObservations())
            self.last_processing_time = float(self._svo.lastProcessingTime())
            c_R = None
            if stage == self._svo_cpp.Stage.DEFAULT_FRAME:
                c_R = np.asarray(self._svo.lastFrame().T_f_w.inverse().translation(), dtype=float).reshape(3)
        state = self._stage_map[stage]
        initialized_now = state is TrackingState.TRACKING and self._prev_state is TrackingState.INITIALIZING
        if initialized_now:
            self.scale = self._config["map_scale"]
        self._prev_state = state
        if c_R is not None and not np.all(np.isfinite(c_R)):
            c_R = None
        quality = min(1.0, n_obs / self.params.max_fts) if state is TrackingState.TRACKING else 0.0
        return BackendResult(state, c_R, None, n_obs, quality, initialized_now)

    def close(self) -> None:
        """Destroy the SVO instance quietly (its destructor logs)."""
        svo = self.__dict__.pop("_svo", None)
        if svo is not None:
            with _LOCK, _silenced():
                del svo

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass
