"""A baseline from the field: the logic of ArduPilot's Throw mode (ArduCopter ``mode_throw.cpp``),
on the same sensors as the paper's stack (IMU and range sensor, no GPS) and the same estimators,
attitude/rate controllers and allocation.

ArduPilot's state machine, as implemented here (our stage numbers in brackets, so that the
simulator's stage timeline and hold check apply unchanged):

    Detecting          [0]  motors at idle, waiting for the throw
    Wait_Throttle_     [1]  throw detected: motors spool from idle to full range in
      Unlimited             ``spool_time`` (MOT_SPOOL_TIME); no control output meanwhile
    Uprighting         [1]  level attitude, zero yaw rate, *fixed 50 % throttle* (no angle boost)
    HgtStabilise       [2]  uprighted (tilt < 30°): climb rate commanded to zero; the height
                            target starts at the current height and climb rate and is braked
                            to a stop at BRAKE_MODE_DECEL_RATE, then held
    PosHold            [3]  within 0.5 m of that target: keep level and hold height. ArduPilot
                            would also hold horizontal position with GPS; there is none here,
                            so the vehicle drifts horizontally, like the paper's stage 3.

Throw detection (ArduPilot ``throw_detected``): a *possible* throw is (free fall: world-frame
specific force along up below 0.25 g, or speed above 5 m/s) and vertical speed above 0.5 m/s
upwards (or downwards for a drop) and |accelerometer| below 1 g; it is *confirmed* when the
vertical velocity then falls by 2.5 m/s within 0.5 s. ArduPilot's velocity comes from its EKF
with GPS; here it is the IMU's world-frame acceleration integrated with the paper's attitude
estimate (22)–(26), held at zero while the IMU looks still (a zero-velocity update), which is
the best an IMU-only vehicle can do. A throw thrown sideways or downwards is therefore never
detected as an "upward" throw, exactly as on ArduPilot.

Control: the attitude law is the paper's (10)–(20) towards e_z^W with the heading free, the
body-rate law (21) and the saturating allocation (6)–(7), so that only the *logic* differs
from the paper's stack. Height: the paper's range/IMU filter (27)–(28), initialised on the
first usable range reading after uprighting, and the vertical terms of the position controller
(8)–(9); the filter starts with the dead-reckoned ż, as ArduPilot starts its z controller from the
EKF climb rate. Same interface as ``onboard.stack.OnboardStack``; never crashes on bad input.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum
from pathlib import Path

import numpy as np

from ...config import (
    PARAMS_DIR,
    ConfigError,
    check_nonnegative,
    check_positive,
    check_range,
    from_mapping,
    load_yaml,
)
from ...messages import ImageFrame, ImuSample, RangeSample, RotorCommand
from ...vehicle import G, VehicleParams
from ..control import _quat
from ..control.allocation import Mixer, allocate_thrusts
from ..control.attitude import attitude_rates
from ..control.position import GainMask, collective_thrust, desired_acceleration, limit_acceleration
from ..control.rates import body_torque
from ..estimation.attitude import AttitudeEstimator
from ..estimation.height import HeightFilter

NAN = math.nan
_ZERO3 = (0.0, 0.0, 0.0)
_LEVEL = (0.0, 0.0, G)  # a_des whose direction is e_z^W
_HEIGHT_MASK = GainMask(p_xy=False, p_z=True, d_xy=False, d_z=True)  # vertical terms of (8) only
PARAMS_YAML = PARAMS_DIR / "ardupilot_throw.yaml"


class ThrowStage(IntEnum):
    """ArduPilot Throw-mode stages, numbered like the paper's stages they correspond to."""

    DETECTING = 0
    UPRIGHTING = 1  # includes Wait_Throttle_Unlimited (spool-up)
    HEIGHT_STABILISE = 2
    HOLD = 3  # PosHold without a position source: level + height hold


@dataclass(frozen=True, slots=True)
class ThrowModeParams:
    """Throw-mode thresholds; values and sources in params/ardupilot_throw.yaml."""

    throw_type: str  # "upward" | "drop"
    high_speed: float  # m/s
    vertical_speed: float  # m/s
    free_fall_acc: float  # fraction of g
    no_throw_acc: float  # fraction of g
    confirm_window: float  # s
    confirm_delta_v: float  # m/s
    spool_time: float  # s
    upright_throttle: float  # fraction of 4 f_max / m
    upright_tilt: float  # rad
    brake_decel: float  # m/s², deceleration of the height target's climb rate
    height_window: float  # m
    zupt_acc: float  # m/s²
    zupt_rate: float  # rad/s
    zupt_gain: float  # 1/s

    def __post_init__(self) -> None:
        if self.throw_type not in ("upward", "drop"):
            raise ConfigError(f"throw_type must be 'upward' or 'drop', got {self.throw_type!r}")
        for name in (
            "high_speed",
            "vertical_speed",
            "free_fall_acc",
            "no_throw_acc",
            "confirm_window",
            "confirm_delta_v",
            "height_window",
            "zupt_acc",
            "zupt_rate",
        ):
            check_positive(name, getattr(self, name))
        check_nonnegative("spool_time", self.spool_time)
        check_range("upright_throttle", self.upright_throttle, 0.0, 1.0)
        check_range("upright_tilt", self.upright_tilt, 0.0, math.pi / 2)
        check_positive("brake_decel", self.brake_decel)
        check_nonnegative("zupt_gain", self.zupt_gain)


SECTION = "ardupilot_throw"  # config section (params/ardupilot_throw.yaml) and override prefix


def load_throw_mode_params(path: str | Path | None = None, overrides: dict | None = None) -> ThrowModeParams:
    """Read params/ardupilot_throw.yaml; ``overrides`` maps field names to new values."""
    data = dict(load_yaml(path or PARAMS_YAML).get(SECTION, {}))
    for key, value in (overrides or {}).items():
        if key not in data:
            raise ConfigError(f"override {SECTION}.{key}: unknown key")
        data[key] = value
    return from_mapping(ThrowModeParams, data, SECTION)


def split_overrides(overrides: dict | None) -> tuple[dict, dict]:
    """Split run overrides into (on-board stack overrides, Throw-mode overrides).

    Throw-mode keys are ``"ardupilot_throw.<field>"`` or a nested ``{"ardupilot_throw": {...}}``,
    e.g. ``{"ardupilot_throw.spool_time": 0.0}``; everything else is for ``OnboardConfig.load``.
    """
    onboard, throw_mode = {}, {}
    for key, value in (overrides or {}).items():
        if key == SECTION and isinstance(value, dict):
            throw_mode.update(value)
        elif str(key).startswith(SECTION + "."):
            throw_mode[str(key)[len(SECTION) + 1 :]] = value
        else:
            onboard[key] = value
    return onboard, throw_mode


def possible_throw(f_up: float, acc_norm: float, v_W, p: ThrowModeParams) -> bool:
    """ArduPilot's possible-throw predicate: (free fall or high speed) and changing height and
    the throw action over. f_up: world-frame specific force along up (m/s²)."""
    free_falling = f_up < p.free_fall_acc * G
    high_speed = v_W[0] * v_W[0] + v_W[1] * v_W[1] + v_W[2] * v_W[2] > p.high_speed * p.high_speed
    changing_height = v_W[2] > p.vertical_speed if p.throw_type == "upward" else v_W[2] < -p.vertical_speed
    no_throw_action = acc_norm < p.no_throw_acc * G
    return (free_falling or high_speed) and changing_height and no_throw_action


def attitude_good(cos_tilt: float, p: ThrowModeParams) -> bool:
    """Uprighted: the thrust axis within ``upright_tilt`` of vertical (c.z > cos 30°)."""
    return cos_tilt > math.cos(p.upright_tilt)


def height_good(z: float, z_target: float, p: ThrowModeParams) -> bool:
    return abs(z - z_target) < p.height_window


class ArduPilotThrowStack:
    """ArduPilot Throw-mode logic with the interface of ``OnboardStack`` (see module doc)."""

    def __init__(self, vehicle: VehicleParams, config, params: ThrowModeParams | None = None) -> None:
        self.vehicle = vehicle
        self.config = config  # onboard.stack.OnboardConfig: estimator and controller parameters
        self.params = params or load_throw_mode_params()
        self._ctl = config.control
        self._J = tuple(float(j) for j in vehicle.inertia)
        self._mixer = Mixer.of(vehicle)
        self._idle = (vehicle.thrust_min,) * 4
        self._c_upright = self.params.upright_throttle * 4.0 * vehicle.thrust_max / vehicle.mass
        self.attitude = AttitudeEstimator(config.attitude)
        self.height = HeightFilter(config.height)
        self.reset()

    def reset(self) -> None:
        self.attitude.reset()
        self.height.reset()
        self._stage = ThrowStage.DETECTING
        self._t_stage = NAN
        self._events: list[tuple[float, str, str]] = []
        self.t = NAN
        self.t_launch: float | None = None  # time the throw was confirmed
        self._v = [0.0, 0.0, 0.0]  # m/s, IMU dead-reckoned velocity (detection only)
        self._t_possible = -math.inf  # s, start of the current possible-throw window
        self._vz_possible = 0.0  # m/s, vertical velocity at that start
        self._spooled = False
        self._z_target = NAN  # m, height target (ArduPilot's z position target)
        self._vz_target = NAN  # m/s, its climb rate, braked to zero
        self._az_target = 0.0  # m/s², its acceleration (feed-forward of (8))
        self._cmd = RotorCommand(0.0, np.array(self._idle))
        self._q = _quat.IDENTITY
        self._c_des = NAN
        self._omega_des = (NAN, NAN, NAN)
        self._n_bad_imu = 0
        self._n_errors = 0

    # ---- interface of OnboardStack ------------------------------------------------------

    @property
    def stage(self) -> ThrowStage:
        return self._stage

    @property
    def events(self) -> list[tuple[float, str, str]]:
        return sorted(self._events, key=lambda e: e[0])

    def update_image(self, frame: ImageFrame) -> None:
        """Throw mode has no camera: frames are ignored."""

    def command(self, cmd) -> bool:
        """Throw mode takes no ground-station commands: rejected, with an event."""
        self._events.append(
            (
                getattr(cmd, "t", math.nan),
                "command_rejected",
                f"{type(cmd).__name__}: not supported by throw mode",
            )
        )
        return False

    def update_range(self, sample: RangeSample) -> None:
        try:
            if self._stage < ThrowStage.HEIGHT_STABILISE:
                return
            q = self.attitude.q_WB
            if not self.height.initialized:
                # ArduPilot initialises its z controller with the EKF's current climb rate
                # ("init_U_controller_no_descent"); here that is the IMU dead-reckoned ż
                z = self.height.tilt_compensated_checked(sample.distance, q)
                if z == z:
                    self.height.initialize(z, sample.t, z_dot=self._v[2])
                    self._z_target, self._vz_target = self.height.z, self._v[2]
                    self._event(
                        sample.t,
                        "height_filter",
                        f"initialised at z {self.height.z:.3f} m, dz/dt {self._v[2]:.2f} m/s",
                    )
                return
            self.height.update_range(sample, q)
        except Exception as exc:
            self._internal_error(sample.t, "update_range", exc)

    def update_imu(self, sample: ImuSample) -> RotorCommand:
        t = sample.t
        try:
            gx, gy, gz = (float(v) for v in sample.gyro_B)
            ax, ay, az = (float(v) for v in sample.acc_B)
        except (TypeError, ValueError):
            gx = NAN
        ok = (
            math.isfinite(gx + gy + gz + ax + ay + az)
            and t == t
            and not (self.t == self.t and not t > self.t)
        )
        if not ok:
            self._n_bad_imu += 1
            if self._n_bad_imu == 1 or self._n_bad_imu % 500 == 0:
                self._event(
                    t if t == t else self.t,
                    "imu_sample_dropped",
                    f"non-finite or out-of-order sample ({self._n_bad_imu} so far)",
                )
            return self._cmd
        try:
            return self._tick(t, gx, gy, gz, ax, ay, az)
        except Exception as exc:
            self._internal_error(t, "update_imu", exc)
            return self._cmd

    def telemetry(self) -> dict[str, float]:
        q = self._q
        qi = self.attitude.q_tuple()
        return {
            "t": self.t,
            "stage": float(int(self._stage)),
            "time_in_stage": self.t - self._t_stage if self._t_stage == self._t_stage else NAN,
            "launched": float(self.t_launch is not None),
            "q_w": q[0],
            "q_x": q[1],
            "q_y": q[2],
            "q_z": q[3],
            "q_imu_w": qi[0],
            "q_imu_x": qi[1],
            "q_imu_y": qi[2],
            "q_imu_z": qi[3],
            "tilt_hat": _quat.tilt(q),
            "z_hat": self.height.z,
            "zdot_hat": self.height.z_dot,
            "z_ref": self._z_target,
            "v_dr_x": self._v[0],
            "v_dr_y": self._v[1],
            "v_dr_z": self._v[2],
            "spooled": float(self._spooled),
            "c_des": self._c_des,
            "omega_des_x": self._omega_des[0],
            "omega_des_y": self._omega_des[1],
            "omega_des_z": self._omega_des[2],
            "f1": self._cmd.thrusts[0],
            "f2": self._cmd.thrusts[1],
            "f3": self._cmd.thrusts[2],
            "f4": self._cmd.thrusts[3],
            "n_imu_dropped": float(self._n_bad_imu),
        }

    # ---- internals ----------------------------------------------------------------------

    def _event(self, t: float, name: str, detail: str) -> None:
        self._events.append((t, name, detail))

    def _internal_error(self, t: float, where: str, exc: Exception) -> None:
        self._n_errors += 1
        if self._n_errors <= 10:
            self._event(t, "internal_error", f"{where}: {type(exc).__name__}: {exc}")

    def _enter(self, stage: ThrowStage, t: float, why: str) -> None:
        self._stage = stage
        self._t_stage = t
        self._event(t, f"stage {int(stage)}", why)

    def _brake_target(self, dt: float) -> tuple[float, float, float]:
        """ArduPilot's set_pos_target_U_from_climb_rate(0): the target's climb rate is braked to
        zero at ``brake_decel`` and its height integrated, so the vehicle is stopped smoothly and
        held where the target stops (not pulled back to the uprighting height)."""
        v = self._vz_target
        dv = self.params.brake_decel * dt
        if abs(v) <= dv:
            a, v_new = 0.0, 0.0
        else:
            a = -self.params.brake_decel if v > 0.0 else self.params.brake_decel
            v_new = v + a * dt
        self._z_target += 0.5 * (v + v_new) * dt
        self._vz_target = v_new
        self._az_target = a
        return self._z_target, v_new, a

    def _tick(self, t, gx, gy, gz, ax, ay, az) -> RotorCommand:
        p = self.params
        dt = t - self.t if self.t == self.t else 0.0
        self.t = t
        att = self.attitude
        att.update(t, gx, gy, gz, ax, ay, az)  # (22)–(26)
        q = att.q_tuple()
        self._q = q
        w, x, y, z = q
        # world-frame specific force q ⊙ ã, and the dead-reckoned velocity (ArduPilot: EKF)
        fx = (1.0 - 2.0 * (y * y + z * z)) * ax + 2.0 * (x * y - w * z) * ay + 2.0 * (x * z + w * y) * az
        fy = 2.0 * (x * y + w * z) * ax + (1.0 - 2.0 * (x * x + z * z)) * ay + 2.0 * (y * z - w * x) * az
        fz = 2.0 * (x * z - w * y) * ax + 2.0 * (y * z + w * x) * ay + (1.0 - 2.0 * (x * x + y * y)) * az
        acc_norm = math.sqrt(ax * ax + ay * ay + az * az)
        hf = self.height
        if hf.initialized:
            hf.predict(fz - G, dt)  # (27)
        if not att.initialized:
            return self._cmd
        v = self._v
        v[0] += fx * dt
        v[1] += fy * dt
        v[2] += (fz - G) * dt
        if (
            self._stage == ThrowStage.DETECTING
            and abs(acc_norm - G) < p.zupt_acc
            and gx * gx + gy * gy + gz * gz < p.zupt_rate**2
        ):
            k = min(1.0, p.zupt_gain * dt)  # zero-velocity update while the IMU looks still
            v[0] -= k * v[0]
            v[1] -= k * v[1]
            v[2] -= k * v[2]

        stage = self._stage
        if stage == ThrowStage.DETECTING:
            if possible_throw(fz, acc_norm, v, p) and t - self._t_possible > p.confirm_window:
                self._t_possible = t
                self._vz_possible = v[2]
            if t - self._t_possible < p.confirm_window and v[2] - self._vz_possible < -p.confirm_delta_v:
                self.t_launch = t
                self._event(
                    t,
                    "launch_detected",
                    f"vertical velocity fell {self._vz_possible - v[2]:.2f} m/s since {self._t_possible:.3f} s",
                )
                self._enter(ThrowStage.UPRIGHTING, t, "throw detected - spooling motors")
            else:
                self._cmd = RotorCommand(t, np.array(self._idle))
                return self._cmd
        stage = self._stage
        if stage == ThrowStage.UPRIGHTING and not self._spooled:
            if t - self._t_stage >= p.spool_time:
                self._spooled = True
                self._event(t, "throttle_unlimited", "spooled up - uprighting")
            else:
                self._cmd = RotorCommand(t, np.array(self._idle))
                return self._cmd
        cos_tilt = _quat.cos_tilt(q)
        if stage == ThrowStage.UPRIGHTING and attitude_good(cos_tilt, p):
            self._enter(ThrowStage.HEIGHT_STABILISE, t, "uprighted - controlling height")
            hf.reset()  # initialised on the next usable range reading; the target starts there
            self._z_target = self._vz_target = NAN
        elif stage == ThrowStage.HEIGHT_STABILISE and hf.initialized and height_good(hf.z, self._z_target, p):
            self._enter(ThrowStage.HOLD, t, "height achieved - holding (no position source)")
        stage = self._stage

        ctl = self._ctl
        if stage == ThrowStage.UPRIGHTING:
            a_des = _LEVEL
            c_des = self._c_upright  # fixed 50 % throttle, no angle boost
        elif not hf.initialized:
            a_des = _LEVEL
            c_des = collective_thrust(a_des, q)  # (9): hold g along the vertical until a range reading
        else:
            z_t, v_t, a_t = self._brake_target(dt)
            a_des = desired_acceleration(
                (NAN, NAN, z_t),
                (NAN, NAN, hf.z),
                (0.0, 0.0, v_t),
                (NAN, NAN, hf.z_dot),
                (0.0, 0.0, a_t),
                ctl.position,
                _HEIGHT_MASK,
            )  # (8)
            a_des = limit_acceleration(a_des, ctl.acceleration)
            c_des = collective_thrust(a_des, q)  # (9)
        if c_des > ctl.thrust.c_max:
            c_des = ctl.thrust.c_max
        bx, by, bz = att.bias_B.tolist()
        omega_B = (gx - bx, gy - by, gz - bz)
        omega_des = attitude_rates(q, a_des, NAN, ctl.attitude)  # (10)–(15), heading free
        tau = body_torque(omega_des, omega_B, self._J, ctl.rates)  # (21)
        al = allocate_thrusts(c_des, tau, self._mixer)  # (6)–(7)
        f = (al.f1, al.f2, al.f3, al.f4)
        if not math.isfinite(al.f1 + al.f2 + al.f3 + al.f4):
            self._internal_error(t, "allocation", ValueError(f"non-finite thrusts {f}"))
            return self._cmd
        self._c_des = c_des
        self._omega_des = omega_des
        self._cmd = RotorCommand(t, np.array(f))
        return self._cmd
