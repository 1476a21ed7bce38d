"""Rendered camera sequences for the vision tests: truth poses plus the images the camera sees."""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from quadrecover.geometry import q_from_rpy, q_to_rot
from quadrecover.messages import ImageFrame
from quadrecover.world.camera import Camera, CameraFaults, load_camera_config
from quadrecover.world.truth import TruthState

RATE_HZ = 50.0  # Hz, the default camera rate


@dataclasses.dataclass(frozen=True)
class Sequence:
    t: np.ndarray  # s, (N,)
    p_W: np.ndarray  # m, body positions (N, 3)
    q_WB: np.ndarray  # body attitudes (N, 4)
    frames: tuple  # ImageFrame per sample

    def truth_in_first_body_frame(self, i0: int) -> tuple[np.ndarray, np.ndarray]:
        """Body positions and rotations R_VB expressed in V = body frame at sample i0."""
        R0 = q_to_rot(self.q_WB[i0])
        p = (self.p_W - self.p_W[i0]) @ R0
        R = np.array([R0.T @ q_to_rot(q) for q in self.q_WB])
        return p, R


def drift_pose(t: float, height: float = 1.5, v=(0.7, 0.3), wobble: float = 0.03):
    """Constant-height drift with a small attitude wobble (stage 3 of the paper)."""
    p = np.array([v[0] * t, v[1] * t, height + 0.02 * np.sin(2.0 * t)])
    q = q_from_rpy(wobble * np.sin(3.1 * t), wobble * np.sin(2.3 * t + 1.0), 0.2 + 0.05 * np.sin(t))
    return p, q


def render_sequence(
    duration: float = 5.0,
    faults: CameraFaults | None = None,
    seed: int = 0,
    pose=drift_pose,
    **camera_overrides,
) -> Sequence:
    cam_p, ground, _ = load_camera_config()
    cam_p = dataclasses.replace(cam_p, **camera_overrides)
    camera = Camera(cam_p, ground, faults)
    rng = np.random.default_rng(seed)
    camera.start(0.0, rng)
    n = int(round(duration * RATE_HZ))
    ts = np.arange(n) / RATE_HZ
    P, Q, frames = [], [], []
    for t in ts:
        p, q = pose(float(t))
        truth = TruthState(float(t), p, np.zeros(3), q, np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(4))
        frames.append(ImageFrame(float(t), camera.expose(truth, float(t), rng)))
        P.append(p)
        Q.append(q)
    return Sequence(ts, np.array(P), np.array(Q), tuple(frames))


@functools.cache
def drift_sequence() -> Sequence:
    return render_sequence(5.0)


@functools.cache
def blackout_sequence() -> Sequence:
    return render_sequence(5.0, CameraFaults(blackout=(1.5, 2.0)), seed=1)


def run_frontend(frontend, seq: Sequence, hint: bool = True):
    """Feed every frame with the true height and attitude as hints; per-frame (state, measurement)."""
    out = []
    for i, frame in enumerate(seq.frames):
        h = float(seq.p_W[i, 2]) if hint else float("nan")
        m = frontend.update(frame, h, seq.q_WB[i] if hint else None)
        out.append((frontend.state, m))
    return out
