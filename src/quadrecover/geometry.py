"""Quaternions and rotations in the paper's nomenclature (Sec. II-A).

Convention (README, Conventions): Hamilton quaternions, scalar first ``[w, x, y, z]``; ``q_WB``
rotates body vectors into the world frame, ``v_W = q_WB ⊙ v_B``. Plain numpy on
length-4/length-3 float arrays so the 500 Hz on-board path stays cheap; nothing here
allocates more than the result.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

IDENTITY_Q = np.array([1.0, 0.0, 0.0, 0.0])
E_Z = np.array([0.0, 0.0, 1.0])


def q_mul_f(q1, q2) -> tuple[float, float, float, float]:
    """Hamilton product q1 ⊗ q2 of any length-4 sequences, as a float tuple.

    The 500 Hz paths (controllers, EKF propagation, the hand) use this form: no numpy
    temporaries."""
    w1, x1, y1, z1 = q1
    w2, x2, y2, z2 = q2
    return (
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    )


# q_mul_f compiled (numba, no fast-math: the same IEEE results), for the compiled kernels of
# the world (the hand) and of the on-board stack (control/_quat.py)
q_mul_k = njit(cache=True)(q_mul_f)


def q_mul(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Hamilton product q1 ⊗ q2."""
    return np.array(q_mul_f(q1, q2))


def q_conj(q: np.ndarray) -> np.ndarray:
    """Conjugate; the inverse of a unit quaternion."""
    return np.array([q[0], -q[1], -q[2], -q[3]])


def q_normalize(q: np.ndarray) -> np.ndarray:
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return q / n


def q_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """q ⊙ v: rotate the 3-vector v by the unit quaternion q (v_W = q_WB ⊙ v_B)."""
    w, x, y, z = q
    # v + 2 w (u × v) + 2 u × (u × v) with u = (x, y, z): no matrix built.
    tx = 2.0 * (y * v[2] - z * v[1])
    ty = 2.0 * (z * v[0] - x * v[2])
    tz = 2.0 * (x * v[1] - y * v[0])
    return np.array(
        [
            v[0] + w * tx + (y * tz - z * ty),
            v[1] + w * ty + (z * tx - x * tz),
            v[2] + w * tz + (x * ty - y * tx),
        ]
    )


def q_rotate_inv(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """q⁻¹ ⊙ v: world vector into body coordinates."""
    return q_rotate(q_conj(q), v)


def q_to_rot(q: np.ndarray) -> np.ndarray:
    """Rotation matrix R_WB of the unit quaternion q_WB."""
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def rot_to_q(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w >= 0) of a rotation matrix; Shepperd's method, stable for any R."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0.0:
        s = 2.0 * math.sqrt(1.0 + tr)
        q = np.array([0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s])
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = np.array([(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s])
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = np.array([(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s])
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = np.array([(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s])
    q = q_normalize(q)
    return q if q[0] >= 0.0 else -q


def lambda_matrix(omega: np.ndarray) -> np.ndarray:
    """Λ(ω) of (5): q̇ = Λ(ω) q for body rates ω = [p, q, r]."""
    p, q, r = omega
    return 0.5 * np.array(
        [
            [0.0, -p, -q, -r],
            [p, 0.0, r, -q],
            [q, -r, 0.0, p],
            [r, q, -p, 0.0],
        ]
    )


def q_dot(q: np.ndarray, omega_B: np.ndarray) -> np.ndarray:
    """(3) q̇ = Λ(ω)·q, written as ½ q ⊗ [0, ω] (the same thing for body rates)."""
    return 0.5 * q_mul(q, np.array([0.0, omega_B[0], omega_B[1], omega_B[2]]))


def q_exp(rotvec: np.ndarray) -> np.ndarray:
    """Unit quaternion of the rotation vector (axis * angle)."""
    angle = math.sqrt(rotvec[0] ** 2 + rotvec[1] ** 2 + rotvec[2] ** 2)
    if angle < 1e-12:
        return q_normalize(np.array([1.0, 0.5 * rotvec[0], 0.5 * rotvec[1], 0.5 * rotvec[2]]))
    s = math.sin(0.5 * angle) / angle
    return np.array([math.cos(0.5 * angle), rotvec[0] * s, rotvec[1] * s, rotvec[2] * s])


def q_log(q: np.ndarray) -> np.ndarray:
    """Rotation vector of a unit quaternion, taking the short way (|angle| <= π)."""
    if q[0] < 0.0:
        q = -q
    v = q[1:]
    n = math.sqrt(v[0] ** 2 + v[1] ** 2 + v[2] ** 2)
    if n < 1e-12:
        return 2.0 * v
    return 2.0 * math.atan2(n, q[0]) * v / n


def q_angle(q1: np.ndarray, q2: np.ndarray) -> float:
    """Angle in rad of the rotation between two unit quaternions (q and -q are equal)."""
    e = q_mul(q_conj(q1), q2)  # atan2 keeps precision near 0, where acos loses it
    return 2.0 * math.atan2(math.sqrt(e[1] ** 2 + e[2] ** 2 + e[3] ** 2), abs(e[0]))


def q_from_axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    axis = np.asarray(axis, dtype=float)
    axis = axis / np.linalg.norm(axis)
    return q_exp(axis * angle)


def tilt_angle(q: np.ndarray) -> float:
    """Angle in rad between body z axis e_z^B and world z axis e_z^W (0 level, π upside down)."""
    # third component of q ⊙ e_z, cheaply
    ez_z = 1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2])
    return math.acos(max(-1.0, min(1.0, ez_z)))


def body_z(q: np.ndarray) -> np.ndarray:
    """World coordinates of the body z axis, q ⊙ [0, 0, 1]."""
    w, x, y, z = q
    return np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])


def roll_pitch_yaw(q: np.ndarray) -> tuple[float, float, float]:
    """Z-Y-X Euler angles (roll, pitch, yaw) in rad. For plots and humans only."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def q_from_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


def skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def q_wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    """Boundary conversion for scipy / TUM files, which store [x, y, z, w]."""
    q = np.asarray(q)
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def q_xyzw_to_wxyz(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q)
    return np.concatenate([q[..., 3:], q[..., :3]], axis=-1)


def binned_intrinsics(width: int, height: int, fx: float, fy: float, cx: float, cy: float, b: int):
    """(width, height, fx, fy, cx, cy) of a pinhole image binned b x b on the sensor.

    Binned pixel j is the mean of sensor pixels b j ... b j + b - 1, so its centre is the sensor
    coordinate u = b j + (b - 1) / 2 (pixel centres at integers, OpenCV's convention): the focal
    lengths divide by b and the principal point maps as c' = (c - (b - 1) / 2) / b."""
    o = 0.5 * (b - 1)
    return width // b, height // b, fx / b, fy / b, (cx - o) / b, (cy - o) / b
