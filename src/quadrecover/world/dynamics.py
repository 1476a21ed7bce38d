"""Rigid-body dynamics of the quadrotor, the paper's (1)–(7), plus what the paper leaves out.

State x (13 floats, a tuple): ``[r (3), v (3), q (4, [w, x, y, z]), ω (3)]`` as in
Sec. II-B: r, v world, q = q_WB, ω body. Motor state: the 4 actual rotor thrusts f (N).

Three separate pieces (STYLE.md: derivative, wrench and step apart, so forces are testable
without the integrator):

- ``make_wrench`` — (6)–(7): mass-normalised thrust c and body torque τ from rotor thrusts.
- ``make_derivative`` — ẋ of (1)–(4) for a given c, τ, with linear rotor drag acting on the
  air-relative velocity (wind).
- ``make_rk4`` — one fixed step of classic RK4, with the motors' first-order lag solved in
  closed form over the step (so the thrust at each RK4 stage is exact), quaternion renormalised.
- ``ground_contact`` — the plane z = 0, applied after a step.

What is added to the paper's model (issue 2), each with its parameter:

- Motor lag: ḟ = (f_cmd − f) / T_m with f_cmd clipped to [thrust_min, thrust_max]; the
  lag of a clipped command never leaves that range, so f stays saturated correctly.
- Rotor drag: force −D v_B^air on the body, D = diag(d_x, d_y, d_z) (``rotor_drag``,
  ``vertical_drag``, kg/s), v_B^air = R_WBᵀ (v − w_W) the air-relative body velocity.
- Wind: w_W(t) = mean + gust (1 − cos) profile; see ``WindParams``.
- Ground: inelastic contact of the centre of mass with the plane z = contact_height; while
  in contact, horizontal velocity and body rates are damped (friction), nothing falls through.
  Tipping over on the arms is not modelled.

Everything here is plain Python floats: a 13-vector in numpy costs more in call overhead
than in arithmetic, and the step must stay under ~30 µs (measured in ``world/bench.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..config import check_finite, check_nonnegative, check_positive, ConfigError
from ..vehicle import G, VehicleParams

State = tuple  # 13 floats: px py pz vx vy vz qw qx qy qz wx wy wz


@dataclass(frozen=True, slots=True)
class WindParams:
    """Wind w_W(t) = mean_W + gust_W · ½ (1 − cos(2π (t − gust_start) / gust_duration)) inside the gust."""

    mean_W: tuple[float, float, float]  # m/s, constant wind in world axes
    gust_W: tuple[float, float, float]  # m/s, peak of the (1 − cos) gust added to the mean
    gust_start: float  # s, simulated time the gust begins
    gust_duration: float  # s, length of the gust (> 0)

    def __post_init__(self) -> None:
        if len(self.mean_W) != 3 or len(self.gust_W) != 3:
            raise ConfigError("wind mean_W and gust_W must have 3 entries")
        for i in range(3):
            check_finite(f"mean_W[{i}]", self.mean_W[i])
            check_finite(f"gust_W[{i}]", self.gust_W[i])
        check_nonnegative("gust_start", self.gust_start)
        check_positive("gust_duration", self.gust_duration)

    def at(self, t: float) -> tuple[float, float, float]:
        mx, my, mz = self.mean_W
        s = (t - self.gust_start) / self.gust_duration
        if 0.0 < s < 1.0:
            k = 0.5 * (1.0 - math.cos(2.0 * math.pi * s))
            gx, gy, gz = self.gust_W
            return (mx + k * gx, my + k * gy, mz + k * gz)
        return (mx, my, mz)


CALM = WindParams((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 1.0)


@dataclass(frozen=True, slots=True)
class GroundParams:
    """The ground plane z = 0 and how the vehicle touches it."""

    contact_height: float  # m, height of the centre of mass when standing on the ground (legs)
    friction_rate: float  # 1/s, decay rate of horizontal velocity while in contact
    spin_damping_rate: float  # 1/s, decay rate of body rates while in contact

    def __post_init__(self) -> None:
        check_nonnegative("contact_height", self.contact_height)
        check_nonnegative("friction_rate", self.friction_rate)
        check_nonnegative("spin_damping_rate", self.spin_damping_rate)


@dataclass(frozen=True, slots=True)
class Coeffs:
    """Constants of one vehicle at one step size, derived once (floats for the hot loop)."""

    h: float  # s, step
    inv_m: float  # 1/kg
    arm: float  # m, √2/2 l of (7)
    kappa: float  # m, κ of (7)
    inv_jx: float  # 1/(kg m²)
    inv_jy: float
    inv_jz: float
    gx: float  # (J_yy − J_zz)/J_xx of ω × Jω in (4)
    gy: float  # (J_zz − J_xx)/J_yy
    gz: float  # (J_xx − J_yy)/J_zz
    dx: float  # 1/s, rotor drag per mass, body x
    dy: float  # 1/s, body y
    dz: float  # 1/s, body z
    f_min: float  # N
    f_max: float  # N
    lag_half: float  # exp(−h/2 / T_m): motor lag over half a step
    lag_full: float  # exp(−h / T_m)

    @staticmethod
    def of(vehicle: VehicleParams, h: float) -> "Coeffs":
        check_positive("physics step", h)
        jx, jy, jz = vehicle.inertia
        tm = vehicle.motor_time_constant
        lag_half = math.exp(-0.5 * h / tm) if tm > 0.0 else 0.0
        m = vehicle.mass
        return Coeffs(
            h=h,
            inv_m=1.0 / m,
            arm=math.sqrt(2.0) / 2.0 * vehicle.arm_length,
            kappa=vehicle.kappa,
            inv_jx=1.0 / jx,
            inv_jy=1.0 / jy,
            inv_jz=1.0 / jz,
            gx=(jy - jz) / jx,
            gy=(jz - jx) / jy,
            gz=(jx - jy) / jz,
            dx=vehicle.rotor_drag[0] / m,
            dy=vehicle.rotor_drag[1] / m,
            dz=vehicle.vertical_drag / m,
            f_min=vehicle.thrust_min,
            f_max=vehicle.thrust_max,
            lag_half=lag_half,
            lag_full=lag_half * lag_half,
        )


def make_wrench(k: Coeffs):
    """(6)–(7) as a fast closure ``wrench(f1, f2, f3, f4) -> (c, τ_x, τ_y, τ_z)``, c in m/s², τ in N m."""
    a, kappa, inv_m = k.arm, k.kappa, k.inv_m

    def wrench(f1: float, f2: float, f3: float, f4: float) -> tuple[float, float, float, float]:
        return (
            (f1 + f2 + f3 + f4) * inv_m,  # (6) m c = f1 + f2 + f3 + f4
            a * (f1 - f2 - f3 + f4),  # (7) τ_x = √2/2 l (f1 − f2 − f3 + f4)
            a * (-f1 - f2 + f3 + f4),  # (7) τ_y = √2/2 l (−f1 − f2 + f3 + f4)
            kappa * (f1 - f2 + f3 - f4),  # (7) τ_z = κ (f1 − f2 + f3 − f4)
        )

    return wrench


def make_derivative(k: Coeffs, general: bool = False):
    """The dynamic part of (2)–(4) as a fast closure on scalars (ṙ = v of (1) needs no code).

    ``deriv(v_x, v_y, v_z, q_w, q_x, q_y, q_z, ω_x, ω_y, ω_z, c, τ_x, τ_y, τ_z, w_x, w_y, w_z)``
    returns ``(v̇ (3), q̇ (4), ω̇ (3))``. c: mass-normalised thrust (m/s²), τ: body torque
    (N m), w: wind in world axes (m/s); rotor drag acts on the air-relative velocity.

    When the in-plane drag is the same on x and y (the usual case), D = d_xy I + (d_z − d_xy)
    e_z e_zᵀ in body axes, so only the body z axis b = q ⊙ e_z is needed:
    v̇ = g + (c − (d_z − d_xy) b·u) b − d_xy u, u = v − w. ``general=True`` forces the full
    rotation (used by the tests to check both forms agree).
    """
    dx, dy, dz = k.dx, k.dy, k.dz
    ijx, ijy, ijz = k.inv_jx, k.inv_jy, k.inv_jz
    gx, gy, gz = k.gx, k.gy, k.gz
    g = G
    dzx = dz - dx

    def deriv_axisym(vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, c, tau_x, tau_y, tau_z, wind_x, wind_y, wind_z):
        # body z axis b in world coordinates: third column of R_WB
        bx = 2.0 * (qx * qz + qw * qy)
        by = 2.0 * (qy * qz - qw * qx)
        bz = 1.0 - 2.0 * (qx * qx + qy * qy)
        ux = vx - wind_x
        uy = vy - wind_y
        uz = vz - wind_z
        s = c - dzx * (bx * ux + by * uy + bz * uz)  # thrust minus axial drag, per mass
        return (
            s * bx - dx * ux,  # (2) v̇ = g + q ⊙ c (+ drag)
            s * by - dx * uy,
            s * bz - dx * uz - g,
            -0.5 * (qx * wx + qy * wy + qz * wz),  # (3) q̇ = Λ(ω) q with Λ of (5)
            0.5 * (qw * wx + qy * wz - qz * wy),
            0.5 * (qw * wy - qx * wz + qz * wx),
            0.5 * (qw * wz + qx * wy - qy * wx),
            tau_x * ijx + gx * wy * wz,  # (4) ω̇ = J⁻¹ (τ − ω × Jω), J diagonal
            tau_y * ijy + gy * wz * wx,
            tau_z * ijz + gz * wx * wy,
        )

    if dx == dy and not general:
        return deriv_axisym

    def deriv(vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, c, tau_x, tau_y, tau_z, wind_x, wind_y, wind_z):
        # R_WB of q (q may be slightly off unit inside an RK4 step; RK4 handles that)
        xx = qx * qx
        yy = qy * qy
        zz = qz * qz
        xy = qx * qy
        xz = qx * qz
        yz = qy * qz
        wxq = qw * qx
        wyq = qw * qy
        wzq = qw * qz
        r00 = 1.0 - 2.0 * (yy + zz)
        r01 = 2.0 * (xy - wzq)
        r02 = 2.0 * (xz + wyq)
        r10 = 2.0 * (xy + wzq)
        r11 = 1.0 - 2.0 * (xx + zz)
        r12 = 2.0 * (yz - wxq)
        r20 = 2.0 * (xz - wyq)
        r21 = 2.0 * (yz + wxq)
        r22 = 1.0 - 2.0 * (xx + yy)
        # air-relative velocity in body axes, v_B = R_WBᵀ (v − w)
        ux = vx - wind_x
        uy = vy - wind_y
        uz = vz - wind_z
        # body force per mass: thrust c e_z of (2) and rotor drag −D v_B / m
        fx = -dx * (r00 * ux + r10 * uy + r20 * uz)
        fy = -dy * (r01 * ux + r11 * uy + r21 * uz)
        fz = c - dz * (r02 * ux + r12 * uy + r22 * uz)
        return (
            r00 * fx + r01 * fy + r02 * fz,  # (2) v̇ = g + q ⊙ c (+ drag)
            r10 * fx + r11 * fy + r12 * fz,
            r20 * fx + r21 * fy + r22 * fz - g,
            -0.5 * (qx * wx + qy * wy + qz * wz),  # (3) q̇ = Λ(ω) q with Λ of (5)
            0.5 * (qw * wx + qy * wz - qz * wy),
            0.5 * (qw * wy - qx * wz + qz * wx),
            0.5 * (qw * wz + qx * wy - qy * wx),
            tau_x * ijx + gx * wy * wz,  # (4) ω̇ = J⁻¹ (τ − ω × Jω), J diagonal
            tau_y * ijy + gy * wz * wx,
            tau_z * ijz + gz * wx * wy,
        )

    return deriv


def rotor_wrench(f, k: Coeffs) -> tuple[float, float, float, float]:
    """(6)–(7): (c, τ_x, τ_y, τ_z) of the rotor thrusts f (N, 4 values); convenience form."""
    return make_wrench(k)(*(float(v) for v in f))


def derivative(x: State, f, wind, k: Coeffs) -> State:
    """ẋ of (1)–(4) (13 values) at state x for rotor thrusts f (N) and wind (m/s); convenience form."""
    x = tuple(float(v) for v in x)
    d = make_derivative(k)(*x[3:], *rotor_wrench(f, k), *(float(w) for w in wind))
    return (x[3], x[4], x[5], *d)


def clip_command(f_cmd, k: Coeffs) -> tuple[float, float, float, float]:
    """Commanded rotor thrusts (4 values, N) saturated to [thrust_min, thrust_max]; NaN commands idle."""
    lo, hi = k.f_min, k.f_max
    if isinstance(f_cmd, np.ndarray):
        f_cmd = f_cmd.tolist()
    f1, f2, f3, f4 = f_cmd
    # `not f >= lo` is also true for NaN: a broken command idles the rotor
    return (
        lo if not f1 >= lo else (hi if f1 > hi else float(f1)),
        lo if not f2 >= lo else (hi if f2 > hi else float(f2)),
        lo if not f3 >= lo else (hi if f3 > hi else float(f3)),
        lo if not f4 >= lo else (hi if f4 > hi else float(f4)),
    )


def make_rk4(k: Coeffs):
    """Classic RK4 over one step k.h as a fast closure ``step(x, f0, f_cmd, wind, d1=None)``.

    x: state, f0: actual rotor thrusts (N) at the step start, f_cmd: clipped commands (N),
    held over the step, wind: (3,) m/s held at its start value. The motor lag
    ḟ = (f_cmd − f)/T_m is solved in closed form, so each RK4 stage sees the exact thrust.
    ``d1`` may pass ``deriv`` at the start if known (the previous step's end value, FSAL).
    Returns (new state with the quaternion renormalised, new thrusts, ``deriv`` at start).
    Written out on scalars: this is the hot loop of every simulation.
    """
    deriv = make_derivative(k)
    wrench = make_wrench(k)
    h = k.h
    hh = 0.5 * h
    h6 = h / 6.0
    e_half = k.lag_half
    e_full = k.lag_full
    sqrt = math.sqrt

    def step(x, f0, f_cmd, wind, d1=None):
        px, py, pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz = x
        a1, a2, a3, a4 = f0
        c1, c2, c3, c4 = f_cmd
        ux, uy, uz = wind
        if d1 is None:
            d1 = deriv(vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, *wrench(a1, a2, a3, a4), ux, uy, uz)
        wh = wrench(c1 + (a1 - c1) * e_half, c2 + (a2 - c2) * e_half, c3 + (a3 - c3) * e_half, c4 + (a4 - c4) * e_half)
        f_end = (c1 + (a1 - c1) * e_full, c2 + (a2 - c2) * e_full, c3 + (a3 - c3) * e_full, c4 + (a4 - c4) * e_full)
        b0, b1, b2, b3, b4, b5, b6, b7, b8, b9 = d1
        v2x = vx + hh * b0
        v2y = vy + hh * b1
        v2z = vz + hh * b2
        d2 = deriv(
            v2x, v2y, v2z,
            qw + hh * b3, qx + hh * b4, qy + hh * b5, qz + hh * b6,
            wx + hh * b7, wy + hh * b8, wz + hh * b9,
            *wh, ux, uy, uz,
        )  # fmt: skip
        e0, e1, e2, e3, e4, e5, e6, e7, e8, e9 = d2
        v3x = vx + hh * e0
        v3y = vy + hh * e1
        v3z = vz + hh * e2
        d3 = deriv(
            v3x, v3y, v3z,
            qw + hh * e3, qx + hh * e4, qy + hh * e5, qz + hh * e6,
            wx + hh * e7, wy + hh * e8, wz + hh * e9,
            *wh, ux, uy, uz,
        )  # fmt: skip
        g0, g1, g2, g3, g4, g5, g6, g7, g8, g9 = d3
        v4x = vx + h * g0
        v4y = vy + h * g1
        v4z = vz + h * g2
        d4 = deriv(
            v4x, v4y, v4z,
            qw + h * g3, qx + h * g4, qy + h * g5, qz + h * g6,
            wx + h * g7, wy + h * g8, wz + h * g9,
            *wrench(*f_end), ux, uy, uz,
        )  # fmt: skip
        m0, m1, m2, m3, m4, m5, m6, m7, m8, m9 = d4
        # y = x + h/6 (k1 + 2 k2 + 2 k3 + k4); the position's k_i are the stage velocities
        nqw = qw + h6 * (b3 + 2.0 * (e3 + g3) + m3)
        nqx = qx + h6 * (b4 + 2.0 * (e4 + g4) + m4)
        nqy = qy + h6 * (b5 + 2.0 * (e5 + g5) + m5)
        nqz = qz + h6 * (b6 + 2.0 * (e6 + g6) + m6)
        n = 1.0 / sqrt(nqw * nqw + nqx * nqx + nqy * nqy + nqz * nqz)
        y = (
            px + h6 * (vx + 2.0 * (v2x + v3x) + v4x),
            py + h6 * (vy + 2.0 * (v2y + v3y) + v4y),
            pz + h6 * (vz + 2.0 * (v2z + v3z) + v4z),
            vx + h6 * (b0 + 2.0 * (e0 + g0) + m0),
            vy + h6 * (b1 + 2.0 * (e1 + g1) + m1),
            vz + h6 * (b2 + 2.0 * (e2 + g2) + m2),
            nqw * n,
            nqx * n,
            nqy * n,
            nqz * n,
            wx + h6 * (b7 + 2.0 * (e7 + g7) + m7),
            wy + h6 * (b8 + 2.0 * (e8 + g8) + m8),
            wz + h6 * (b9 + 2.0 * (e9 + g9) + m9),
        )
        return y, f_end, d1

    return step


def ground_contact(x: State, h: float, ground: GroundParams) -> tuple[State, bool, float]:
    """Apply the ground plane after a step: returns (state, in contact, impact speed m/s).

    Below ``contact_height`` the vehicle is put back on it, its downward velocity is removed
    (inelastic), and horizontal velocity and body rates decay by friction over the step.
    The impact speed is the downward speed removed (0 when resting).
    """
    if x[2] >= ground.contact_height:
        return x, False, 0.0
    y = list(x)
    y[2] = ground.contact_height
    impact = -y[5] if y[5] < 0.0 else 0.0
    if y[5] < 0.0:
        y[5] = 0.0
    fr = math.exp(-ground.friction_rate * h)
    sp = math.exp(-ground.spin_damping_rate * h)
    y[3] *= fr
    y[4] *= fr
    y[10] *= sp
    y[11] *= sp
    y[12] *= sp
    return tuple(y), True, impact


def state_from_arrays(p_W, v_W, q_WB, omega_B) -> State:
    """Pack numpy/sequence parts into the 13-float state tuple (quaternion normalised)."""
    q = np.asarray(q_WB, dtype=float)
    q = q / math.sqrt(float(q @ q))
    return tuple(float(a) for a in (*p_W, *v_W, *q, *omega_B))


def motor_lag_over(f0: tuple, f_cmd: tuple, duration: float, time_constant: float) -> tuple:
    """Rotor thrusts after ``duration`` s of the first-order lag toward the (clipped) command."""
    if time_constant <= 0.0:
        return tuple(f_cmd)
    e = math.exp(-duration / time_constant)
    return tuple(fc + (fi - fc) * e for fi, fc in zip(f0, f_cmd))
