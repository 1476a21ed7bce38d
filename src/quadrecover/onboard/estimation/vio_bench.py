"""Timing of the visual-inertial EKF (``vio.py``) on a seeded synthetic hover stream.

``run_benchmarks()`` (wired into ``quadrecover bench``) feeds 500 Hz IMU, 50 Hz VO (30 ms
latency) and 100 Hz range samples in arrival order and times each call by message type, plus
the whole cost per simulated second, as wall time and as the process's CPU time (on a shared,
loaded machine the wall time also counts other processes). The 500 Hz call only propagates the nominal state; the
covariance is propagated lazily at VO/range updates (see ``vio`` module doc).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from ...benchtools import BenchResult
from ...messages import ImuSample, RangeSample
from ...vehicle import G
from .vio import VisualInertialEkf, load_vio_params

IMU_RATE, VO_RATE, RANGE_RATE = 500.0, 50.0, 100.0  # Hz
LATENCY = 0.03  # s, camera capture to arrival


@dataclass(frozen=True, slots=True)
class _Meas:
    """A VO measurement in the front-end's shape (see onboard.vision.frontend.VisualMeasurement)."""

    t: float
    p_V: np.ndarray
    q_V: np.ndarray | None
    n_features: int = 120
    quality: float = 0.9
    session: int = 1


def _stream(duration: float, rng: np.random.Generator, rotation: bool) -> list[tuple[float, int, object]]:
    """Hover at 1 m: level, noisy IMU (MPU-6000 densities), VO at the origin with 5 mm noise."""
    n = int(duration * IMU_RATE)
    gyro = rng.normal(0.0, 8.7e-5 * math.sqrt(IMU_RATE), (n, 3))
    acc = np.array([0.0, 0.0, G]) + rng.normal(0.0, 3.9e-3 * math.sqrt(IMU_RATE), (n, 3))
    ev: list[tuple[float, int, object]] = [
        ((k + 1) / IMU_RATE, 0, ImuSample((k + 1) / IMU_RATE, gyro[k], acc[k])) for k in range(n)
    ]
    q = np.array([1.0, 0.0, 0.0, 0.0]) if rotation else None
    for k in range(int(duration * VO_RATE)):
        t = (k + 1) / VO_RATE
        ev.append((t + LATENCY, 1, _Meas(t, rng.normal(0.0, 0.005, 3), q)))
    for k in range(int(duration * RANGE_RATE)):
        t = (k + 1) / RANGE_RATE + 0.003
        ev.append((t, 2, RangeSample(t, 1.0 + rng.normal(0.0, 0.02))))
    ev.sort(key=lambda e: (e[0], e[1]))
    return ev


def _timed_run(
    duration: float, rotation: bool
) -> tuple[dict[int, np.ndarray], float, float, VisualInertialEkf]:
    """Per-call wall times (µs) by message kind, and wall and CPU seconds per simulated second."""
    ekf = VisualInertialEkf(load_vio_params())
    events = _stream(duration, np.random.default_rng(0), rotation)
    calls = (ekf.update_imu, ekf.update_vision, ekf.update_range)
    times: dict[int, list[float]] = {0: [], 1: [], 2: []}
    clock = time.perf_counter
    last_vo = None
    i_start = 0
    for i, (t_arr, kind, msg) in enumerate(events):  # warm-up: initialise and converge (2 s)
        if t_arr > 2.0:
            i_start = i
            break
        if kind == 1:
            last_vo = msg
        if not ekf.initialized and kind == 0 and t_arr >= 1.0 and last_vo is not None:
            ekf.initialize(msg.t, np.array([1.0, 0.0, 0.0, 0.0]), 1.0, 0.0, last_vo, 1.0)
        calls[kind](msg)
    timed = events[i_start:]
    wall0, cpu0 = clock(), time.thread_time()
    for _, kind, msg in timed:
        t0 = clock()
        calls[kind](msg)
        times[kind].append(clock() - t0)
    wall, cpu = clock() - wall0, time.thread_time() - cpu0
    span = timed[-1][0] - timed[0][0]
    return {k: np.array(v) * 1e6 for k, v in times.items()}, wall / span, cpu / span, ekf


def run_benchmarks(duration: float = 12.0) -> list[BenchResult]:
    results = []
    for rotation in (True, False):
        label = "pose" if rotation else "position-only"
        times, wall, cpu, ekf = _timed_run(duration, rotation)
        if ekf.diverged or not ekf.ready:
            raise RuntimeError(f"vio bench stream diverged: {ekf.divergence_reason}")
        names = {
            0: ("vio update_imu (nominal propagation, 500 Hz)", "aim <= 20 us"),
            1: (
                f"vio update_vision ({label}, 30 ms latency: cov. propagation + update + re-propagation)",
                "aim <= 50 us (issue 20)",
            ),
            2: ("vio update_range (queue; fused with the next VO frame)", "aim <= 5 us"),
        }
        for kind, (name, note) in names.items():
            if kind != 1 and not rotation:
                continue  # the IMU and range paths do not depend on the VO kind
            x = times[kind]
            results.append(
                BenchResult(name, float(np.median(x)), float(np.percentile(x, 90)), "us", len(x), note)
            )
        span = int(duration - 2.0)
        for what, x in (("wall", wall), ("CPU", cpu)):
            results.append(
                BenchResult(
                    f"vio per simulated second ({label}: 500 IMU + 50 VO + 100 range), {what} time",
                    x * 1e3,
                    x * 1e3,
                    "ms",
                    span,
                    f"{1.0 / x:.0f}x real time; aim <= 30 ms",
                )
            )
    return results


if __name__ == "__main__":  # pragma: no cover
    for r in run_benchmarks():
        print(f"{r.name:95s} {r.median:9.2f} {r.p90:9.2f} {r.unit:3s} n={r.n:6d}  {r.note}")
