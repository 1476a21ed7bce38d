"""One interface to the visual-odometry front-ends (issue 4, paper Sec. III-B stage 3, Sec. IV-A).

The paper runs SVO [15] on the down-looking camera and hands its unscaled pose to MSF. Here a
front-end takes ``ImageFrame`` messages and returns a ``VisualMeasurement``; the back-end is
either the original SVO 1.0 (``svo_backend``) or the OpenCV VO written here (``own_vo``).

Frames and scale (pinned here, used by the EKF):
- V, the vision frame, is the *body* frame at the first keyframe of the current VO session
  (the camera frame of that keyframe moved to the body origin with the known extrinsics).
  A new session starts after every ``reset()`` or re-initialisation; ``session`` counts them so
  the EKF can re-align V to W.
- ``p_V`` is the position of the body origin in V, ``q_V`` the body attitude in V (q_VB,
  Hamilton [w, x, y, z]); ``q_V`` is None when the back-end gives no rotation (SVO binding).
- Scale: at initialisation the map is scaled so that the camera's distance to the ground
  plane equals the metric height hint (tilt-compensated height of the body from the on-board
  height filter, corrected by the camera lever arm) -- the paper's "initial scale corresponding
  to the current height estimate". So ``p_V`` is in metres *as of initialisation*; the VO
  scale then drifts slowly, which the EKF's scale state absorbs. ``scale`` reports the factor
  that was applied (metres per raw VO unit).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np


class TrackingState(enum.Enum):
    """Where the front-end is in its life cycle."""

    NOT_INITIALIZED = "no map yet; waiting for a first keyframe"
    INITIALIZING = "first keyframe taken; waiting for enough disparity to build the map"
    TRACKING = "pose tracked against the map; measurements are valid"
    LOST = "tracking lost; relocalising against the last keyframe (or reset() to start over)"


@dataclass(frozen=True, slots=True)
class VisualMeasurement:
    """A pose from the VO, valid only while TRACKING."""

    t: float  # s, mid-exposure time of the image it came from (ImageFrame.t)
    p_V: np.ndarray  # m (metric at initialisation, see module doc), body origin in V, shape (3,)
    q_V: np.ndarray | None  # q_VB [w, x, y, z], body attitude in V, shape (4,); None if not given
    n_features: int  # number of features used for this pose (inliers)
    quality: float  # in [0, 1]: tracking quality (inlier ratio x coverage); low = do not trust
    session: int = 0  # increments at every (re-)initialisation: a new V frame and a new scale
    scale: float = 1.0  # metres per raw VO unit, fixed at initialisation from the height hint
