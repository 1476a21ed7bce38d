"""The on-board flight stack: sensor messages in, rotor thrust commands out (paper Fig. 2).

``OnboardStack.update_imu`` runs once per IMU sample (500 Hz): IMU attitude estimator
(22)–(26), launch detector (29), height-filter prediction (27), the recovery supervisor
(Sec. III-B), the position controller (8)–(9), the attitude controller (10)–(20), the
body-rate controller (21) and the rotor allocation (6)–(7). ``update_range`` runs the
height-filter update (28); ``update_image`` hands camera frames to the visual-inertial
estimate (VO + EKF), if one is plugged in. The numerics of a tick are compiled kernels on
state vectors (``tick.py``: the estimators, the supervisor with the stack's entry actions,
``control/law.py``); this class feeds them, keeps the event log and talks to vision.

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
holding height and drifting (stages 1–3 only). The stack feeds the vision estimate every
valid IMU sample, and camera frames while in stages 3–5 together with the current height
estimate (its metric-scale hint). It calls ``vision.reset()`` at launch, whenever the
supervisor falls back from stages 4–5 (tracking lost or diverged: re-initialise while
holding height) and when the estimate reports divergence in stage 3.

Beyond the paper (each one a ``stack`` setting in control.yaml, the paper's behaviour one
value away): the height filter starts at the 1→2 transition with the vertical velocity
dead-reckoned from the IMU since the vehicle was last still in the hand
(``height_init_velocity``; the filter alone needs about 0.5 s to find a 3 m/s fall), and
that velocity stands in for ż in stage 2 until the first usable range reading; the
stage-3 reference height is at least ``min_reference_height``; the desired roll/pitch rates
lead the yaw spin by ``spin_lead_time`` (control/rates.py ``spin_lead``); in stages 1–2 the
attitude and thrust laws act on the attitude ``attitude_prediction_time`` ahead while the
thrust axis is at or below the horizon, fading to none at 20° of tilt (control/attitude.py
``predict_attitude``, ``prediction_horizon``), and the collective may reach the vehicle's full
thrust (``control.thrust.c_max_recovery``, against ``c_max`` in stages 3–5); in stage 3 with
vision plugged in but not initialised, the stack pushes along its heading now and then
(``parallax_*``) so that the camera sees the parallax monocular initialisation needs.

Ground-station commands (``command``, onboard/mission.py): a flip (stages 3–5) and a shift of
the locked position (stage 5), the two flights that make vision fail on purpose.

Never crashes or freezes on bad input. Every IMU sample passes a gate (tick.py ``_gate``):
a non-finite value or one beyond the IMU's full scale is dropped; a time stamp off the
timeline is held until the next sample tells a glitch (dropped) from a clock jump (accepted,
later stamps shifted onto the stack's timeline); every kind is counted and logged at most
once per ``gate_log_period``, and the previous command repeats. An exception inside a tick
does the same.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from ..config import (
    PARAMS_DIR,
    ConfigError,
    check_nonnegative,
    check_positive,
    check_range,
    from_mapping,
    load_yaml,
    merge_overrides,
)
from ..messages import (
    FlipCommand,
    ImageFrame,
    ImuSample,
    MoveCommand,
    RangeSample,
    RatesThrustCommand,
    RotorCommand,
)
from ..statevec import views
from ..vehicle import VehicleParams
from . import tick as tk
from .control import _quat
from .control.allocation import Mixer
from .control.law import LAW, Attitude, Refs, law_params
from .control.law import PHASES as _PHASES
from .control.params import CONTROL_YAML, ControlParams
from .estimation.attitude import A_Q, AttitudeEstimator, AttitudeParams
from .estimation.height import HeightFilter, HeightParams
from .estimation.params import DEFAULT_PATH as ESTIMATION_YAML
from .estimation.rotor_health import (
    R_FAILED,
    R_LOST_NOW,
    R_T_FAILED,
    new_rotor_health_state,
    rotor_health_params,
)
from .estimation.thrust_gain import T_ETA, new_thrust_gain_state, thrust_gain_params
from .mission import Flip, MissionParams, load_mission_data, mission_params
from .recovery.launch import FIRED_BY, LaunchDetector, LaunchParams
from .recovery.supervisor import STAGE_GAIN_MASKS, Stage, Supervisor, SupervisorParams

NAN = math.nan
_ZERO3 = (0.0, 0.0, 0.0)
_NAN3 = (NAN, NAN, NAN)


@runtime_checkable
class VisionEstimate(Protocol):
    """What the stack needs from the visual-inertial estimate (VO + an MSF-like EKF).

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


HEIGHT_INIT_VELOCITY_MODES = ("zero", "imu")
OUTPUT_MODES = ("rotors", "rates_thrust")
LOCK_FRAMES = ("world", "vo")


@dataclass(frozen=True, slots=True)
class StackParams:
    """How the stack glues estimators and controllers (source: control.yaml, section ``stack``)."""

    # "zero": the height filter starts with ż = 0 (what (27)–(28) alone can do).
    # "imu": with the vertical velocity dead-reckoned from the IMU since the vehicle was last
    # still in the hand (see ``OnboardStack``), so that stage 2 brakes from the first tick.
    height_init_velocity: str
    min_reference_height: float  # m, stage 3 reference height is at least this (0 = paper)
    spin_lead_time: float  # s, rate-command lead against the yaw spin (rates.spin_lead; 0 = paper)
    # s, stages 1–2: the attitude and thrust laws act on the attitude predicted this far
    # ahead from the body rates (control/attitude.py predict_attitude; 0 = paper) while the
    # thrust axis is at or below the horizon; the horizon fades linearly to 0 at
    # ``attitude_prediction_tilt_min`` (rad) of tilt, so that near level (15) acts as the paper's
    attitude_prediction_time: float
    attitude_prediction_tilt_min: float
    # stage 3 without vision initialised: parallax drift along the heading (0 accel = paper)
    parallax_delay: float  # s in stage 3 before the first push
    parallax_accel: float  # m/s², horizontal acceleration of a push
    parallax_time: float  # s, length of a push
    parallax_period: float  # s, from one push to the next while vision is still not initialised
    # the IMU sample gate (tick.py _gate)
    imu_gyro_full_scale: float  # rad/s, the gyro's full scale
    imu_acc_full_scale: float  # m/s², the accelerometer's full scale
    imu_full_scale_margin: float  # 1, an axis beyond full scale × this is rejected
    imu_jump_max: float  # s, a step longer than this, or not forward, is held for confirmation
    gate_log_period: float  # s, each kind of gate event is logged at most once per this
    # "rotors" (RotorCommand) or "rates_thrust" (RatesThrustCommand, for an autopilot)
    output: str = "rotors"
    rates_thrust_min: float = 0.02  # 1, the least normalised collective after launch
    # "world": stage 5 holds the locked point's metric position p_ref (the paper). "vo": the
    # locked point is kept in the VO frame and mapped to W with the estimate's current scale
    # and alignment every tick (vision_pipeline.from_vo), so that the hold stays over the
    # same ground when the scale estimate moves.
    lock_frame: str = "vo"

    def __post_init__(self) -> None:
        if self.height_init_velocity not in HEIGHT_INIT_VELOCITY_MODES:
            raise ConfigError(
                f"height_init_velocity must be one of {', '.join(HEIGHT_INIT_VELOCITY_MODES)}, got {self.height_init_velocity!r}"
            )
        check_nonnegative("min_reference_height", self.min_reference_height)
        check_nonnegative("spin_lead_time", self.spin_lead_time)
        check_range("attitude_prediction_time", self.attitude_prediction_time, 0.0, 0.2)
        check_range("attitude_prediction_tilt_min", self.attitude_prediction_tilt_min, 0.0, 1.5)
        check_nonnegative("parallax_delay", self.parallax_delay)
        check_range("parallax_accel", self.parallax_accel, 0.0, 3.0)
        check_nonnegative("parallax_time", self.parallax_time)
        check_range("parallax_period", self.parallax_period, self.parallax_time, math.inf)
        check_positive("imu_gyro_full_scale", self.imu_gyro_full_scale)
        check_positive("imu_acc_full_scale", self.imu_acc_full_scale)
        check_range("imu_full_scale_margin", self.imu_full_scale_margin, 1.0, 2.0)
        check_range("imu_jump_max", self.imu_jump_max, 0.01, 10.0)
        check_positive("gate_log_period", self.gate_log_period)
        if self.output not in OUTPUT_MODES:
            raise ConfigError(f"output must be one of {', '.join(OUTPUT_MODES)}, got {self.output!r}")
        check_range("rates_thrust_min", self.rates_thrust_min, 1e-6, 0.5)
        if self.lock_frame not in LOCK_FRAMES:
            raise ConfigError(f"lock_frame must be one of {', '.join(LOCK_FRAMES)}, got {self.lock_frame!r}")


def _gate_event_text(kind: int, n: int, value: float) -> tuple[str, str]:
    """(name, detail) of an IMU gate event (tick.py ``_gate``, kinds ``IMU_*``)."""
    if kind == tk.IMU_NONFINITE:
        return "imu_sample_dropped", f"non-finite value or time stamp ({n} so far)"
    if kind == tk.IMU_FULL_SCALE:
        return "imu_sample_dropped", f"beyond full scale: |axis| {value:.4g} ({n} so far)"
    if kind == tk.IMU_GLITCH:
        return (
            "imu_sample_dropped",
            f"time-stamp glitch of {value:+.4g} s, next sample refuted it ({n} so far)",
        )
    if kind == tk.IMU_CLOCK_JUMP:
        return (
            "imu_clock_jump",
            f"clock jumped {value:+.4g} s, next sample confirmed it; stamps shifted ({n} so far)",
        )
    return "imu_gap", f"{value * 1e3:.1f} ms between samples ({n} so far)"


PRESETS_YAML = PARAMS_DIR / "presets.yaml"


def preset_overrides(name: str) -> dict[str, Any]:
    """The on-board overrides of a named preset (params/presets.yaml), e.g. "paper": the
    paper exactly as written. An unknown name is a ConfigError naming the known ones."""
    presets = load_yaml(PRESETS_YAML)
    if name not in presets:
        raise ConfigError(f"unknown preset {name!r}; known: {', '.join(sorted(presets))}")
    return dict(presets[name])


@dataclass(frozen=True, slots=True)
class OnboardConfig:
    """Everything the on-board stack is configured with (estimation.yaml + control.yaml)."""

    attitude: AttitudeParams  # (22)–(26)
    height: HeightParams  # (27)–(28)
    launch: LaunchParams  # (29)
    control: ControlParams  # (8)–(21) and the stage-1 thrust
    supervisor: SupervisorParams  # Sec. III-B thresholds
    stack: StackParams  # glue: height-filter initialisation, reference height floor
    mission: MissionParams  # ground-station commands (mission.yaml)

    @staticmethod
    def load(
        control_path: str | Path | None = None,
        estimation_path: str | Path | None = None,
        overrides: Mapping[str, Any] | None = None,
        mission_path: str | Path | None = None,
    ) -> OnboardConfig:
        """Read params/estimation.yaml, params/control.yaml and params/mission.yaml (or the
        given files).

        ``overrides`` changes values before validation, as a nested mapping or dotted keys
        over the sections ``attitude``, ``height``, ``launch`` (estimation.yaml),
        ``control``, ``supervisor``, ``stack`` (control.yaml) and ``mission`` (mission.yaml), e.g.
        ``{"control.thrust.stage1_thrust": "tilt_shaped"}``. An unknown key is a ConfigError.
        """
        est = load_yaml(estimation_path or ESTIMATION_YAML)
        ctl = load_yaml(control_path or CONTROL_YAML)
        for name, data, sections in (
            ("estimation", est, ("attitude", "height", "launch")),
            ("control", ctl, ("control", "supervisor", "stack")),
        ):
            unknown = set(data) - set(sections)
            if unknown:
                raise ConfigError(f"{name} config: unknown section(s): {', '.join(sorted(unknown))}")
            for s in sections:
                if not isinstance(data.get(s), dict):
                    raise ConfigError(f"{name} config: missing section {s}")
        data = {**est, **ctl, "mission": load_mission_data(mission_path)}
        if overrides:
            data = merge_overrides(data, overrides)
        return OnboardConfig(
            attitude=from_mapping(AttitudeParams, data["attitude"], "attitude"),
            height=from_mapping(HeightParams, data["height"], "height"),
            launch=from_mapping(LaunchParams, data["launch"], "launch"),
            control=from_mapping(ControlParams, data["control"], "control"),
            supervisor=from_mapping(SupervisorParams, data["supervisor"], "supervisor"),
            stack=from_mapping(StackParams, data["stack"], "stack"),
            mission=mission_params(data["mission"]),
        )


def _adopt(view: np.ndarray, values: np.ndarray) -> np.ndarray:
    """``view`` (a slot of the stack's vector) holding ``values``: what a component keeps from now on."""
    view[...] = values
    return view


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

    # tick.stack_tick whenever it can (no vision, no flip in flight); a test sets it False to
    # check that the steps one by one give the same flight
    compiled_tick = True

    def __init__(
        self, vehicle: VehicleParams, config: OnboardConfig, vision: VisionEstimate | None = None
    ) -> None:
        self.vehicle = vehicle
        self.config = config
        self.vision = vision
        self.attitude = AttitudeEstimator(config.attitude)
        self.height = HeightFilter(config.height)
        # (29)'s |c_idle| is the vehicle's own idle thrust, not a second copy in estimation.yaml
        self.launch = LaunchDetector(
            dataclasses.replace(config.launch, c_idle=vehicle.c_idle), vehicle.inertia
        )
        self.supervisor = Supervisor(config.supervisor)  # its stage machine; the entry actions are in tick.py
        st = config.stack
        # stage 2 brakes on the dead-reckoned velocity until the height filter's first reading
        self._vz_stand_in = st.height_init_velocity == "imu"
        ks = np.zeros(tk.KS_SIZE)  # tick.py's parameters
        ks[tk.KS_SETTLE] = config.supervisor.height_settle_time
        ks[tk.KS_VZ_STAND_IN] = float(self._vz_stand_in)
        ks[tk.KS_MIN_REF_HEIGHT] = st.min_reference_height
        ks[tk.KS_IDLE] = vehicle.thrust_min
        pos = config.control.position
        ks[tk.KS_I_XY], ks[tk.KS_I_MAX] = pos.i_xy, pos.max_integral_xy
        ks[tk.KS_I_Z], ks[tk.KS_I_Z_MAX] = pos.i_z, pos.max_integral_z
        ks[tk.KS_W_DOT_TAU] = config.control.rates.d_filter
        ks[tk.KS_GYRO_MAX] = st.imu_gyro_full_scale * st.imu_full_scale_margin
        ks[tk.KS_ACC_MAX] = st.imu_acc_full_scale * st.imu_full_scale_margin
        ks[tk.KS_JUMP] = st.imu_jump_max
        ks[tk.KS_GAP] = config.attitude.dt_max  # the attitude estimator's gap
        ks[tk.KS_LOG_PERIOD] = st.gate_log_period
        law = law_params(
            config.control,
            Mixer.of(vehicle, config.control.allocation),  # saturation option (allocation.py)
            vehicle.inertia,
            [STAGE_GAIN_MASKS[Stage(k)] for k in range(6)],
            c_idle=vehicle.c_idle,
            prediction_time=st.attitude_prediction_time,
            prediction_tilt_min=st.attitude_prediction_tilt_min,
            spin_lead_time=st.spin_lead_time,
            flip_thrust=config.mission.flip.thrust,
        )
        # everything the compiled tick reads and writes: one vector (tick.STACK); the
        # estimators keep their vectors as views of it, with the values they were built with
        self.kernel = np.zeros(tk.STACK.size)
        v = views(tk.STACK, self.kernel)
        v["ks"][:], v["k"][:] = ks, law
        att, lau, hf, sup = self.attitude, self.launch, self.height, self.supervisor
        att.st, att.pp = _adopt(v["att"], att.st), _adopt(v["att_p"], att.pp)
        lau.st, lau.buf, lau.pp = (
            _adopt(v["lau"], lau.st),
            _adopt(v["lau_buf"], lau.buf),
            _adopt(v["lau_p"], lau.pp),
        )
        hf.st, hf.pp = _adopt(v["hgt"], hf.st), _adopt(v["hgt_p"], hf.pp)
        sup.st, sup.pp, sup.tr = _adopt(v["sup"], sup.st), _adopt(v["sup_p"], sup.pp), _adopt(v["tr"], sup.tr)
        # the thrust per command (estimation/thrust_gain.py), with the motors' lag the stack believes
        v["thr_p"][:] = thrust_gain_params(config.control.thrust_adaptation, vehicle.motor_time_constant)
        self._thr, self._thr_p = v["thr"], v["thr_p"]
        # a stopped rotor (estimation/rotor_health.py), on the stack's belief of the vehicle
        v["rot_p"][:] = rotor_health_params(config.control.rotor_failure, vehicle)
        self._rot = v["rot"]
        self._S, self._ev, self._cmd_now = v["S"], v["ev"], v["cmd"]
        self._rates_out = config.stack.output == "rates_thrust"  # what update_imu returns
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
        self._S[:] = tk.new_stack_state()
        self._thr[:] = new_thrust_gain_state(self._thr_p)
        self._rot[:] = new_rotor_health_state()
        self._cmd_now[:] = self.vehicle.thrust_min
        self._cmd = RotorCommand(0.0, self._cmd_now.copy())
        self._out = self._cmd if not self._rates_out else RatesThrustCommand(0.0, np.zeros(3), 0.0)
        self._move = None  # (t0, start p, unit direction, distance): a commanded move in flight
        self._lock_V = None  # ((stage-5 entry time, VO session), p_ref in the VO frame, p_ref in W)
        self._flip: Flip | None = None  # a commanded flip in progress
        self._push = None  # (stage-3 entry time, number) of the last parallax push
        self._n_errors = 0
        # range readings and camera frames whose stamp is off their sensor's timeline (not
        # finite, not after the last one, or ahead of it by more than the IMU's clock advanced
        # since plus stack.imu_jump_max): dropped, counted, logged at most once per
        # gate_log_period. Two finite ones in a row that follow each other are the sensor's
        # clock set back or ahead: accepted from the second, as the IMU gate accepts a jump
        # the next sample confirms
        self._stamp = {"range": NAN, "image": NAN}
        self._imu_at = {"range": NAN, "image": NAN}  # the IMU time at the last accepted stamp
        self._n_bad_stamp = {"range": 0, "image": 0}
        self._off_line = {"range": [], "image": []}  # the finite stamps dropped in a row
        self._t_logged = {"range": NAN, "image": NAN}

    def _stamp_ok(self, sensor: str, t) -> bool:
        """Whether a ``sensor`` sample stamped ``t`` may be used (see ``reset``)."""
        try:
            t = float(t)
        except (TypeError, ValueError):
            t = NAN
        last, jump, off = self._stamp[sensor], self.config.stack.imu_jump_max, self._off_line[sensor]
        now = self.t
        # a sensor may be silent for a while (a camera not yet streaming): its stamps may
        # advance as far as the IMU's clock did
        waited = now - self._imu_at[sensor]
        ahead = jump + (waited if waited > 0.0 else 0.0)
        if math.isfinite(t) and (last != last or last < t <= last + ahead):
            self._stamp[sensor], self._imu_at[sensor] = t, now
            off.clear()
            return True
        if math.isfinite(t) and t != last:  # (a repeated stamp is only dropped)
            if off and not 0.0 < t - off[-1] <= jump:  # not following the last one dropped
                off.clear()
            off.append(t)
            if len(off) >= 2:  # two in a row that follow each other: the clock moved
                self._stamp[sensor], self._imu_at[sensor] = t, now
                off.clear()
                self._event(self.t, f"{sensor}_clock_reset", f"stamps moved from {last!r} to {t!r}")
                return True
        self._n_bad_stamp[sensor] += 1
        logged = self._t_logged[sensor]
        if not now - logged < self.config.stack.gate_log_period:
            self._t_logged[sensor] = now
            n = self._n_bad_stamp[sensor]
            self._event(
                now, f"{sensor}_dropped", f"time stamp {t!r} off the timeline at {last!r} ({n} so far)"
            )
        return False

    @property
    def t(self) -> float:
        """s, time of the last accepted IMU sample (NaN before the first)."""
        return float(self._S[tk.S_T])

    @property
    def t_launch(self) -> float | None:
        """s, when the launch was detected (None before)."""
        t = float(self._S[tk.S_T_LAUNCH])
        return t if t == t else None

    @property
    def _q(self) -> tuple[float, float, float, float]:
        """The attitude the controllers used on the last tick (IMU estimator in stages 1–3, vision in 4–5)."""
        return tuple(self._S[tk.S_Q : tk.S_Q + 4].tolist())

    @property
    def _p_ref(self) -> tuple[float, float, float]:
        """m, the locked position (stage 5; NaN before)."""
        return tuple(self._S[tk.S_P_REF : tk.S_P_REF + 3].tolist())

    @property
    def stage(self) -> Stage:
        return self.supervisor.stage

    @property
    def thrust_gain(self) -> float:
        """η, the vehicle's acceleration per commanded collective as learned in flight (1 = the
        belief; estimation/thrust_gain.py)."""
        return float(self._thr[T_ETA])

    @property
    def rotor_failed(self) -> tuple[int, float] | None:
        """(rotor 0-3, s when) of a rotor the stack detected as stopped (None: none;
        estimation/rotor_health.py)."""
        r = int(self._rot[R_FAILED])
        return (r, float(self._rot[R_T_FAILED])) if r >= 0 else None

    @property
    def flies_compiled(self) -> bool:
        """Whether a tick is one compiled call (``tick.stack_tick``): no vision, no flip in
        flight. Then a compiled flight loop may run the stack on ``kernel`` by itself, and
        calls ``after_compiled_flight`` when it hands back."""
        return self.vision is None and self._ticks_compiled(None)

    def _ticks_compiled(self, vision) -> bool:
        """Whether this tick is the compiled one: no flip in flight, and no vision or vision
        with no part in it yet (before stage 2 its estimate has restarted at launch and takes
        no frames until stage 3, so its readings are tick.NO_READINGS; not after a fall-back
        with the estimate still ready)."""
        if self._flip is not None or not self.compiled_tick:
            return False
        if vision is None:
            return True
        return self.supervisor.stage_index <= 1 and not (vision.ready or vision.diverged)

    def after_compiled_flight(self) -> None:
        """Take back from a compiled flight loop: its events into the log, its last rotor command."""
        self._cmd = RotorCommand(self.t, self._cmd_now.copy())
        self._out = self._cmd  # (rates_thrust output never flies the compiled loop: sim.py)
        if self._S[tk.S_N_EV]:
            self._drain_events()

    @property
    def events(self) -> list[tuple[float, str, str]]:
        """Every event, in time order: (t in s, name, detail). Stage entries are named
        "stage N" (detail: "NAME <- previous: reason"); others: launch_detected,
        height_filter, reference_height, position_lock, vision_reset, flip_start, flip_done,
        move, move_done, command_rejected, parallax_push, imu_sample_dropped, internal_error."""
        return self.supervisor.events

    def _event(self, t: float, name: str, detail: str) -> None:
        self.supervisor.events.append((t, name, detail))

    def _drain_events(self) -> None:
        """The event rows of the last kernel calls (tick.py) into the log; vision resets."""
        S, ev, sup = self._S, self._ev, self.supervisor
        for i in range(int(S[tk.S_N_EV])):
            row = ev[i]
            code, t = int(row[0]), float(row[1])
            if code == tk.EV_STAGE:
                sup.record(row[1:7])
            elif code == tk.EV_LAUNCH:
                lp = self.launch.params
                detail = f"{FIRED_BY[int(row[2])]}; mean |a| {row[3]:.2f} m/s^2 over {lp.window * 1e3:.0f} ms"
                if lp.fast_window > 0.0:
                    detail += f", {row[4]:.2f} over {lp.fast_window * 1e3:.0f} ms"
                self._event(t, "launch_detected", detail)
                if self.vision is not None:
                    self.vision.reset()
            elif code == tk.EV_HEIGHT_KEPT:
                self._event(t, "height_filter", "kept: already running")
            elif code == tk.EV_HEIGHT_WAITING:
                self._event(t, "height_filter", "waiting for a range reading to initialise")
            elif code == tk.EV_REFERENCE_HEIGHT:
                self._event(t, "reference_height", f"z_ref {row[2]:.3f} m")
            elif code == tk.EV_POSITION_LOCK:
                p, psi = row[2:5].tolist(), float(row[5])
                self._event(
                    t,
                    "position_lock",
                    f"p_ref ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m, psi_ref {math.degrees(psi):.1f} deg",
                )
            elif code == tk.EV_HEIGHT_INIT:
                self._event(t, "height_filter", f"initialised at z {row[2]:.3f} m, z_dot {row[3]:.3f} m/s")
            elif code == tk.EV_IMU_GATE:
                self._event(t, *_gate_event_text(int(row[2]), int(row[3]), float(row[4])))
            elif code == tk.EV_ROTOR_FAILED:
                self._event(t, "rotor_failed", f"rotor {int(row[2])} stopped: {row[3]:.2f} N of thrust lost")
            elif code == tk.EV_NONFINITE:
                self._internal_error(
                    t, "allocation", ValueError(f"non-finite thrusts {tuple(row[2:6].tolist())}")
                )
            elif code == tk.EV_VISION_RESET:
                self._move = None
                if self.vision is not None:
                    self.vision.reset()
                    self._event(t, "vision_reset", "re-initialising the visual-inertial estimate")
        S[tk.S_N_EV] = 0.0

    # ---- inputs --------------------------------------------------------------------------

    def update_range(self, sample: RangeSample) -> None:
        """Range reading along body −z: height-filter update (28), or its start (tick.range_tick)."""
        if not self._stamp_ok("range", getattr(sample, "t", NAN)):
            return
        try:
            code = tk.range_tick(self.kernel, float(sample.t), float(sample.distance))
            if code == tk.RANGE_STARTED:
                self._drain_events()
            elif code >= tk.RANGE_ACCEPTED:
                forward = getattr(self.vision, "update_range", None)
                if forward is not None:
                    forward(sample)  # the fused estimate's height update (flat ground)
        except Exception as exc:  # never crash on board
            self._internal_error(sample.t, "update_range", exc)

    def update_image(self, frame: ImageFrame) -> None:
        """Camera frame: to the visual-inertial estimate in stages 3–5, with the height hint."""
        if not self._stamp_ok("image", getattr(frame, "t", NAN)):
            return
        if self.vision is None or self.supervisor.stage_index < 3:
            return
        try:
            self.vision.update_image(frame, self.height.z if self.height.initialized else NAN)
        except Exception as exc:
            self._internal_error(frame.t, "update_image", exc)

    def command(self, cmd) -> bool:
        """A ground-station command (``messages.FlipCommand`` or ``MoveCommand``).

        Returns whether it was accepted; either way the answer is an event (flip_start, move,
        command_rejected). A flip needs stages 3–5 (attitude and height known) and no flip
        in progress; a move needs stage 5 (a locked position and heading)."""
        t = getattr(cmd, "t", self.t)
        try:
            s = self.supervisor.stage_index
            if isinstance(cmd, FlipCommand):
                if s < 3 or self._flip is not None:
                    return self._reject(t, f"flip: needs stage 3-5 and no flip in progress (stage {s})")
                try:
                    self._flip = Flip(self.config.mission.flip, t, cmd.axis, int(cmd.direction))
                except (ConfigError, TypeError, ValueError) as exc:
                    return self._reject(t, f"flip: {exc}")
                self._event(t, "flip_start", f"{cmd.axis} {'+' if cmd.direction > 0 else '-'}")
                return True
            if isinstance(cmd, MoveCommand):
                psi = float(self._S[tk.S_PSI_REF])
                px, py, pz = self._p_ref
                if s != 5 or not math.isfinite(psi + px + py + pz):
                    return self._reject(t, f"move: needs a locked position (stage {s})")
                f, l = float(cmd.forward), float(cmd.left)
                d = math.hypot(f, l)
                if not d <= self.config.mission.move.max_distance:  # also NaN
                    return self._reject(t, f"move: distance {d:.2f} m not within move.max_distance")
                if self._move is not None:  # a move in flight: start from where its reference is
                    px, py, pz = self._move_reference(t)[0]
                c, sn = math.cos(psi), math.sin(psi)
                u = ((c * f - sn * l) / d, (sn * f + c * l) / d) if d > 0.0 else (0.0, 0.0)
                self._move = (t, (px, py, pz), u, d)
                self._event(t, "move", f"to ({px + u[0] * d:.3f}, {py + u[1] * d:.3f}, {pz:.3f}) m")
                return True
            return self._reject(t, f"unknown command {type(cmd).__name__}")
        except Exception as exc:  # never crash on board
            self._internal_error(t, "command", exc)
            return False

    def _move_reference(self, t: float):
        """(r_ref, v_ref) of the move in flight: the reference slides along the line at
        ``move.speed`` (a step of several metres would saturate (8)'s error limits)."""
        t0, (px, py, pz), (ux, uy), d = self._move
        speed = self.config.mission.move.speed
        s = min(d, speed * max(0.0, t - t0))
        v = speed if s < d else 0.0
        return (px + ux * s, py + uy * s, pz), (ux * v, uy * v, 0.0)

    def _reject(self, t: float, why: str) -> bool:
        self._event(t, "command_rejected", why)
        return False

    def update_imu(self, sample: ImuSample) -> RotorCommand | RatesThrustCommand:
        """One on-board tick at IMU rate; returns the rotor thrust command, or with
        ``stack.output: rates_thrust`` the body-rate and normalised-thrust setpoint."""
        t = sample.t
        try:
            gyro = tuple(map(float, sample.gyro_B.tolist()))
            acc = tuple(map(float, sample.acc_B.tolist()))
            t = float(t)
            ok = len(gyro) == 3 and len(acc) == 3
        except (AttributeError, TypeError, ValueError):
            ok = False
        if not ok:  # malformed: counted as non-finite
            gyro, acc, t = (NAN, NAN, NAN), (NAN, NAN, NAN), t if isinstance(t, float) else NAN
        code, tm = tk.gate_imu_sample(self.kernel, t, *gyro, *acc)
        if code != tk.GATE_TICK:  # dropped or held (tick.py _gate); the last command stays
            if self._S[tk.S_N_EV]:
                self._drain_events()
            return self._out
        if tm != t:  # on the stack's timeline after a clock jump
            sample = ImuSample(tm, sample.gyro_B, sample.acc_B)
        if self._S[tk.S_N_EV]:
            self._drain_events()
        try:
            return self._tick(tm, gyro, acc, sample)
        except Exception as exc:  # never crash on board: keep the previous command
            self._internal_error(t, "update_imu", exc)
            return self._out

    def _internal_error(self, t: float, where: str, exc: Exception) -> None:
        self._n_errors += 1
        if self._n_errors <= 10:
            self._event(t, "internal_error", f"{where}: {type(exc).__name__}: {exc}")

    # ---- the tick -----------------------------------------------------------------------

    def _tick(self, t: float, gyro, acc, sample: ImuSample) -> RotorCommand:
        gx, gy, gz = gyro
        ax, ay, az = acc
        sk, sup, S = self.kernel, self.supervisor, self._S
        vision = self.vision
        if self._ticks_compiled(vision):  # tick.py's steps 1, 3, 5 at once
            code = tk.stack_tick(sk, t, gx, gy, gz, ax, ay, az)
            if S[tk.S_N_EV]:
                self._drain_events()  # a launch resets vision: before it gets this sample
            if vision is not None:
                vision.update_imu(sample)
            return self._command_of(t, code)

        # ---- with vision or a flip: the steps one by one (tick.py), with Python in between
        launched_now, dt, q_imu, omega = tk.tick_estimate(sk, t, gx, gy, gz, ax, ay, az)
        if launched_now:
            self._drain_events()  # the launch event; vision restarts
        if vision is not None:
            vision.update_imu(sample)
        stage = sup.stage_index  # int: 0 IDLE .. 5 POSITION
        q = q_imu
        if stage >= 4 and vision is not None:
            q = self._vision_attitude() or q_imu

        flip = self._flip
        phase = ""
        if flip is not None:
            phase = flip.update(t, dt, omega)
            if phase == "done":
                self._event(t, "flip_done", flip.why)
                self._flip = None

        ready = diverged = False
        v_xy = NAN
        v_W = p_vision = None
        if vision is not None:
            ready = bool(vision.ready)
            diverged = bool(vision.diverged)
            if ready and not diverged:
                v_W = _finite3(vision.v_W)
                if v_W is None:
                    ready = False
            if diverged and stage == 3:
                vision.reset()
                self._event(t, "vision_reset", "estimate diverged in stage 3")
            if v_W is not None:
                v_xy = math.sqrt(v_W[0] * v_W[0] + v_W[1] * v_W[1])
            if ready and not diverged and stage >= 3:  # a 4 → 5 lock may take it in this tick
                p_vision = _finite3(vision.p_W)
        readings = tk.Readings(
            self._flip is not None, ready, diverged, v_xy, p_vision or _NAN3, p_vision is not None
        )
        new_stage, c, tilt = tk.tick_supervise(sk, t, dt, q, omega, acc, readings)
        if S[tk.S_N_EV]:
            self._drain_events()
        if new_stage != stage:
            stage = new_stage
            q = (self._vision_attitude() or q_imu) if (stage >= 4 and vision is not None) else q_imu
        # ---- the arguments of (8): the height filter's, and vision's where it has them
        refs = tk.height_references(sk, stage)
        if refs.use_pd and vision is not None and stage >= 3:
            r_ref, r_hat, v_ref, v_hat, a_ref = refs.r_ref, refs.r_hat, refs.v_ref, refs.v_hat, refs.a_ref
            if stage == 5:
                r_hat = _finite3(vision.p_W) or (NAN, NAN, r_hat[2])
                r_ref = self._locked_point(vision)
                if self._move is not None:
                    r_ref, v_ref = self._move_reference(t)
                    if v_ref == _ZERO3:  # arrived: the end of the line is the locked position
                        S[tk.S_P_REF : tk.S_P_REF + 3] = r_ref
                        self._move = None
                        self._event(
                            t, "move_done", f"p_ref ({r_ref[0]:.3f}, {r_ref[1]:.3f}, {r_ref[2]:.3f}) m"
                        )
            if stage >= 4 and v_W is not None:
                v_hat = v_W
            if stage == 3:
                a_ref = self._parallax(t, q)
            refs = Refs(True, r_ref, r_hat, v_ref, v_hat, a_ref)

        # ---- (8)–(9), attitude (10)–(20), body rates (21), allocation (6)–(7), compiled
        w_flip = flip.rate_command() if phase == "rotate" else _NAN3
        att = Attitude(q, omega, c, tilt)
        return self._command_of(t, tk.tick_control(sk, t, stage, _PHASES[phase], att, refs, w_flip))

    def _locked_point(self, vision) -> tuple[float, float, float]:
        """Stage 5's p_ref (m, W). With ``lock_frame: vo`` the point locked at stage-5 entry
        (or where a move ended) is kept in the VO frame and mapped back with the estimate's
        current scale and alignment: a scale estimate still converging then moves the metric
        reference with the estimate of the vehicle's position, and the vehicle stays over the
        ground it locked over (issue 16: a 13 % scale change after the lock moved a hold by
        0.25 m). Beyond the paper."""
        p = self._p_ref
        to_vo = getattr(vision, "to_vo", None)
        if self.config.stack.lock_frame != "vo" or to_vo is None or self._move is not None:
            return p
        key = (self.supervisor.t_entry, getattr(vision, "vo_session", None))
        lock = self._lock_V
        if lock is None or lock[0] != key or lock[2] != p:  # a new lock, or a move has ended
            p_V = to_vo(p)
            self._lock_V = (key, p_V, p) if p_V is not None else None
            return p
        q = vision.from_vo(lock[1])
        if q is None:
            return p
        self._S[tk.S_P_REF : tk.S_P_REF + 3] = q
        self._lock_V = (key, lock[1], q)
        return q

    def _command_of(self, t: float, code: int) -> RotorCommand | RatesThrustCommand:
        """The command of a tick (``tick.stack_command`` has set the rotors' in the kernel)."""
        if code == tk.TICK_NONFINITE:  # the last command is kept; the kernel logged why
            self._drain_events()
            return self._out
        self._cmd = RotorCommand(t, self._cmd_now.copy())
        if not self._rates_out:
            self._out = self._cmd
        elif code == tk.TICK_IDLE:
            self._out = RatesThrustCommand(t, np.zeros(3), 0.0)
        else:  # ω_des of (10)–(20) and c_des of (9) on the stack's belief of its thrust range
            law = self._S[tk.S_LAW : tk.S_LAW + LAW.size]
            v, p = self.vehicle, self.config.stack
            per_rotor = v.mass * float(law[LAW.c_des]) / 4.0
            thrust = (per_rotor - v.thrust_min) / (v.thrust_max - v.thrust_min)
            thrust = min(max(thrust, p.rates_thrust_min), 1.0)
            self._out = RatesThrustCommand(t, law[LAW.omega_des : LAW.omega_des + 3].copy(), thrust)
        return self._out

    def _parallax(self, t: float, q) -> tuple[float, float, float]:
        """a_ref of (8) in stage 3 while vision is not initialised: a push along the heading
        every ``parallax_period`` s from ``parallax_delay`` s in the stage (StackParams), so
        that the camera sees parallax to initialise from (the paper relies on throw drift)."""
        p = self.config.stack
        since = t - self.supervisor.t_entry - p.parallax_delay
        if p.parallax_accel == 0.0 or since < 0.0 or since % p.parallax_period >= p.parallax_time:
            return _ZERO3
        psi = _quat.heading(q)
        if psi != psi:  # body x vertical: no heading to push along
            return _ZERO3
        k = (self.supervisor.t_entry, int(since // p.parallax_period))
        if k != self._push:
            self._push = k
            self._event(
                t,
                "parallax_push",
                f"{p.parallax_accel:.2f} m/s^2 for {p.parallax_time:.1f} s along heading {math.degrees(psi):.0f} deg",
            )
        return (p.parallax_accel * math.cos(psi), p.parallax_accel * math.sin(psi), 0.0)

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
        """Flat float record of the last tick, for the log (NaN where not defined).

        Keys: t, stage, time_in_stage, launched; q_w..q_z (attitude the controllers use: IMU
        estimator in stages 1–3, vision in 4–5), q_imu_w..q_imu_z (IMU estimator (22)–(26));
        z_hat, zdot_hat (height filter (27)–(28)), z_ctrl, zdot_ctrl (what (8) used),
        z_ref, vz_dead_reckoned, p_ref_x..z, psi_ref; vision_ready, vis_p_x..z, vis_v_x..z;
        a_des_x..z, c_des, omega_des_x..z, tau_x..z, f1..f4 (commanded, N), c_applied,
        rp_scale, yaw_scale (allocation saturation); thrust_gain (η); rotor_lost_1..4
        (N, each rotor's thrust loss the rates show, 0 if none; estimation/rotor_health.py); n_imu_dropped,
        n_range_rejected, n_range_stamp_dropped, n_frame_stamp_dropped.
        """
        sup = self.supervisor
        S = self._S.tolist()  # layout tick.S_*
        q = S[tk.S_Q : tk.S_Q + 4]
        qi = self.attitude.st[A_Q : A_Q + 4].tolist()
        hf = self.height
        law = S[tk.S_LAW : tk.S_LAW + LAW.size]  # control.law.LawOutput
        f = self._cmd.thrusts.tolist()
        p_ref = S[tk.S_P_REF : tk.S_P_REF + 3]
        v = self.vision
        vp = vv = _NAN3
        ready = 0.0
        if v is not None:
            try:
                if v.ready:
                    ready = 1.0
                    if sup.stage_index >= 3:
                        vp = _finite3(v.p_W) or _NAN3
                        vv = _finite3(v.v_W) or _NAN3
            except Exception:
                pass
        t = self.t
        return {
            "t": t,
            "stage": float(sup.stage_index),
            "time_in_stage": t - sup.t_entry,
            "launched": 1.0 if self.launch.launched else 0.0,
            "q_w": q[0],
            "q_x": q[1],
            "q_y": q[2],
            "q_z": q[3],
            "q_imu_w": qi[0],
            "q_imu_x": qi[1],
            "q_imu_y": qi[2],
            "q_imu_z": qi[3],
            "z_hat": hf.z,
            "zdot_hat": hf.z_dot,
            "z_ctrl": S[tk.S_Z],
            "zdot_ctrl": S[tk.S_Z_DOT],
            "z_ref": S[tk.S_Z_REF],
            "vz_dead_reckoned": S[tk.S_VZ_DR],
            "p_ref_x": p_ref[0],
            "p_ref_y": p_ref[1],
            "p_ref_z": p_ref[2],
            "psi_ref": S[tk.S_PSI_REF],
            "vision_ready": ready,
            "vis_p_x": vp[0],
            "vis_p_y": vp[1],
            "vis_p_z": vp[2],
            "vis_v_x": vv[0],
            "vis_v_y": vv[1],
            "vis_v_z": vv[2],
            "a_des_x": law[LAW.a_des],
            "a_des_y": law[LAW.a_des + 1],
            "a_des_z": law[LAW.a_des + 2],
            "c_des": law[LAW.c_des],
            "omega_des_x": law[LAW.omega_des],
            "omega_des_y": law[LAW.omega_des + 1],
            "omega_des_z": law[LAW.omega_des + 2],
            "tau_x": law[LAW.tau],
            "tau_y": law[LAW.tau + 1],
            "tau_z": law[LAW.tau + 2],
            "f1": f[0],
            "f2": f[1],
            "f3": f[2],
            "f4": f[3],
            "c_applied": law[LAW.c_applied],
            "rp_scale": law[LAW.rp_scale],
            "yaw_scale": law[LAW.yaw_scale],
            "thrust_gain": float(self._thr[T_ETA]),
            "rotor_lost_1": float(self._rot[R_LOST_NOW]),
            "rotor_lost_2": float(self._rot[R_LOST_NOW + 1]),
            "rotor_lost_3": float(self._rot[R_LOST_NOW + 2]),
            "rotor_lost_4": float(self._rot[R_LOST_NOW + 3]),
            "n_imu_dropped": S[tk.S_N_BAD_IMU],
            "n_range_rejected": S[tk.S_N_BAD_RANGE],
            "n_range_stamp_dropped": float(self._n_bad_stamp["range"]),
            "n_frame_stamp_dropped": float(self._n_bad_stamp["image"]),
        }
