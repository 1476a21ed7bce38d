"""Quaternion helpers on plain float tuples, for the 500 Hz path.

``quadrecover.geometry`` is the reference implementation (numpy arrays, same conventions:
Hamilton, scalar first ``(w, x, y, z)``, ``q_WB`` rotates body vectors into the world frame).
These helpers do the same maths on scalars because a controller tick calls them a few dozen
times and each small numpy call costs about a microsecond; the control tests check them
against ``geometry``. They accept any length-4/length-3 sequence (tuple, list, array) and
return tuples. They are compiled (numba, no fast-math, so IEEE results equal Python's) because
the compiled control law (``control/law.py``) calls them; Python callers get the same code.
"""

from __future__ import annotations

import math

from numba import njit

from ...geometry import q_mul_k

Quat = tuple[float, float, float, float]
Vec3 = tuple[float, float, float]

IDENTITY: Quat = (1.0, 0.0, 0.0, 0.0)


# Hamilton product a ⊗ b on float tuples (one implementation, geometry.q_mul_f, compiled there)
qmul = q_mul_k


@njit(cache=True)
def qconj(q) -> Quat:
    return (q[0], -q[1], -q[2], -q[3])


@njit(cache=True)
def qnormalize(q) -> Quat:
    w, x, y, z = q
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return (w / n, x / n, y / n, z / n)


@njit(cache=True)
def rotate(q, v) -> Vec3:
    """q ⊙ v (body → world for q_WB)."""
    w, x, y, z = q
    vx, vy, vz = v
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (
        vx + w * tx + (y * tz - z * ty),
        vy + w * ty + (z * tx - x * tz),
        vz + w * tz + (x * ty - y * tx),
    )


@njit(cache=True)
def rotate_inv(q, v) -> Vec3:
    """q⁻¹ ⊙ v (world → body for q_WB)."""
    w, x, y, z = q
    return rotate((w, -x, -y, -z), v)


@njit(cache=True)
def body_z(q) -> Vec3:
    """World coordinates of the body z axis, q ⊙ e_z."""
    w, x, y, z = q
    return (2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y))


@njit(cache=True)
def cos_tilt(q) -> float:
    """e_z^B · e_z^W: 1 level, -1 upside down."""
    return 1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2])


@njit(cache=True)
def tilt(q) -> float:
    """Angle between e_z^B and e_z^W in rad (as geometry.tilt_angle)."""
    c = cos_tilt(q)
    return math.acos(1.0 if c > 1.0 else (-1.0 if c < -1.0 else c))


@njit(cache=True)
def from_axes(ex, ey, ez) -> Quat:
    """Unit quaternion (w >= 0) of the rotation whose columns are the body axes ex, ey, ez in W.

    Shepperd's method: picks the largest of w, x, y, z to divide by, stable for any rotation.
    """
    r00, r10, r20 = ex
    r01, r11, r21 = ey
    r02, r12, r22 = ez
    tr = r00 + r11 + r22
    if tr > 0.0:
        s = 2.0 * math.sqrt(1.0 + tr)
        q = (0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s)
    elif r00 > r11 and r00 > r22:
        s = 2.0 * math.sqrt(1.0 + r00 - r11 - r22)
        q = ((r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s)
    elif r11 > r22:
        s = 2.0 * math.sqrt(1.0 + r11 - r00 - r22)
        q = ((r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + r22 - r00 - r11)
        q = ((r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s)
    q = qnormalize(q)
    return q if q[0] >= 0.0 else (-q[0], -q[1], -q[2], -q[3])


@njit(cache=True)
def heading(q) -> float:
    """Heading ψ in rad as the paper defines it (Sec. II-C 2b, (16)–(18)): the direction of the
    body x axis projected on the world x-y plane. With this definition (18) plus its negation
    for a downward desired z axis reproduces the current heading for any attitude. NaN when the
    body x axis is vertical (no heading defined)."""
    w, x, y, z = q
    ex_x = 1.0 - 2.0 * (y * y + z * z)
    ex_y = 2.0 * (x * y + w * z)
    if ex_x * ex_x + ex_y * ex_y < 1e-12:
        return math.nan
    return math.atan2(ex_y, ex_x)
