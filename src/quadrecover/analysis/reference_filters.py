"""Reference orientation filters run on the same samples as the on-board estimator.

Well-kept third-party implementations, used as they are published, 6D (gyro + accelerometer,
no magnetometer), at the log's mean sample rate:
- Madgwick and Mahony from ``ahrs`` (pure Python: about 0.1 ms per sample, so Mahony is
  opt-in for long files);
- VQF from ``vqf`` (Laidig & Seel 2023, the authors of the BROAD benchmark; compiled), with
  its rest detection and gyro-bias estimation.
All return ``q_WB`` as (N, 4) Hamilton [w, x, y, z], rotating sensor vectors into a z-up
world frame (checked against ground truth: the gravity direction agrees to < 1° on BROAD).
Heading is unobservable without a magnetometer, so only the tilt is compared.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

REFERENCE_FILTERS = ("madgwick", "mahony", "vqf")


def _rate_hz(t: np.ndarray) -> float:
    return float((len(t) - 1) / (t[-1] - t[0]))


def run_madgwick(t: np.ndarray, gyro_B: np.ndarray, acc_B: np.ndarray) -> np.ndarray:
    """ahrs.filters.Madgwick with its default IMU gain (β = 0.033)."""
    from ahrs.filters import Madgwick

    f = Madgwick(gyr=np.ascontiguousarray(gyro_B), acc=np.ascontiguousarray(acc_B), frequency=_rate_hz(t))
    return np.asarray(f.Q, dtype=float)


def run_mahony(t: np.ndarray, gyro_B: np.ndarray, acc_B: np.ndarray) -> np.ndarray:
    """ahrs.filters.Mahony with its default gains (k_P = 1, k_I = 0.3)."""
    from ahrs.filters import Mahony

    f = Mahony(gyr=np.ascontiguousarray(gyro_B), acc=np.ascontiguousarray(acc_B), frequency=_rate_hz(t))
    return np.asarray(f.Q, dtype=float)


def run_vqf(t: np.ndarray, gyro_B: np.ndarray, acc_B: np.ndarray) -> np.ndarray:
    """vqf.VQF (online, causal) with its default parameters, 6D output."""
    from vqf import VQF

    f = VQF(1.0 / _rate_hz(t))
    out = f.updateBatch(np.ascontiguousarray(gyro_B, dtype=float), np.ascontiguousarray(acc_B, dtype=float))
    return np.asarray(out["quat6D"], dtype=float)


RUNNERS: dict[str, Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]] = {
    "madgwick": run_madgwick,
    "mahony": run_mahony,
    "vqf": run_vqf,
}
