"""The physical limit of a throw: lower bounds on the time to level and to stop falling.

Whatever the on-board stack does, the vehicle's torque and thrust limits (the paper's (6)–(7)
with per-rotor thrust in [f_min, f_max]) bound how fast it can stop rotating, level, and stop
its vertical motion. This module computes those bounds from the release state of a throw, and
decides whether a throw is *physically unrecoverable*: it would hit the ground even under the
best possible use of the actuators, in the model below (and only there: "Not covered"). A throw
not flagged is not shown recoverable. Campaign rows carry achieved time / bound.

Derivation
----------
Torque. With u_i = f_i − f_min ∈ [0, Δ], Δ = f_max − f_min, and a = √2/2 · l, (7) gives
τ_x + τ_y = 2a (u_4 − u_2) and τ_x − τ_y = 2a (u_1 − u_3), two independent ranges, so the
roll/pitch torques reachable are exactly the square |τ_x| + |τ_y| ≤ 2 a Δ. The largest
roll/pitch angular acceleration in any direction is at a vertex:

    α_max = 2 a Δ / min(J_xx, J_yy).                                  (torque bound)

Tilt. The thrust axis z_B moves in the world at speed |ż_B| = |ω_xy| (only the body x/y
rates turn it), so the tilt d = ∠(z_B, e_z) changes at |ḋ| ≤ s, s := |ω_xy|. Euler's
equation gives d(s²/2)/dt = ω_x τ_x/J_xx + ω_y τ_y/J_yy + ω_x ω_y ω_z [(J_zz − J_yy)/J_xx
+ (J_xx − J_zz)/J_yy]; the gyroscopic bracket vanishes for J_xx = J_yy (−0.03 for the
default vehicle) and is neglected, so |ṡ| ≤ α_max. To reach tilt ≤ d_f with s ≤ s_f at
time T, the speed profile is bounded by s(t) ≤ min(s_0 + α t, s_f + α (T − t)), and the
angle covered ∫ s dt must reach d_0 − d_f. The smallest such T (bang-bang: full torque
towards level, then full torque to stop) is the bound `time_to_level`. For s_f = d_f = 0:
T = max(s_0/α, (−s_0 + 2 √(s_0²/2 + α d_0)) / α); for a vehicle at rest upside down
(d_0 = π) it is 2 √(π/α), the time of a π rotation under maximum torque.

Vertical. The thrust c ∈ [c_min, c_max] (c = Σf/m) acts along z_B, so its vertical part
is c cos d. The tilt at time t is at least d_lb(t) = max(0, d_0 − Θ(t), arccos U(t)) and at
most d_ub(t) = min(π, d_0 + Θ(t)), Θ = ∫ s_max dt the largest angle swept (s_max = s_0 + α t
without gyroscopic terms; the envelopes integrate ṡ_max = α_max + b_s r_max s_max, which keeps
the small bracket above as a bound instead of neglecting it) and U the bound of "Rate
direction" below. Since max_c c cos d is decreasing in d,

    z̈ ≤ −g + F(d_lb(t)) − k_hi(ż) ż + P(t),   F(x) = c_max cos x (cos x ≥ 0), c_min cos x (else)
    z̈ ≥ −g + H(d_ub(t)) − k_lo(ż) ż − P(t),   H(x) = c_min cos x (cos x ≥ 0), c_max cos x (else)

Drag. The world's rotor drag is −M u / m with M = R D Rᵀ, D = diag(d_x, d_y, d_z) (``rotor_drag``,
``vertical_drag``) and u = v − w the air-relative velocity. Its vertical part from the vertical
speed, −M_zz ż / m with M_zz ∈ [d_min, d_max], is taken in the most favourable way (k_hi = d_max/m
while falling, d_min/m while rising; the reverse for the lower envelope). The rest is the push
P: for unit h ⊥ e_z, |hᵀ M e_z| ≤ (d_max − d_min)/2 (M symmetric with eigenvalues in [d_min,
d_max]), so the horizontal velocity v_h pushes vertically by at most k_c |v_h|, k_c = (d_max −
d_min)/(2m): 0.84 m/s² at 6 m/s for the default vehicle, up or down depending on the tilt; and
the wind adds M w / m, at most k_w W, k_w = d_max/m, for |w| ≤ W (``LimitParams.wind_speed``).
So P = k_c V_h + k_w W, with V_h ≥ |v_h| from the same argument along v_h:

    d|v_h|/dt ≤ c_top S(t) − (d_min/m) |v_h| + k_c |ż| + k_w W,   S = max sin d over [d_lb, d_ub],

|ż| ≤ max(|ż_lo|, |ż_hi|). The three bounds are integrated together (each one's right side grows
with the others' width, so the comparison holds for the system). It is loose (full thrust
counted along and across at once), but a bound. By
comparison of ODEs every achievable height and vertical speed stays between the two envelopes
(z_lo ≤ z ≤ z_hi, ż_lo ≤ ż ≤ ż_hi). Hence:
- *unrecoverable*: z_hi(t) ≤ ground clearance at some t — every strategy touches the ground by
  then (the upper envelope is at least as good as "time-optimal uprighting then full thrust");
- the vertical motion cannot be stopped (|ż| ≤ ε) before the first t after levelling with
  ż_lo(t) ≤ ε and ż_hi(t) ≥ −ε: the bound `t_stop`.

Idealisations (all optimistic, so the bounds stay lower bounds): instantaneous motors (unless
``motor_lag``, below), the gyroscopic bracket neglected in `time_to_level` (not in the
envelopes), ground contact only when
the centre of mass reaches the clearance height, the speed bound's sweep counted as all towards
level (only partly corrected by "Rate direction"), the rotation free to stop at level at no
cost in the envelopes, and torque and thrust limits taken independently: the rotors cannot give
full roll/pitch torque and full collective at once (from (6)–(7), Σu ≤ 4Δ − max(|τ_x|, |τ_y|)/a,
so at the largest torque about a body axis c = (2 f_max + 2 f_min)/m, about half of c_max), and
that coupling is not used. It is the largest gap between these bounds and what a stack flies.
Not covered, so a bound only without them: a wind stronger than ``wind_speed`` (0 by default:
still air, which is what campaign rows use, so in a windy world their bound columns are bounds
for still air only), a sloped ground (the clearance is a height above z = 0), and a vehicle's
per-rotor ``thrust_gain`` and ``com_offset`` (the bound uses its mass, inertia, thrust limits,
drag and motor lag only). (``analysis/best_flight.py`` looks from the other side: a recovering command
sequence found through the full dynamics shows a throw recoverable.)

Rate direction (always on). The speed bound above ignores where the release rate points. A
second bound uses it: with u = cos d = e_z · z_B, z̈_B = ω̇ × z_B + ω × (ω × z_B) and
ω × (ω × z_B) = r ω_xy − s² z_B (r the body yaw rate, ω_xy the body x/y rate in world axes), so

    ü ≤ |ω̇_xy| + |r| s + s² max(0, −cos d_ub),   |ω̇_xy| ≤ α_max + γ |r| s,

γ = max(|J_zz − J_yy|/J_xx, |J_xx − J_zz|/J_yy) (Euler's equations, no neglect). The speed and
yaw rate are bounded by ṡ ≤ α_max + b_s |r| s (b_s = |bracket above|/2) and
|ṙ| ≤ 2 κ Δ / J_zz + |J_yy − J_xx| s² / (2 J_zz). Integrating from the exact u̇_0 = (ω_W × z_B)_z
gives u ≤ U(t); the tilt is at least max(d_0 − ∫s, arccos U). A throw released rotating
away from level (u̇_0 < 0) must first turn around, which the speed bound alone does not see.
The stage-2 bound is also at least the first time this tilt bound reaches the tilt guard.

Motor lag (``LimitParams.motor_lag``, physics of the vehicle). Each rotor follows its command
with the first-order lag ḟ_i = (f_cmd − f_i)/τ_m (vehicle.yaml ``motor_time_constant``), and
the vehicle leaves the hand with its rotors at idle (the hand-held state of the paper's stack:
rotors idle until (29) fires). Then, t' after the rotors may first leave idle, every rotor has
u_i = f_i − f_min ∈ [0, Δ λ(t')] with λ(t') = 1 − exp(−t'/τ_m), whatever was commanded. The
torque square and the collective range above shrink by λ:

    |ṡ| ≤ α_max λ(t'),   c ≤ c_min + (c_max − c_min) λ(t'),

so s(t) ≤ s_0 + α_max Λ(t') with Λ(t') = ∫λ = t' − τ_m (1 − exp(−t'/τ_m)), and the tilt is at
least d_0 − s_0 t' − α_max ∫Λ, ∫Λ = t'²/2 − τ_m t' + τ_m² (1 − exp(−t'/τ_m)). The same
comparison of ODEs then gives the envelopes; `time_to_level` takes τ_m and integrates the
speed profile min(s_0 + α Λ(t), s_f + α (Λ(T) − Λ(t))) numerically. τ_m → 0 gives the ideal
bound back. (Reversing a torque also takes time under lag; that is not used.)

Detection delay (``LimitParams.detection_delay``, *not* physics, a separate named variant):
"unrecoverable for any stack that must first detect the release with (29)" and keeps its
rotors at idle until then, t_d seconds after release (the detector's latency on that throw,
or a lower bound on it). Until t_d all four rotors are at idle, so roll, pitch and yaw torque
are exactly zero (equal thrusts in (7)) and the collective is c_min: the attitude follows the
torque-free Euler equations J ω̇ = −ω × J ω, integrated exactly (RK4) from the release state,
and the vertical envelopes use that known tilt with c = c_min. From t_d on the bound above
applies to the propagated attitude and rates (with the motor lag starting at t_d when
``motor_lag``). Only the rotors' idling is assumed; the stack's estimates and laws are not.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..geometry import q_normalize, q_rotate, tilt_angle
from ..vehicle import G, VehicleParams


@dataclass(frozen=True, slots=True)
class ReleaseState:
    """The vehicle's state at the instant of release (world z up)."""

    height: float  # m, centre-of-mass height above the ground
    v_W: tuple[float, float, float]  # m/s, velocity
    q_WB: tuple[float, float, float, float]  # Hamilton [w, x, y, z], body → world
    omega_B: tuple[float, float, float]  # rad/s, body rates


@dataclass(frozen=True, slots=True)
class LimitParams:
    stage2_tilt: float = math.radians(20.0)  # rad, the paper's stage 1→2 tilt guard
    stage2_rate: float = 10.0  # rad/s, the paper's stage 1→2 roll/pitch-rate guard
    stop_speed: float = 0.3  # m/s, the paper's stage 2→3 |ż| guard
    ground_clearance: float = 0.0  # m, centre-of-mass height at which the vehicle touches (optimistic)
    dt: float = 5e-4  # s, integration step of the vertical envelopes
    horizon: float = 20.0  # s, longest time integrated
    # first-order rotor lag (vehicle.motor_time_constant) from idle at release (module doc)
    motor_lag: bool = False
    # s, variant "any stack that must first detect the release with (29)": rotors at idle
    # (zero torque, c = c_min) for this long after release (module doc). 0 = physics only.
    detection_delay: float = 0.0
    wind_speed: float = 0.0  # m/s, a bound on |wind| (module doc, "Drag"); 0 = still air

    def __post_init__(self) -> None:
        for name in ("stage2_tilt", "stage2_rate", "stop_speed", "detection_delay", "wind_speed"):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        if not (self.dt > 0.0 and self.horizon > 0.0):
            raise ValueError("dt and horizon must be positive")


# The named variants of the bound (module doc). IDEAL is the physics with instantaneous motors;
# MOTOR_LAG adds the vehicle's rotor lag; ``detect_29(t_d)`` adds the release-detection delay.
IDEAL = LimitParams()
MOTOR_LAG = LimitParams(motor_lag=True)


def detect_29(delay: float, motor_lag: bool = True) -> LimitParams:
    """Variant "unrecoverable for any stack that must first detect the release with (29)":
    rotors at idle for ``delay`` s after release (e.g. the throw's measured launch latency)."""
    return LimitParams(motor_lag=motor_lag, detection_delay=float(delay))


@dataclass(frozen=True, slots=True)
class RecoveryBound:
    """Lower bounds for one release state (times from release, s)."""

    alpha_max: float  # rad/s², largest roll/pitch angular acceleration
    tilt0: float  # rad, tilt at release
    rate_xy0: float  # rad/s, |ω_xy| at release
    t_level: float  # s, bound to tilt 0 and ω_xy 0
    t_stage2: float  # s, bound to the stage 1→2 guards (tilt and roll/pitch rate)
    t_stop: float  # s, bound to |ż| ≤ stop_speed after levelling to the stage-2 tilt
    z_min_upper: float  # m, the lowest point of the best-case height envelope z_hi
    t_z_min: float  # s, when z_hi is lowest
    unrecoverable: bool  # z_hi reaches the ground clearance: every strategy touches the ground

    def detail(self) -> dict[str, float]:
        return {
            "alpha_max (rad/s^2)": self.alpha_max,
            "tilt at release (deg)": math.degrees(self.tilt0),
            "roll/pitch rate at release (rad/s)": self.rate_xy0,
            "time to level bound (s)": self.t_level,
            "time to stage-2 guards bound (s)": self.t_stage2,
            "time to stop vertical motion bound (s)": self.t_stop,
            "best-case lowest height (m)": self.z_min_upper,
            "time of best-case lowest height (s)": self.t_z_min,
        }


def alpha_max(vehicle: VehicleParams) -> float:
    """Largest roll/pitch angular acceleration, rad/s²: 2 a Δ / min(J_xx, J_yy), from (7)."""
    a = math.sqrt(2.0) / 2.0 * vehicle.arm_length  # (7) lever of each rotor about x and y
    delta = vehicle.thrust_max - vehicle.thrust_min
    return 2.0 * a * delta / min(vehicle.inertia[0], vehicle.inertia[1])


def _area(T: float, s0: float, sf: float, alpha: float) -> float:
    """Largest angle covered in time T with s(0)=s0, |ṡ|≤α, s(T)≤sf: ∫ min(s0+αt, sf+α(T−t))."""
    t_cross = min(max((sf - s0 + alpha * T) / (2.0 * alpha), 0.0), T)
    rest = T - t_cross
    return s0 * t_cross + 0.5 * alpha * t_cross**2 + sf * rest + 0.5 * alpha * rest**2


def _lag_integral(t: float, tau: float) -> float:
    """Λ(t) = ∫_0^t (1 − e^{−u/τ}) du (= t for τ = 0): the speed gain per unit α_max under lag."""
    if tau <= 0.0:
        return t
    return t - tau * (1.0 - math.exp(-t / tau))


def _lag_double_integral(t: float, tau: float) -> float:
    """∫_0^t Λ(u) du = t²/2 − τ t + τ² (1 − e^{−t/τ}) (= t²/2 for τ = 0)."""
    if tau <= 0.0:
        return 0.5 * t * t
    return 0.5 * t * t - tau * t + tau * tau * (1.0 - math.exp(-t / tau))


def _area_lag(T: float, s0: float, sf: float, alpha: float, tau: float, n: int = 200) -> float:
    """``_area`` under the lag envelope |ṡ| ≤ α (1 − e^{−t/τ}): ∫ min(s0 + αΛ(t), sf + α(Λ(T) − Λ(t))).

    Midpoint rule on n panels; the integrand is a minimum of two monotone functions, so the
    error is O(T²α/n²) (far below the other idealisations; a test checks the τ → 0 limit)."""
    if T <= 0.0:
        return 0.0
    h = T / n
    LT = _lag_integral(T, tau)
    total = 0.0
    for i in range(n):
        t = (i + 0.5) * h
        L = _lag_integral(t, tau)
        a = s0 + alpha * L
        b = sf + alpha * (LT - L)
        total += a if a < b else b
    return total * h


def time_to_level(
    tilt0: float, rate_xy0: float, alpha: float, tilt_f: float = 0.0, rate_f: float = 0.0, tau: float = 0.0
) -> float:
    """Bang-bang lower bound (s) on reaching tilt ≤ tilt_f with |ω_xy| ≤ rate_f (derivation above).

    ``tau`` > 0: under the motor-lag envelope |ṡ| ≤ α (1 − e^{−t/τ}) from rotors at idle at t = 0."""
    distance = tilt0 - tilt_f
    if tau > 0.0:
        # time just to slow the rotation down: α Λ(T) ≥ s0 − sf (Λ increasing)
        need = rate_xy0 - rate_f
        lo = 0.0
        hi = max(need, 0.0) / alpha + tau + 1e-9
        while _lag_integral(hi, tau) * alpha < need:
            hi *= 2.0
        if need > 0.0:
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                if alpha * _lag_integral(mid, tau) >= need:
                    hi = mid
                else:
                    lo = mid
            t_min = hi
        else:
            t_min = 0.0
        if distance <= 0.0 or _area_lag(t_min, rate_xy0, rate_f, alpha, tau) >= distance:
            return t_min
        lo, hi = t_min, t_min + 2.0 * math.sqrt(max(distance, 0.0) / alpha) + 2.0 * tau + 1.0
        for _ in range(40):  # _area_lag is increasing in T
            mid = 0.5 * (lo + hi)
            if _area_lag(mid, rate_xy0, rate_f, alpha, tau) >= distance:
                hi = mid
            else:
                lo = mid
        return hi
    t_min = max(0.0, (rate_xy0 - rate_f) / alpha)  # time just to slow the rotation down
    if distance <= 0.0 or _area(t_min, rate_xy0, rate_f, alpha) >= distance:
        return t_min
    if rate_f == 0.0:  # closed form of the double integrator with initial speed towards the goal
        return max(t_min, (-rate_xy0 + 2.0 * math.sqrt(0.5 * rate_xy0**2 + alpha * distance)) / alpha)
    lo, hi = t_min, t_min + 2.0 * math.sqrt(distance / alpha) + 1.0
    for _ in range(80):  # _area is increasing in T
        mid = 0.5 * (lo + hi)
        if _area(mid, rate_xy0, rate_f, alpha) >= distance:
            hi = mid
        else:
            lo = mid
    return hi


def _envelope_step(z_hi, v_hi, v_lo, vh, up_hi, up_lo, side, h, k_big, k_small, k_c, push_w):
    """One step h of the upper (z_hi, v_hi) and lower (v_lo) vertical envelopes and of the
    horizontal-speed bound vh: vertical thrust accelerations up_hi / up_lo, the vertical drag
    taken the favourable way for each, the drag's push P = k_c vh + push_w up for the upper and
    down for the lower one; ``side`` bounds the horizontal thrust acceleration (module doc, "Drag")."""
    push = k_c * vh + push_w
    a_hi = -G + up_hi - (k_big if v_hi < 0.0 else k_small) * v_hi + push
    a_lo = -G + up_lo - (k_big if v_lo > 0.0 else k_small) * v_lo - push
    a_h = side - k_small * vh + k_c * max(abs(v_hi), abs(v_lo)) + push_w
    return z_hi + h * (v_hi + 0.5 * h * a_hi), v_hi + h * a_hi, v_lo + h * a_lo, max(0.0, vh + h * a_h)


def _sin_max(d_lo: float, d_hi: float) -> float:
    """max sin d over d in [d_lo, d_hi] ⊂ [0, π]."""
    return 1.0 if d_lo <= 0.5 * math.pi <= d_hi else max(math.sin(d_lo), math.sin(d_hi))


def _thrust_vertical_max(d: float, c_min: float, c_max: float) -> float:
    c = math.cos(d)
    return c_max * c if c >= 0.0 else c_min * c  # F(d): max over c of c cos d


def _thrust_vertical_min(d: float, c_min: float, c_max: float) -> float:
    c = math.cos(d)
    return c_min * c if c >= 0.0 else c_max * c  # H(d): min over c of c cos d


def _torque_free_step(q, w, J, h):
    """One RK4 step of q̇ = ½ q ⊗ [0, ω], J ω̇ = −ω × J ω (all rotors at idle: τ = 0)."""
    jx, jy, jz = J

    def deriv(q, w):
        qw, qx, qy, qz = q
        p, r_, s_ = w
        dq = (
            0.5 * (-qx * p - qy * r_ - qz * s_),
            0.5 * (qw * p + qy * s_ - qz * r_),
            0.5 * (qw * r_ + qz * p - qx * s_),
            0.5 * (qw * s_ + qx * r_ - qy * p),
        )
        dw = ((jy - jz) * r_ * s_ / jx, (jz - jx) * s_ * p / jy, (jx - jy) * p * r_ / jz)
        return dq, dw

    def add(a, b, k):
        return tuple(x + k * y for x, y in zip(a, b))

    k1q, k1w = deriv(q, w)
    k2q, k2w = deriv(add(q, k1q, 0.5 * h), add(w, k1w, 0.5 * h))
    k3q, k3w = deriv(add(q, k2q, 0.5 * h), add(w, k2w, 0.5 * h))
    k4q, k4w = deriv(add(q, k3q, h), add(w, k3w, h))
    q = tuple(q[i] + h / 6.0 * (k1q[i] + 2.0 * k2q[i] + 2.0 * k3q[i] + k4q[i]) for i in range(4))
    w = tuple(w[i] + h / 6.0 * (k1w[i] + 2.0 * k2w[i] + 2.0 * k3w[i] + k4w[i]) for i in range(3))
    n = math.sqrt(sum(x * x for x in q))
    return tuple(x / n for x in q), w


def _tilt_of(q) -> float:
    qw, qx, qy, qz = q
    c = 1.0 - 2.0 * (qx * qx + qy * qy)
    return math.acos(max(-1.0, min(1.0, c)))


def recovery_bound(
    state: ReleaseState, vehicle: VehicleParams, params: LimitParams = LimitParams()
) -> RecoveryBound:
    """Lower bounds on levelling and stopping, and whether the throw is physically unrecoverable.

    ``params`` selects the variant (module doc): ``IDEAL`` (default), ``MOTOR_LAG``, or
    ``detect_29(t_d)``. Times are from release in every variant."""
    q = q_normalize(np.asarray(state.q_WB, dtype=float))
    tilt_rel = float(tilt_angle(q))
    rate_rel = math.hypot(state.omega_B[0], state.omega_B[1])
    alpha = alpha_max(vehicle)
    tau = vehicle.motor_time_constant if params.motor_lag else 0.0
    t_d = params.detection_delay

    m = vehicle.mass
    c_min, c_max = 4.0 * vehicle.thrust_min / m, 4.0 * vehicle.thrust_max / m  # (6)
    drags = (*vehicle.rotor_drag, vehicle.vertical_drag)
    k_big, k_small = max(drags) / m, min(drags) / m
    k_c = 0.5 * (max(drags) - min(drags)) / m  # 1/s, vertical push per horizontal speed (module doc)
    push_w = k_big * params.wind_speed  # m/s², the wind's drag, any direction
    vh = math.hypot(state.v_W[0], state.v_W[1])  # bound on the horizontal speed

    dt = params.dt
    z_hi = state.height
    v_hi = v_lo = float(state.v_W[2])
    z_min, t_z_min = z_hi, 0.0
    t = 0.0
    # ---- detection delay: rotors at idle, torque-free rotation, c = c_min (known tilt)
    qt = tuple(float(x) for x in q)
    wt = tuple(float(x) for x in state.omega_B)
    J = tuple(float(j) for j in vehicle.inertia)
    while t < t_d - 1e-12:
        h = min(dt, t_d - t)
        d_now = _tilt_of(qt)
        qt, wt = _torque_free_step(qt, wt, J, h)
        d_mid = 0.5 * (d_now + _tilt_of(qt))
        up = c_min * math.cos(d_mid)
        side = c_min * math.sin(d_mid)
        z_hi, v_hi, v_lo, vh = _envelope_step(
            z_hi, v_hi, v_lo, vh, up, up, side, h, k_big, k_small, k_c, push_w
        )
        t += h
        if z_hi < z_min:
            z_min, t_z_min = z_hi, t
    tilt0 = _tilt_of(qt) if t_d > 0.0 else tilt_rel
    rate_xy0 = math.hypot(wt[0], wt[1]) if t_d > 0.0 else rate_rel
    t0 = t  # rotors may leave idle from here on

    t_level = t0 + time_to_level(tilt0, rate_xy0, alpha, tau=tau)
    t_stage2 = t0 + time_to_level(tilt0, rate_xy0, alpha, params.stage2_tilt, params.stage2_rate, tau=tau)

    # ---- second tilt bound, from the signed rate (module doc, "Rate direction")
    jx, jy, jz = J
    gamma = max(abs(jz - jy) / jx, abs(jx - jz) / jy)  # gyroscopic gain on ω̇_xy
    b_s = 0.5 * abs((jz - jy) / jx + (jx - jz) / jy)  # gyroscopic gain on ṡ (≈ 0 for J_xx = J_yy)
    b_r = abs(jy - jx) / (2.0 * jz)  # gyroscopic gain on ṙ
    k_r = (
        2.0 * vehicle.kappa * (vehicle.thrust_max - vehicle.thrust_min) / jz
    )  # rad/s², largest yaw acceleration
    qw, qx, qy, qz = qt
    zb = (2.0 * (qx * qz + qw * qy), 2.0 * (qy * qz - qw * qx), 1.0 - 2.0 * (qx * qx + qy * qy))
    w_W = tuple(float(x) for x in q_rotate(np.array(qt), np.array(wt)))
    u_bound = zb[2]  # cos tilt
    du_bound = w_W[0] * zb[1] - w_W[1] * zb[0]  # u̇ = (ω_W × z_B)_z, exact at t0
    s_max = rate_xy0
    r_max = abs(wt[2])
    sweep = 0.0
    t_guard = (
        t0 if tilt0 <= params.stage2_tilt else math.nan
    )  # first time the tilt bound allows the stage-2 guard

    t_stop = math.nan
    eps = params.stop_speed
    while t < params.horizon:
        if math.isnan(t_stop) and t >= t_stage2 and v_lo <= eps and v_hi >= -eps:
            t_stop = t
        # end of the step (the most favourable tilt and thrust of the step, keeping a bound),
        # counted from when the rotors may first leave idle
        tp = t - t0 + dt
        lam = 1.0 - math.exp(-tp / tau) if tau > 0.0 else 1.0
        s_max += dt * (alpha * lam + b_s * r_max * s_max)
        r_max += dt * (k_r * lam + b_r * s_max * s_max)
        sweep += dt * s_max
        d_ub = min(math.pi, tilt0 + sweep)
        ddu = alpha * lam + (1.0 + gamma) * r_max * s_max + s_max * s_max * max(0.0, -math.cos(d_ub))
        du_bound += dt * ddu
        u_bound += dt * du_bound
        d_lb = max(0.0, tilt0 - sweep, math.acos(u_bound) if u_bound < 1.0 else 0.0)
        if math.isnan(t_guard) and d_lb <= params.stage2_tilt:
            t_guard = t + dt
            if t_guard > t_stage2:
                t_stage2 = t_guard
        c_top = c_min + (c_max - c_min) * lam
        if not math.isnan(t_stop) and c_top * math.cos(d_lb) >= G and v_hi >= 0.0:
            break  # thrust and tilt bounds only improve: from here on z_hi only rises
        z_hi, v_hi, v_lo, vh = _envelope_step(
            z_hi,
            v_hi,
            v_lo,
            vh,
            _thrust_vertical_max(d_lb, c_min, c_top),
            _thrust_vertical_min(d_ub, c_min, c_top),
            c_top * _sin_max(d_lb, d_ub),
            dt,
            k_big,
            k_small,
            k_c,
            push_w,
        )
        t += dt
        if z_hi < z_min:
            z_min, t_z_min = z_hi, t
    return RecoveryBound(
        alpha_max=alpha,
        tilt0=tilt_rel,
        rate_xy0=rate_rel,
        t_level=t_level,
        t_stage2=t_stage2,
        t_stop=t_stop,
        z_min_upper=z_min,
        t_z_min=t_z_min,
        unrecoverable=z_min <= params.ground_clearance,
    )


def release_state_of(scenario) -> ReleaseState:
    """The release state of a ``quadrecover.world.scenario.ThrowScenario``."""
    return ReleaseState(
        height=float(scenario.release_height),
        v_W=tuple(float(x) for x in scenario.release_v_W),
        q_WB=tuple(float(x) for x in scenario.release_q_WB),
        omega_B=tuple(float(x) for x in scenario.release_omega_B),
    )


def physically_unrecoverable(
    scenario, vehicle: VehicleParams, params: LimitParams = LimitParams()
) -> tuple[bool, dict]:
    """(True, detail) when even the best possible actuation cannot keep the vehicle off the ground.

    ``scenario`` is a ThrowScenario or a ReleaseState. The detail dict gives the computation:
    the torque bound, the levelling bound and the best-case height envelope's lowest point.
    """
    state = scenario if isinstance(scenario, ReleaseState) else release_state_of(scenario)
    bound = recovery_bound(state, vehicle, params)
    detail = bound.detail()
    detail["release height (m)"] = state.height
    detail["release vertical speed (m/s)"] = float(state.v_W[2])
    detail["ground clearance (m)"] = params.ground_clearance
    detail["variant"] = variant_name(params)
    return bound.unrecoverable, detail


def variant_name(params: LimitParams) -> str:
    """What a bound with ``params`` claims, in words (for reports)."""
    if params.detection_delay > 0.0:
        lag = " and the rotor lag" if params.motor_lag else ""
        return f"any stack that must first detect the release with (29), rotors idle for {params.detection_delay * 1e3:.1f} ms{lag}"
    return "physics with the rotor lag from idle" if params.motor_lag else "physics, instantaneous rotors"
