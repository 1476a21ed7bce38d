"""Rigid-body dynamics of the quadrotor, the paper's (1)–(7), plus what the paper leaves out.

State x (13 floats): ``[r (3), v (3), q (4, [w, x, y, z]), ω (3)]`` as in Sec. II-B: r, v
world, q = q_WB, ω body. Motor state: the 4 actual rotor thrusts f (N).

Every law is written once, as a numba-compiled function on floats (``@njit(cache=True)``,
no fastmath, so a run is the same bit for bit; compiled once per machine and cached on
disk). Separate pieces (derivative, wrench and step apart, so forces are testable
without the integrator), each callable from Python as well:

- ``wrench`` — (6)–(7): mass-normalised thrust c and body torque τ from rotor thrusts.
- ``body_derivative`` — ẋ of (2)–(4) for a given c, τ, with linear rotor drag acting on the
  air-relative velocity (wind); ṙ = v of (1) needs no code.
- ``rk4`` — one fixed step of classic RK4, with the motors' first-order lag (``motor_lag``)
  solved in closed form over the step (so the thrust at each RK4 stage is exact), quaternion
  renormalised.
- ``ground_contact`` — the ground plane (level, or sloped: ``GroundParams``), applied after a step.
- ``physics_step`` — what the world does per step: clip, RK4, ground, ẋ at the end.

The world keeps its whole simulation state in one float vector ``s`` (layout ``S_*`` below:
state, its derivative, rotor thrusts, wind), so one step is one compiled call. Constants of a
vehicle at one step size are derived once (``Coeffs``; ``Coeffs.vec`` is what the kernels read).

What is added to the paper's model (what a real vehicle has), each with its parameter:

- Motor lag: ḟ = (f_cmd − f) / T_m with f_cmd clipped to [thrust_min, thrust_max]; the
  lag of a clipped command never leaves that range, so f stays saturated correctly.
- Rotor drag: force −D v_B^air on the body, D = diag(d_x, d_y, d_z) (``rotor_drag``,
  ``vertical_drag``, kg/s), v_B^air = R_WBᵀ (v − w_W) the air-relative body velocity.
- Wind: w_W(t) = mean + gust (1 − cos) profile; see ``WindParams``.
- Ground: inelastic contact of the centre of mass with the plane n·p = contact_height (n = e_z
  unless ``slope_deg`` > 0); while in contact, the velocity along the ground and the body
  rates are damped (friction), nothing falls through. Tipping over on the arms is not modelled.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from ..config import ConfigError, check_finite, check_nonnegative, check_positive, check_range
from ..statevec import slots
from ..vehicle import G, VehicleParams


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

    @property
    def gusty(self) -> bool:
        return any(self.gust_W)

    def at(self, t: float) -> tuple[float, float, float]:
        """m/s, the wind at time t (``gust_wind``)."""
        return gust_wind(
            float(t), *map(float, self.mean_W), *map(float, self.gust_W), self.gust_start, self.gust_duration
        )


@njit(cache=True)
def gust_wind(t, mx, my, mz, gx, gy, gz, start, duration):
    """m/s, w_W(t) of ``WindParams``: the mean plus the (1 − cos) gust inside its window."""
    s = (t - start) / duration
    if 0.0 < s < 1.0:
        k = 0.5 * (1.0 - math.cos(2.0 * math.pi * s))
        return (mx + k * gx, my + k * gy, mz + k * gz)
    return (mx, my, mz)


CALM = WindParams((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 1.0)


@dataclass(frozen=True, slots=True)
class GroundParams:
    """The ground plane n·p = 0 through the world origin and how the vehicle touches it.

    Level (z = 0) unless ``slope_deg`` > 0: then it falls by that angle towards
    ``slope_azimuth_deg`` (degrees from world x towards y), and its upward normal is
    n = (sin s cos ψ, sin s sin ψ, cos s). Still a plane, so the renderer's homography, the
    range sensor's beam and the contact all see the same ground (``R_WG``: its own frame).
    """

    contact_height: float  # m, height of the centre of mass when standing on the ground (legs)
    friction_rate: float  # 1/s, decay rate of the velocity along the ground while in contact
    spin_damping_rate: float  # 1/s, decay rate of body rates while in contact
    slope_deg: float = 0.0  # deg, the ground's angle from level
    slope_azimuth_deg: float = 0.0  # deg, the direction it falls towards, from world x towards y

    def __post_init__(self) -> None:
        check_nonnegative("contact_height", self.contact_height)
        check_nonnegative("friction_rate", self.friction_rate)
        check_nonnegative("spin_damping_rate", self.spin_damping_rate)
        check_range("slope_deg", self.slope_deg, 0.0, 30.0)
        check_finite("slope_azimuth_deg", self.slope_azimuth_deg)

    @property
    def sloped(self) -> bool:
        return self.slope_deg != 0.0

    @property
    def normal(self) -> tuple[float, float, float]:
        """The ground's upward unit normal, world axes ((0, 0, 1) when level)."""
        if not self.sloped:
            return (0.0, 0.0, 1.0)
        s, a = math.radians(self.slope_deg), math.radians(self.slope_azimuth_deg)
        return (math.sin(s) * math.cos(a), math.sin(s) * math.sin(a), math.cos(s))

    @property
    def R_WG(self) -> np.ndarray:
        """Rotation from the ground's frame (x, y along the plane, z its normal) to the world's:
        the smallest rotation taking world z to the normal (identity when level)."""
        if not self.sloped:
            return np.eye(3)
        from scipy.spatial.transform import Rotation

        s, a = math.radians(self.slope_deg), math.radians(self.slope_azimuth_deg)
        axis = np.array([-math.sin(a), math.cos(a), 0.0])  # z × n, normalised
        return Rotation.from_rotvec(s * axis).as_matrix()


NO_GROUND = GroundParams(0.0, 0.0, 0.0)  # for kernels used away from the world: plane z = 0, no friction

# Layout of the coefficient vector ``Coeffs.vec`` the kernels read (globals are compile-time constants).
K_H, K_INV_M, K_ARM, K_KAPPA, K_IJX, K_IJY, K_IJZ, K_GX, K_GY, K_GZ, K_DX, K_DY, K_DZ = range(13)
K_F_MIN, K_F_MAX, K_LAG_HALF, K_LAG_FULL, K_Z_CONTACT, K_FRICTION_RATE, K_SPIN_RATE, K_FRICTION, K_SPIN = (
    range(13, 22)
)
K_GAIN = 22  # 4: thrust per command of each rotor (vehicle.thrust_gain)
K_COM = 26  # 3: m, centre of mass offset from the rotors' centre, body axes (vehicle.com_offset)
K_SLOPED = 29  # 1.0: the ground is not level; then K_NORMAL
K_NORMAL = 30  # 3: the ground's upward unit normal, world axes (GroundParams.normal)
K_GUSTY = 33  # 1.0: the wind has a gust; ``physics_steps`` then sets the wind per step from:
K_WIND = 34  # 3: m/s, mean wind, world axes (WindParams.mean_W)
K_GUST = 37  # 3: m/s, peak of the gust (WindParams.gust_W)
K_GUST_START, K_GUST_DURATION = 40, 41  # s
K_SIZE = 42

# Layout of the world's simulation vector s: state x, its derivative ẋ (dynamic part, FSAL),
# actual rotor thrusts f, wind at the step start and end. s[:S_WIND0] is the truth of a step.
S_X, S_D, S_F, S_WIND0, S_WIND1, S_SIZE = slots(
    "simulation vector",
    x=13,  # p (3), v (3), q (4), ω (3)
    d=10,  # v̇ (3), q̇ (4), ω̇ (3) at x, f and the wind at the step end
    f=4,  # N, actual rotor thrusts
    wind0=3,  # m/s, wind held over the step's RK4 stages
    wind1=3,  # m/s, wind at the step end (for ẋ there)
)


@dataclass(frozen=True, slots=True)
class Coeffs:
    """Constants of one vehicle and ground at one step size, derived once (``vec`` for the kernels)."""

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
    ground: GroundParams
    vec: np.ndarray = field(compare=False, repr=False)  # (K_SIZE,) the above as floats, layout K_*

    @staticmethod
    def of(
        vehicle: VehicleParams, h: float, ground: GroundParams = NO_GROUND, wind: WindParams = CALM
    ) -> Coeffs:
        check_positive("physics step", h)
        jx, jy, jz = vehicle.inertia
        tm = vehicle.motor_time_constant
        lag_half = math.exp(-0.5 * h / tm) if tm > 0.0 else 0.0
        m = vehicle.mass
        v = np.zeros(K_SIZE)
        v[K_H] = h
        v[K_INV_M] = 1.0 / m
        v[K_ARM] = math.sqrt(2.0) / 2.0 * vehicle.arm_length
        v[K_KAPPA] = vehicle.kappa
        v[K_IJX], v[K_IJY], v[K_IJZ] = 1.0 / jx, 1.0 / jy, 1.0 / jz
        v[K_GX], v[K_GY], v[K_GZ] = (jy - jz) / jx, (jz - jx) / jy, (jx - jy) / jz
        v[K_DX], v[K_DY], v[K_DZ] = (
            vehicle.rotor_drag[0] / m,
            vehicle.rotor_drag[1] / m,
            vehicle.vertical_drag / m,
        )
        v[K_F_MIN], v[K_F_MAX] = vehicle.thrust_min, vehicle.thrust_max
        v[K_LAG_HALF], v[K_LAG_FULL] = lag_half, lag_half * lag_half
        v[K_Z_CONTACT] = ground.contact_height
        v[K_FRICTION_RATE], v[K_SPIN_RATE] = ground.friction_rate, ground.spin_damping_rate
        v[K_FRICTION] = math.exp(
            -ground.friction_rate * h
        )  # horizontal velocity kept over one step in contact
        v[K_SPIN] = math.exp(-ground.spin_damping_rate * h)
        v[K_GAIN : K_GAIN + 4] = vehicle.thrust_gain
        v[K_COM : K_COM + 3] = vehicle.com_offset
        v[K_SLOPED] = float(ground.sloped)
        v[K_NORMAL : K_NORMAL + 3] = ground.normal
        v[K_GUSTY] = float(wind.gusty)
        v[K_WIND : K_WIND + 3], v[K_GUST : K_GUST + 3] = wind.mean_W, wind.gust_W
        v[K_GUST_START], v[K_GUST_DURATION] = wind.gust_start, wind.gust_duration
        v.flags.writeable = False
        names = (
            "h",
            "inv_m",
            "arm",
            "kappa",
            "inv_jx",
            "inv_jy",
            "inv_jz",
            "gx",
            "gy",
            "gz",
            "dx",
            "dy",
            "dz",
            "f_min",
            "f_max",
            "lag_half",
            "lag_full",
        )
        return Coeffs(*(float(x) for x in v[: len(names)]), ground, v)


# ------------------------------------------------------------------------------ the laws


@njit(cache=True)
def wrench(f1, f2, f3, f4, k):
    """(6)–(7): ``(c, τ_x, τ_y, τ_z)`` of rotor thrusts f (N); c in m/s², τ in N m; k = ``Coeffs.vec``."""
    a = k[K_ARM]
    tx = a * (f1 - f2 - f3 + f4)  # (7) τ_x = √2/2 l (f1 − f2 − f3 + f4)
    ty = a * (-f1 - f2 + f3 + f4)  # (7) τ_y = √2/2 l (−f1 − f2 + f3 + f4)
    cx, cy = k[K_COM], k[K_COM + 1]
    if cx != 0.0 or cy != 0.0:  # (r_i − c) × f_i e_z: the thrust's moment about an offset centre of mass
        f = f1 + f2 + f3 + f4
        tx -= cy * f
        ty += cx * f
    return (
        (f1 + f2 + f3 + f4) * k[K_INV_M],  # (6) m c = f1 + f2 + f3 + f4
        tx,
        ty,
        k[K_KAPPA] * (f1 - f2 + f3 - f4),  # (7) τ_z = κ (f1 − f2 + f3 − f4)
    )


@njit(cache=True)
def body_derivative(
    vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, c, tau_x, tau_y, tau_z, wind_x, wind_y, wind_z, k, general
):
    """The dynamic part of (2)–(4): ``(v̇ (3), q̇ (4), ω̇ (3))`` as a 10-tuple.

    c: mass-normalised thrust (m/s²), τ: body torque (N m), wind in world axes (m/s); rotor
    drag acts on the air-relative velocity u = v − w. k = ``Coeffs.vec``.

    When the in-plane drag is the same on x and y (the usual case), D = d_xy I + (d_z − d_xy)
    e_z e_zᵀ in body axes, so only the body z axis b = q ⊙ e_z is needed:
    v̇ = g + (c − (d_z − d_xy) b·u) b − d_xy u. ``general=True`` forces the full rotation
    (the tests check both forms agree).
    """
    dx, dy, dz = k[K_DX], k[K_DY], k[K_DZ]
    ux = vx - wind_x
    uy = vy - wind_y
    uz = vz - wind_z
    if dx == dy and not general:
        # body z axis b in world coordinates: third column of R_WB
        bx = 2.0 * (qx * qz + qw * qy)
        by = 2.0 * (qy * qz - qw * qx)
        bz = 1.0 - 2.0 * (qx * qx + qy * qy)
        s = c - (dz - dx) * (bx * ux + by * uy + bz * uz)  # thrust minus axial drag, per mass
        ax = s * bx - dx * ux  # (2) v̇ = g + q ⊙ c (+ drag)
        ay = s * by - dx * uy
        az = s * bz - dx * uz - G
    else:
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
        # body force per mass: thrust c e_z of (2) and rotor drag −D v_B / m, v_B = R_WBᵀ u
        fx = -dx * (r00 * ux + r10 * uy + r20 * uz)
        fy = -dy * (r01 * ux + r11 * uy + r21 * uz)
        fz = c - dz * (r02 * ux + r12 * uy + r22 * uz)
        ax = r00 * fx + r01 * fy + r02 * fz  # (2) v̇ = g + q ⊙ c (+ drag)
        ay = r10 * fx + r11 * fy + r12 * fz
        az = r20 * fx + r21 * fy + r22 * fz - G
    return (
        ax,
        ay,
        az,
        -0.5 * (qx * wx + qy * wy + qz * wz),  # (3) q̇ = Λ(ω) q with Λ of (5)
        0.5 * (qw * wx + qy * wz - qz * wy),
        0.5 * (qw * wy - qx * wz + qz * wx),
        0.5 * (qw * wz + qx * wy - qy * wx),
        tau_x * k[K_IJX] + k[K_GX] * wy * wz,  # (4) ω̇ = J⁻¹ (τ − ω × Jω), J diagonal
        tau_y * k[K_IJY] + k[K_GY] * wz * wx,
        tau_z * k[K_IJZ] + k[K_GZ] * wx * wy,
    )


@njit(cache=True)
def derivative_into(s, k, wind_at):
    """s[S_D:S_D+10] = ẋ of (2)–(4) at the state, thrusts and wind (s[wind_at:wind_at+3]) of s."""
    c, tx, ty, tz = wrench(s[S_F], s[S_F + 1], s[S_F + 2], s[S_F + 3], k)
    d = body_derivative(
        s[3],
        s[4],
        s[5],
        s[6],
        s[7],
        s[8],
        s[9],
        s[10],
        s[11],
        s[12],
        c,
        tx,
        ty,
        tz,
        s[wind_at],
        s[wind_at + 1],
        s[wind_at + 2],
        k,
        False,
    )
    for i in range(10):
        s[S_D + i] = d[i]


@njit(cache=True)
def clip_thrust(f, k):
    """A commanded rotor thrust (N) saturated to [thrust_min, thrust_max]; NaN idles the rotor."""
    lo = k[K_F_MIN]
    hi = k[K_F_MAX]
    # `not f >= lo` is also true for NaN: a broken command idles the rotor
    return lo if not f >= lo else (hi if f > hi else f)


@njit(cache=True)
def rotor_target(f_cmd, i, k):
    """The thrust rotor i settles at for a command f_cmd (N): its thrust per command
    (``vehicle.thrust_gain``) times the saturated command."""
    return k[K_GAIN + i] * clip_thrust(f_cmd, k)


@njit(cache=True)
def motor_lag(f0, f_cmd, e):
    """First-order lag ḟ = (f_cmd − f)/T_m in closed form: f after a time τ, e = exp(−τ / T_m)."""
    return f_cmd + (f0 - f_cmd) * e


@njit(cache=True)
def motor_lag_into(s, f_cmd, k, e):
    """Rotor thrusts s[S_F:S_F+4] after the lag toward the clipped commands f_cmd (N), e = exp(−τ / T_m)."""
    for i in range(4):
        s[S_F + i] = motor_lag(s[S_F + i], rotor_target(f_cmd[i], i, k), e)


@njit(cache=True)
def rk4(s, c1, c2, c3, c4, k):
    """Classic RK4 over one step k[K_H], in place on s: state, thrusts (and ẋ at the start, s[S_D]).

    c: clipped rotor commands (N) held over the step; wind s[S_WIND0] held too. The motor
    lag is solved in closed form, so each RK4 stage sees the exact thrust (mid-step thrust at
    stages 2–3, end thrust at stage 4). s[S_D] must hold ẋ at the start (FSAL: the previous
    step's end value). The quaternion is renormalised. s[S_D] is left stale (see physics_step).
    """
    h = k[K_H]
    hh = 0.5 * h
    h6 = h / 6.0
    e_half = k[K_LAG_HALF]
    e_full = k[K_LAG_FULL]
    px, py, pz, vx, vy, vz = s[0], s[1], s[2], s[3], s[4], s[5]
    qw, qx, qy, qz, wx, wy, wz = s[6], s[7], s[8], s[9], s[10], s[11], s[12]
    a1, a2, a3, a4 = s[S_F], s[S_F + 1], s[S_F + 2], s[S_F + 3]
    ux, uy, uz = s[S_WIND0], s[S_WIND0 + 1], s[S_WIND0 + 2]
    b0, b1, b2, b3, b4, b5, b6, b7, b8, b9 = (
        s[S_D],
        s[S_D + 1],
        s[S_D + 2],
        s[S_D + 3],
        s[S_D + 4],
        s[S_D + 5],
        s[S_D + 6],
        s[S_D + 7],
        s[S_D + 8],
        s[S_D + 9],
    )
    wc, wtx, wty, wtz = wrench(
        motor_lag(a1, c1, e_half),
        motor_lag(a2, c2, e_half),
        motor_lag(a3, c3, e_half),
        motor_lag(a4, c4, e_half),
        k,
    )
    n1, n2, n3, n4 = (
        motor_lag(a1, c1, e_full),
        motor_lag(a2, c2, e_full),
        motor_lag(a3, c3, e_full),
        motor_lag(a4, c4, e_full),
    )
    v2x = vx + hh * b0
    v2y = vy + hh * b1
    v2z = vz + hh * b2
    e0, e1, e2, e3, e4, e5, e6, e7, e8, e9 = body_derivative(
        v2x,
        v2y,
        v2z,
        qw + hh * b3,
        qx + hh * b4,
        qy + hh * b5,
        qz + hh * b6,
        wx + hh * b7,
        wy + hh * b8,
        wz + hh * b9,
        wc,
        wtx,
        wty,
        wtz,
        ux,
        uy,
        uz,
        k,
        False,
    )
    v3x = vx + hh * e0
    v3y = vy + hh * e1
    v3z = vz + hh * e2
    g0, g1, g2, g3, g4, g5, g6, g7, g8, g9 = body_derivative(
        v3x,
        v3y,
        v3z,
        qw + hh * e3,
        qx + hh * e4,
        qy + hh * e5,
        qz + hh * e6,
        wx + hh * e7,
        wy + hh * e8,
        wz + hh * e9,
        wc,
        wtx,
        wty,
        wtz,
        ux,
        uy,
        uz,
        k,
        False,
    )
    v4x = vx + h * g0
    v4y = vy + h * g1
    v4z = vz + h * g2
    ec, etx, ety, etz = wrench(n1, n2, n3, n4, k)
    m0, m1, m2, m3, m4, m5, m6, m7, m8, m9 = body_derivative(
        v4x,
        v4y,
        v4z,
        qw + h * g3,
        qx + h * g4,
        qy + h * g5,
        qz + h * g6,
        wx + h * g7,
        wy + h * g8,
        wz + h * g9,
        ec,
        etx,
        ety,
        etz,
        ux,
        uy,
        uz,
        k,
        False,
    )
    # y = x + h/6 (k1 + 2 k2 + 2 k3 + k4); the position's k_i are the stage velocities
    nqw = qw + h6 * (b3 + 2.0 * (e3 + g3) + m3)
    nqx = qx + h6 * (b4 + 2.0 * (e4 + g4) + m4)
    nqy = qy + h6 * (b5 + 2.0 * (e5 + g5) + m5)
    nqz = qz + h6 * (b6 + 2.0 * (e6 + g6) + m6)
    n = 1.0 / math.sqrt(nqw * nqw + nqx * nqx + nqy * nqy + nqz * nqz)
    s[0] = px + h6 * (vx + 2.0 * (v2x + v3x) + v4x)
    s[1] = py + h6 * (vy + 2.0 * (v2y + v3y) + v4y)
    s[2] = pz + h6 * (vz + 2.0 * (v2z + v3z) + v4z)
    s[3] = vx + h6 * (b0 + 2.0 * (e0 + g0) + m0)
    s[4] = vy + h6 * (b1 + 2.0 * (e1 + g1) + m1)
    s[5] = vz + h6 * (b2 + 2.0 * (e2 + g2) + m2)
    s[6] = nqw * n
    s[7] = nqx * n
    s[8] = nqy * n
    s[9] = nqz * n
    s[10] = wx + h6 * (b7 + 2.0 * (e7 + g7) + m7)
    s[11] = wy + h6 * (b8 + 2.0 * (e8 + g8) + m8)
    s[12] = wz + h6 * (b9 + 2.0 * (e9 + g9) + m9)
    s[S_F], s[S_F + 1], s[S_F + 2], s[S_F + 3] = n1, n2, n3, n4


@njit(cache=True)
def ground_contact(s, k):
    """Apply the ground plane after a step, in place on the state s[:13]; returns the impact speed.

    Below ``contact_height`` the vehicle is put back on it, its downward velocity is removed
    (inelastic), and horizontal velocity and body rates decay by friction over the step.
    Returns −1 when not in contact, else the downward speed removed (m/s, 0 when resting).
    On a sloped ground the same along its normal and in its plane (``sloped_contact``).
    """
    if k[K_SLOPED] != 0.0:
        return sloped_contact(s, k)
    if s[2] >= k[K_Z_CONTACT]:
        return -1.0
    s[2] = k[K_Z_CONTACT]
    impact = 0.0
    if s[5] < 0.0:
        impact = -s[5]
        s[5] = 0.0
    fr = k[K_FRICTION]
    sp = k[K_SPIN]
    s[3] *= fr
    s[4] *= fr
    s[10] *= sp
    s[11] *= sp
    s[12] *= sp
    return impact


@njit(cache=True)
def sloped_contact(s, k):
    """``ground_contact`` on the plane n·p = 0 (n = k[K_NORMAL]): below ``contact_height``
    along n the vehicle is put back on it, its velocity into the ground removed, its velocity
    along the ground and its body rates decay by friction."""
    nx, ny, nz = k[K_NORMAL], k[K_NORMAL + 1], k[K_NORMAL + 2]
    h = nx * s[0] + ny * s[1] + nz * s[2]
    if h >= k[K_Z_CONTACT]:
        return -1.0
    dh = k[K_Z_CONTACT] - h
    s[0] += dh * nx
    s[1] += dh * ny
    s[2] += dh * nz
    vx, vy, vz = s[3], s[4], s[5]
    v_in = nx * vx + ny * vy + nz * vz  # along the normal
    impact = 0.0
    vn = v_in
    if vn < 0.0:
        impact = -vn
        vn = 0.0
    fr = k[K_FRICTION]  # on the velocity along the ground, v − (n·v) n
    s[3] = vn * nx + fr * (vx - v_in * nx)
    s[4] = vn * ny + fr * (vy - v_in * ny)
    s[5] = vn * nz + fr * (vz - v_in * nz)
    sp = k[K_SPIN]
    s[10] *= sp
    s[11] *= sp
    s[12] *= sp
    return impact


@njit(cache=True)
def height_above_ground(px, py, pz, k):
    """m, height of the point (px, py, pz) above the ground straight below it (world z; the
    ground of ``Coeffs.vec`` k): what a flat-ground belief calls its height."""
    if k[K_SLOPED] == 0.0:
        return pz
    return (k[K_NORMAL] * px + k[K_NORMAL + 1] * py + k[K_NORMAL + 2] * pz) / k[K_NORMAL + 2]


@njit(cache=True)
def physics_step(s, f_cmd, k):
    """One world step in place on s: clip f_cmd (N, 4), RK4, ground, then ẋ at the end (wind s[S_WIND1]).

    Returns the impact speed of ``ground_contact`` (−1: not in contact).
    """
    rk4(
        s,
        rotor_target(f_cmd[0], 0, k),
        rotor_target(f_cmd[1], 1, k),
        rotor_target(f_cmd[2], 2, k),
        rotor_target(f_cmd[3], 3, k),
        k,
    )
    impact = ground_contact(s, k)
    derivative_into(s, k, S_WIND1)
    return impact


@njit(cache=True)
def set_wind(s, k, t0, t1):
    """The wind of ``Coeffs.vec`` k at a step's start t0 and end t1 into s (S_WIND0, S_WIND1)."""
    mx, my, mz, gx, gy, gz = k[K_WIND], k[K_WIND + 1], k[K_WIND + 2], k[K_GUST], k[K_GUST + 1], k[K_GUST + 2]
    a, d = k[K_GUST_START], k[K_GUST_DURATION]
    s[S_WIND0], s[S_WIND0 + 1], s[S_WIND0 + 2] = gust_wind(t0, mx, my, mz, gx, gy, gz, a, d)
    s[S_WIND1], s[S_WIND1 + 1], s[S_WIND1 + 2] = gust_wind(t1, mx, my, mz, gx, gy, gz, a, d)


@njit(cache=True)
def physics_steps(s, f_cmd, k, n, dt, t_next, t_stop):
    """``physics_step`` from step n on until a sensor is due (its time t_next), the time
    reaches t_stop or the ground is touched, whichever comes first (at least one step). With
    a gust (K_GUSTY) the wind of each step is set first (``set_wind``), as ``World.step`` does.

    The due test is ``World.step``'s: t_next ≤ n dt + 10⁻⁹ dt. Returns (steps taken, impact
    of the last step: −1 = not in contact)."""
    i = 0
    while True:
        if k[K_GUSTY] != 0.0:
            set_wind(s, k, (n + i) * dt, (n + i + 1) * dt)
        impact = physics_step(s, f_cmd, k)
        i += 1
        t = (n + i) * dt
        if impact >= 0.0 or not t_next > t + 1e-9 * dt or not t < t_stop:
            return i, impact


@njit(cache=True)
def contact_acceleration(b, k):
    """In a truth vector b = s[:S_WIND0] in ground contact: add the ground's normal force and friction to ẋ."""
    fr = k[K_FRICTION_RATE]
    sp = k[K_SPIN_RATE]
    if k[K_SLOPED] != 0.0:  # friction on the velocity along the plane, the normal force along n
        nx, ny, nz = k[K_NORMAL], k[K_NORMAL + 1], k[K_NORMAL + 2]
        v_in = nx * b[3] + ny * b[4] + nz * b[5]
        ax = b[S_D] - fr * (b[3] - v_in * nx)
        ay = b[S_D + 1] - fr * (b[4] - v_in * ny)
        az = b[S_D + 2] - fr * (b[5] - v_in * nz)
        a_in = min(nx * ax + ny * ay + nz * az, 0.0)
        b[S_D], b[S_D + 1], b[S_D + 2] = ax - a_in * nx, ay - a_in * ny, az - a_in * nz
        for i in range(3):
            b[S_D + 7 + i] -= sp * b[10 + i]
        return
    b[S_D] -= fr * b[3]
    b[S_D + 1] -= fr * b[4]
    b[S_D + 2] = max(b[S_D + 2], 0.0)
    for i in range(3):
        b[S_D + 7 + i] -= sp * b[10 + i]


# ------------------------------------------------------------------------------ Python conveniences


def rotor_wrench(f, k: Coeffs) -> tuple[float, float, float, float]:
    """(6)–(7): (c, τ_x, τ_y, τ_z) of the rotor thrusts f (N, 4 values)."""
    f1, f2, f3, f4 = (float(v) for v in f)
    return wrench(f1, f2, f3, f4, k.vec)


def derivative(x, f, wind, k: Coeffs, general: bool = False) -> tuple:
    """ẋ of (1)–(4) (13 values) at state x for rotor thrusts f (N) and wind (m/s)."""
    x = tuple(float(v) for v in x)
    d = body_derivative(*x[3:], *rotor_wrench(f, k), *(float(w) for w in wind), k.vec, general)
    return (x[3], x[4], x[5], *d)


def clip_command(f_cmd, k: Coeffs) -> tuple[float, float, float, float]:
    """Commanded rotor thrusts (4 values, N) saturated to [thrust_min, thrust_max]; NaN commands idle."""
    return tuple(clip_thrust(float(f), k.vec) for f in f_cmd)


def new_sim_vector(x, f, wind0, wind1, k: Coeffs) -> np.ndarray:
    """The world's simulation vector s (layout S_*) for state x (13), thrusts f (N, clipped) and wind, with ẋ."""
    s = np.zeros(S_SIZE)
    s[S_X : S_X + 13] = x
    s[S_F : S_F + 4] = clip_command(f, k)
    s[S_WIND0 : S_WIND0 + 3] = wind0
    s[S_WIND1 : S_WIND1 + 3] = wind1
    derivative_into(s, k.vec, S_WIND0)
    return s


def state_from_arrays(p_W, v_W, q_WB, omega_B) -> tuple:
    """Pack numpy/sequence parts into the 13-float state (quaternion normalised)."""
    q = np.asarray(q_WB, dtype=float)
    q = q / math.sqrt(float(q @ q))
    return tuple(float(a) for a in (*p_W, *v_W, *q, *omega_B))
