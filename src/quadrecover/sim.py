"""The loop that ties the world and the on-board stack together, and classifies the throw.

One simulated clock (docs/ARCHITECTURE.md, data flow): the world advances in fixed physics steps and
returns the sensor messages of each step; the on-board stack consumes them in order and
emits rotor commands, which reach the motors after the autopilot link latency. The stack
sees only messages; the log records ground truth beside the stack's telemetry. A scenario's
commanded flights (``world/faults.py``: a flip, a move across a textureless patch) reach the
stack as ground-station commands at their time; the patch is laid down on the true path.

A run never stops at a limit: it is classified (``Outcome``) at the end. The success
definition is the README's, with thresholds in ``params/sim.yaml``:

* with vision (``vo`` != "none"): stage 5 reached, then for ``hold_window`` s the true
  position stays within ``lock_radius`` of the locked point and above ``min_height`` (a
  commanded move ends the window unjudged and starts a new one where the move ends);
* without vision (``vo`` == "none", stages 1–3 only): stage 3 reached and, from ``settle_time``
  after its entry to the end of the run, the true height stays within
  ``height_tolerance`` of the stage-3 reference, with no ground contact after release.

Both are judged to the end of the run (``HoldMonitor``): a hold won can still be lost, and a
ground contact at any time after release makes any throw ``CRASHED``. So a run's outcome is
fixed before its end only by what nothing later can undo (``run_throw``'s
``stop_when_decided``): an exception in the stack (ERROR) or a NaN (NAN), which end every run
at once, and a ground contact after release (CRASHED, ``failure_class`` from the stages
entered by then) once the scenario's last scheduled change is past (``world.faults.
last_scheduled``, a gust's end, the camera's blackout or gain ramp): a rotor stopped later
would make it ``motor_failure``. Success, TIMEOUT, DIVERGED and UNDECIDED are decided only at
the end. What a stopped run cannot see is a NaN or an exception after the contact, which the
full run would classify NAN or ERROR (``_classify`` puts them first).
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .config import PARAMS_DIR, check_nonnegative, check_positive, from_mapping, load_yaml
from .geometry import roll_pitch_yaw
from .messages import ImageFrame, ImuSample, RangeSample
from .onboard.stack import OnboardConfig, OnboardStack
from .simloop import (
    FLY_NAN,
    H_LEFT_AT,
    H_MAX_ERR,
    H_T_FINAL,
    M_ACC_IMU,
    M_ACC_TRUTH,
    M_ATT_N,
    M_ATT_SQ,
    M_H_N,
    M_H_SQ,
    M_N_IMU,
    M_RATE_IMU,
    M_RATE_TRUTH,
    M_SPEED_TRUTH,
    M_T_TOUCH,
    M_Z_MIN,
    M_Z_RELEASE,
    TELEMETRY_DECIMATION,
    fly_free,
    held_at_end,
    hold_height,
    link_command,
    link_deliver,
    link_send,
    monitor_hold,
    monitor_measures,
    new_link,
    new_monitor,
    observe_estimates,
    observe_imu,
    observe_truth,
    touch_time,
)
from .statevec import optional_slot, slot
from .vehicle import VehicleParams, load_vehicle
from .world.autopilot import Autopilot
from .world.faults import SensorFaults, command_for, motor_faults, scheduled_commands, world_overrides_for
from .world.spec import WorldSpec, world_spec


class Outcome(Enum):
    """How a throw ended."""

    RECOVERED = "recovered"  # met the success definition of the module docstring
    CRASHED = "crashed"  # touched the ground after release
    TIMEOUT = "timeout"  # never reached the final stage / never held within limits
    DIVERGED = "diverged"  # left the hold region after reaching it (estimate diverged or drift)
    NAN = "nan"  # a NaN appeared in the true state or the commands
    ERROR = "error"  # the on-board stack raised
    # the run ended before its judgement fitted: holding at the end, but the hold window (after
    # the last lock or fault) not complete. Neither a success nor a failure of the stack; rates
    # are over the decided throws
    UNDECIDED = "undecided"


@dataclass(frozen=True, slots=True)
class SuccessCriteria:
    hold_window: float  # s, time the vehicle must hold after lock (README's success definition: 3 s)
    lock_radius: float  # m, max true distance from the locked point during the hold window
    min_height: float  # m, true height must stay above this during the hold window
    height_tolerance: float  # m, stage-3-only runs: |z − z_ref| bound (README, without vision: 0.1 m)
    settle_time: float  # s, stage-3-only runs: time after stage-3 entry before the bound applies
    link_latency: float  # s, on-board command to motor (the PX4 UART link of Fig. 2)

    def __post_init__(self) -> None:
        check_positive("hold_window", self.hold_window)
        check_positive("lock_radius", self.lock_radius)
        check_nonnegative("min_height", self.min_height)
        check_positive("height_tolerance", self.height_tolerance)
        check_nonnegative("settle_time", self.settle_time)
        check_nonnegative("link_latency", self.link_latency)


def load_criteria(path: str | Path | None = None) -> SuccessCriteria:
    data = load_yaml(path or PARAMS_DIR / "sim.yaml")
    return from_mapping(SuccessCriteria, data["sim"], "sim")


@dataclass
class ThrowResult:
    outcome: Outcome
    failure_class: str  # "" if recovered
    t_release: float
    t_stage: dict[int, float]  # stage -> first entry time (absolute sim time)
    t_lock: float | None
    metrics: dict[str, float]
    events: list[tuple[float, str, str]]
    log: pd.DataFrame | None = None
    # textureless ground patches the camera saw (configured or laid during the run; world
    # x, y corners in m; for plots)
    patches: list[list[tuple[float, float]]] = field(default_factory=list)
    # s after release the run flew: its duration, or less if it stopped when decided (or at
    # a NaN or an exception); the metrics of the whole run are over this part
    flown: float = math.nan

    @property
    def recovered(self) -> bool:
        return self.outcome is Outcome.RECOVERED

    def summary(self) -> dict[str, Any]:
        """JSON-safe summary (times relative to release are in the metrics)."""
        return {
            "outcome": self.outcome.value,
            "failure_class": self.failure_class,
            "t_release_s": self.t_release,
            "t_stage_s": {str(k): v for k, v in sorted(self.t_stage.items())},
            "t_lock_s": self.t_lock,
            "metrics": {
                k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in self.metrics.items()
            },
            "events": [list(e) for e in self.events],
            "textureless_patches": [[list(c) for c in poly] for poly in self.patches],
        }


def stage_entries(events: list[tuple[float, str, str]]) -> list[tuple[float, int]]:
    """Every stage entry (t, stage) from the stack's transition events ("stage N ..."), in
    order, re-entries after a fall-back included."""
    out: list[tuple[float, int]] = []
    for t, name, _ in events:
        if name.startswith("stage "):
            try:
                out.append((t, int(name.split()[1])))
            except (IndexError, ValueError):
                continue
    return out


def _stage_time(events: list[tuple[float, str, str]]) -> dict[int, float]:
    """First entry time of each stage."""
    out: dict[int, float] = {}
    for t, k in stage_entries(events):
        out.setdefault(k, t)
    return out


def with_binning(spec: WorldSpec, binning: int | None) -> WorldSpec:
    """``spec`` with its camera binning ``binning`` (run_throw's), or as it is for None."""
    if binning is None:
        return spec
    return dataclasses.replace(spec, camera=dataclasses.replace(spec.camera, binning=binning))


def make_stack(
    vehicle: VehicleParams,
    *,
    vo: str,
    controller: str,
    config_overrides: dict | None,
    binning: int | None = None,
):
    """Build the on-board stack the run flies: the paper's, or a baseline with the same interface
    (``binning``: the camera's, if not vision.yaml's; ``onboard.vision_pipeline.make_vision``)."""
    if controller == "ardupilot":
        from .onboard.baselines.ardupilot_throw import (
            ArduPilotThrowStack,
            load_throw_mode_params,
            split_overrides,
        )

        onboard_ov, mode_ov = split_overrides(config_overrides)
        config = OnboardConfig.load(overrides=onboard_ov or None)
        return ArduPilotThrowStack(vehicle, config, load_throw_mode_params(overrides=mode_ov or None))
    config = OnboardConfig.load(overrides=config_overrides)
    if controller != "paper":
        raise ValueError(f"controller must be 'paper' or 'ardupilot', got {controller!r}")
    vision = None
    if vo != "none":
        from .onboard.vision_pipeline import make_vision

        vision = make_vision(vo, binning)
    stack = OnboardStack(vehicle, config, vision=vision)
    if vision is not None:
        vision.bind(stack.attitude, stack.height)
    return stack


def _none_if_nan(x) -> float | None:
    x = float(x)
    return None if x != x else x


class HoldMonitor:
    """Watches the true state against the success definition while the run goes on.

    Judged over the whole run, so that a throw is held only if it is held at the end (after
    every fault). Stage-3-only runs: every entry into stage 3 opens a window; from
    ``settle_time`` on, |z_true − z_ref| must stay within the tolerance and the stack in
    stage 3 to the end (``simloop.hold_height``). Vision runs: at every entry into stage 5
    the true position becomes the locked point and a window starts; it completes after
    ``hold_window`` within ``lock_radius`` of its locked point and above ``min_height``. A
    completed hold is lost again if the vehicle later leaves the radius or stage 5 (a flip,
    a fall-back), and must then be won back by a new window (a re-lock, as the paper's
    re-initialisation does, may recover a throw).
    """

    def __init__(self, criteria: SuccessCriteria, final_stage: int, st: np.ndarray | None = None):
        self.c = criteria
        self.final_stage = final_stage
        # t_final, max_height_err, left_at (layout simloop.H_*): a view of the loop's monitor
        # vector; stage-3 runs update it in ``simloop.hold_height`` (so does the compiled loop)
        self.st = (
            st
            if st is not None
            else monitor_hold(new_monitor(criteria.settle_time, criteria.height_tolerance, 0.0))
        )
        self.n_locks = 0  # entries into stage 5 (vision runs)
        self.max_lock_dist = 0.0  # m, vision runs, over the current hold window
        self.held_at: float | None = None  # time a full hold window was completed
        self._t_window: float | None = None  # start of the current stage-5 window
        self._p_lock: np.ndarray | None = None
        self._window_ok = False
        self._prev_stage = 0

    t_final = optional_slot(H_T_FINAL, "s, first entry into the final stage (None: not yet)")
    max_height_err = slot(H_MAX_ERR, float, "m, stage-3 runs: the largest |z − z_ref| after settling")
    left_at = optional_slot(H_LEFT_AT, "s, when the hold bound was broken (None: never)")

    def update(self, t: float, stage: int, z_ref: float, truth, height: float) -> None:
        """``height``: m, the truth's height above the ground below it (``World.height_above_ground``)."""
        entered = stage == self.final_stage and self._prev_stage != self.final_stage
        self._prev_stage = stage
        if self.final_stage == 3:
            hold_height(self.st, t, stage, z_ref, height, self.c.settle_time, self.c.height_tolerance)
            return
        if entered:
            self.n_locks += 1
            if self.t_final is None:
                self.t_final = t
            self._t_window, self._p_lock, self._window_ok = t, truth.p_W.copy(), True
            self.max_lock_dist = 0.0
        if self._t_window is None or not self._window_ok:
            return
        d = float(np.linalg.norm(truth.p_W - self._p_lock))
        self.max_lock_dist = max(self.max_lock_dist, d)
        if d > self.c.lock_radius or height < self.c.min_height:
            self._window_ok = False
            self.held_at = None  # a hold won before is lost
            self.left_at = t
        elif stage != 5:
            self._window_ok = False  # fell back: a hold won before is lost
            self.held_at = None
        elif self.held_at is None and t >= self._t_window + self.c.hold_window:
            self.held_at = t

    def commanded_move(self, t: float, truth, done: bool) -> None:
        """The locked point moves on purpose (a ``MoveCommand``): the current hold window ends
        unjudged (a hold won before stands); when the move is done, a new window starts at
        the new locked point, and breaking it loses the hold."""
        if self.final_stage != 5:
            return
        self._window_ok = False
        if done and self._prev_stage == 5:
            self._t_window, self._p_lock, self._window_ok = t, truth.p_W.copy(), True
            self.max_lock_dist = 0.0

    def held(self, t_end: float) -> bool:
        """Whether the hold criterion was met by the end of the run."""
        if self.final_stage == 3:
            return held_at_end(self.st, t_end, self.c.settle_time)
        return self.held_at is not None


def build_world(scenario, spec: WorldSpec, rng: np.random.Generator, *, camera: bool):
    """The world of one throw from its own truth ``spec`` (``world.spec``): dynamics, the hand,
    IMU and range sensor, and the camera if asked. Returns (world, the camera sensor or None)."""
    world, cam, _ = _build_world(as_flown(scenario, spec), spec, rng, camera=camera)
    return world, cam


def as_flown(scenario, spec: WorldSpec):
    """The scenario as the world ``spec`` flies it: a throw after its hand's rest on the ground."""
    return scenario.resting_first(spec.world.hand)


def _build_world(scenario, spec: WorldSpec, rng: np.random.Generator, *, camera: bool):
    """``build_world`` and its IMU (whose true biases a ``Recording`` taps)."""
    from .world.faults import rangefinder_params
    from .world.imu import Imu
    from .world.rangefinder import Rangefinder
    from .world.world import World

    imu = Imu(spec.imu)
    sensors = [imu, Rangefinder(rangefinder_params(scenario, spec.rangefinder))]
    world = World(scenario, spec.vehicle, sensors, rng, params=spec.world)
    cam = None
    if camera:
        from .world.camera import Camera, load_camera_config
        from .world.faults import camera_faults

        _, ground, faults = load_camera_config()  # the texture and the fault settings
        cam = Camera(spec.camera, ground, camera_faults(scenario, faults))
        world.add_sensor(cam)
    return world, cam, imu


def nominal_world(scenario, criteria: SuccessCriteria | None = None) -> WorldSpec:
    """The world ``run_throw`` flies in when given none: nominal, with the scenario's world
    faults (wind, gust, link delay) and the link latency of ``criteria`` (params/sim.yaml)."""
    criteria = criteria or load_criteria()
    return world_spec({"link.latency": criteria.link_latency, **world_overrides_for(scenario)})


def _rates_output(stack) -> bool:
    """Whether the stack outputs body rates and thrust for an autopilot (stack.output)."""
    config = getattr(stack, "config", None)
    return config is not None and config.stack.output == "rates_thrust"


def _flies_compiled(world, stack, commands) -> bool:
    """Whether ``simloop.fly_free`` can fly from here: the paper's stack without vision and no
    flip in flight, a world of an IMU and a range sensor in free flight, no
    ground command left (a stage-3 run without a full log: the caller decides that)."""
    return world.flies_compiled and not commands and type(stack) is OnboardStack and stack.flies_compiled


def run_throw(
    scenario,
    *,
    seed: int,
    vo: str = "none",
    controller: str = "paper",
    duration: float = 10.0,
    record: bool = False,
    config_overrides: dict | None = None,
    vehicle: VehicleParams | None = None,
    criteria: SuccessCriteria | None = None,
    save_frames: tuple[Path, int | None] | None = None,
    world: WorldSpec | None = None,
    recording: Recording | None = None,
    stack=None,
    stop_when_decided: bool = False,
    binning: int | None = None,
) -> ThrowResult:
    """Fly one throw and classify it.

    ``scenario`` is a ``world.scenario.ThrowScenario``; ``seed`` seeds every random draw of
    the world (sensor noise, hand tremor). ``duration`` is simulated time after release.
    ``vo`` is "none" (stages 1–3 only), "own" or "svo". ``record`` keeps the full time
    series (truth, estimates, stage, commands) at IMU rate in ``ThrowResult.log``.
    ``save_frames`` = (folder, n) writes the first n camera frames after release as PNG, or
    with n None every frame of the run, each named ``<mid-exposure time in ns>.png``.
    ``stack``: an object with the stack's interface flown instead of one built here (a
    ``bridge.vehicle.RemoteStack``: the stack in another process, over MAVLink).
    ``recording`` (a ``Recording``) collects the raw sensor samples as the stack received them,
    for log.mcap and the EuRoC export; a read-only tap that changes nothing in the flight (with
    ``record``, the log's rows then carry the raw samples too: ``_raw_columns``).
    ``stop_when_decided`` ends the run as soon as its outcome can no longer change (the module
    docstring: a ground contact after release, once the scenario's last scheduled change is
    past) instead of flying the whole ``duration``: the same outcome and failure class, and
    the metrics of the whole run over the part flown (``ThrowResult.flown``).
    ``binning`` (1, 2, 4) configures the camera's on-sensor binning on both sides, the world's
    camera and the stack's calibration (the camera driver set to bin); None: camera.yaml's and
    vision.yaml's (``--world-set camera.binning`` sets the world's alone).

    Truth apart from belief: the world is built from ``world`` (``world.spec.WorldSpec``: its
    own vehicle, sensors, ground, wind and link latency; the nominal one if None, with the
    link latency of ``criteria``), the stack from ``vehicle`` (its belief; params/vehicle.yaml
    if None) and its own configuration with ``config_overrides``.
    """
    vehicle = vehicle or load_vehicle()
    criteria = criteria or load_criteria()
    spec = with_binning(world or nominal_world(scenario, criteria), binning)
    scenario = as_flown(scenario, spec)  # the faults below are timed from its release
    latency = spec.link_latency
    rng = np.random.default_rng(seed)
    world, camera, imu = _build_world(scenario, spec, rng, camera=(vo != "none"))
    # ground-station commands of the scenario's faults (a flip, a move over a textureless patch)
    commands = deque(scheduled_commands(scenario))
    watch_moves = any(name == "textureless_patch" for _, name, _ in commands)
    n_events = 0
    if stack is None:
        stack = make_stack(
            vehicle, vo=vo, controller=controller, config_overrides=config_overrides, binning=binning
        )
    final_stage = 3 if vo == "none" or controller != "paper" else 5

    t_release = float(world.t_release)
    t_end = t_release + duration
    # Commands travel over the link: a FIFO of (time they take effect, 4 floats); ``cmd`` is
    # what has arrived now: rotor thrusts (N), or for a rates_thrust stack the setpoint of an
    # autopilot (world/autopilot.py) that turns it into rotor thrusts on every IMU sample.
    # The motors follow ``motor_cmd``.
    autopilot = Autopilot(spec.autopilot) if _rates_output(stack) else None
    link = new_link(latency, world.dt, np.full(4, vehicle.thrust_min) if autopilot is None else np.zeros(4))
    cmd = link_command(link)
    motor_cmd = cmd if autopilot is None else autopilot.idle()
    # peaks, heights, error sums, IMU samples, touch-down (M_*) and the hold state (H_*)
    mon = new_monitor(criteria.settle_time, criteria.height_tolerance, t_release)
    m = monitor_measures(mon)
    monitor = HoldMonitor(criteria, final_stage, monitor_hold(mon))
    # the compiled loop may take over whenever the world and the stack allow (_flies_compiled)
    sensor_faults = SensorFaults.of(scenario)  # what the stack receives, not the world
    motors = deque(motor_faults(scenario))  # (sim time, rotor, thrust factor): the world's truth
    t_rotor_stopped = math.nan  # sim time the first rotor stopped (world's truth)
    may_compile = not (record or recording is not None or camera is not None or sensor_faults or motors)
    may_compile = may_compile and final_stage == 3 and autopilot is None  # a recording taps the Python loop
    # stop when decided: from ``stop_at`` on (after the scenario's last scheduled change), a
    # ground contact after release (M_T_TOUCH) fixes the outcome; inf: fly the whole duration
    stop_at = _last_scheduled(scenario, spec, camera) if stop_when_decided else math.inf

    rows: list[dict[str, float]] = []
    # with a recording, the log's rows carry the raw samples too: the IMU sample of the row and
    # the newest range sample, as the stack received them (None: none received yet)
    last_range: RangeSample | None = None
    error = ""
    nan_seen = False
    frames_saved = 0

    advance = world.advance
    t_stop = t_end - 1e-9
    t = world.t

    def decided() -> bool:  # touched after release, past stop_at, no command or motor fault left
        return t >= stop_at and m[M_T_TOUCH] == m[M_T_TOUCH] and not motors and not commands

    while t < t_stop and not (error or nan_seen or decided()):
        if may_compile and _flies_compiled(world, stack, commands):  # compiled, to a hand-back
            world.refill()
            # it hands back at a touch-down; touched before stop_at, it flies to stop_at only
            t_fly = min(t_stop, stop_at) if m[M_T_TOUCH] == m[M_T_TOUCH] else t_stop
            try:
                nan_seen = fly_free(world.kernel, stack.kernel, link, mon, t_fly) == FLY_NAN
            except Exception as exc:  # an on-board exception is a result, not a crash of the run
                error = f"{type(exc).__name__}: {exc}"
            world.after_compiled_flight()
            stack.after_compiled_flight()
            t = world.t
            continue
        msgs = advance(motor_cmd, t_stop)
        t = world.t
        released = t >= t_release
        touch_time(mon, t, world.ground_contact)
        if not msgs:
            continue
        while motors and motors[0][0] <= t + 1e-12:
            _, rotor, factor = motors.popleft()
            world.scale_rotor_thrust(rotor, factor)
            if factor == 0.0 and not t_rotor_stopped == t_rotor_stopped:
                t_rotor_stopped = t
        # truth at sensor times only (500 Hz): enough for peaks and the hold monitor
        truth = world.truth
        height = world.height_above_ground(truth.p_W)
        while commands and commands[0][0] <= t + 1e-12:
            _, name, args = commands.popleft()
            footprint = camera.footprint_along_body_x(height) if camera is not None else 0.0
            cmd_msg, patch = command_for(name, args, t, truth.p_W, roll_pitch_yaw(truth.q_WB)[2], footprint)
            if patch is not None and camera is not None:
                camera.add_textureless_patch(patch)
            stack.command(cmd_msg)
        if not observe_truth(m, released, truth.p_W, truth.v_W, truth.q_WB, truth.omega_B, truth.a_W, height):
            nan_seen = True
            break
        for msg in msgs:
            try:
                if isinstance(msg, ImuSample):
                    to_stack = msg if sensor_faults is None else sensor_faults.imu(msg)
                    out = stack.update_imu(to_stack) if to_stack is not None else None
                    if recording is not None and to_stack is not None:
                        recording.add_imu(to_stack, imu)
                    if watch_moves and len(stack.events) != n_events:
                        for _, name, _ in stack.events[n_events:]:
                            if name in ("move", "move_done"):
                                monitor.commanded_move(t, truth, done=(name == "move_done"))
                        n_events = len(stack.events)
                    gx, gy, gz = msg.gyro_B.tolist()
                    ax, ay, az = msg.acc_B.tolist()
                    observe_imu(m, released, gx, gy, gz, ax, ay, az)
                    if out is not None:
                        vec = out.as_vector()
                        f1, f2, f3, f4 = vec.tolist()
                        if (f1 + f2 + f3 + f4) * 0.0 == 0.0:  # all finite
                            link_send(link, msg.t, vec)
                        else:
                            nan_seen = True
                    m[M_N_IMU] += 1.0
                    if not (record or m[M_N_IMU] % TELEMETRY_DECIMATION == 0.0):
                        continue
                    tel = stack.telemetry()
                    stage = int(tel.get("stage", 0))
                    q_hat = (tel["q_w"], tel["q_x"], tel["q_y"], tel["q_z"])
                    observe_estimates(
                        m, released, stage, q_hat, truth.q_WB, tel.get("z_hat", math.nan), height
                    )
                    monitor.update(t, stage, tel.get("z_ref", math.nan), truth, height)
                    if record:
                        row = _log_row(t, truth, tel, world)
                        if recording is not None:
                            row.update(_raw_columns(to_stack, last_range, imu))
                        rows.append(row)
                elif isinstance(msg, RangeSample):
                    to_stack = msg if sensor_faults is None else sensor_faults.range(msg)
                    if to_stack is not None:
                        stack.update_range(to_stack)
                        if recording is not None:
                            recording.add_range(to_stack)
                            last_range = to_stack
                elif isinstance(msg, ImageFrame):
                    stack.update_image(msg)
                    if recording is not None:
                        recording.add_frame(msg)
                    if save_frames is not None and (
                        save_frames[1] is None or (released and frames_saved < save_frames[1])
                    ):
                        _save_frame(save_frames[0], msg)
                        frames_saved += 1
            except Exception as exc:  # an on-board exception is a result, not a crash of the run
                error = f"{type(exc).__name__}: {exc}"
                break
        link_deliver(link, t)
        if autopilot is not None:
            for msg in msgs:
                if isinstance(msg, ImuSample):  # the flight controller's rate loop, on its own IMU
                    motor_cmd = autopilot.update(msg.t, msg.gyro_B, cmd)

    events = list(stack.events)
    t_stage = _stage_time(events)
    t_touch = _none_if_nan(m[M_T_TOUCH])
    z_release, z_min = float(m[M_Z_RELEASE]), float(m[M_Z_MIN])
    att_n, h_n = m[M_ATT_N], m[M_H_N]
    metrics: dict[str, float] = {
        "peak_acc_imu": float(m[M_ACC_IMU]),
        "peak_acc_truth": float(m[M_ACC_TRUTH]),
        "peak_rate_imu": float(m[M_RATE_IMU]),
        "peak_rate_truth": float(m[M_RATE_TRUTH]),
        "peak_speed_truth": float(m[M_SPEED_TRUTH]),
        "height_release": z_release,
        "height_min": z_min if math.isfinite(z_min) else math.nan,
        "height_lost": (z_release - z_min) if math.isfinite(z_min) else math.nan,
        "t_ground_contact": (t_touch - t_release) if t_touch is not None else math.nan,
        "att_err_rms_deg": math.degrees(math.sqrt(m[M_ATT_SQ] / att_n)) if att_n else math.nan,
        "height_err_rms": math.sqrt(m[M_H_SQ] / h_n) if h_n else math.nan,
        "hold_height_err_max": monitor.max_height_err
        if monitor.final_stage == 3 and monitor.t_final is not None
        else math.nan,
        "hold_lock_dist_max": monitor.max_lock_dist
        if monitor.final_stage == 5 and monitor.t_final is not None
        else math.nan,
        "n_locks": float(monitor.n_locks),
    }
    for k in range(1, 6):
        metrics[f"t_stage{k}"] = t_stage[k] - t_release if k in t_stage else math.nan
    t_launch = getattr(stack, "t_launch", None)
    metrics["launch_latency"] = (t_launch - t_release) if t_launch is not None else math.nan
    t_lock = t_stage.get(5)
    metrics["t_lock"] = (t_lock - t_release) if t_lock is not None else math.nan

    # a rotor the stack detected as stopped (onboard/estimation/rotor_health.py)
    failed = getattr(stack, "rotor_failed", None)
    metrics["rotor_failed"] = float(failed[0]) if failed else math.nan
    metrics["t_rotor_failed"] = failed[1] - t_release if failed else math.nan
    metrics["rotor_failure_latency"] = failed[1] - t_rotor_stopped if failed else math.nan
    rotor_stopped = t_rotor_stopped == t_rotor_stopped
    outcome, failure = _classify(monitor, t_end, t_stage, t_touch, nan_seen, error)
    if rotor_stopped and outcome is not Outcome.RECOVERED:
        failure = "motor_failure"  # a fault the stack is not built for, not a failure of recovery
    log = None
    if record:
        log = pd.DataFrame(rows)
        log = log.astype({c: dtype for c, dtype in LOG_INTEGERS.items() if c in log})
    patches = (
        [[(float(x), float(y)) for x, y in poly] for poly in camera.patches] if camera is not None else []
    )
    flown = world.t - t_release
    return ThrowResult(outcome, failure, t_release, t_stage, t_lock, metrics, events, log, patches, flown)


def _last_scheduled(scenario, spec: WorldSpec, camera) -> float:
    """Sim time of the run's last scheduled change (``stop_when_decided`` waits for it): the
    scenario's faults (``world.faults.last_scheduled``), the world's gust, the camera's
    blackout and gain ramp (a ``--world-set`` or camera.yaml may set them without a fault)."""
    from .world.faults import last_scheduled

    t = float(scenario.t_release) + last_scheduled(getattr(scenario, "faults", ()))
    wind = spec.world.wind
    if wind.gusty:
        t = max(t, wind.gust_start + wind.gust_duration)
    if camera is not None:
        for window in (camera.faults.blackout, camera.faults.gain_ramp):
            if window:
                t = max(t, float(window[1]))
    return t


def _classify(monitor: HoldMonitor, t_end, t_stage, t_touch, nan_seen, error) -> tuple[Outcome, str]:
    """Outcome and failure class from what the run recorded (the README's success definition)."""
    if error:
        return Outcome.ERROR, f"onboard_exception: {error}"
    if nan_seen:
        return Outcome.NAN, "nan_in_state_or_command"
    last_stage = max(t_stage) if t_stage else 0
    if t_touch is not None:
        at_touch = max((k for k, t in t_stage.items() if t <= t_touch), default=0)
        return Outcome.CRASHED, f"ground_contact_stage{at_touch}"
    if monitor.held(t_end):
        return Outcome.RECOVERED, ""
    if monitor.t_final is None:
        if monitor.final_stage == 5 and last_stage >= 3:
            return Outcome.TIMEOUT, "vision_never_initialised" if 4 not in t_stage else "timeout_stage4"
        return Outcome.TIMEOUT, f"timeout_stage{last_stage}"
    if monitor.left_at is not None:
        return Outcome.DIVERGED, "left_hold_region" if monitor.final_stage == 5 else "height_not_held"
    if monitor.final_stage == 5 and monitor.n_locks > 1:
        return Outcome.UNDECIDED, "relocked_hold_window_incomplete"
    return Outcome.UNDECIDED, "hold_window_incomplete"


def throw_seed(master_seed: int, index: int) -> int:
    """World noise seed of throw ``index`` of a campaign: fixed per throw, distinct from the scenario draw."""
    return int(np.random.SeedSequence([master_seed, index, 1]).generate_state(1)[0])


def time_ns(t: float) -> int:
    """ns of simulated time ``t`` (s): the stamp of frame files, log.mcap and the EuRoC export."""
    return round(t * 1e9)


def _save_frame(folder: Path, frame: ImageFrame) -> None:
    import cv2

    folder.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(folder / f"{time_ns(frame.t)}.png"), frame.image)


class Recording:
    """The raw sensor streams of one run as the stack received them (after the scenario's
    sensor faults), with the IMU's true biases at each sample: a read-only tap for log.mcap and
    the EuRoC export (``analysis/mcap_log.py``). The stack never sees it.

    ``frame_every`` keeps every n-th camera frame of the run (0: none) encoded as ``frame_format``
    ("jpeg" or "png"): whole frames at 50 Hz would hold hundreds of MB.
    """

    JPEG_QUALITY = 75  # 1, about 80 kB for a 752x480 ground frame in flight (90: 140 kB; PNG: 200 kB)

    def __init__(self, frame_every: int = 5, frame_format: str = "jpeg"):
        if frame_every < 0:
            raise ValueError(f"frame_every must be >= 0, got {frame_every}")
        if frame_format not in ("jpeg", "png"):
            raise ValueError(f"frame_format must be jpeg or png, got {frame_format!r}")
        self.frame_every = frame_every
        self.frame_format = frame_format
        # rows t (s), gyro x y z (rad/s), acc x y z (m/s^2), true gyro bias x y z (rad/s),
        # true accelerometer bias x y z (m/s^2), sensor axes
        self.imu: list[tuple[float, ...]] = []
        self.range: list[tuple[float, float]] = []  # t (s), distance (m along body -z; NaN: no reading)
        self.frames: list[tuple[float, bytes]] = []  # t (s, mid-exposure), encoded image
        self.n_frames = 0  # frames the stack received

    def add_imu(self, msg: ImuSample, imu) -> None:
        self.imu.append(
            (
                msg.t,
                *msg.gyro_B.tolist(),
                *msg.acc_B.tolist(),
                *imu.gyro_bias.tolist(),
                *imu.acc_bias.tolist(),
            )
        )

    def add_range(self, msg: RangeSample) -> None:
        self.range.append((msg.t, msg.distance))

    def add_frame(self, msg: ImageFrame) -> None:
        if self.frame_every and self.n_frames % self.frame_every == 0:
            import cv2

            if self.frame_format == "jpeg":
                _, data = cv2.imencode(".jpg", msg.image, [cv2.IMWRITE_JPEG_QUALITY, self.JPEG_QUALITY])
            else:
                _, data = cv2.imencode(".png", msg.image)
            self.frames.append((msg.t, data.tobytes()))
        self.n_frames += 1


# the log's integer codes (every other column is float64): their dtype in log.parquet
LOG_INTEGERS = {"phase": "int8", "contact": "int8", "est_stage": "int8"}
_PHASES = {"held": 0, "push": 1, "free": 2}
_NAN = float("nan")


def _log_row(t: float, truth, tel: dict[str, float], world) -> dict[str, float]:
    """One row of ``ThrowResult.log`` (docs/OUTPUTS.md, its column dictionary)."""
    roll, pitch, yaw = roll_pitch_yaw(truth.q_WB)
    row = {
        "t": t,
        "phase": _PHASES.get(world.phase, -1),
        "x": truth.p_W[0],
        "y": truth.p_W[1],
        "z": truth.p_W[2],
        "vx": truth.v_W[0],
        "vy": truth.v_W[1],
        "vz": truth.v_W[2],
        "qw": truth.q_WB[0],
        "qx": truth.q_WB[1],
        "qy": truth.q_WB[2],
        "qz": truth.q_WB[3],
        "p": truth.omega_B[0],
        "q": truth.omega_B[1],
        "r": truth.omega_B[2],
        "roll": roll,
        "pitch": pitch,
        "yaw": yaw,
        "f1": truth.thrusts[0],
        "f2": truth.thrusts[1],
        "f3": truth.thrusts[2],
        "f4": truth.thrusts[3],
        "contact": int(bool(world.ground_contact)),
    }
    for k, v in tel.items():
        row[f"est_{k}"] = float(v)
    stage = row.get("est_stage")
    if stage is not None:
        row["est_stage"] = int(stage) if stage == stage else -1  # -1: not reported
    return row


def _raw_columns(imu_msg: ImuSample | None, rng: RangeSample | None, imu) -> dict[str, float]:
    """The raw sensor columns of a log row: the IMU sample the stack received (NaN: dropped by
    a fault), the newest range sample received (``range_t`` its stamp; NaN before the first),
    and the IMU's true biases at this sample (the world's, never seen by the stack)."""
    if imu_msg is None:
        t_imu, (gx, gy, gz), (ax, ay, az) = _NAN, (_NAN,) * 3, (_NAN,) * 3
    else:
        t_imu, (gx, gy, gz), (ax, ay, az) = imu_msg.t, imu_msg.gyro_B.tolist(), imu_msg.acc_B.tolist()
    bg, ba = imu.gyro_bias.tolist(), imu.acc_bias.tolist()
    return {
        "imu_t": t_imu,
        "imu_gx": gx,
        "imu_gy": gy,
        "imu_gz": gz,
        "imu_ax": ax,
        "imu_ay": ay,
        "imu_az": az,
        "range_t": rng.t if rng is not None else _NAN,
        "range_d": rng.distance if rng is not None else _NAN,
        "true_gyro_bias_x": bg[0],
        "true_gyro_bias_y": bg[1],
        "true_gyro_bias_z": bg[2],
        "true_acc_bias_x": ba[0],
        "true_acc_bias_y": ba[1],
        "true_acc_bias_z": ba[2],
    }
