"""The hand and the throw: what happens to the vehicle before it flies.

A scenario is a frozen description; ``hand_path(hand, rng)`` turns it into a ``HandPath``,
the kinematic motion the hand imposes until release. The world follows that path exactly
(position, velocity, acceleration, attitude, body rates and angular acceleration are all
analytic and mutually consistent), so the simulated IMU reads the specific force and rates
of the hand's motion, tremor included.

Throw (``ThrowScenario``), three phases, after an optional rest on the ground:

- **on the ground** for ``ground_rest`` (0 by default: the throw starts held): still where it
  was switched on, on the ground below the hold pose, with the hold's heading; then **picked
  up** over ``pickup_duration`` (min-jerk, tremor fading in) to the hold pose. Real vehicles are
  switched on on the ground, and PX4 and ArduPilot calibrate the gyro then (both real logs of
  shared/data/real rest on the floor first: LOG00231 for 5.5 s).
- **held** for ``hold_duration``: still at the push's start pose, plus tremor and sway
  (``HandParams``) that fade out smoothly over the last ``fade_duration``.
- **push** for ``push_duration`` T: along a straight line with velocity v(t) = v_rel s(u),
  s(u) = 5u⁴ − 4u⁵, u = t/T: the acceleration v_rel s'(u)/T = v_rel 20u³(1 − u)/T starts at
  zero, peaks at u = 3/4 with PUSH_PEAK_FACTOR |v_rel| / T (2.11 |v_rel| / T) and falls back to
  zero at release. The late peak and quick fall are those of the real hand throw
  (shared/data/real/LOG00231: |acc| rises for 0.4 s to 50 m/s², peaks 58 ms before release,
  then drops to free fall). Meanwhile the body rate spins up as ω(t) = ω_rel s(u) about the fixed body
  axis of ω_rel. The start pose is chosen so that the path ends exactly at the release state
  (position (0, 0, h), q_WB, ω_B, v_W).
- **free** from t_release = hold + push on: the world integrates the dynamics.

The sampler (``sample_throw``) draws releases from one fixed distribution:
height U(1, 2) m; attitude uniform over SO(3); rate magnitude U(0, max) about a uniform axis;
speed U(0, max), azimuth U(0, 2π), elevation U(−20°, +80°). Nothing is filtered out. The push
lasts T = max(MIN_PUSH_DURATION, 2.11 |v| / a_max), so its peak acceleration 2.11 |v| / T never
exceeds the envelope's. "Peak push acceleration" is the hand's linear acceleration |a_W|.

Handling (``handling_scenario``): held, carried around (walking bob), tilted, put down on the
ground and picked up again, never released — for launch-detection false-trigger tests.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from numba import njit

from ..config import PARAMS_DIR, ConfigError, check_nonnegative, check_positive, from_mapping, load_yaml
from ..geometry import q_conj, q_exp, q_from_axis_angle, q_log, q_mul, q_mul_f, q_mul_k

DEG = math.pi / 180.0
MIN_PUSH_DURATION = 0.15  # s, shortest push (a flick of the arm). Assumption.
PUSH_PEAK_FACTOR = 20.0 * 27.0 / 256.0  # max of s'(u) = 20u³(1 − u), at u = 3/4: peak |a| = 2.11 |v| / T
DEFAULT_HOLD_DURATION = 1.0  # s, held still before the push. Assumption: long enough for the
# attitude estimator's first gravity measurement, short for campaigns.
ELEVATION_RANGE = (-20.0 * DEG, 80.0 * DEG)  # rad, release-velocity elevation (sampler's distribution)
HEIGHT_RANGE = (1.0, 2.0)  # m, release height (the sampler's fixed distribution)


# --------------------------------------------------------------------------- envelopes


@dataclass(frozen=True, slots=True)
class Envelope:
    """The paper's throw envelope (Sec. IV-B/C): the largest values the sampler draws."""

    name: str
    max_push_acc: float  # m/s², peak linear acceleration of the push
    max_rate: float  # rad/s, body-rate magnitude at release
    max_speed: float  # m/s, speed at release

    def __post_init__(self) -> None:
        check_positive("max_push_acc", self.max_push_acc)
        check_positive("max_rate", self.max_rate)
        check_positive("max_speed", self.max_speed)

    def scaled(self, scale: float) -> Envelope:
        """The envelope with its push acceleration, body rate and speed times ``scale`` (a stress
        test: throw i of a scaled envelope is throw i with those three scaled, the rest equal)."""
        if not (isinstance(scale, int | float) and math.isfinite(scale) and scale > 0.0):
            raise ConfigError(f"envelope_scale must be a finite number > 0, got {scale!r}")
        s = float(scale)
        return Envelope(self.name, self.max_push_acc * s, self.max_rate * s, self.max_speed * s)


ENVELOPES = {
    "indoor": Envelope("indoor", 25.0, 650.0 * DEG, 3.6),  # paper Sec. IV-B
    "outdoor": Envelope("outdoor", 40.0, 800.0 * DEG, 6.0),  # paper Sec. IV-C
}


def envelope_named(envelope: str | Envelope) -> Envelope:
    if isinstance(envelope, Envelope):
        return envelope
    try:
        return ENVELOPES[envelope]
    except KeyError:
        raise ConfigError(f"unknown envelope {envelope!r}; known: {', '.join(ENVELOPES)}") from None


# --------------------------------------------------------------------------- hand params


@dataclass(frozen=True, slots=True)
class HandParams:
    """How a human hand moves a held vehicle. Values and sources: params/world.yaml ``hand``."""

    tremor_freqs: tuple[float, ...]  # Hz, tremor sinusoids (8–12 Hz band)
    tremor_pos_amp: float  # m, amplitude of each tremor sinusoid per axis
    tremor_rot_amp: float  # rad, amplitude of each tremor sinusoid per axis
    sway_freqs: tuple[float, ...]  # Hz, slow arm sway sinusoids
    sway_pos_amp: float  # m
    sway_rot_amp: float  # rad
    fade_duration: float  # s, tremor fades to zero before a push
    step_freq: float  # Hz, walking bob frequency
    bob_amp: float  # m, vertical walking bob amplitude
    ground_rest: float = 0.0  # s, a throw rests on the ground this long before the pickup (0: starts held)
    pickup_duration: float = 2.0  # s, the pickup from the ground to the hold pose

    def __post_init__(self) -> None:
        for name in ("tremor_freqs", "sway_freqs"):
            for i, f in enumerate(getattr(self, name)):
                check_positive(f"{name}[{i}]", f)
        for name in ("tremor_pos_amp", "tremor_rot_amp", "sway_pos_amp", "sway_rot_amp", "bob_amp"):
            check_nonnegative(name, getattr(self, name))
        check_positive("fade_duration", self.fade_duration)
        check_positive("step_freq", self.step_freq)
        check_nonnegative("ground_rest", self.ground_rest)
        check_positive("pickup_duration", self.pickup_duration)


def load_hand_params(path: str | Path | None = None) -> HandParams:
    data = load_yaml(path or PARAMS_DIR / "world.yaml")
    return from_mapping(HandParams, data.get("hand", {}), "hand")


# --------------------------------------------------------------------------- scenarios


@dataclass(frozen=True, slots=True)
class HandSegment:
    """A smooth hand move from the previous segment's end to this end pose (min-jerk profile)."""

    duration: float  # s
    p_W: tuple[float, float, float]  # m, position at the end
    q_WB: tuple[float, float, float, float]  # attitude at the end, [w, x, y, z]
    tremor: float  # 0..1, weight of tremor and sway at the end (0 = not touched, e.g. on the ground)
    bob: float  # 0..1, weight of the walking bob at the end

    def __post_init__(self) -> None:
        check_positive("duration", self.duration)


@dataclass(frozen=True, slots=True)
class ThrowScenario:
    """One throw, fully determined; see the module docstring for the phases."""

    release_height: float  # m, z of the centre of mass at release (x = y = 0)
    release_q_WB: tuple[float, float, float, float]  # attitude at release, [w, x, y, z]
    release_omega_B: tuple[float, float, float]  # rad/s, body rates at release
    release_v_W: tuple[float, float, float]  # m/s, velocity at release
    hold_duration: float  # s, held still before the push
    push_duration: float  # s, length T of the push
    push_peak_acc: float  # m/s², peak |a_W| of the push = PUSH_PEAK_FACTOR |v_rel| / T (derived)
    envelope: str  # name of the envelope it was drawn from ("" if built by hand)
    faults: tuple = ()  # reserved for fault options (sunlight, vision loss, ...)
    ground_rest: float = 0.0  # s, on the ground before it is picked up (0: the throw starts held)
    pickup_duration: float = 0.0  # s, from the ground to the hold pose (with ground_rest > 0)

    def __post_init__(self) -> None:
        check_positive("release_height", self.release_height)
        check_nonnegative("hold_duration", self.hold_duration)
        check_positive("push_duration", self.push_duration)
        check_nonnegative("push_peak_acc", self.push_peak_acc)
        check_nonnegative("ground_rest", self.ground_rest)
        check_nonnegative("pickup_duration", self.pickup_duration)
        if self.ground_rest > 0.0 and not self.pickup_duration > 0.0:
            raise ConfigError("pickup_duration must be > 0 when the vehicle rests on the ground first")
        if len(self.release_q_WB) != 4 or len(self.release_omega_B) != 3 or len(self.release_v_W) != 3:
            raise ConfigError("release_q_WB needs 4 entries, release_omega_B and release_v_W 3")
        n = math.sqrt(sum(v * v for v in self.release_q_WB))
        if abs(n - 1.0) > 1e-9:
            raise ConfigError(f"release_q_WB must be a unit quaternion, norm {n}")

    @property
    def t_hold(self) -> float:
        """s, when the hand holds the vehicle at the hold pose (0 unless it rested on the ground)."""
        return self.ground_rest + self.pickup_duration if self.ground_rest > 0.0 else 0.0

    @property
    def t_release(self) -> float:
        return self.t_hold + self.hold_duration + self.push_duration

    def resting_first(self, hand: HandParams) -> ThrowScenario:
        """This throw after the hand's ``ground_rest`` on the ground and its pickup (none if 0)."""
        if hand.ground_rest == 0.0:
            return self
        return replace(self, ground_rest=hand.ground_rest, pickup_duration=hand.pickup_duration)

    @staticmethod
    def build(
        release_height: float,
        release_q_WB,
        release_omega_B,
        release_v_W,
        hold_duration: float = DEFAULT_HOLD_DURATION,
        max_push_acc: float = 25.0,
        envelope: str = "",
    ) -> ThrowScenario:
        """A throw whose push lasts max(MIN_PUSH_DURATION, PUSH_PEAK_FACTOR |v| / max_push_acc)."""
        v = tuple(float(x) for x in release_v_W)
        speed = math.sqrt(sum(x * x for x in v))
        push = max(MIN_PUSH_DURATION, PUSH_PEAK_FACTOR * speed / max_push_acc)
        q = np.asarray(release_q_WB, dtype=float)
        q = q / np.linalg.norm(q)
        return ThrowScenario(
            release_height=float(release_height),
            release_q_WB=tuple(float(x) for x in q),
            release_omega_B=tuple(float(x) for x in release_omega_B),
            release_v_W=v,
            hold_duration=float(hold_duration),
            push_duration=push,
            push_peak_acc=PUSH_PEAK_FACTOR * speed / push,
            envelope=envelope,
        )

    def hand_path(self, hand: HandParams, rng: np.random.Generator, ground=None) -> HandPath:
        """The hand's motion; ``ground`` (``dynamics.GroundParams``, level if None) is where the
        vehicle rests first when ``ground_rest`` > 0."""
        T = self.push_duration
        v = np.array(self.release_v_W)
        w = np.array(self.release_omega_B)
        q_rel = np.array(self.release_q_WB)
        p_rel = np.array([0.0, 0.0, self.release_height])
        p_start = p_rel - T / 3.0 * v  # ∫ s(u) du over [0, 1] is 1/3
        q_start = q_mul(q_rel, q_exp(-T / 3.0 * w))  # body-fixed axis: rotation angle |ω| T / 3
        push = _Push(self.t_hold + self.hold_duration, T, p_start, v, q_start, w)
        fade = min(hand.fade_duration, self.hold_duration)
        pose = (tuple(p_start), tuple(q_start))
        segs = []
        start_weight = 1.0 if self.hold_duration > 0.0 else 0.0
        p0, q0 = p_start, q_start
        if self.ground_rest > 0.0:
            p0, q0 = _resting_pose(p_start, q_start, ground)
            segs.append(HandSegment(self.ground_rest, tuple(p0), tuple(q0), tremor=0.0, bob=0.0))
            segs.append(HandSegment(self.pickup_duration, *pose, tremor=start_weight, bob=0.0))
            start_weight = 0.0
        if self.hold_duration - fade > 0.0:
            segs.append(HandSegment(self.hold_duration - fade, *pose, tremor=1.0, bob=0.0))
        if fade > 0.0:
            segs.append(HandSegment(fade, *pose, tremor=0.0, bob=0.0))
        return HandPath(hand, rng, p0, q0, start_weight, tuple(segs), push)


def _resting_pose(p_hold, q_hold, ground) -> tuple[np.ndarray, np.ndarray]:
    """Standing on the ground below ``p_hold`` with the heading of ``q_hold``: the centre of mass
    at ``contact_height`` along the ground's normal, the body z along it."""
    from scipy.spatial.transform import Rotation

    contact = _nominal_contact_height() if ground is None else ground.contact_height
    n = (0.0, 0.0, 1.0) if ground is None else ground.normal
    x_B = Rotation.from_quat(np.roll(q_hold, -1)).apply([1.0, 0.0, 0.0])
    yaw = math.atan2(x_B[1], x_B[0])
    R = Rotation.from_euler("z", yaw)
    if ground is not None and ground.sloped:
        R = Rotation.from_matrix(ground.R_WG) * R
    p = np.array([p_hold[0], p_hold[1], 0.0])
    p[2] = (contact - n[0] * p[0] - n[1] * p[1]) / n[2]  # on the plane n·p = contact_height
    q = np.roll(R.as_quat(), 1)
    return p, (q if q[0] >= 0.0 else -q)


def _nominal_contact_height() -> float:
    """m, where the centre of mass rests on the nominal ground (params/world.yaml)."""
    return float(load_yaml(PARAMS_DIR / "world.yaml")["ground"]["contact_height"])


@dataclass(frozen=True, slots=True)
class HandlingScenario:
    """Held and moved around by hand, never released (``t_release`` is infinite)."""

    initial_p_W: tuple[float, float, float]  # m
    initial_q_WB: tuple[float, float, float, float]
    segments: tuple[HandSegment, ...]
    faults: tuple = ()

    @property
    def t_release(self) -> float:
        return math.inf

    @property
    def duration(self) -> float:
        return sum(s.duration for s in self.segments)

    def resting_first(self, hand: HandParams) -> HandlingScenario:
        """Itself: its segments already say when it is on the ground."""
        return self

    def hand_path(self, hand: HandParams, rng: np.random.Generator, ground=None) -> HandPath:
        """The hand's motion (``ground`` is unused: the segments say where the ground is)."""
        return HandPath(
            hand, rng, np.array(self.initial_p_W), np.array(self.initial_q_WB), 1.0, self.segments, None
        )


# --------------------------------------------------------------------------- sampling


def uniform_quaternion(rng: np.random.Generator) -> np.ndarray:
    """Attitude uniform over SO(3): a normalised 4-D Gaussian (Haar measure), w >= 0."""
    q = rng.standard_normal(4)
    q /= np.linalg.norm(q)
    return q if q[0] >= 0.0 else -q


def uniform_direction(rng: np.random.Generator) -> np.ndarray:
    d = rng.standard_normal(3)
    return d / np.linalg.norm(d)


def sample_throw(
    envelope: str | Envelope, rng: np.random.Generator, hold_duration: float = DEFAULT_HOLD_DURATION
) -> ThrowScenario:
    """One throw from the fixed release distribution inside ``envelope`` (module docstring)."""
    env = envelope_named(envelope)
    height = rng.uniform(*HEIGHT_RANGE)
    q = uniform_quaternion(rng)
    rate = rng.uniform(0.0, env.max_rate)
    omega = rate * uniform_direction(rng)
    speed = rng.uniform(0.0, env.max_speed)
    azimuth = rng.uniform(0.0, 2.0 * math.pi)
    elevation = rng.uniform(*ELEVATION_RANGE)
    v = speed * np.array(
        [
            math.cos(elevation) * math.cos(azimuth),
            math.cos(elevation) * math.sin(azimuth),
            math.sin(elevation),
        ]
    )
    return ThrowScenario.build(height, q, omega, v, hold_duration, env.max_push_acc, env.name)


def throw_for_index(
    envelope: str | Envelope, master_seed: int, index: int, scale: float = 1.0
) -> ThrowScenario:
    """Throw number ``index`` of a campaign: always the same for the same (seed, index); with
    ``scale``, its push acceleration, body rate and speed scaled (``Envelope.scaled``)."""
    env = envelope_named(envelope)
    return sample_throw(
        env if scale == 1.0 else env.scaled(scale), np.random.default_rng([master_seed, index])
    )


def handling_scenario(
    duration_s: float, rng: np.random.Generator, contact_height: float | None = None
) -> HandlingScenario:
    """Random handling for ``duration_s``: hold, walk, tilt, put down on the ground and pick up.

    Moves are min-jerk with durations chosen so accelerations stay at what a person does
    when carrying something (about 2 m/s² or less besides tremor and walking bob).
    ``contact_height`` (m) is where the centre of mass rests on the ground (default: world.yaml).
    """
    if contact_height is None:
        contact_height = _nominal_contact_height()
    yaw = rng.uniform(-math.pi, math.pi)
    p = np.array([0.0, 0.0, 1.2])
    q = q_from_axis_angle(np.array([0.0, 0.0, 1.0]), yaw)
    p0, q0 = p.copy(), q.copy()
    segs: list[HandSegment] = []
    total = 0.0

    def add(duration, p_end, q_end, tremor, bob=0.0):
        nonlocal total
        segs.append(
            HandSegment(
                float(duration), tuple(float(x) for x in p_end), tuple(float(x) for x in q_end), tremor, bob
            )
        )
        total += duration

    def level(yaw_angle):
        return q_from_axis_angle(np.array([0.0, 0.0, 1.0]), yaw_angle)

    while total < duration_s:
        action = rng.choice(["hold", "walk", "tilt", "ground"])
        if action == "hold":
            add(rng.uniform(1.0, 3.0), p, q, 1.0)
        elif action == "walk":
            dist = rng.uniform(1.0, 3.0)
            head = rng.uniform(-math.pi, math.pi)
            target = p + dist * np.array([math.cos(head), math.sin(head), 0.0])
            target[2] = rng.uniform(0.9, 1.5)
            half = 0.5 * (dist / 0.8 + 1.0)
            add(half, 0.5 * (p + target), q, 1.0, bob=1.0)
            add(half, target, q, 1.0, bob=0.0)
            p = target
        elif action == "tilt":
            tilt = rng.uniform(20.0 * DEG, 70.0 * DEG)
            axis_az = rng.uniform(-math.pi, math.pi)
            yaw += rng.uniform(-math.pi / 2, math.pi / 2)
            q = q_mul(
                level(yaw), q_from_axis_angle(np.array([math.cos(axis_az), math.sin(axis_az), 0.0]), tilt)
            )
            add(rng.uniform(1.0, 2.0), p, q, 1.0)
        else:  # put down, let go, pick up again
            yaw += rng.uniform(-0.5, 0.5)
            q = level(yaw)
            down = np.array([p[0], p[1], contact_height])
            add(rng.uniform(2.0, 3.0), down, q, 0.0)
            add(rng.uniform(1.0, 3.0), down, q, 0.0)
            p = np.array([p[0], p[1], rng.uniform(1.0, 1.4)])
            add(rng.uniform(2.0, 3.0), p, q, 1.0)
    return HandlingScenario(tuple(float(x) for x in p0), tuple(float(x) for x in q0), tuple(segs))


# --------------------------------------------------------------------------- hand path


def _smootherstep(u: float) -> tuple[float, float, float]:
    """σ(u) = 6u⁵ − 15u⁴ + 10u³ and its first two derivatives (min-jerk, zero slope and curvature at 0, 1)."""
    u2 = u * u
    return (
        u2 * u * (10.0 + u * (-15.0 + 6.0 * u)),
        30.0 * u2 * (1.0 - u) ** 2,
        60.0 * u * (1.0 - u) * (1.0 - 2.0 * u),
    )


# Small float helpers (the hand is evaluated at every IMU sample while held: no numpy here;
# compiled, numba without fast-math, so that the hand's pose below is one call).


@njit(cache=True)
def _qexp(x: float, y: float, z: float):
    """Unit quaternion of the rotation vector (x, y, z)."""
    th = math.sqrt(x * x + y * y + z * z)
    if th < 1e-12:
        return (1.0, 0.5 * x, 0.5 * y, 0.5 * z)
    s = math.sin(0.5 * th) / th
    return (math.cos(0.5 * th), x * s, y * s, z * s)


@njit(cache=True)
def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@njit(cache=True)
def _rot_inv(q, v):
    """q⁻¹ ⊙ v (world to body) for a unit quaternion q."""
    w, x, y, z = q
    x, y, z = -x, -y, -z
    tx = 2.0 * (y * v[2] - z * v[1])
    ty = 2.0 * (z * v[0] - x * v[2])
    tz = 2.0 * (x * v[1] - y * v[0])
    return (
        v[0] + w * tx + (y * tz - z * ty),
        v[1] + w * ty + (z * tx - x * tz),
        v[2] + w * tz + (x * ty - y * tx),
    )


@njit(cache=True)
def _jr_times(phi, v):
    """J_r(φ) v, with J_r the right Jacobian of SO(3): body rate ω = J_r(φ) φ̇ of the rotation Exp(φ)."""
    th2 = phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2]
    if th2 < 1e-8:
        a, b = 0.5 - th2 / 24.0, 1.0 / 6.0 - th2 / 120.0
    else:
        th = math.sqrt(th2)
        a, b = (1.0 - math.cos(th)) / th2, (th - math.sin(th)) / (th2 * th)
    c1 = _cross(phi, v)
    c2 = _cross(phi, c1)
    return (v[0] - a * c1[0] + b * c2[0], v[1] - a * c1[1] + b * c2[1], v[2] - a * c1[2] + b * c2[2])


@njit(cache=True)
def _segment_pose(p0, dp, q0, rho, sg, d1, d2, wt0, dwt_, wb0, dwb_):
    """The base pose of a hand segment (min-jerk from its start to its end): s = sg, ṡ = d1,
    s̈ = d2 of the smootherstep; with the tremor and bob weights and their rates."""
    p = (p0[0] + sg * dp[0], p0[1] + sg * dp[1], p0[2] + sg * dp[2])
    v = (d1 * dp[0], d1 * dp[1], d1 * dp[2])
    a = (d2 * dp[0], d2 * dp[1], d2 * dp[2])
    q = q_mul_k(q0, _qexp(sg * rho[0], sg * rho[1], sg * rho[2]))
    w_seg = (d1 * rho[0], d1 * rho[1], d1 * rho[2])
    dw_seg = (d2 * rho[0], d2 * rho[1], d2 * rho[2])
    return (
        p,
        v,
        a,
        q,
        w_seg,
        dw_seg,
        wt0 + sg * dwt_,
        d1 * dwt_,
        d2 * dwt_,
        wb0 + sg * dwb_,
        d1 * dwb_,
        d2 * dwb_,
    )


@njit(cache=True)
def _tremor_pose(p, v, a, q, w_seg, dw_seg, wt, dwt, ddwt, wb, dwb, ddwb, sn, cs, A, bw, t):
    """The segment pose with tremor and sway (weight wt; their sums sn = [x, φ, ẍ, φ̈],
    cs = [ẋ, φ̇]) and the walking bob (weight wb, amplitude A, angular rate bw): product rule
    on each. Returns the flat hand state [p v a q ω ω̇]."""
    sb, cb = math.sin(bw * t), math.cos(bw * t)
    bz, dbz, ddbz = A * sb, A * bw * cb, -A * bw * bw * sb
    px = p[0] + wt * sn[0]
    py = p[1] + wt * sn[1]
    pz = p[2] + wt * sn[2] + wb * bz
    vx = v[0] + dwt * sn[0] + wt * cs[0]
    vy = v[1] + dwt * sn[1] + wt * cs[1]
    vz = v[2] + dwt * sn[2] + wt * cs[2] + dwb * bz + wb * dbz
    ax = a[0] + ddwt * sn[0] + 2.0 * dwt * cs[0] + wt * sn[6]
    ay = a[1] + ddwt * sn[1] + 2.0 * dwt * cs[1] + wt * sn[7]
    az = a[2] + ddwt * sn[2] + 2.0 * dwt * cs[2] + wt * sn[8] + ddwb * bz + 2.0 * dwb * dbz + wb * ddbz
    psi = (wt * sn[3], wt * sn[4], wt * sn[5])
    dpsi = (dwt * sn[3] + wt * cs[3], dwt * sn[4] + wt * cs[4], dwt * sn[5] + wt * cs[5])
    ddpsi = (
        ddwt * sn[3] + 2.0 * dwt * cs[3] + wt * sn[9],
        ddwt * sn[4] + 2.0 * dwt * cs[4] + wt * sn[10],
        ddwt * sn[5] + 2.0 * dwt * cs[5] + wt * sn[11],
    )
    # q = q_seg ⊗ Exp(ψ): ω = R(ψ)ᵀ ω_seg + J_r(ψ) ψ̇,  ω̇ ≈ R(ψ)ᵀ ω̇_seg − (J_r ψ̇) × (R(ψ)ᵀ ω_seg) + J_r ψ̈
    e = _qexp(psi[0], psi[1], psi[2])
    w_rot = _rot_inv(e, w_seg)
    w_psi = _jr_times(psi, dpsi)
    dw_rot = _rot_inv(e, dw_seg)
    c = _cross(w_psi, w_rot)
    j2 = _jr_times(psi, ddpsi)
    qw, qx, qy, qz = q_mul_k(q, e)
    return (
        px,
        py,
        pz,
        vx,
        vy,
        vz,
        ax,
        ay,
        az,
        qw,
        qx,
        qy,
        qz,
        w_rot[0] + w_psi[0],
        w_rot[1] + w_psi[1],
        w_rot[2] + w_psi[2],
        dw_rot[0] - c[0] + j2[0],
        dw_rot[1] - c[1] + j2[1],
        dw_rot[2] - c[2] + j2[2],
    )


@dataclass(frozen=True, slots=True)
class HandState:
    """The hand-imposed kinematic state at one instant (all numpy arrays)."""

    p_W: np.ndarray  # m
    v_W: np.ndarray  # m/s
    a_W: np.ndarray  # m/s²
    q_WB: np.ndarray  # [w, x, y, z]
    omega_B: np.ndarray  # rad/s
    alpha_B: np.ndarray  # rad/s²

    @staticmethod
    def of(flat) -> HandState:
        b = np.array(flat)
        return HandState(b[0:3], b[3:6], b[6:9], b[9:13], b[13:16], b[16:19])


class _Push:
    """The push of a throw: v = v_rel s(u), ω = ω_rel s(u), s(u) = 5u⁴ − 4u⁵, ending at the release state."""

    def __init__(self, t0, T, p_start, v_rel, q_start, omega_rel):
        self.t0, self.T = t0, T
        self.p_start = tuple(float(x) for x in p_start)
        self.v_rel = tuple(float(x) for x in v_rel)
        self.q_start = tuple(float(x) for x in q_start)
        self.omega_rel = tuple(float(x) for x in omega_rel)

    def flat(self, t: float) -> tuple:
        T = self.T
        u = min(max((t - self.t0) / T, 0.0), 1.0)
        u3 = u * u * u
        s = u3 * u * (5.0 - 4.0 * u)  # s(u)
        S = u3 * u * u * (1.0 - 2.0 / 3.0 * u)  # ∫₀ᵘ s
        ds = 20.0 * u3 * (1.0 - u) / T  # s'(u) / T
        (px, py, pz), (vx, vy, vz), (wx, wy, wz) = self.p_start, self.v_rel, self.omega_rel
        TS = T * S
        q = q_mul_f(self.q_start, _qexp(TS * wx, TS * wy, TS * wz))
        return (
            px + TS * vx,
            py + TS * vy,
            pz + TS * vz,
            s * vx,
            s * vy,
            s * vz,
            ds * vx,
            ds * vy,
            ds * vz,
            *q,
            s * wx,
            s * wy,
            s * wz,
            ds * wx,
            ds * wy,
            ds * wz,
        )


class HandPath:
    """Kinematic motion of the held vehicle: segments (+ tremor, sway, bob), then an optional push.

    ``state(t)`` gives position, velocity, acceleration, attitude, body rate and angular
    acceleration, consistent with each other: q̇ = ½ q ⊗ ω holds exactly (ω from the right
    Jacobian of the tremor rotation), ω̇ drops only the J̇_r φ̇ term of the tremor (of order
    |φ| |φ̇|², below 1e-3 rad/s² here). Tremor phases are drawn once from ``rng``.
    ``flat(t)`` is the same as 19 floats [p, v, a, q, ω, ω̇] (the world's fast path).
    """

    def __init__(self, hand: HandParams, rng, p0, q0, weight0: float, segments, push: _Push | None):
        self.hand = hand
        self.push = push
        self.t_release = push.t0 + push.T if push is not None else math.inf
        self.t_push = push.t0 if push is not None else math.inf
        # segment table: start time, duration, start pose/weights and their changes
        self._segs = []
        self._starts = []
        t, p, q, wt, wb = 0.0, np.asarray(p0, float), np.asarray(q0, float), weight0, 0.0
        for s in segments:
            p1, q1 = np.array(s.p_W), np.array(s.q_WB)
            rho = q_log(q_mul(q_conj(q), q1))  # rotation from start to end, body axes
            self._segs.append(
                (
                    t,
                    s.duration,
                    tuple(p.tolist()),
                    tuple((p1 - p).tolist()),
                    tuple(q.tolist()),
                    tuple(rho.tolist()),
                    wt,
                    s.tremor - wt,
                    wb,
                    s.bob - wb,
                )
            )
            self._starts.append(t)
            t, p, q, wt, wb = t + s.duration, p1, q1, s.tremor, s.bob
        self._t_end = t
        self._end = (tuple(p.tolist()), tuple(q.tolist()), wt, wb)
        # tremor and sway: sinusoids with one random phase per (wave, axis), position and rotation
        waves = [(f, hand.tremor_pos_amp, hand.tremor_rot_amp) for f in hand.tremor_freqs]
        waves += [(f, hand.sway_pos_amp, hand.sway_rot_amp) for f in hand.sway_freqs]
        nw = len(waves)
        self._omega = np.repeat(
            [2.0 * math.pi * f for f, _, _ in waves], 6
        )  # (nw*6,), order wave, (pos xyz, rot xyz)
        self._phase = rng.uniform(0.0, 2.0 * math.pi, size=nw * 6)
        amp = np.array([[a_p] * 3 + [a_r] * 3 for _, a_p, a_r in waves]).ravel()
        # signal rows: value = Σ A sin, rate = Σ A ω cos, accel = −Σ A ω² sin, per channel (6)
        sel = np.zeros((6, nw * 6))
        for j in range(nw):
            for c in range(6):
                sel[c, j * 6 + c] = 1.0
        self._m_sin = np.vstack([sel * amp, -sel * amp * self._omega**2])  # (12, nw*6) on sin
        self._m_cos = sel * amp * self._omega  # (6, nw*6) on cos
        self._bob_w = 2.0 * math.pi * hand.step_freq

    def phase(self, t: float) -> str:
        if t < self.t_push:
            return "held"
        if t < self.t_release:
            return "push"
        return "free"

    def state(self, t: float) -> HandState:
        return HandState.of(self.flat(t))

    def flat(self, t: float) -> tuple:
        if t >= self.t_push:
            return self.push.flat(t)
        # base pose of the segment (min-jerk from its start to its end)
        if t >= self._t_end:
            p, q, wt, wb = self._end
            v = a = w_seg = dw_seg = (0.0, 0.0, 0.0)
            dwt = ddwt = dwb = ddwb = 0.0
        else:
            t0, T, p0, dp, q0, rho, wt0, dwt_, wb0, dwb_ = self._segs[
                max(bisect_right(self._starts, t) - 1, 0)
            ]
            u = min(max((t - t0) / T, 0.0), 1.0)
            sg, dsg, ddsg = _smootherstep(u)
            p, v, a, q, w_seg, dw_seg, wt, dwt, ddwt, wb, dwb, ddwb = _segment_pose(
                p0, dp, q0, rho, sg, dsg / T, ddsg / (T * T), wt0, dwt_, wb0, dwb_
            )
        if wt == 0.0 and dwt == 0.0 and ddwt == 0.0 and wb == 0.0 and dwb == 0.0 and ddwb == 0.0:
            return (*p, *v, *a, *q, *w_seg, *dw_seg)
        # tremor and sway (weight wt), walking bob (weight wb, vertical): product rule on each
        arg = self._omega * t + self._phase
        sn = self._m_sin @ np.sin(arg)
        cs = self._m_cos @ np.cos(arg)
        return _tremor_pose(
            p, v, a, q, w_seg, dw_seg, wt, dwt, ddwt, wb, dwb, ddwb, sn, cs, self.hand.bob_amp, self._bob_w, t
        )
