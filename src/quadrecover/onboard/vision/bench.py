"""Benchmarks of the VO front-ends (``quadrecover bench`` collects ``run_benchmarks``).

The on-board package may not use the simulated camera (``quadrecover.world``), so the frames
here come from a small stand-in made the same way: scikit-image's ground photographs warped
through the exact plane homography of a down-looking 752x480 camera drifting at 1.5 m and
0.76 m/s with a small attitude wobble, plus 2 DN noise. The render time of the real camera is
``quadrecover.world.camera.run_benchmarks``.

Per back-end: median and p90 wall time per frame over the tracking part of a 5 s sequence, and
the initialisation frames separately (the homography/first-map step is the slow frame).
"""

from __future__ import annotations

import math
import time

import cv2
import numpy as np

from ...benchtools import BenchResult
from ...geometry import q_from_rpy, q_to_rot
from ...messages import ImageFrame
from .frontend import R_BC, TrackingState, VisualFrontend, load_vision_config

_RATE_HZ = 50.0  # Hz, camera rate
_PX_PER_M = 256.0  # texels per metre of the stand-in ground


def _stand_in_ground() -> np.ndarray:
    from skimage import data as skdata

    a, b, c = skdata.grass(), skdata.gravel(), skdata.brick()
    return np.block([[a, b[:, ::-1]], [c.T, a[::-1, :]]])  # 1024 x 1024 texels = 4 m, tiled by wrap


def bench_frames(
    duration: float = 5.0, seed: int = 0, binning: int = 1
) -> tuple[list[ImageFrame], np.ndarray, np.ndarray]:
    """Frames, body heights (m) and attitudes q_WB of the stand-in drift sequence, as the camera
    binned ``binning`` x ``binning`` delivers them (from a ground reduced as much, not aliased)."""
    image = load_vision_config().binned(binning).calibration.image()
    K = image.K
    t_BC = np.asarray(image.t_BC)
    ground = _stand_in_ground()
    for _ in range(binning.bit_length() - 1):
        ground = cv2.pyrDown(ground)
    n_tex = ground.shape[0]
    s = _PX_PER_M / binning
    A = np.array([[s, 0.0, n_tex / 2], [0.0, s, n_tex / 2], [0.0, 0.0, 1.0]])
    rng = np.random.default_rng(seed)
    frames, heights, qs = [], [], []
    for k in range(int(duration * _RATE_HZ)):
        t = k / _RATE_HZ
        p = np.array([0.7 * t, 0.3 * t, 1.5 + 0.02 * math.sin(2.0 * t)])
        q = q_from_rpy(0.03 * math.sin(3.1 * t), 0.03 * math.sin(2.3 * t + 1.0), 0.2 + 0.05 * math.sin(t))
        R_WB = q_to_rot(q)
        R_CW = (R_WB @ R_BC).T
        p_WC = p + R_WB @ t_BC
        H = K @ np.column_stack((R_CW[:, 0], R_CW[:, 1], -R_CW @ p_WC))  # ground (x, y, 1) -> pixel
        img = cv2.warpPerspective(
            ground,
            A @ np.linalg.inv(H),
            (image.width, image.height),
            flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
            borderMode=cv2.BORDER_WRAP,
        )
        img = np.clip(img + rng.normal(0.0, 2.0, img.shape), 0, 255).astype(np.uint8)
        frames.append(ImageFrame(t, img))
        heights.append(p[2])
        qs.append(q)
    return frames, np.array(heights), np.array(qs)


def time_backend(
    backend: str, frames, heights, qs, binning: int = 1
) -> tuple[np.ndarray, np.ndarray, VisualFrontend]:
    """Per-frame wall times (s) while tracking and while initialising, and the front-end after."""
    fe = VisualFrontend(load_vision_config().binned(binning), backend=backend)
    tracking, initialising = [], []
    clock = time.perf_counter
    for frame, h, q in zip(frames, heights, qs):
        before = fe.state
        t0 = clock()
        fe.update(frame, float(h), q)
        dt = clock() - t0
        (tracking if before is TrackingState.TRACKING else initialising).append(dt)
    return np.array(tracking), np.array(initialising), fe


def run_benchmarks() -> list[BenchResult]:
    full, binned = bench_frames(), bench_frames(binning=2)
    out = []
    for backend, binning, sequence in (("own", 1, full), ("own", 2, binned), ("svo", 1, full)):
        try:
            tracking, initialising, fe = time_backend(backend, *sequence, binning)
        except ImportError as exc:  # svo-cpp missing: say so, do not fail the bench
            out.append(BenchResult(f"VO {backend}: unavailable ({exc})", math.nan, math.nan, "us", 0))
            continue
        if len(tracking):
            us = tracking * 1e6
            size = "752x480" if binning == 1 else f"binned {binning}x{binning}, 376x240"
            out.append(
                BenchResult(
                    f"VO {backend} per frame while tracking ({size})",
                    float(np.median(us)),
                    float(np.percentile(us, 90)),
                    "us",
                    len(us),
                    "aim <= 800 us (issue 20)"
                    if backend == "own"
                    else "aim <= 5000 us (>= 4x the 50 Hz frame budget)",
                )
            )
        if len(initialising) and binning == 1:
            us = initialising * 1e6
            out.append(
                BenchResult(
                    f"VO {backend} per frame before tracking",
                    float(np.median(us)),
                    float(np.max(us)),
                    "us",
                    len(us),
                    "p90 column = slowest frame (map creation)",
                )
            )
    return out


if __name__ == "__main__":
    for r in run_benchmarks():
        print(f"{r.name}: median {r.median:.1f} {r.unit}, p90 {r.p90:.1f} {r.unit} (n={r.n}) {r.note}")
