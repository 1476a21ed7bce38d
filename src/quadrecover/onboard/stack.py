"""The on-board flight stack: sensor messages in, rotor thrust commands out (paper Fig. 2).

``OnboardStack.update_imu`` runs once per IMU sample (500 Hz): IMU attitude estimator
(22)–(26), launch detector (29), height-filter prediction (27), the recovery supervisor
(Sec. III-B), the position controller (8)–(9), the attitude controller (10)–(20), the
body-rate controller (21) and the rotor allocation (6)–(7). ``update_range`` runs the
height-filter update (28); ``update_image`` hands camera frames to the visual-inertial
estimate (issue 4), if one is plugged in.

Which estimate feeds the controllers, per stage (paper Sec. IV-B, Fig. 6–8):

    stage   attitude        height z            velocity            horizontal position
    1       IMU (22)–(26)   –                   –                   –
    2       IMU             –                   ż range/IMU (27)    –
    3       IMU             range/IMU           ż range/IMU         –
    4       vision (MSF)    range/IMU           vision v_W          –
    5       vision          vision p_W          vision v_W          vision p_W

Stage 1 has no position controller: e_z,des = e_z^W and a fixed collective (``thrust``).
Heading is free (r_des = 0, only the yaw rate is damped) until stage 5 locks it.

Vision (``VisionEstimate``) is optional: with ``vision=None`` the stack stops in stage 3,
holding height and drifting, as issue 3 says. The stack feeds the vision estimate every
valid IMU sample, and camera frames while in stages 3–5 together with the current height
estimate (its metric-scale hint). It calls ``vision.reset()`` at launch, whenever the
supervisor falls back from stages 4–5 (tracking lost or diverged: re-initialise while
holding height) and when the estimate reports divergence in stage 3.

Never crashes on bad input: a non-finite or out-of-order IMU sample is dropped, the event
logged, and the previous command repeated; an exception inside a tick does the same.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Protocol, runtime_checkable

import numpy as np

from ..config import ConfigError, from_mapping, load_yaml
from ..messages import ImageFrame, ImuSample, RangeSample, RotorCommand
from ..vehicle import G, VehicleParams
from .control import _quat
from .control.allocation import Mixer, allocate_thrusts
from .control.attitude import attitude_rates
from .control.params import CONTROL_YAML, ControlParams
from .control.position import collective_thrust, desired_acceleration, limit_acceleration
from .control.rates import body_torque
from .control.thrust import stage1_thrust
from .estimation.attitude import AttitudeEstimator, AttitudeParams
from .estimation.height import HeightFilter, HeightParams
from .estimation.params import DEFAULT_PATH as ESTIMATION_YAML
from .recovery.launch import LaunchDetector, LaunchParams
from .recovery.supervisor import STAGE_GAIN_MASKS, Observation, Stage, Supervisor, SupervisorParams

NAN = math.nan
_ZERO3 = (0.0, 0.0, 0.0)


@runtime_checkable
class VisionEstimate(Protocol):
    """What the stack needs from the visual-inertial estimate (issue 4: VO + MSF-like EKF).

    Frame: W is gravity-aligned with z up (the on-board world frame); its origin and heading
    are the estimate's own (set at initialisation). Arrays are float, [w, x, y, z] for q.
    """

    def update_imu(self, sample: ImuSample) -> None: ...  # every valid IMU sample

    def update_image(self, frame: ImageFrame, height_hint: float) -> None: ...  # stages 3–5;
    # height_hint: m, tilt-compensated height above ground from the range/IMU filter (NaN if unknown)

    @property
    def ready(self) -> bool: ...  # initialised and healthy: p_W, v_W, q_WB may be used

    @property
    def diverged(self) -> bool: ...  # the estimate is known bad (covariance/innovation check)

    @property
    def p_W(self) -> np.ndarray: ...  # m, shape (3,)

    @property
    def v_W(self) -> np.ndarray: ...  # m/s, shape (3,)

    @property
    def q_WB(self) -> np.ndarray: ...  # shape (4,)

    def reset(self) -> None: ...  # forget everything; re-initialise from the next frames


# ---- configuration ---------------------------------------------------------------------


def _merge(base: dict, overrides: Mapping[str, Any], where: str = "") -> dict:
    """Deep-merge ``overrides`` into a copy of ``base``; keys may be dotted ("a.b.c")."""
    out = copy.deepcopy(base)
    for key, value in overrides.items():
        parts = str(key).split(".")
        node = out
        for i, part in enumerate(parts[:-1]):
            if not isinstance(node.get(part), dict):
                raise ConfigError(f"override {where}{'.'.join(parts[: i + 1])}: not a section")
            node = node[part]
        last = parts[-1]
        if isinstance(value, Mapping) and isinstance(node.get(last), dict):
            node[last] = _merge(node[last], value, f"{where}{key}.")
        else:
            if last not in node:
                raise ConfigError(f"override {where}{key}: unknown key")
            node[last] = value
    return out


@dataclass(frozen=True, slots=True)
class OnboardConfig:
    """Everything the on-board stack is configured with (estimation.yaml + control.yaml)."""

    attitude: AttitudeParams  # (22)–(26)
    height: HeightParams  # (27)–(28)
    launch: LaunchParams  # (29)
    control: ControlParams  # (8)–(21) and the stage-1 thrust
    supervisor: SupervisorParams  # Sec. III-B thresholds

    @staticmethod
    def load(
        control_path: str | Path | None = None,
        estimation_path: str | Path | None = None,
        overrides: Mapping[str, Any] | None = None,
    ) -> "OnboardConfig":
        """Read params/estimation.yaml and params/control.yaml (or the given files).

        ``overrides`` changes values before validation, as a nested mapping or dotted keys
        over the sections ``attitude``, ``height``, ``launch`` (estimation.yaml) and
        ``control``, ``supervisor`` (control.yaml), e.g.
        ``{"control.thrust.stage1_thrust": "tilt_shaped"}``. An unknown key is a ConfigError.
        """
        est = load_yaml(estimation_path or ESTIMATION_YAML)
        ctl = load_yaml(control_path or CONTROL_YAML)
        for name, data, sections in (
            ("estimation", est, ("attitude", "height", "launch")),
            ("control", ctl, ("control", "supervisor")),
        ):
            unknown = set(data) - set(sections)
            if unknown:
                raise ConfigError(f"{name} config: unknown section(s): {', '.join(sorted(unknown))}")
            for s in sections:
                if not isinstance(data.get(s), dict):
                    raise ConfigError(f"{name} config: missing section {s}")
        data = {**est, **ctl}
        if overrides:
            data = _merge(data, overrides)
        return OnboardConfig(
            attitude=from_mapping(AttitudeParams, data["attitude"], "attitude"),
            height=from_mapping(HeightParams, data["height"], "height"),
            launch=from_mapping(LaunchParams, data["launch"], "launch"),
            control=from_mapping(ControlParams, data["control"], "control"),
            supervisor=from_mapping(SupervisorParams, data["supervisor"], "supervisor"),
        )


def _finite3(v) -> tuple[float, float, float] | None:
    """Tuple of 3 Python floats, or None if not all finite (cheap on the hot path)."""
    try:
        x, y, z = v.tolist() if hasattr(v, "tolist") else v
    except (TypeError, ValueError):
        return None
    s = x + y + z
    if s - s != 0.0:  # NaN or ±inf anywhere
        return None
    return (float(x), float(y), float(z))


class OnboardStack:
    """Paper Fig. 2 on one clock: ``update_imu`` → ``RotorCommand``; see the module doc."""

    def __init__(self, vehicle: VehicleParams, config: OnboardConfig, vision: VisionEstimate | None = None) -> None:
        self.vehicle = vehicle
        self.config = config
        self.vision = vision
        self._ctl = config.control
        self._J = tuple(float(j) for j in vehicle.inertia)
        self._mixer = Mixer.of(vehicle)
        self._c_idle = vehicle.c_idle
        self._idle = (vehicle.thrust_min,) * 4
        self.attitude = AttitudeEstimator(config.attitude)
        self.height = HeightFilter(config.height)
        self.launch = LaunchDetector(config.launch)
        self.supervisor = Supervisor(config.supervisor, actions=self)
        self._obs = Observation()
        self.reset()

    # ---- state -------------------------------------------------------------------------

    def reset(self) -> None:
        """Back to the state at power-on: on the ground or in the hand, waiting for launch."""
        self.attitude.reset()
        self.height.reset()
        self.launch.reset()
        self.supervisor.reset()
        if self.vision is not None:
            self.vision.reset()
        self.t = NAN  # s, time of the last accepted IMU sample
        self.t_launch: float | None = None
        self._cmd = RotorCommand(0.0, np.array(self._idle))
        self._height_pending = False  # stage 2 entered, waiting for a usable range reading
        self._z_ref = NAN  # m, reference height (stage 3 on)
        self._p_ref = (NAN, NAN, NAN)  # m, locked position (stage 5)
        self._psi_ref = NAN  # rad, locked heading (stage 5); NaN = heading free
        self._n_bad_imu = 0
        self._n_bad_range = 0
        self._n_errors = 0
        # last values, for telemetry
        self._q = _quat.IDENTITY  # attitude used by the controllers
        self._a_des = (NAN, NAN, NAN)
        self._c_des = NAN
        self._omega_des = (NAN, NAN, NAN)
        self._tau = (NAN, NAN, NAN)
        self._alloc = None
        self._z = NAN
        self._z_dot = NAN
        self._vision_p = (NAN, NAN, NAN)
        self._vision_v = (NAN, NAN, NAN)

    @property
    def stage(self) -> Stage:
        return self.supervisor.stage

    @property
    def events(self) -> list[tuple[float, str, str]]:
        """Every event, in time order: (t in s, name, detail). Stage entries are named
        "stage N" (detail: "NAME <- previous: reason"); others: launch_detected,
        height_filter, reference_height, position_lock, vision_reset, imu_sample_dropped,
        internal_error."""
        return self.supervisor.events

    def _event(self, t: float, name: str, detail: str) -> None:
        self.supervisor.events.append((t, name, detail))

    # ---- entry actions (called by the supervisor, see recovery/supervisor.py) ------------

    def init_height_filter(self, t: float) -> None:
        """Stage 2 entry: (re)start the height filter on the next usable range reading."""
        self.height.reset()
        self._height_pending = True
        self._event(t, "height_filter", "waiting for a range reading to initialise")

    def set_reference_height(self, t: float) -> None:
        """Stage 3 entry: the current height estimate becomes the reference."""
        self._z_ref = self.height.z
        self._psi_ref = NAN
        self._event(t, "reference_height", f"z_ref {self._z_ref:.3f} m")

    def lock_position_and_heading(self, t: float) -> None:
        """Stage 5 entry: lock the current (fused) position and heading."""
        v = self.vision
        p = _finite3(v.p_W) if v is not None else None
        q = self._q
        psi = _quat.heading(q)
        if p is None:  # cannot happen with a ready estimate; keep height control then
            p = (NAN, NAN, self._z)
        self._p_ref = p
        self._psi_ref = psi
        self._event(t, "position_lock", f"p_ref ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m, psi_ref {math.degrees(psi):.1f} deg")

    def reset_vision(self, t: float) -> None:
        """Leaving stages 4–5 downwards: re-initialise vision while holding height."""
        self._p_ref = (NAN, NAN, NAN)
        self._psi_ref = NAN
        if self.vision is not None:
            self.vision.reset()
            self._event(t, "vision_reset", "re-initialising the visual-inertial estimate")

    # ---- inputs --------------------------------------------------------------------------

    def update_range(self, sample: RangeSample) -> None:
        """Range reading along body −z: height-filter update (28), or its initialisation."""
        try:
            if self.supervisor.stage < Stage.VERTICAL_VELOCITY:
                return  # the height filter starts at the 1→2 transition (Sec. III-B 1)
            q = self._q  # the attitude in use (IMU in stages 1–3, vision in 4–5)
            if self._height_pending:
                if self.height.initialize_from_range(sample, q):
                    self._height_pending = False
                    self._event(sample.t, "height_filter", f"initialised at z {self.height.z:.3f} m")
                return
            if not self.height.update_range(sample, q):
                self._n_bad_range += 1
        except Exception as exc:  # never crash on board
            self._internal_error(sample.t, "update_range", exc)

    def update_image(self, frame: ImageFrame) -> None:
        """Camera frame: to the visual-inertial estimate in stages 3–5, with the height hint."""
        if self.vision is None or self.supervisor.stage < Stage.HEIGHT:
            return
        try:
            self.vision.update_image(frame, self.height.z if self.height.initialized else NAN)
        except Exception as exc:
            self._internal_error(frame.t, "update_image", exc)

    def update_imu(self, sample: ImuSample) -> RotorCommand:
        """One on-board tick at IMU rate; returns the rotor thrust command."""
        t = sample.t
        gyro = _finite3(sample.gyro_B)
        acc = _finite3(sample.acc_B)
        if gyro is None or acc is None or not (t - t == 0.0) or (self.t == self.t and not t > self.t):
            self._n_bad_imu += 1
            if self._n_bad_imu == 1 or self._n_bad_imu % 500 == 0:
                self._event(t if t == t else self.t, "imu_sample_dropped", f"non-finite or out-of-order sample ({self._n_bad_imu} so far)")
            return self._cmd
        try:
            return self._tick(t, gyro, acc, sample)
        except Exception as exc:  # never crash on board: keep the previous command
            self._internal_error(t, "update_imu", exc)
            return self._cmd

    def _internal_error(self, t: float, where: str, exc: Exception) -> None:
        self._n_errors += 1
        if self._n_errors <= 10:
            self._event(t, "internal_error", f"{where}: {type(exc).__name__}: {exc}")

    # ---- the tick -----------------------------------------------------------------------

    def _tick(self, t: float, gyro, acc, sample: ImuSample) -> RotorCommand:
        dt = t - self.t if self.t == self.t else 0.0
        self.t = t
        att = self.attitude
        att.update(t, gyro[0], gyro[1], gyro[2], acc[0], acc[1], acc[2])  # (22)–(26)
        sup = self.supervisor
        if self.launch.update(t, gyro[0], gyro[1], gyro[2], acc[0], acc[1], acc[2]):  # (29)
            self.t_launch = t
            self._event(t, "launch_detected", f"mean |a| {self.launch.last_mean:.2f} m/s^2")
            if self.vision is not None:
                self.vision.reset()
        vision = self.vision
        if vision is not None:
            vision.update_imu(sample)

        stage = sup.stage
        use_vision = stage >= Stage.VELOCITY and vision is not None
        q = None
        if use_vision:
            q = self._vision_attitude()
        q_imu = tuple(att.q_WB.tolist())
        if q is None:
            q = q_imu

        hf = self.height
        if hf.initialized:  # (27) with z̃_imu = (q ⊙ ã)_z − g
            w, x, y, z = q
            a_z = 2.0 * (x * z - w * y) * acc[0] + 2.0 * (y * z + w * x) * acc[1] + (1.0 - 2.0 * (x * x + y * y)) * acc[2] - G
            hf.predict(a_z, dt)

        # ---- supervisor
        obs = self._obs
        obs.t = t
        obs.launched = self.launch.launched
        obs.attitude_ok = att.initialized
        obs.tilt = _quat.tilt(q)
        wx, wy, wz = att.omega_B.tolist()
        obs.omega_xy = math.sqrt(wx * wx + wy * wy)
        obs.height_ok = hf.initialized and t - hf.t_init >= self.config.supervisor.height_settle_time
        obs.z_dot = hf.z_dot
        v_W = None
        if vision is not None:
            ready = bool(vision.ready)
            diverged = bool(vision.diverged)
            obs.vision_ready = ready
            obs.vision_diverged = diverged
            if ready and not diverged:
                v_W = _finite3(vision.v_W)
                if v_W is None:
                    obs.vision_ready = False
            if diverged and stage == Stage.HEIGHT:
                vision.reset()
                self._event(t, "vision_reset", "estimate diverged in stage 3")
            obs.v_xy = math.sqrt(v_W[0] * v_W[0] + v_W[1] * v_W[1]) if v_W is not None else NAN
        new_stage = sup.update(obs)
        if new_stage != stage:
            stage = new_stage
            use_vision = stage >= Stage.VELOCITY and vision is not None
            qv = self._vision_attitude() if use_vision else None
            q = qv if qv is not None else q_imu
        self._q = q

        if stage == Stage.IDLE:
            self._cmd = RotorCommand(t, np.array(self._idle))
            return self._cmd

        # ---- high level: a_des and c_des
        ctl = self._ctl
        if stage == Stage.ATTITUDE or (stage == Stage.VERTICAL_VELOCITY and not hf.initialized):
            a_des = (0.0, 0.0, G)  # e_z,des = e_z^W
            if stage == Stage.ATTITUDE:
                c_des = stage1_thrust(_quat.cos_tilt(q), ctl.thrust, self._c_idle)  # Sec. III-B 1
            else:  # stage 2 before the first usable range reading: level, hold c = g (9)
                c_des = collective_thrust(a_des, q)
        else:
            z = hf.z
            z_dot = hf.z_dot
            if stage == Stage.POSITION and use_vision:
                p = _finite3(vision.p_W)
                r_hat = p if p is not None else (NAN, NAN, z)
                r_ref = self._p_ref
            else:
                r_hat = (NAN, NAN, z)
                r_ref = (NAN, NAN, self._z_ref)
            v_hat = v_W if (use_vision and v_W is not None) else (NAN, NAN, z_dot)
            a_des = desired_acceleration(r_ref, r_hat, _ZERO3, v_hat, _ZERO3, ctl.position, STAGE_GAIN_MASKS[stage])  # (8)
            a_des = limit_acceleration(a_des, ctl.acceleration)
            c_des = collective_thrust(a_des, q)  # (9)
            self._z = r_hat[2]
            self._z_dot = v_hat[2]
        if c_des > ctl.thrust.c_max:
            c_des = ctl.thrust.c_max

        # ---- attitude (10)–(20), body rates (21), allocation (6)–(7)
        omega_des = attitude_rates(q, a_des, self._psi_ref if stage == Stage.POSITION else NAN, ctl.attitude)
        tau = body_torque(omega_des, (wx, wy, wz), self._J, ctl.rates)
        al = allocate_thrusts(c_des, tau, self._mixer)
        f = (al.f1, al.f2, al.f3, al.f4)
        if not math.isfinite(al.f1 + al.f2 + al.f3 + al.f4):
            self._internal_error(t, "allocation", ValueError(f"non-finite thrusts {f}"))
            return self._cmd
        self._a_des = a_des
        self._c_des = c_des
        self._omega_des = omega_des
        self._tau = tau
        self._alloc = al
        self._cmd = RotorCommand(t, np.array(f))
        return self._cmd

    def _vision_attitude(self):
        v = self.vision
        try:
            q = v.q_WB
            w, x, y, z = q.tolist() if hasattr(q, "tolist") else q
        except (TypeError, ValueError):
            return None
        n = w * w + x * x + y * y + z * z
        if not (0.5 < n < 2.0):  # also rejects NaN
            return None
        n = math.sqrt(n)
        return (w / n, x / n, y / n, z / n)

    # ---- telemetry ----------------------------------------------------------------------

    def telemetry(self) -> dict[str, float]:
        """Flat float record of the last tick, for the log (NaN where not defined)."""
        qi = self.attitude.q_WB.tolist()
        f = self._cmd.thrusts.tolist()
        al = self._alloc
        q = self._q
        hf = self.height
        v = self.vision
        vp = vv = (NAN, NAN, NAN)
        if v is not None and self.supervisor.stage >= Stage.HEIGHT:
            try:
                if v.ready:
                    vp = _finite3(v.p_W) or vp
                    vv = _finite3(v.v_W) or vv
            except Exception:
                pass
        t = self.t
        return {
            "t": t,
            "stage": float(int(self.supervisor.stage)),
            "time_in_stage": self.supervisor.time_in_stage(t),
            "launched": float(self.launch.launched),
            # attitude the controllers use (IMU estimator in 1–3, vision in 4–5)
            "q_w": q[0], "q_x": q[1], "q_y": q[2], "q_z": q[3],
            # the IMU attitude estimator (22)–(26)
            "q_imu_w": qi[0], "q_imu_x": qi[1], "q_imu_y": qi[2], "q_imu_z": qi[3],
            "tilt_hat": _quat.tilt(q),
            # height filter (27)–(28)
            "z_hat": hf.z, "zdot_hat": hf.z_dot,
            # values the position controller used (may be vision's in 4–5)
            "z_ctrl": self._z, "zdot_ctrl": self._z_dot,
            "z_ref": self._z_ref,
            "p_ref_x": self._p_ref[0], "p_ref_y": self._p_ref[1], "p_ref_z": self._p_ref[2],
            "psi_ref": self._psi_ref,
            "vision_ready": float(bool(v.ready)) if v is not None else 0.0,
            "vis_p_x": vp[0], "vis_p_y": vp[1], "vis_p_z": vp[2],
            "vis_v_x": vv[0], "vis_v_y": vv[1], "vis_v_z": vv[2],
            "a_des_x": self._a_des[0], "a_des_y": self._a_des[1], "a_des_z": self._a_des[2],
            "c_des": self._c_des,
            "omega_des_x": self._omega_des[0], "omega_des_y": self._omega_des[1], "omega_des_z": self._omega_des[2],
            "tau_x": self._tau[0], "tau_y": self._tau[1], "tau_z": self._tau[2],
            "f1": f[0], "f2": f[1], "f3": f[2], "f4": f[3],
            "c_applied": al.c if al is not None else NAN,
            "rp_scale": al.rp_scale if al is not None else NAN,
            "yaw_scale": al.yaw_scale if al is not None else NAN,
            "n_imu_dropped": float(self._n_bad_imu),
            "n_range_rejected": float(self._n_bad_range),
        }
