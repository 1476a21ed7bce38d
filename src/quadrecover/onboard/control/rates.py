"""Body-rate controller, paper Sec. II-D: the feedback-linearising law (21).

τ_des = J P_att (ω_des − ω̂) + ω̂ × J ω̂, with P_att = diag(p_pq, p_pq, p_r) and
J = diag(J_xx, J_yy, J_zz). Symbols: p_pq → ``RateGains.p_pq``, p_r → ``p_r`` (1/s).

Beyond the paper, a roll/pitch damping term − J d_pq ω̇ (``RateGains.d_pq``; 0 = the paper's
(21)) on the measured angular acceleration, low-passed (tick.py). With motors of time constant
T the rate loop is T s² + (1 + d_pq) s + p_pq: the term divides the lag the loop sees by
1 + d_pq, so a vehicle with slower motors than believed keeps its damping.
The result feeds (6)–(7) through ``allocation.allocate_thrusts``. Compiled (numba) so that
the stack's compiled control law (``law.py``) runs the same code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from numba import njit

from ...config import check_nonnegative


@dataclass(frozen=True, slots=True)
class RateGains:
    """Gains of (21) (source: control.yaml)."""

    p_pq: float  # 1/s, roll and pitch rate gain in P_att (21)
    p_r: float  # 1/s, yaw rate gain in P_att (21)
    d_pq: float = 0.0  # 1, roll/pitch damping on the angular acceleration (module doc; 0 = paper)
    d_filter: float = 0.01  # s, time constant of the angular acceleration's low-pass

    def __post_init__(self) -> None:
        check_nonnegative("p_pq", self.p_pq)
        check_nonnegative("p_r", self.p_r)
        check_nonnegative("d_pq", self.d_pq)
        check_nonnegative("d_filter", self.d_filter)


def body_torque(omega_des_B, omega_B, J, gains: RateGains) -> tuple[float, float, float]:
    """(21) τ_des = J P_att (ω_des − ω̂) + ω̂ × J ω̂, in N m, body frame.

    omega_des_B, omega_B: rad/s, length 3. J: the diagonal (J_xx, J_yy, J_zz) in kg m²
    (``VehicleParams.inertia``). The second term cancels the gyroscopic torque of (4)."""
    return body_torque_k(omega_des_B, omega_B, J, gains.p_pq, gains.p_r, (0.0, 0.0, 0.0), 0.0)


@njit(cache=True)
def body_torque_k(omega_des_B, omega_B, J, p_pq, p_r, omega_dot_B, d_pq):
    """``body_torque`` with the gains as floats, plus − J d_pq ω̇ about x and y (module doc)."""
    jx, jy, jz = J
    p, q, r = omega_B
    # ω̂ × J ω̂ for diagonal J
    gx = q * jz * r - r * jy * q
    gy = r * jx * p - p * jz * r
    gz = p * jy * q - q * jx * p
    return (
        jx * (p_pq * (omega_des_B[0] - p) - d_pq * omega_dot_B[0]) + gx,  # (21)
        jy * (p_pq * (omega_des_B[1] - q) - d_pq * omega_dot_B[1]) + gy,
        jz * p_r * (omega_des_B[2] - r) + gz,
    )


@njit(cache=True)
def spin_lead(omega_des_B, r_B: float, lead_time: float) -> tuple[float, float, float]:
    """Rotate the desired roll/pitch rates about body z by −r̂ T_lead (beyond the paper).

    A tilt correction about a world-fixed horizontal axis appears, in body coordinates, to
    turn at −r while the vehicle spins about its z axis (common right after a throw: yaw
    authority is weak, so the spin lasts). The rate loop realises a command only after a lag
    T (rate-loop and motor time constants); by then the body has turned by r T and the
    correction lands on the wrong axis, so the tilt circles instead of closing. Commanding
    the body-frame direction predicted T_lead ahead cancels that lag to first order.
    ``lead_time`` = 0 is the paper's cascade unchanged."""
    if lead_time == 0.0:
        return omega_des_B[0], omega_des_B[1], omega_des_B[2]
    a = -r_B * lead_time
    c = math.cos(a)
    s = math.sin(a)
    p, q = omega_des_B[0], omega_des_B[1]
    return (c * p - s * q, s * p + c * q, omega_des_B[2])
