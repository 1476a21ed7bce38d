"""Attitude controller, paper Sec. II-C 2: desired body rates from a_des and ψ_ref, (10)–(20).

The law is split as the paper splits it, because roll/pitch authority (thrust differences)
is far larger than yaw authority (rotor drag torques):

- roll and pitch, (10)–(15): the error quaternion q_e,rp is the shortest rotation that takes
  the estimated body z axis ê_z^B onto e_z,des = a_des / |a_des|; its body-z component is zero
  by construction. [p, q]_des = ±2 p_rp q_e,rp^(x,y), the sign following q_e,rp^(w) (15).
- yaw, (16)–(20): the full desired attitude q_des is built from e_z,des and the reference
  heading ψ_ref through the intermediate frame C; q_e,y = (q̂ ⊗ q_e,rp)⁻¹ ⊗ q_des is the
  rotation left about the body z axis, and r_des = ±2 p_yaw q_e,y^(z).

Special cases the paper names, each behind a named threshold:
- α = 0 (ê_z^B already on e_z,des): the axis n of (12) is undefined, q_e,rp = identity.
- α = π (exactly upside down w.r.t. e_z,des; the paper does not name it, but the axis is
  equally undefined): rotate about the body x axis, q_e,rp = [0, 1, 0, 0].
- e_y^C × e_z,des = 0 in (18): any rotation about e_z,des has the desired heading, r_des = 0.
- e_z,des pointing down (negative z component): the x axis from (18) is negated.

Symbols: p_rp → ``AttitudeGains.p_rp`` (1/s), p_yaw → ``p_yaw`` (1/s). Quaternions are q_WB,
Hamilton [w, x, y, z]. Pure functions on float sequences, returning tuples (500 Hz path),
compiled with numba so that the stack's compiled control law (``law.py``) calls the same code;
the functions that take a gains object are thin wrappers around a ``*_k`` kernel on floats.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from numba import njit

from ...config import check_nonnegative, check_positive
from ._quat import IDENTITY, Quat, Vec3, from_axes, qconj, qmul, rotate_inv

# |sin α| below which the rotation axis of (12) counts as undefined (α = 0 or α = π).
AXIS_UNDEFINED_SIN = 1e-9
# |e_y^C × e_z,des| below which the desired heading (18) counts as undefined (r_des = 0).
HEADING_UNDEFINED_NORM = 1e-6
# |a_des| below which no thrust direction is asked for: keep the world z axis as e_z,des.
A_DES_MIN_NORM = 1e-9


@dataclass(frozen=True, slots=True)
class AttitudeGains:
    """Gains and output limits of (15) and the yaw law after (20) (source: control.yaml)."""

    p_rp: float  # 1/s, p_rp in (15)
    p_yaw: float  # 1/s, p_yaw of the yaw law after (20)
    omega_xy_max: float  # rad/s, |[p, q]_des| is scaled down to this (direction kept)
    omega_z_max: float  # rad/s, |r_des| is clipped to this

    def __post_init__(self) -> None:
        check_nonnegative("p_rp", self.p_rp)
        check_nonnegative("p_yaw", self.p_yaw)
        check_positive("omega_xy_max", self.omega_xy_max)
        check_positive("omega_z_max", self.omega_z_max)


@njit(cache=True)
def desired_body_z(a_des) -> Vec3:
    """(10) e_z,des = a_des / |a_des| (world frame). For a_des ≈ 0 the world z axis."""
    ax, ay, az = a_des
    n = math.sqrt(ax * ax + ay * ay + az * az)
    if n < A_DES_MIN_NORM:
        return (0.0, 0.0, 1.0)
    return (ax / n, ay / n, az / n)


@njit(cache=True)
def roll_pitch_error(q_WB, ez_des) -> Quat:
    """(11)–(14) the error quaternion q_e,rp, in body coordinates, with zero z component.

    (11) α = arccos(ê_z^B · e_z,des), (12) n = ê_z^B × e_z,des / |…|, (13) _B n = q̂⁻¹ ⊙ n,
    (14) q_e,rp = [cos(α/2), _B n sin(α/2)]. Computed in body coordinates directly: with
    d = q̂⁻¹ ⊙ e_z,des, ê_z^B becomes [0, 0, 1], so α = arccos(d_z) and _B n = e_z × d / |…|
    = [−d_y, d_x, 0] / |…| (a rotation preserves cross products, so this equals (12)–(13)).
    """
    dx, dy, dz = rotate_inv(q_WB, ez_des)
    s = math.sqrt(dx * dx + dy * dy)  # |e_z × d| = sin α
    if s < AXIS_UNDEFINED_SIN:
        if dz > 0.0:
            return IDENTITY  # α = 0: axis undefined, no rotation needed (paper)
        return (0.0, 1.0, 0.0, 0.0)  # α = π: any horizontal body axis works; take body x
    cos_a = max(-1.0, min(1.0, dz))
    cos_half = math.sqrt(0.5 * (1.0 + cos_a))  # cos(α/2)
    sin_half = math.sqrt(0.5 * (1.0 - cos_a))  # sin(α/2)
    k = sin_half / s
    return (cos_half, -dy * k, dx * k, 0.0)  # (14), z component zero by construction


@njit(cache=True)
def roll_pitch_rates(q_e_rp, p_rp: float) -> tuple[float, float]:
    """(15) [p, q]_des = 2 p_rp q_e,rp^(x,y) if q_e,rp^(w) >= 0, else −2 p_rp q_e,rp^(x,y).

    The sign makes q and −q (the same rotation) give the same, short-way command."""
    k = 2.0 * p_rp if q_e_rp[0] >= 0.0 else -2.0 * p_rp
    return (k * q_e_rp[1], k * q_e_rp[2])


@njit(cache=True)
def desired_attitude(ez_des, psi_ref: float) -> Quat | None:
    """(16)–(19) the full desired attitude q_des from e_z,des and the reference heading ψ_ref.

    (16)–(17) e_x^C = [cos ψ, sin ψ, 0], e_y^C = [−sin ψ, cos ψ, 0];
    (18) e_x,des = e_y^C × e_z,des / |…|, negated when e_z,des points downwards;
    (19) e_y,des = e_z,des × e_x,des / |…|. Returns None when the cross product of (18) is
    zero (e_z,des along e_y^C): the heading is then undefined and the caller applies r_des = 0.
    """
    zx, zy, zz = ez_des
    sy = math.sin(psi_ref)
    cy = math.cos(psi_ref)
    # (18) e_y^C × e_z,des with e_y^C = (−sin ψ, cos ψ, 0)
    xx = cy * zz
    xy = sy * zz
    xz = -sy * zy - cy * zx
    n = math.sqrt(xx * xx + xy * xy + xz * xz)
    if n < HEADING_UNDEFINED_NORM:
        return None
    if zz < 0.0:
        n = -n  # downward e_z,des: the projection of (18) points against e_x^C; negate it
    xx /= n
    xy /= n
    xz /= n
    # (19) e_y,des = e_z,des × e_x,des (already unit: both unit and orthogonal)
    yx = zy * xz - zz * xy
    yy = zz * xx - zx * xz
    yz = zx * xy - zy * xx
    m = math.sqrt(yx * yx + yy * yy + yz * yz)
    return from_axes((xx, xy, xz), (yx / m, yy / m, yz / m), (zx, zy, zz))


@njit(cache=True)
def yaw_error(q_WB, q_e_rp, q_des) -> Quat:
    """(20) q_e,y = (q̂ ⊗ q_e,rp)⁻¹ ⊗ q_des: the rotation about the body z axis that remains
    after the roll/pitch correction; its x and y components are zero (up to rounding)."""
    return qmul(qconj(qmul(q_WB, q_e_rp)), q_des)


@njit(cache=True)
def yaw_rate(q_e_y, p_yaw: float) -> float:
    """Yaw law after (20), like (15): r_des = ±2 p_yaw q_e,y^(z), the sign following q_e,y^(w)."""
    return 2.0 * p_yaw * q_e_y[3] if q_e_y[0] >= 0.0 else -2.0 * p_yaw * q_e_y[3]


def attitude_rates(q_WB, a_des, psi_ref: float, gains: AttitudeGains) -> Vec3:
    """Desired body rates ω_des = [p, q, r]_des (rad/s) from (10)–(20).

    The composition ``desired_body_z`` (10) → ``roll_pitch_error`` (11)–(14) →
    ``roll_pitch_rates`` (15), and ``desired_attitude`` (16)–(19) → ``yaw_error`` (20) →
    ``yaw_rate``, written out in one function body (``attitude_rates_k``) because this runs at
    500 Hz; a test checks it equals the composition.

    ``psi_ref`` NaN means "heading free": r_des = 0 (the recovery stages before position lock
    only damp the yaw rate). Limits: [p, q]_des scaled to ``omega_xy_max``, r_des clipped."""
    return attitude_rates_k(
        q_WB, a_des, psi_ref, gains.p_rp, gains.p_yaw, gains.omega_xy_max, gains.omega_z_max
    )


@njit(cache=True)
def attitude_rates_k(q_WB, a_des, psi_ref, p_rp, p_yaw, omega_xy_max, omega_z_max):
    """``attitude_rates`` with the gains as floats."""
    qw, qx, qy, qz = q_WB
    ax, ay, az = a_des
    # (10) e_z,des = a_des / |a_des|
    n = math.sqrt(ax * ax + ay * ay + az * az)
    if n < A_DES_MIN_NORM:
        zx, zy, zz = 0.0, 0.0, 1.0
    else:
        zx, zy, zz = ax / n, ay / n, az / n
    # d = q̂⁻¹ ⊙ e_z,des (rotation by the conjugate, as _quat.rotate with −x, −y, −z)
    tx = 2.0 * (-qy * zz + qz * zy)
    ty = 2.0 * (-qz * zx + qx * zz)
    tz = 2.0 * (-qx * zy + qy * zx)
    dx = zx + qw * tx + (-qy * tz + qz * ty)
    dy = zy + qw * ty + (-qz * tx + qx * tz)
    dz = zz + qw * tz + (-qx * ty + qy * tx)
    # (11)–(14) q_e,rp = [cos(α/2), _B n sin(α/2)], _B n = [−d_y, d_x, 0] / |…|
    s = math.sqrt(dx * dx + dy * dy)
    if s < AXIS_UNDEFINED_SIN:
        if dz > 0.0:
            ew, ex, ey = 1.0, 0.0, 0.0  # α = 0
        else:
            ew, ex, ey = 0.0, 1.0, 0.0  # α = π: about body x
    else:
        cos_a = dz if dz < 1.0 else 1.0
        if cos_a < -1.0:
            cos_a = -1.0
        ew = math.sqrt(0.5 * (1.0 + cos_a))
        k = math.sqrt(0.5 * (1.0 - cos_a)) / s
        ex, ey = -dy * k, dx * k
    # (15), with q_e,rp^(w) >= 0 by construction
    k = 2.0 * p_rp
    p_des = k * ex
    q_des_rate = k * ey
    r_des = 0.0
    if psi_ref == psi_ref:  # not NaN: yaw law (16)–(20)
        q_des = desired_attitude((zx, zy, zz), psi_ref)
        if q_des is not None:
            r_des = yaw_rate(yaw_error((qw, qx, qy, qz), (ew, ex, ey, 0.0), q_des), p_yaw)
    n = math.sqrt(p_des * p_des + q_des_rate * q_des_rate)
    if n > omega_xy_max:
        s = omega_xy_max / n
        p_des *= s
        q_des_rate *= s
    lim = omega_z_max
    r_des = lim if r_des > lim else (-lim if r_des < -lim else r_des)
    return (p_des, q_des_rate, r_des)


def attitude_rates_composed(q_WB, a_des, psi_ref: float, gains: AttitudeGains) -> Vec3:
    """``attitude_rates`` as the plain composition of the per-equation functions (reference)."""
    ez_des = desired_body_z(a_des)  # (10)
    q_e_rp = roll_pitch_error(q_WB, ez_des)  # (11)–(14)
    p_des, q_des_rate = roll_pitch_rates(q_e_rp, gains.p_rp)  # (15)
    r_des = 0.0
    if psi_ref == psi_ref:
        q_des = desired_attitude(ez_des, psi_ref)  # (16)–(19)
        if q_des is not None:
            r_des = yaw_rate(yaw_error(q_WB, q_e_rp, q_des), gains.p_yaw)  # (20)
    n = math.sqrt(p_des * p_des + q_des_rate * q_des_rate)
    if n > gains.omega_xy_max:
        s = gains.omega_xy_max / n
        p_des *= s
        q_des_rate *= s
    lim = gains.omega_z_max
    r_des = lim if r_des > lim else (-lim if r_des < -lim else r_des)
    return (p_des, q_des_rate, r_des)


@njit(cache=True)
def predict_attitude(q_WB, omega_B, horizon: float) -> Quat:
    """The attitude ``horizon`` s ahead at constant body rates: q̂ ⊗ [cos(|ω|T/2), ω/|ω| sin(|ω|T/2)],
    the zero-order step of (22) (beyond the paper).

    The stack's stages 1–2 feed it to the attitude and thrust laws: after a throw the vehicle
    turns at up to 15 rad/s and the rotors answer a command only after the rate loop and motor
    lags, so a law that acts on the current attitude brakes a tumble that would have carried
    the vehicle past the inverted pole towards level, and raises thrust only after the thrust
    axis has already turned up. T = 0 returns q̂."""
    wx, wy, wz = omega_B
    n = math.sqrt(wx * wx + wy * wy + wz * wz)
    if horizon == 0.0 or n == 0.0:
        return (q_WB[0], q_WB[1], q_WB[2], q_WB[3])
    h = 0.5 * n * horizon
    k = math.sin(h) / n
    return qmul(q_WB, (math.cos(h), wx * k, wy * k, wz * k))


@njit(cache=True)
def prediction_horizon(tilt: float, horizon: float, tilt_min: float) -> float:
    """The horizon ``predict_attitude`` is used with in stages 1–2 (beyond the paper): the full
    ``horizon`` while the thrust axis is at or below the horizon (tilt >= 90°), fading linearly
    to 0 at ``tilt_min`` (rad) and 0 below it. Near level a prediction only damps the turn,
    which slows the last degrees of levelling and spends collective on torque."""
    if tilt <= tilt_min:
        return 0.0
    return horizon * min(1.0, (tilt - tilt_min) / (0.5 * math.pi - tilt_min))
