"""SVO 1.0 [15], the paper's own visual odometry, through the ``svo-cpp`` binding (pinned 1.5.0).

The binding (verified against svo-cpp 1.5.0) gives ``SVO(PinholeCamera(w, h, fx, fy, cx, cy))``,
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
  relocalises against the nearest keyframe while RELOCALIZING; by default the adapter does
  not trust that (``svo.trust_relocalisation``) and re-initialises instead.
- Crashes: two live SVO objects in one process, or ``reset()`` + re-initialisation, crash
  svo-cpp 1.5.0 (segfault/bus error, measured here). One instance per process is kept
  (``_SvoSlot``) and a reset builds a new one.

Known limits: SVO's depth filter runs in its own thread, so two identical runs can differ
slightly (sub-millimetre here); a frame of the wrong size or dtype raises inside SVO (the
front-end checks frames first).
"""

from __future__ import annotations

import atexit
import contextlib
import ctypes
import math
import os
import sys
import threading
import weakref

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


class _SvoSlot:
    """The one live SVO instance of this process, lent to one adapter at a time.

    Measured with svo-cpp 1.5.0 here: two live ``SVO`` objects in one process crash it (segfault
    while tracking, or abort at exit), and ``reset()`` followed by a new initialisation crashes
    within a few cycles; destroying the object and constructing a new one does not (20 cycles
    clean). So the adapter never calls ``reset()``: it builds a fresh instance, always after the
    previous one is gone. Only this class holds a reference to the instance.
    """

    instance = None
    camera = None
    owner: weakref.ref | None = None
    generation = 0

    @classmethod
    def _destroy(cls) -> None:
        if cls.instance is not None:
            with _silenced():
                cls.instance = None  # the destructor joins SVO's depth-filter thread (and logs)
                cls.camera = None
        cls.owner = None

    @classmethod
    def fresh(cls, svo_cpp, owner, calibration: CameraCalibration, config: dict) -> int:
        """Destroy the current instance (whoever owns it), build a new one for ``owner``."""
        with _LOCK:
            cls._destroy()
            c = calibration
            with _silenced():
                svo_cpp.set_svo_config(config)
                cls.camera = svo_cpp.PinholeCamera(c.width, c.height, c.fx, c.fy, c.cx, c.cy)
                cls.instance = svo_cpp.SVO(cls.camera)
                cls.instance.start()
            cls.owner = weakref.ref(owner)
            cls.generation += 1
            return cls.generation

    @classmethod
    def held_by(cls, owner, generation: int) -> bool:
        return (
            cls.instance is not None
            and cls.generation == generation
            and cls.owner is not None
            and cls.owner() is owner
        )

    @classmethod
    def release(cls, owner, generation: int) -> None:
        with _LOCK:
            if cls.generation == generation and cls.owner is not None and cls.owner() in (owner, None):
                cls._destroy()


atexit.register(lambda: _SvoSlot._destroy())


class SvoBackend:
    """``VoBackend`` over svo-cpp. Position only (``R_RC`` is None).

    Only one adapter in a process can hold SVO at a time (see ``_SvoSlot``): an adapter that
    processes a frame while another holds it takes a fresh instance, and the other one starts
    over (NOT_INITIALIZED) at its next frame.
    """

    name = "svo"

    def __init__(self, calibration: CameraCalibration, params: SvoParams):
        self._svo_cpp = _import_svo()
        # SVO works in the pixels of the image it is given: a binned camera's own intrinsics,
        # and vision.yaml's px settings (sensor pixels, as the own VO's) divided by the binning
        self.calibration = calibration.image()
        self.params = params
        b = calibration.binning
        self._config = {
            "max_fts": params.max_fts,
            "grid_size": max(5, round(params.grid_size / b)),
            "init_min_disparity": params.init_min_disparity / b,
            "init_min_tracked": params.init_min_tracked,
            "init_min_inliers": params.init_min_inliers,
            "quality_min_fts": params.quality_min_fts,
            "quality_max_drop_fts": params.quality_max_drop_fts,
            "kfselect_mindist": params.kfselect_mindist,
            "n_pyr_levels": params.n_pyr_levels,
            "map_scale": 1.0,
        }
        self._stage_map = {
            self._svo_cpp.Stage.PAUSED: TrackingState.NOT_INITIALIZED,
            self._svo_cpp.Stage.FIRST_FRAME: TrackingState.NOT_INITIALIZED,
            self._svo_cpp.Stage.SECOND_FRAME: TrackingState.INITIALIZING,
            self._svo_cpp.Stage.DEFAULT_FRAME: TrackingState.TRACKING,
            self._svo_cpp.Stage.RELOCALIZING: TrackingState.LOST,
        }
        self.scale = math.nan
        self.last_processing_time = 0.0  # s, SVO's own timing of the last frame
        self._generation = -1  # which _SvoSlot instance is ours (none yet)
        self._prev_state = TrackingState.NOT_INITIALIZED

    def reset(self) -> None:
        """Forget the map: the next frame gets a fresh SVO instance (never SVO's own reset())."""
        _SvoSlot.release(self, self._generation)
        self._generation = -1
        self.scale = math.nan
        self._prev_state = TrackingState.NOT_INITIALIZED

    def _instance(self):
        if not _SvoSlot.held_by(self, self._generation):
            self._generation = _SvoSlot.fresh(self._svo_cpp, self, self.calibration, self._config)
            self._prev_state = TrackingState.NOT_INITIALIZED
            self.scale = math.nan
        return _SvoSlot.instance

    def process(self, image: np.ndarray, t: float, hint: GroundHint | None) -> BackendResult:
        svo = self._instance()
        if (
            self._prev_state in (TrackingState.NOT_INITIALIZED, TrackingState.INITIALIZING)
            and hint is not None
        ):
            n_z = float(hint.normal_C[2]) if hint.normal_C is not None else 1.0
            self._config["map_scale"] = hint.plane_distance / max(n_z, 0.2)
        with _LOCK, _silenced():
            self._svo_cpp.set_svo_config(self._config)
            if svo.stage() == self._svo_cpp.Stage.PAUSED:
                svo.start()
            svo.addImage(image, float(t))
            stage = svo.stage()
            n_obs = int(svo.lastNumObservations())
            self.last_processing_time = float(svo.lastProcessingTime())
            c_R = None
            if stage == self._svo_cpp.Stage.DEFAULT_FRAME:
                c_R = np.asarray(svo.lastFrame().T_f_w.inverse().translation(), dtype=float).reshape(3)
        del svo  # only _SvoSlot keeps the instance alive (so a reset destroys it right away)
        state = self._stage_map[stage]
        if (
            state is TrackingState.TRACKING
            and self._prev_state is TrackingState.LOST
            and not self.params.trust_relocalisation
        ):
            # SVO relocalises by aligning to the nearest keyframe from that keyframe's pose; after
            # a blackout with drift it can converge to a wrong pose and extend its map from there
            # (measured: a lasting 0.46 m offset after 0.5 s dark at 0.76 m/s). Start over instead.
            self.reset()
            return BackendResult(TrackingState.NOT_INITIALIZED, None, None, n_obs, 0.0, False)
        initialized_now = state is TrackingState.TRACKING and self._prev_state is TrackingState.INITIALIZING
        first_keyframe_now = (
            state is TrackingState.INITIALIZING and self._prev_state is TrackingState.NOT_INITIALIZED
        )
        if initialized_now:
            self.scale = self._config["map_scale"]
        self._prev_state = state
        if c_R is not None and not np.all(np.isfinite(c_R)):
            c_R = None
        quality = min(1.0, n_obs / self.params.max_fts) if state is TrackingState.TRACKING else 0.0
        return BackendResult(state, c_R, None, n_obs, quality, initialized_now, first_keyframe_now)

    def close(self) -> None:
        """Destroy this adapter's SVO instance quietly (its destructor logs)."""
        _SvoSlot.release(self, self._generation)
        self._generation = -1

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass
