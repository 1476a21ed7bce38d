"""Simulated down-looking range sensor (TeraRanger One-like), a world sensor (see ``sensor.py``).

The beam points along body −z from ``offset_B``. Over the flat ground z = 0 it hits at
distance d = h_S / cos θ, h_S the sensor's height and θ the tilt (angle between body −z and
world −z), so d = h / cos(tilt). "No reading" (NaN) when the beam points at or above the
horizon, hits at more than ``max_incidence`` from the normal, or d is outside
[min_range, max_range]; optional dropouts (NaN) and outliers (uniform in range) model
sunlight. Parameters and sources: ``params/sensors.yaml``. The beam geometry is compiled
(``beam_range``); noise, dropouts and outliers are a few float operations per sample.
"""

from __future__ import annotations

import math
from statistics import NormalDist
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numba import njit

from ..config import PARAMS_DIR, ConfigError, check_finite, check_nonnegative, check_positive, check_range, from_mapping, load_yaml
from ..messages import RangeSample
from .truth import TruthState

NO_READING = float("nan")


@dataclass(frozen=True, slots=True)
class RangefinderParams:
    rate_hz: float  # Hz, sample rate
    min_range: float  # m, closest distance that gives a reading
    max_range: float  # m, farthest distance that gives a reading
    noise_std: float  # m, 1σ of the distance noise
    resolution: float  # m, output quantisation step (0 = none)
    max_incidence: float  # rad, largest beam angle from the ground normal that still reads
    outlier_prob: float  # probability per sample of an outlier, uniform in [min_range, max_range]
    dropout_prob: float  # probability per sample of no reading
    offset_B: tuple[float, float, float]  # m, sensor position from the centre of mass, body axes

    def __post_init__(self) -> None:
        check_positive("rate_hz", self.rate_hz)
        check_nonnegative("min_range", self.min_range)
        check_positive("max_range", self.max_range)
        if self.min_range >= self.max_range:
            raise ConfigError("min_range must be below max_range")
        check_nonnegative("noise_std", self.noise_std)
        check_nonnegative("resolution", self.resolution)
        check_range("max_incidence", self.max_incidence, 0.0, math.pi / 2)
        check_range("outlier_prob", self.outlier_prob, 0.0, 1.0)
        check_range("dropout_prob", self.dropout_prob, 0.0, 1.0)
        if len(self.offset_B) != 3:
            raise ConfigError("offset_B must have 3 entries")
        for i, r in enumerate(self.offset_B):
            check_finite(f"offset_B[{i}]", r)


def load_rangefinder_params(path: str | Path | None = None) -> RangefinderParams:
    data = load_yaml(path or PARAMS_DIR / "sensors.yaml")
    return from_mapping(RangefinderParams, data.get("rangefinder", {}), "rangefinder")


def true_range(truth: TruthState, params: RangefinderParams) -> float:
    """Noise-free distance along body −z to the ground z = 0 (m), NaN if no reading."""
    return beam_range(truth.q_WB, truth.p_W, _geometry(params))


def _geometry(p: RangefinderParams) -> np.ndarray:
    """The vector ``beam_range`` reads: offset_B (3), cos(max_incidence), min_range, max_range."""
    return np.array([*p.offset_B, math.cos(p.max_incidence), p.min_range, p.max_range])


@njit(cache=True)
def beam_range(q, p_W, geo):
    """d = h_S / cos(tilt) along body −z from the sensor at height h_S (m), NaN past the limits in geo."""
    qw, qx, qy, qz = q[0], q[1], q[2], q[3]
    cos_tilt = 1.0 - 2.0 * (qx * qx + qy * qy)  # world z of body z = cos(tilt)
    if cos_tilt <= geo[3]:
        return np.nan  # beam above the horizon, or glancing
    ox, oy, oz = geo[0], geo[1], geo[2]
    h = p_W[2]
    if ox != 0.0 or oy != 0.0 or oz != 0.0:  # world z of R_WB offset
        h += 2.0 * (qx * qz - qw * qy) * ox + 2.0 * (qy * qz + qw * qx) * oy + cos_tilt * oz
    if h <= 0.0:
        return np.nan
    d = h / cos_tilt
    if d < geo[4] or d > geo[5]:
        return np.nan
    return d


def _probit(u: float) -> float:
    """Standard normal quantile of u in (0, 1) (so one uniform draw gives the Gaussian noise)."""
    return _ND.inv_cdf(min(max(u, 1e-300), 1.0 - 1e-16))


_ND = NormalDist()
_BLOCK = 256  # samples of random numbers drawn at once


class Rangefinder:
    """Plug into ``World.add_sensor``; no state besides its parameters."""

    def __init__(self, params: RangefinderParams):
        self.params = params
        self.rate_hz = params.rate_hz
        self._geo = _geometry(params)
        self._u: list = []
        self._i = 0

    def start(self, t0: float, rng: np.random.Generator) -> None:
        self._u: list = []  # uniforms (dropout, outlier, outlier value, noise), drawn in blocks
        self._i = 0

    def sample(self, truth: TruthState, t: float, rng: np.random.Generator) -> RangeSample:
        p = self.params
        if self._i >= len(self._u):
            self._u = rng.random((_BLOCK, 4)).tolist()
            self._i = 0
        u_drop, u_out, u_val, u_n = self._u[self._i]
        self._i += 1
        if u_drop < p.dropout_prob:
            return RangeSample(t, NO_READING)
        if u_out < p.outlier_prob:
            d = p.min_range + u_val * (p.max_range - p.min_range)
        else:
            d = beam_range(truth.q_WB, truth.p_W, self._geo)
            if d != d:
                return RangeSample(t, NO_READING)
            d += p.noise_std * _probit(u_n)
        if p.resolution > 0.0:
            d = round(d / p.resolution) * p.resolution
        d = min(max(d, p.min_range), p.max_range)
        return RangeSample(t, d)
