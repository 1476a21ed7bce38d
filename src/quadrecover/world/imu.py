"""Simulated IMU (gyroscope + accelerometer, MPU-6000-like), a world sensor (see ``sensor.py``).

Measurement model per sample k at rate f_s = ``rate_hz`` (Δt = 1/f_s), per axis:

    gyro_k = sat(ω_B + b_g,k + σ_g n),                 σ_g = N_g √B
    acc_k  = sat(a_S + b_a,k + σ_a n),                 σ_a = N_a √B
    a_S    = R_WBᵀ (a_W − g) + ω̇ × r + ω × (ω × r)     (specific force at the IMU, lever arm r)
    b_k+1  = b_k + σ_b √Δt n                           (bias random walk)

N are noise densities (unit/√Hz), B the noise bandwidth (Hz; the datasheet's own relation:
0.005 °/s/√Hz × √(100 Hz) = 0.05 °/s rms "total noise at 100 Hz bandwidth"; default B = f_s/2,
unfiltered white noise up to Nyquist), n ~ N(0, 1), sat clips to ± range. At rest and level the
accelerometer reads (0, 0, +g). Parameters and their sources: ``params/sensors.yaml``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config import PARAMS_DIR, ConfigError, check_finite, check_nonnegative, check_positive, from_mapping, load_yaml
from ..messages import ImuSample
from ..vehicle import G
from .truth import TruthState


@dataclass(frozen=True, slots=True)
class ImuParams:
    rate_hz: float  # Hz, sample rate f_s
    gyro_noise_density: float  # rad/s/√Hz, white-noise density N_g
    gyro_bias_std: float  # rad/s, 1σ per axis of the initial gyro bias
    gyro_bias_random_walk: float  # rad/s²/√Hz, σ_b of the gyro bias random walk
    gyro_range: float  # rad/s, full scale (saturation)
    acc_noise_density: float  # m/s²/√Hz, white-noise density N_a
    acc_bias_std: float  # m/s², 1σ per axis of the initial accelerometer bias
    acc_bias_random_walk: float  # m/s³/√Hz, σ_b of the accelerometer bias random walk
    acc_range: float  # m/s², full scale (saturation)
    lever_arm_B: tuple[float, float, float]  # m, IMU position r from the centre of mass, body axes
    noise_bandwidth: float  # Hz, bandwidth B of the white noise: per-sample σ = N √B (≤ rate_hz / 2)

    def __post_init__(self) -> None:
        check_positive("rate_hz", self.rate_hz)
        for name in ("gyro_noise_density", "gyro_bias_std", "gyro_bias_random_walk",
                     "acc_noise_density", "acc_bias_std", "acc_bias_random_walk"):  # fmt: skip
            check_nonnegative(name, getattr(self, name))
        check_positive("noise_bandwidth", self.noise_bandwidth)
        if self.noise_bandwidth > 0.5 * self.rate_hz:
            raise ConfigError(f"noise_bandwidth ({self.noise_bandwidth} Hz) must not exceed rate_hz / 2 (Nyquist)")
        check_positive("gyro_range", self.gyro_range)
        check_positive("acc_range", self.acc_range)
        if len(self.lever_arm_B) != 3:
            raise ConfigError("lever_arm_B must have 3 entries")
        for i, r in enumerate(self.lever_arm_B):
            check_finite(f"lever_arm_B[{i}]", r)

    @property
    def gyro_noise_std(self) -> float:
        """rad/s, 1σ of the white noise of one sample, N_g √B."""
        return self.gyro_noise_density * math.sqrt(self.noise_bandwidth)

    @property
    def acc_noise_std(self) -> float:
        """m/s², 1σ of the white noise of one sample, N_a √B."""
        return self.acc_noise_density * math.sqrt(self.noise_bandwidth)


def load_imu_params(path: str | Path | None = None) -> ImuParams:
    data = load_yaml(path or PARAMS_DIR / "sensors.yaml")
    return from_mapping(ImuParams, data.get("imu", {}), "imu")


def specific_force_B(truth: TruthState, lever_arm_B) -> tuple[float, float, float]:
    """Ideal accelerometer reading a_S = R_WBᵀ (a_W − g) + ω̇ × r + ω × (ω × r), m/s², body axes."""
    return _specific_force(truth.q_WB.tolist(), truth.a_W.tolist(), truth.omega_B.tolist(), truth.alpha_B.tolist(),
                           lever_arm_B)  # fmt: skip


def _specific_force(q, a_W, omega, alpha, lever_arm_B) -> tuple[float, float, float]:
    qw, qx, qy, qz = q
    ax, ay, az = a_W
    az += G  # a_W − g with g = (0, 0, −G)
    # R_WBᵀ (a_W − g) = q⁻¹ ⊙ (a_W − g), written out
    tx = 2.0 * (-qy * az + qz * ay)
    ty = 2.0 * (-qz * ax + qx * az)
    tz = 2.0 * (-qx * ay + qy * ax)
    bx = ax + qw * tx + (-qy * tz + qz * ty)
    by = ay + qw * ty + (-qz * tx + qx * tz)
    bz = az + qw * tz + (-qx * ty + qy * tx)
    rx, ry, rz = lever_arm_B
    if rx == 0.0 and ry == 0.0 and rz == 0.0:
        return bx, by, bz
    wx, wy, wz = omega
    dx, dy, dz = alpha
    # ω × r, then ω × (ω × r), and ω̇ × r
    cx, cy, cz = wy * rz - wz * ry, wz * rx - wx * rz, wx * ry - wy * rx
    return (
        bx + (dy * rz - dz * ry) + (wy * cz - wz * cy),
        by + (dz * rx - dx * rz) + (wz * cx - wx * cz),
        bz + (dx * ry - dy * rx) + (wx * cy - wy * cx),
    )


class Imu:
    """An IMU that remembers its biases; plug into ``World.add_sensor``."""

    def __init__(self, params: ImuParams):
        self.params = params
        self.rate_hz = params.rate_hz
        self._bg = (0.0, 0.0, 0.0)  # rad/s, current true gyro bias b_g
        self._ba = (0.0, 0.0, 0.0)  # m/s², current true accelerometer bias b_a
        self._noise: list = []
        self._i = 0
        dt = 1.0 / params.rate_hz
        self._sg = params.gyro_noise_std
        self._sa = params.acc_noise_std
        self._rwg = params.gyro_bias_random_walk * math.sqrt(dt)  # rad/s per sample
        self._rwa = params.acc_bias_random_walk * math.sqrt(dt)  # m/s² per sample

    @property
    def gyro_bias(self) -> np.ndarray:
        """rad/s, the true gyro bias now (for tests and logs; the on-board stack never sees it)."""
        return np.array(self._bg)

    @property
    def acc_bias(self) -> np.ndarray:
        """m/s², the true accelerometer bias now."""
        return np.array(self._ba)

    def start(self, t0: float, rng: np.random.Generator) -> None:
        p = self.params
        n = rng.standard_normal(6).tolist()
        self._bg = tuple(p.gyro_bias_std * v for v in n[:3])
        self._ba = tuple(p.acc_bias_std * v for v in n[3:])
        self._noise: list = []  # standard normals, drawn in blocks (cheaper than per sample)
        self._i = 0

    def _draw(self, rng: np.random.Generator) -> list:
        if self._i >= len(self._noise):
            self._noise = rng.standard_normal((_BLOCK, 12)).tolist()
            self._i = 0
        n = self._noise[self._i]
        self._i += 1
        return n

    def sample(self, truth: TruthState, t: float, rng: np.random.Generator) -> ImuSample:
        p = self.params
        n0, n1, n2, n3, n4, n5, n6, n7, n8, n9, n10, n11 = self._draw(rng)
        wx, wy, wz = omega = truth.omega_B.tolist()
        sx, sy, sz = _specific_force(truth.q_WB.tolist(), truth.a_W.tolist(), omega, truth.alpha_B.tolist(),
                                     p.lever_arm_B)  # fmt: skip
        (bgx, bgy, bgz), (bax, bay, baz) = self._bg, self._ba
        sg, sa, gr, ar = self._sg, self._sa, p.gyro_range, p.acc_range
        gx, gy, gz = wx + bgx + sg * n0, wy + bgy + sg * n1, wz + bgz + sg * n2
        ax, ay, az = sx + bax + sa * n3, sy + bay + sa * n4, sz + baz + sa * n5
        b = np.array((gx, gy, gz, ax, ay, az))  # one allocation, two views
        gyro, acc = b[:3], b[3:]
        if not (-gr < gx < gr and -gr < gy < gr and -gr < gz < gr):
            np.clip(gyro, -gr, gr, out=gyro)  # saturation
        if not (-ar < ax < ar and -ar < ay < ar and -ar < az < ar):
            np.clip(acc, -ar, ar, out=acc)
        # bias random walk over one sample period
        rwg, rwa = self._rwg, self._rwa
        self._bg = (bgx + rwg * n6, bgy + rwg * n7, bgz + rwg * n8)
        self._ba = (bax + rwa * n9, bay + rwa * n10, baz + rwa * n11)
        return ImuSample(t, gyro, acc)


_BLOCK = 256  # samples of noise drawn at once
