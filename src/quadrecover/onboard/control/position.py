"""Position controller, paper Sec. II-C 1: the PD law (8) and the thrust projection (9).

Symbols: P_pos = diag(p_xy, p_xy, p_z) → ``PositionGains.p_xy``, ``p_z`` (1/s²);
D_pos = diag(d_xy, d_xy, d_z) → ``d_xy``, ``d_z`` (1/s). The recovery stages switch terms of
(8) off (Sec. III-B); a ``GainMask`` says which are on, and a masked-off term neither adds
anything nor reads its estimate, so an unknown horizontal position or velocity may be NaN.

All functions are pure, take length-3 sequences (tuples or arrays, world frame) and return
float tuples: the 500 Hz path calls them every tick, and plain float maths is several times
faster than small numpy calls here. The maths is compiled (numba, ``*_k`` kernels on floats)
so that the stack's compiled control law (``law.py``) runs the same code; the functions that
take gains objects are thin wrappers.

Stage-2 braking (beyond the paper, ``PositionGains.d_z_quadratic``): while the height term is
off (stage 2, vertical velocity control), the vertical velocity term is d_z e + k_q e |e|
instead of d_z e (e = v_ref,z − v̂_z, after the clip). The linear law lets the deceleration
fade with the speed (time constant 1/d_z, a stopping distance |v|/d_z); the added term keeps
the braking near full thrust down to lower speeds, so a fast fall stops in about v²/(2 a)
instead. Small errors (|e| ≪ d_z / k_q) see the paper's law. k_q = 0 is (8) unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from numba import njit

from ...config import check_nonnegative, check_positive, check_range
from ...vehicle import G

Vec3 = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class PositionGains:
    """Gains of (8) and the error saturation applied before them (source: control.yaml)."""

    p_xy: float  # 1/s², p_xy in P_pos (8)
    p_z: float  # 1/s², p_z in P_pos (8)
    d_xy: float  # 1/s, d_xy in D_pos (8)
    d_z: float  # 1/s, d_z in D_pos (8)
    max_position_error_xy: float  # m, horizontal |r_ref − r̂| is clipped to this before P_pos
    max_position_error_z: float  # m, |z_ref − ẑ| clip
    max_velocity_error_xy: float  # m/s, horizontal |v_ref − v̂| clip before D_pos
    max_velocity_error_z: float  # m/s, |v_ref,z − v̂_z| clip
    d_z_quadratic: float  # 1/m, k_q of the stage-2 braking term k_q e|e| (module doc; 0 = paper)
    i_xy: float  # 1/s, gain of the horizontal integral in stages 4–5 (tick.py _integrate; 0 = paper)
    max_integral_xy: float  # m/s², the integral's horizontal size is clipped to this (anti-windup)
    i_z: float  # 1/s, gain of the vertical integral in stages 3–5 (tick.py _integrate; 0 = paper)
    max_integral_z: float  # m/s², its clip (anti-windup)

    def __post_init__(self) -> None:
        for name in (
            "p_xy",
            "p_z",
            "d_xy",
            "d_z",
            "d_z_quadratic",
            "i_xy",
            "max_integral_xy",
            "i_z",
            "max_integral_z",
        ):
            check_nonnegative(name, getattr(self, name))
        for name in (
            "max_position_error_xy",
            "max_position_error_z",
            "max_velocity_error_xy",
            "max_velocity_error_z",
        ):
            check_positive(name, getattr(self, name))


@dataclass(frozen=True, slots=True)
class AccelerationLimits:
    """Bounds on a_des that keep the desired thrust direction sane (e_z,des of (10))."""

    a_z_min: float  # m/s², lowest vertical component of a_des: e_z,des never points down
    tilt_max: float  # rad, largest angle of a_des from the vertical (horizontal part is scaled)

    def __post_init__(self) -> None:
        check_positive("a_z_min", self.a_z_min)
        check_range("tilt_max", self.tilt_max, 0.0, 0.5 * math.pi - 1e-3)


@dataclass(frozen=True, slots=True)
class GainMask:
    """Which terms of (8) are active in a recovery stage (Sec. III-B)."""

    p_xy: bool
    p_z: bool
    d_xy: bool
    d_z: bool


FULL_MASK = GainMask(True, True, True, True)


@njit(cache=True)
def _clip(e: float, limit: float) -> float:
    return limit if e > limit else (-limit if e < -limit else e)


@njit(cache=True)
def _clip_xy(ex: float, ey: float, limit: float) -> tuple[float, float]:
    n2 = ex * ex + ey * ey
    if n2 > limit * limit:
        s = limit / math.sqrt(n2)
        return ex * s, ey * s
    return ex, ey


def desired_acceleration(
    r_ref, r_hat, v_ref, v_hat, a_ref, gains: PositionGains, mask: GainMask = FULL_MASK
) -> Vec3:
    """(8) a_des = P_pos (r_ref − r̂) + D_pos (v_ref − v̂) + a_ref − g, with g = [0, 0, −g].

    Errors are saturated (``max_*_error``) before the gains, horizontally as a vector.
    Without the height term (stage 2) the vertical velocity term adds d_z_quadratic e|e|.
    Terms switched off by ``mask`` are skipped entirely: their estimates are not read.
    Returns a_des in m/s², world frame, before ``limit_acceleration``.
    """
    g = gains
    return desired_acceleration_k(
        r_ref,
        r_hat,
        v_ref,
        v_hat,
        a_ref,
        g.p_xy,
        g.p_z,
        g.d_xy,
        g.d_z,
        g.max_position_error_xy,
        g.max_position_error_z,
        g.max_velocity_error_xy,
        g.max_velocity_error_z,
        g.d_z_quadratic,
        mask.p_xy,
        mask.p_z,
        mask.d_xy,
        mask.d_z,
    )


@njit(cache=True)
def desired_acceleration_k(
    r_ref,
    r_hat,
    v_ref,
    v_hat,
    a_ref,
    p_xy,
    p_z,
    d_xy,
    d_z,
    max_exy,
    max_ez,
    max_vxy,
    max_vz,
    k_q,
    m_pxy,
    m_pz,
    m_dxy,
    m_dz,
):
    """``desired_acceleration`` with the gains and the mask as scalars."""
    ax = a_ref[0]
    ay = a_ref[1]
    az = a_ref[2] + G  # − g
    if m_pxy:
        ex, ey = _clip_xy(r_ref[0] - r_hat[0], r_ref[1] - r_hat[1], max_exy)
        ax += p_xy * ex
        ay += p_xy * ey
    if m_pz:
        az += p_z * _clip(r_ref[2] - r_hat[2], max_ez)
    if m_dxy:
        ex, ey = _clip_xy(v_ref[0] - v_hat[0], v_ref[1] - v_hat[1], max_vxy)
        ax += d_xy * ex
        ay += d_xy * ey
    if m_dz:
        e = _clip(v_ref[2] - v_hat[2], max_vz)
        az += d_z * e
        if not m_pz:  # stage 2: braking term (module doc)
            az += k_q * e * (e if e > 0.0 else -e)
    return (ax, ay, az)


def limit_acceleration(a_des, limits: AccelerationLimits) -> Vec3:
    """Keep a_des above ``a_z_min`` vertically and within ``tilt_max`` of the vertical.

    Without this, braking a fast climb (8) asks for a downward a_des, and (10)–(15) would flip
    the vehicle over to push it down. The vertical part is raised first, then the horizontal
    part is scaled down to the tilt cone; the vertical part is never reduced.
    """
    return limit_acceleration_k(a_des, limits.a_z_min, limits.tilt_max)


@njit(cache=True)
def limit_acceleration_k(a_des, a_z_min, tilt_max):
    """``limit_acceleration`` with the limits as floats."""
    ax, ay, az = a_des
    if az < a_z_min:
        az = a_z_min
    ax, ay = _clip_xy(ax, ay, az * math.tan(tilt_max))
    return (ax, ay, az)


@njit(cache=True)
def collective_thrust(a_des, q_WB) -> float:
    """(9) c_des = a_des · e_z^B: the desired acceleration projected on the current body z
    axis (world coordinates of e_z^B from the attitude estimate q_WB). m/s², mass-normalised."""
    w, x, y, z = q_WB
    return (
        a_des[0] * 2.0 * (x * z + w * y)
        + a_des[1] * 2.0 * (y * z - w * x)
        + a_des[2] * (1.0 - 2.0 * (x * x + y * y))
    )
