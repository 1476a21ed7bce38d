"""Simulated down-looking range sensor (TeraRanger One-like), a world sensor (see ``sensor.py``).

The beam points along body −z from ``offset_B``. Over the flat ground z = 0 it hits at
distance d = h_S / cos θ, h_S the sensor's height and θ the tilt (angle between body −z and
world −z), so d = h / cos(tilt). Over a sloped ground (``see_ground``) the same with h_S and θ
measured from the ground's normal. "No reading" (NaN) when the beam points at or above the
horizon, hits at more than ``max_incidence`` from the normal, or d is outside
[min_range, max_range]; optional dropouts (NaN) and outliers (uniform in range) model
sunlight. Parameters and sources: ``params/sensors.yaml``. A sample is one compiled call
(``range_measure``: the beam geometry ``beam_range``, then noise, dropouts and outliers from
four uniforms), so that the simulator's compiled flight loop runs the same code.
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
from ..messages import RangeSample
from ..statevec import slots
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
    # rad, the beam's tilt from body −z as a rotation vector about body x and y (the world's
    # truth: a mounting error; the stack assumes −z; params/spread.yaml draws up to 2°)
    mount_tilt: tuple[float, float] = (0.0, 0.0)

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
        if len(self.mount_tilt) != 2:
            raise ConfigError("mount_tilt must have 2 entries")
        for i, a in enumerate(self.mount_tilt):
            check_range(f"mount_tilt[{i}]", a, -0.2, 0.2)  # rad, about 11 deg

    @property
    def beam_B(self) -> tuple[float, float, float]:
        """The beam's direction, body axes: −z tilted by ``mount_tilt``."""
        from scipy.spatial.transform import Rotation

        b = Rotation.from_rotvec([self.mount_tilt[0], self.mount_tilt[1], 0.0]).apply([0.0, 0.0, -1.0])
        return float(b[0]), float(b[1]), float(b[2])


def load_rangefinder_params(path: str | Path | None = None) -> RangefinderParams:
    data = load_yaml(path or PARAMS_DIR / "sensors.yaml")
    return from_mapping(RangefinderParams, data.get("rangefinder", {}), "rangefinder")


def true_range(truth: TruthState, params: RangefinderParams, ground=None) -> float:
    """Noise-free distance along the beam (body −z, tilted by ``mount_tilt``) to the ground
    (m; level z = 0, or ``ground``, a ``dynamics.GroundParams``), NaN if no reading."""
    geo = _geometry(params)
    if ground is not None:
        _see_ground(geo, ground)
    return beam_range(truth.q_WB, truth.p_W, geo)


def _see_ground(geo: np.ndarray, ground) -> None:
    """The ground plane (``dynamics.GroundParams``) into a rangefinder vector (G_SLOPED, G_NORMAL)."""
    geo[G_SLOPED] = float(ground.sloped)
    geo[G_NORMAL : G_NORMAL + 3] = ground.normal


# The vector ``beam_range`` and ``range_measure`` read, and the next row of the uniforms block.
(
    G_OFFSET,  # 3: m, sensor offset in body axes
    G_COS_MAX_INCIDENCE,
    G_MIN_RANGE,  # m
    G_MAX_RANGE,  # m
    G_NOISE_STD,  # m
    G_RESOLUTION,  # m
    G_OUTLIER_PROB,
    G_DROPOUT_PROB,
    G_ROW,
    G_TILTED,  # 1.0: the beam is not along body −z; then G_BEAM
    G_BEAM,  # 3: the beam's direction, body axes
    G_SLOPED,  # 1.0: the ground is not level; then G_NORMAL
    G_NORMAL,  # 3: the ground's upward unit normal, world axes
    G_SIZE,
) = slots(
    "rangefinder vector",
    offset=3,
    cos_max_incidence=1,
    min_range=1,
    max_range=1,
    noise_std=1,
    resolution=1,
    outlier_prob=1,
    dropout_prob=1,
    row=1,
    tilted=1,
    beam=3,
    sloped=1,
    normal=3,
)


def _geometry(p: RangefinderParams) -> np.ndarray:
    g = np.zeros(G_SIZE)
    g[G_OFFSET : G_OFFSET + 3] = p.offset_B
    g[G_COS_MAX_INCIDENCE] = math.cos(p.max_incidence)
    g[G_MIN_RANGE], g[G_MAX_RANGE] = p.min_range, p.max_range
    g[G_NOISE_STD], g[G_RESOLUTION] = p.noise_std, p.resolution
    g[G_OUTLIER_PROB], g[G_DROPOUT_PROB] = p.outlier_prob, p.dropout_prob
    g[G_ROW] = BLOCK  # no uniforms drawn yet
    if tuple(p.mount_tilt) != (0.0, 0.0):
        g[G_TILTED] = 1.0
        g[G_BEAM : G_BEAM + 3] = p.beam_B
    return g


@njit(cache=True, inline="always")
def _within_limits(h, cos_beam, geo):
    """d = h / cos_beam (m) from the sensor's height h above the ground, NaN below the ground
    or outside [min_range, max_range]."""
    if h <= 0.0:
        return np.nan
    d = h / cos_beam
    if d < geo[G_MIN_RANGE] or d > geo[G_MAX_RANGE]:
        return np.nan
    return d


@njit(cache=True)
def beam_range(q, p_W, geo):
    """d = h_S / cos(tilt) along the beam (body −z unless tilted) from the sensor at height h_S
    (m), NaN past the limits in geo; tilt is the beam's angle from straight down."""
    qw, qx, qy, qz = q[0], q[1], q[2], q[3]
    cos_tilt = 1.0 - 2.0 * (qx * qx + qy * qy)  # world z of body z = cos(tilt)
    cos_beam = cos_tilt
    if geo[G_SLOPED] != 0.0:
        return sloped_beam_range(q, p_W, geo)
    if geo[G_TILTED] != 0.0:  # minus the world z of R_WB beam
        bx, by, bz = geo[G_BEAM], geo[G_BEAM + 1], geo[G_BEAM + 2]
        cos_beam = -(2.0 * (qx * qz - qw * qy) * bx + 2.0 * (qy * qz + qw * qx) * by + cos_tilt * bz)
    if cos_beam <= geo[G_COS_MAX_INCIDENCE]:
        return np.nan  # beam above the horizon, or glancing
    ox, oy, oz = geo[G_OFFSET], geo[G_OFFSET + 1], geo[G_OFFSET + 2]
    h = p_W[2]
    if ox != 0.0 or oy != 0.0 or oz != 0.0:  # world z of R_WB offset
        h += 2.0 * (qx * qz - qw * qy) * ox + 2.0 * (qy * qz + qw * qx) * oy + cos_tilt * oz
    return _within_limits(h, cos_beam, geo)


@njit(cache=True)
def sloped_beam_range(q, p_W, geo):
    """``beam_range`` to the plane n·p = 0 (n = geo[G_NORMAL]): d = (n·p_S) / (−n·R_WB beam),
    p_S the sensor's position; the incidence is the beam's angle from n."""
    qw, qx, qy, qz = q[0], q[1], q[2], q[3]
    nx, ny, nz = geo[G_NORMAL], geo[G_NORMAL + 1], geo[G_NORMAL + 2]
    # the rows of R_WB seen through n: n^T R_WB, so that n·(R_WB v) = m·v
    mx = (
        nx * (1.0 - 2.0 * (qy * qy + qz * qz))
        + ny * 2.0 * (qx * qy + qw * qz)
        + nz * 2.0 * (qx * qz - qw * qy)
    )
    my = (
        nx * 2.0 * (qx * qy - qw * qz)
        + ny * (1.0 - 2.0 * (qx * qx + qz * qz))
        + nz * 2.0 * (qy * qz + qw * qx)
    )
    mz = (
        nx * 2.0 * (qx * qz + qw * qy)
        + ny * 2.0 * (qy * qz - qw * qx)
        + nz * (1.0 - 2.0 * (qx * qx + qy * qy))
    )
    bx, by, bz = 0.0, 0.0, -1.0
    if geo[G_TILTED] != 0.0:
        bx, by, bz = geo[G_BEAM], geo[G_BEAM + 1], geo[G_BEAM + 2]
    cos_beam = -(mx * bx + my * by + mz * bz)
    if cos_beam <= geo[G_COS_MAX_INCIDENCE]:
        return np.nan  # beam parallel to the ground or away from it, or glancing
    ox, oy, oz = geo[G_OFFSET], geo[G_OFFSET + 1], geo[G_OFFSET + 2]
    h = nx * p_W[0] + ny * p_W[1] + nz * p_W[2] + mx * ox + my * oy + mz * oz
    return _within_limits(h, cos_beam, geo)


@njit(cache=True)
def probit(u):
    """Standard normal quantile of u in (0, 1), Wichura's AS241 as Python's
    ``statistics.NormalDist().inv_cdf`` computes it (a test checks they agree bit for bit), so
    that one uniform draw gives the Gaussian noise."""
    q = u - 0.5
    if abs(q) <= 0.425:
        r = 0.180625 - q * q
        num = (
            (
                (
                    (
                        (
                            (
                                (2.5090809287301226727e3 * r + 3.3430575583588128105e4) * r
                                + 6.7265770927008700853e4
                            )
                            * r
                            + 4.5921953931549871457e4
                        )
                        * r
                        + 1.3731693765509461125e4
                    )
                    * r
                    + 1.9715909503065514427e3
                )
                * r
                + 1.3314166789178437745e2
            )
            * r
            + 3.3871328727963666080e0
        ) * q
        den = (
            (
                (
                    (
                        (
                            (5.2264952788528545610e3 * r + 2.8729085735721942674e4) * r
                            + 3.9307895800092710610e4
                        )
                        * r
                        + 2.1213794301586595867e4
                    )
                    * r
                    + 5.3941960214247511077e3
                )
                * r
                + 6.8718700749205790830e2
            )
            * r
            + 4.2313330701600911252e1
        ) * r + 1.0
        return 0.0 + (num / den) * 1.0
    r = u if q <= 0.0 else 1.0 - u
    r = math.sqrt(-math.log(r))
    if r <= 5.0:
        r = r - 1.6
        num = (
            (
                (
                    (
                        (
                            (7.7454501427834140764e-4 * r + 2.2723844989269184583e-2) * r
                            + 2.4178072517745061177e-1
                        )
                        * r
                        + 1.2704582524523683826e0
                    )
                    * r
                    + 3.6478483247632046050e0
                )
                * r
                + 5.7694972214606914055e0
            )
            * r
            + 4.6303378461565452959e0
        ) * r + 1.4234371107496835773e0
        den = (
            (
                (
                    (
                        (
                            (1.0507500716444168432e-9 * r + 5.4759380849953449460e-4) * r
                            + 1.5198666563616457197e-2
                        )
                        * r
                        + 1.4810397642748007459e-1
                    )
                    * r
                    + 6.8976733498510000455e-1
                )
                * r
                + 1.6763848301838038494e0
            )
            * r
            + 2.0531916266377588219e0
        ) * r + 1.0
    else:
        r = r - 5.0
        num = (
            (
                (
                    (
                        (
                            (2.0103343992922881327e-7 * r + 2.7115555687434875782e-5) * r
                            + 1.2426609473880784386e-3
                        )
                        * r
                        + 2.6532189526576123093e-2
                    )
                    * r
                    + 2.9656057182850489123e-1
                )
                * r
                + 1.7848265399172913358e0
            )
            * r
            + 5.4637849111641143699e0
        ) * r + 6.6579046435011037772e0
        den = (
            (
                (
                    (
                        (
                            (2.0442631033899397856e-15 * r + 1.4215117583164458887e-7) * r
                            + 1.8463183175100546818e-5
                        )
                        * r
                        + 7.8686913114561325910e-4
                    )
                    * r
                    + 1.4875361290850614853e-2
                )
                * r
                + 1.3692988092273580531e-1
            )
            * r
            + 5.9983220655588793769e-1
        ) * r + 1.0
    x = num / den
    if q < 0.0:
        x = -x
    return 0.0 + x * 1.0


@njit(cache=True)
def range_measure(q, p_W, geo, u_drop, u_out, u_val, u_n):
    """One reading (m, NaN = none) from the true attitude and position and four uniforms:
    dropout, outlier, outlier value, noise (through ``probit``), then the resolution and the
    range limits. ``geo`` is ``_geometry``'s vector."""
    lo, hi = geo[G_MIN_RANGE], geo[G_MAX_RANGE]
    if u_drop < geo[G_DROPOUT_PROB]:  # dropout
        return NO_READING
    if u_out < geo[G_OUTLIER_PROB]:  # outlier, uniform in the range
        d = lo + u_val * (hi - lo)
    else:
        d = beam_range(q, p_W, geo)
        if d != d:
            return NO_READING
        u = 1e-300 if u_n < 1e-300 else u_n
        u = 1.0 - 1e-16 if u > 1.0 - 1e-16 else u
        d += geo[G_NOISE_STD] * probit(u)
    res = geo[G_RESOLUTION]
    if res > 0.0:
        d = round(d / res) * res
    d = lo if lo > d else d
    return hi if hi < d else d


BLOCK = 256  # samples of random numbers drawn at once


@njit(cache=True)
def range_sample(st, uniforms, q, p_W):
    """The next reading (m, NaN = none) with the next row of the uniforms block (``range_measure``)."""
    i = int(st[G_ROW])
    st[G_ROW] = i + 1
    u = uniforms[i]
    return range_measure(q, p_W, st, u[0], u[1], u[2], u[3])


class Rangefinder:
    """Plug into ``World.add_sensor``. ``st`` (layout ``G_*``: its geometry and noise, and the
    next row of ``uniforms``, a block of uniforms refilled in place) is what ``range_sample``
    reads; a world that runs it compiled keeps both in its own vector (``World``)."""

    def __init__(self, params: RangefinderParams):
        self.params = params
        self.rate_hz = params.rate_hz
        self.st = _geometry(params)
        self.uniforms = np.empty((BLOCK, 4))  # dropout, outlier, outlier value, noise

    def see_ground(self, ground) -> None:
        """Measure to this ground (``dynamics.GroundParams``: level or sloped); the world calls
        it when the sensor is added (``sensor.py``)."""
        _see_ground(self.st, ground)

    def start(self, t0: float, rng: np.random.Generator) -> None:
        self.st[G_ROW] = BLOCK  # drawn in blocks

    def ensure_uniforms(self, rng: np.random.Generator) -> None:
        """Draw the next block of uniforms when the current one is used up."""
        if self.st[G_ROW] >= BLOCK:
            rng.random(out=self.uniforms)
            self.st[G_ROW] = 0.0

    def sample(self, truth: TruthState, t: float, rng: np.random.Generator) -> RangeSample:
        self.ensure_uniforms(rng)
        return RangeSample(t, range_sample(self.st, self.uniforms, truth.q_WB, truth.p_W))
