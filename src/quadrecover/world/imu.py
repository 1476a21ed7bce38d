"""Simulated IMU (gyroscope + accelerometer, MPU-6000-like), a world sensor (see ``sensor.py``).

Measurement model per sample k at rate f_s = ``rate_hz`` (Δt = 1/f_s), per axis:

    gyro_k = sat(K_g M ω_B + b_g,k + σ_g n),           σ_g = N_g √B
    acc_k  = sat(K_a M a_S + b_a,k + σ_a n),           σ_a = N_a √B
    a_S    = R_WBᵀ (a_W − g) + ω̇ × r + ω × (ω × r)     (specific force at the IMU, lever arm r)
    b_k+1  = b_k + σ_b √Δt n                           (bias random walk)

M = R_SB is the sensor's misalignment to the body axes (a small rotation, ``misalignment``) and
K = diag(``gyro_scale``), diag(``acc_scale``) its scale factors (identity and 1 by default:
then they are skipped and the samples are those of the model without them). N are noise
densities (unit/√Hz), B the noise bandwidth (Hz; the datasheet's own relation:
0.005 °/s/√Hz × √(100 Hz) = 0.05 °/s rms "total noise at 100 Hz bandwidth"; default B = f_s/2,
unfiltered white noise up to Nyquist), n ~ N(0, 1), sat clips to ± range. At rest and level the
accelerometer reads (0, 0, +g). Parameters and their sources: ``params/sensors.yaml``.

The model is one numba-compiled function (``measure``); standard normals are drawn from the
sensor's generator in blocks of ``_BLOCK`` samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numba import njit

from ..config import (
    PARAMS_DIR,
    ConfigError,
    check_finite,
    check_nonnegative,
    check_positive,
    check_range,
    from_mapping,
    load_yaml,
)
from ..messages import ImuSample
from ..statevec import slots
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
    # rad/s and m/s², a fixed part of the biases at switch-on, added to the drawn one (the
    # world's truth: an uncalibrated or warmed-up IMU; params/spread.yaml draws it)
    gyro_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
    acc_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
    # 1, scale factor per axis (the world's truth: the MPU-6000 datasheet allows ±3 % of
    # sensitivity before calibration; params/spread.yaml draws ±2 %)
    gyro_scale: tuple[float, float, float] = (1.0, 1.0, 1.0)
    acc_scale: tuple[float, float, float] = (1.0, 1.0, 1.0)
    # rad, the sensor axes' rotation from the body axes as a rotation vector (mounting and the
    # chip's own cross-axis sensitivity, ±2 % on the datasheet; the spread draws up to 2°)
    misalignment: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        check_positive("rate_hz", self.rate_hz)
        for name in (
            "gyro_noise_density",
            "gyro_bias_std",
            "gyro_bias_random_walk",
            "acc_noise_density",
            "acc_bias_std",
            "acc_bias_random_walk",
        ):
            check_nonnegative(name, getattr(self, name))
        check_positive("noise_bandwidth", self.noise_bandwidth)
        if self.noise_bandwidth > 0.5 * self.rate_hz:
            raise ConfigError(
                f"noise_bandwidth ({self.noise_bandwidth} Hz) must not exceed rate_hz / 2 (Nyquist)"
            )
        check_positive("gyro_range", self.gyro_range)
        check_positive("acc_range", self.acc_range)
        if len(self.lever_arm_B) != 3:
            raise ConfigError("lever_arm_B must have 3 entries")
        for i, r in enumerate(self.lever_arm_B):
            check_finite(f"lever_arm_B[{i}]", r)
        for name, full_scale in (("gyro_bias", self.gyro_range), ("acc_bias", self.acc_range)):
            v = getattr(self, name)
            if len(v) != 3:
                raise ConfigError(f"{name} must have 3 entries")
            for i, b in enumerate(v):
                check_range(f"{name}[{i}]", b, -full_scale, full_scale)
        for name in ("gyro_scale", "acc_scale"):
            v = getattr(self, name)
            if len(v) != 3:
                raise ConfigError(f"{name} must have 3 entries")
            for i, k in enumerate(v):
                check_range(f"{name}[{i}]", k, 0.5, 1.5)
        if len(self.misalignment) != 3:
            raise ConfigError("misalignment must have 3 entries")
        for i, a in enumerate(self.misalignment):
            check_range(f"misalignment[{i}]", a, -0.2, 0.2)  # rad, about 11 deg: a mounting, not a flip

    @property
    def sensor_from_body(self) -> np.ndarray | None:
        """K_g M and K_a M as a (2, 3, 3) array (module doc), or None when both are identity."""
        unit = (1.0, 1.0, 1.0)
        if not any(self.misalignment) and tuple(self.gyro_scale) == unit and tuple(self.acc_scale) == unit:
            return None
        from scipy.spatial.transform import Rotation

        M = Rotation.from_rotvec(self.misalignment).as_matrix().T  # R_SB: body vectors into sensor axes
        return np.stack([np.diag(self.gyro_scale) @ M, np.diag(self.acc_scale) @ M])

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
    r = np.asarray(lever_arm_B, dtype=np.float64)
    return specific_force(
        _f64(truth.q_WB), _f64(truth.a_W), _f64(truth.omega_B), _f64(truth.alpha_B), r[0], r[1], r[2]
    )


def _f64(a) -> np.ndarray:
    return a if type(a) is np.ndarray and a.dtype == np.float64 else np.asarray(a, dtype=np.float64)


@njit(cache=True)
def specific_force(q, a_W, omega, alpha, rx, ry, rz):
    """a_S = R_WBᵀ (a_W − g) + ω̇ × r + ω × (ω × r) (m/s², body axes) of q_WB, a_W, ω_B, ω̇_B and lever arm r."""
    qw, qx, qy, qz = q[0], q[1], q[2], q[3]
    ax, ay, az = a_W[0], a_W[1], a_W[2]
    az += G  # a_W − g with g = (0, 0, −G)
    # R_WBᵀ (a_W − g) = q⁻¹ ⊙ (a_W − g), written out
    tx = 2.0 * (-qy * az + qz * ay)
    ty = 2.0 * (-qz * ax + qx * az)
    tz = 2.0 * (-qx * ay + qy * ax)
    bx = ax + qw * tx + (-qy * tz + qz * ty)
    by = ay + qw * ty + (-qz * tx + qx * tz)
    bz = az + qw * tz + (-qx * ty + qy * tx)
    if rx == 0.0 and ry == 0.0 and rz == 0.0:
        return bx, by, bz
    wx, wy, wz = omega[0], omega[1], omega[2]
    dx, dy, dz = alpha[0], alpha[1], alpha[2]
    # ω × r, then ω × (ω × r), and ω̇ × r
    cx, cy, cz = wy * rz - wz * ry, wz * rx - wx * rz, wx * ry - wy * rx
    return (
        bx + (dy * rz - dz * ry) + (wy * cz - wz * cy),
        by + (dz * rx - dx * rz) + (wz * cx - wx * cz),
        bz + (dx * ry - dy * rx) + (wx * cy - wy * cx),
    )


# Layout of the IMU's state vector: lever arm, biases (true, now), per-sample constants.
# (σ_g, σ_a, gyro/acc range, random-walk steps per sample; then the next row of the noise block)
# _MIS: 1.0 if K M is not identity, then _KMG, _KMA: K_g M and K_a M (3 × 3, row-major).
_R, _BG, _BA, _SG, _SA, _GR, _AR, _RWG, _RWA, _ROW, _MIS, _KMG, _KMA, _SIZE = slots(
    "imu state", r=3, bg=3, ba=3, sg=1, sa=1, gr=1, ar=1, rwg=1, rwa=1, row=1, mis=1, kmg=9, kma=9
)


@njit(cache=True, inline="always")
def _rotate(st, o, x, y, z):
    """The 3 × 3 matrix at st[o:o + 9] (row-major) times (x, y, z)."""
    return (
        st[o] * x + st[o + 1] * y + st[o + 2] * z,
        st[o + 3] * x + st[o + 4] * y + st[o + 5] * z,
        st[o + 6] * x + st[o + 7] * y + st[o + 8] * z,
    )


@njit(cache=True)
def _sat(x, r):
    """Saturation to ±r (NaN stays NaN)."""
    return r if x > r else (-r if x < -r else x)


@njit(cache=True)
def measure(q, a_W, omega, alpha, st, noise, i, out):
    """One IMU sample into out (6: gyro, acc) from the truth arrays and standard normals n = noise[i] (12).

    gyro = sat(K_g M ω + b_g + σ_g n), acc = sat(K_a M a_S + b_a + σ_a n), then b += σ_b √Δt n
    (random walk);
    st is the IMU's state vector (layout ``_R`` … ``_RWA``), updated in place.
    """
    n = noise[i]
    sx, sy, sz = specific_force(q, a_W, omega, alpha, st[_R], st[_R + 1], st[_R + 2])
    wx, wy, wz = omega[0], omega[1], omega[2]
    if st[_MIS] != 0.0:  # into the sensor's axes, with its scale factors
        wx, wy, wz = _rotate(st, _KMG, wx, wy, wz)
        sx, sy, sz = _rotate(st, _KMA, sx, sy, sz)
    sg, sa, gr, ar = st[_SG], st[_SA], st[_GR], st[_AR]
    out[0] = _sat(wx + st[_BG] + sg * n[0], gr)
    out[1] = _sat(wy + st[_BG + 1] + sg * n[1], gr)
    out[2] = _sat(wz + st[_BG + 2] + sg * n[2], gr)
    out[3] = _sat(sx + st[_BA] + sa * n[3], ar)
    out[4] = _sat(sy + st[_BA + 1] + sa * n[4], ar)
    out[5] = _sat(sz + st[_BA + 2] + sa * n[5], ar)
    # bias random walk over one sample period
    rwg, rwa = st[_RWG], st[_RWA]
    for i in range(3):
        st[_BG + i] += rwg * n[6 + i]
        st[_BA + i] += rwa * n[9 + i]


@njit(cache=True)
def imu_sample(st, noise, q, a_W, omega, alpha, out):
    """The next sample into out (6: gyro, acc) with the next row of the noise block (``measure``)."""
    i = int(st[_ROW])
    measure(q, a_W, omega, alpha, st, noise, i, out)
    st[_ROW] = i + 1


class Imu:
    """An IMU that remembers its biases; plug into ``World.add_sensor``.

    ``st`` (layout ``_R`` … ``_ROW``) and ``noise`` (a block of standard normals, refilled in
    place) are what ``imu_sample`` reads; a world that runs the IMU compiled keeps them in
    its own vector (``World``)."""

    def __init__(self, params: ImuParams):
        self.params = params
        self.rate_hz = params.rate_hz
        dt = 1.0 / params.rate_hz
        st = np.zeros(_SIZE)
        st[_R : _R + 3] = params.lever_arm_B
        st[_SG], st[_SA] = params.gyro_noise_std, params.acc_noise_std
        st[_GR], st[_AR] = params.gyro_range, params.acc_range
        st[_RWG] = params.gyro_bias_random_walk * math.sqrt(dt)  # rad/s per sample
        st[_RWA] = params.acc_bias_random_walk * math.sqrt(dt)  # m/s² per sample
        st[_ROW] = BLOCK  # no noise drawn yet
        km = params.sensor_from_body
        if km is not None:
            st[_MIS] = 1.0
            st[_KMG : _KMG + 9], st[_KMA : _KMA + 9] = km[0].ravel(), km[1].ravel()
        self.st = st  # lever arm, biases b_g, b_a (zero until start), constants, noise row
        self.noise = np.empty((BLOCK, 12))

    @property
    def gyro_bias(self) -> np.ndarray:
        """rad/s, the true gyro bias now (for tests and logs; the on-board stack never sees it)."""
        return self.st[_BG : _BG + 3].copy()

    @property
    def acc_bias(self) -> np.ndarray:
        """m/s², the true accelerometer bias now."""
        return self.st[_BA : _BA + 3].copy()

    def start(self, t0: float, rng: np.random.Generator) -> None:
        p = self.params
        n = rng.standard_normal(6)
        self.st[_BG : _BG + 3] = p.gyro_bias_std * n[:3]
        self.st[_BA : _BA + 3] = p.acc_bias_std * n[3:]
        if any(p.gyro_bias) or any(p.acc_bias):  # a fixed part at switch-on (none by default)
            self.st[_BG : _BG + 3] += p.gyro_bias
            self.st[_BA : _BA + 3] += p.acc_bias
        self.st[_ROW] = BLOCK  # standard normals are drawn in blocks (cheaper than per sample)

    def ensure_noise(self, rng: np.random.Generator) -> None:
        """Draw the next block of standard normals when the current one is used up."""
        if self.st[_ROW] >= BLOCK:
            rng.standard_normal(out=self.noise)
            self.st[_ROW] = 0.0

    def sample(self, truth: TruthState, t: float, rng: np.random.Generator) -> ImuSample:
        self.ensure_noise(rng)
        b = np.empty(6)  # one allocation, two views
        imu_sample(self.st, self.noise, truth.q_WB, truth.a_W, truth.omega_B, truth.alpha_B, b)
        return ImuSample(t, b[:3], b[3:])


BLOCK = 256  # samples of noise drawn at once
ROW = _ROW  # the slot of st that holds the next row of the noise block
SIZE = _SIZE  # the length of st
