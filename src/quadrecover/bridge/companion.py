"""The stack as a companion computer's process: it reads the flight controller's IMU and range
sensor over MAVLink and streams body-rate and thrust setpoints back (``quadrecover onboard
--mavlink URL``). Wire format: ``mavlink.py``.

Sequence (documented in the README, "Flying on hardware"):

1. heartbeats as an onboard controller (1 Hz, wall clock) from the start;
2. wait for the flight controller's heartbeat, then request its IMU message (``imu_message``:
   ``HIGHRES_IMU``, PX4's, or ``SCALED_IMU``, ArduPilot's) at 500 Hz and ``DISTANCE_SENSOR`` at
   200 Hz (``MAV_CMD_SET_MESSAGE_INTERVAL``, retried until acknowledged); the other IMU message,
   if it comes too, is ignored (one ``imu_message_ignored`` event);
3. answer every IMU sample with a setpoint (before launch: thrust 0 = armed idle, no rates);
4. only with ``arm=True``: after 25 answered samples (PX4 wants a setpoint stream before it
   accepts offboard), ``DO_SET_MODE`` offboard, then ``COMPONENT_ARM_DISARM`` 1; without it the
   vehicle is armed by its pilot. The companion never arms by itself otherwise.

Fail-safes: no IMU sample for ``silence_timeout`` (0.2 s) of wall time: the link is lost, an
event is logged (``link_lost``), nothing is commanded until samples come back (``link_back``;
the flight controller's own offboard fail-safe acts meanwhile). A kill
(``MAV_CMD_DO_FLIGHTTERMINATION`` 1 to this component): a forced disarm is sent and no setpoint
ever again (``killed``). A stage timeout (``stage_timeouts``, default ``STAGE_TIMEOUTS``:
stage 1 for more than 2 s or stage 2 for more than 5 s, on the IMU's clock): the vehicle is not
levelling or not stopping its fall and will not; ``stage_timeout`` is logged and it ends as a
kill does (forced disarm, no setpoint again: the one action that does not lean on the estimate
that has just failed). After either it keeps its heartbeat and log until it is stopped.
Ground-station commands (a flip, a move; ``mavlink.py``) addressed to this component are
queued and go to ``stack.command`` just before the next IMU or range sample, on that sample's
clock: the in-process loop's order. A flip is answered with ``COMMAND_ACK`` (accepted or
denied); a message that cannot be a command is refused with a ``command_rejected`` event
naming the field. After a kill each is refused at once (denied, ``command_rejected``).
Every message received and sent is written to a telemetry log
(``.tlog``: 8-byte big-endian µs time, then the MAVLink frame; MAVProxy/pymavlink read it).

Camera frames (``frames``, a ``frames.FrameReceiver``; the stack then has a vision front-end):
each goes to ``stack.update_image`` just before the first IMU or range sample stamped later
than the frame's ``t_sent_us`` (on arrival if one was already handled), the order of the
in-process loop. A transport problem is an event (``frame_error``) and never stops the loop.
"""

from __future__ import annotations

import math
import select
import struct
import sys
import time
from collections import deque
from pathlib import Path

import numpy as np

from ..messages import ImageFrame, ImuSample, RangeSample
from .mavlink import (
    ARRAY_SIZE,
    ATTITUDE_IGNORE,
    FLIP_COMMAND,
    FLU_FRD,
    IMU_MESSAGE_IDS,
    IMU_MESSAGES,
    NO_READING_QUALITY,
    PX4_CUSTOM_MAIN_MODE_OFFBOARD,
    SILENCE_TIMEOUT,
    TELEMETRY_NAME,
    command_of,
    imu_of,
    mav,
    telemetry_keys,
    time_ms,
    time_usec,
)

IMU_INTERVAL_US = 2000  # 500 Hz, the paper's IMU rate
RANGE_INTERVAL_US = 5000  # 200 Hz
SAMPLES_BEFORE_OFFBOARD = 25
FORCE_DISARM = 21196.0  # MAV_CMD_COMPONENT_ARM_DISARM param2: disarm even in flight
# s on the IMU's clock a recovery stage may last before the companion gives up (module doc):
# measured in process, stage 1 lasts at most 0.46 s and stage 2 at most 0.76 s (README)
STAGE_TIMEOUTS = {1: 2.0, 2: 5.0}


def parse_stage_timeouts(text: str) -> dict[int, float]:
    """``"1=2.0,2=5.0"`` -> {1: 2.0, 2: 5.0}: stages 1-5, seconds > 0; ValueError otherwise."""
    out: dict[int, float] = {}
    for part in text.split(","):
        stage, sep, seconds = part.strip().partition("=")
        try:
            k, v = int(stage), float(seconds)
        except ValueError:
            k, v = -1, math.nan
        if not sep or not 1 <= k <= 5 or not v > 0.0 or not math.isfinite(v) or k in out:
            raise ValueError(f"expected STAGE=SECONDS,... (stages 1-5 once each, seconds > 0), got {part!r}")
        out[k] = v
    return out


def _warm_up_estimator(vision) -> None:
    """Load the visual-inertial EKF's kernels before the link is up: a spare pipeline's filter
    started at rest from a pose 10 ms old, fed 0.4 s of IMU, range and VO poses 30 ms old (as
    frames arrive: fused in the past, re-propagated), and a point mapped to and from the VO
    frame (stage 5's lock). Without it the first fusion in flight loads a dozen kernels from
    numba's cache: 0.2 s in which the IMU samples wait."""
    from ..onboard.vision.frontend import VisualMeasurement

    ekf, level = vision.ekf, np.array([1.0, 0.0, 0.0, 0.0])

    def pose(t: float):
        return VisualMeasurement(t, np.array([0.0, 0.0, 1.0]), level, 100, 1.0)

    def imu(t: float):
        return ImuSample(t, np.zeros(3), np.array([0.0, 0.0, 9.81]))

    try:
        for k in range(1, 11):
            ekf.update_imu(imu(0.002 * k))
        ekf.initialize(0.02, level, 1.0, 0.0, pose(0.01))
        for k in range(11, 200):
            t = 0.002 * k
            ekf.update_imu(imu(t))
            if k % 5 == 0:
                ekf.update_range(RangeSample(t, 1.0))
            if k % 10 == 0:
                ekf.update_vision(pose(t - 0.03))  # a frame 30 ms old, as a camera delivers
        p_V = vision.to_vo((0.0, 0.0, 1.0))
        if p_V is not None:
            vision.from_vo(p_V)
    except Exception:  # a warm-up only: the run itself says what fails
        pass


class Companion:
    """One stack (``OnboardStack`` with ``stack.output: rates_thrust``) on one MAVLink
    connection. ``step()`` handles what arrived (at most ``wait`` s of blocking); ``run()``
    loops until ``idle_exit`` s without an IMU sample after the first, or Ctrl-C (after a kill
    or a stage timeout it commands nothing and only heartbeats and logs)."""

    def __init__(
        self,
        conn,
        stack,
        *,
        arm: bool = False,
        telemetry_every: int = 5,
        log_path: Path | None = None,
        silence_timeout: float = SILENCE_TIMEOUT,
        clock=time.monotonic,
        frames=None,
        imu_message: str = "HIGHRES_IMU",
        stage_timeouts: dict[int, float] | None = STAGE_TIMEOUTS,
    ):
        if stack.config.stack.output != "rates_thrust":
            raise ValueError("the companion needs a stack with stack.output: rates_thrust")
        if telemetry_every < 1:
            raise ValueError(f"telemetry_every must be >= 1, got {telemetry_every}")
        if imu_message not in IMU_MESSAGES:
            raise ValueError(f"imu_message must be one of {', '.join(IMU_MESSAGES)}, got {imu_message!r}")
        self.imu_message = imu_message
        self.stage_timeouts = dict(stage_timeouts or {})  # stage -> s; empty: none
        self._ignored_imu = False
        self.conn, self.stack, self.arm = conn, stack, arm
        self.telemetry_every, self.silence_timeout, self.clock = telemetry_every, silence_timeout, clock
        self.events: list[tuple[float, str, str]] = []  # the companion's own (wall time s, name, detail)
        self.vehicle: tuple[int, int] | None = None  # (system, component) of the flight controller
        self.armed = False
        self.killed = False
        self.lost = False
        self.n_imu = 0
        self._t_imu = 0.0  # s, the vehicle's time of the last IMU sample
        self.n_setpoints = 0
        self._acked: set[int] = set()
        self._requested_at = -math.inf
        self._mode_at = self._arm_at = -math.inf
        self._n_events_sent = 0
        self._statustext_id = 0
        self._last_heartbeat = -math.inf
        self._last_msg = self._last_imu = None
        self._keys = telemetry_keys(stack.config)
        self.frames = frames  # None, or a frames.FrameReceiver
        if frames is not None:
            frames.on_error = lambda line: self._event(self.clock(), "frame_error", line)
        self._pending: deque = deque()  # frames received, not yet fed (module doc)
        self._commands: deque = deque()  # ground-station commands received, not yet given (module doc)
        self._t_seen_us = -1  # µs, the newest IMU/range stamp handled
        self.n_frames = 0  # frames fed to the stack
        self._log = open(log_path, "wb") if log_path else None  # noqa: SIM115 (closed in close())
        if self._log is not None:
            conn.mav.set_send_callback(self._log_message)

    # ---- the loop ------------------------------------------------------------------------

    @staticmethod
    def warm_up(stack, vo: str = "none", binning: int | None = None) -> None:
        """Compile the stack's kernels before the link is up (numba compiles on the first call,
        which would otherwise stall the first setpoints): a sample through a spare stack's
        compiled tick and one through its steps one by one (with vision from stage 2, a flip);
        with ``vo`` its vision too, its visual-inertial filter (``_warm_up_estimator``) and a few textured
        frames straight into the spare's front-end (its detector and tracker; ``binning`` the
        camera's, as ``make_vision``'s)."""
        vision = None
        if vo != "none":
            from ..onboard.vision_pipeline import make_vision

            vision = make_vision(vo, binning)
        spare = type(stack)(stack.vehicle, stack.config, vision=vision)
        if vision is not None:
            vision.bind(spare.attitude, spare.height)
        spare.update_imu(ImuSample(0.002, np.zeros(3), np.array([0.0, 0.0, 9.81])))  # the compiled tick
        spare.compiled_tick = False  # and its steps one by one (with vision from stage 2, a flip)
        spare.update_imu(ImuSample(0.004, np.zeros(3), np.array([0.0, 0.0, 9.81])))
        spare.update_range(RangeSample(0.004, 1.0))
        if vision is not None:
            rng = np.random.default_rng(0)
            h, w = vision.frontend.config.calibration.image_shape
            texture = rng.integers(0, 256, (-(-h // 8), -(-w // 8))).astype(np.uint8)
            image = np.kron(texture, np.ones((8, 8), np.uint8))[:h, :w]  # blocks to track, the frame's size
            for k in range(3):
                try:
                    vision.update_image(ImageFrame(0.004 + 0.02 * k, np.roll(image, 2 * k, axis=1)), 1.0)
                except Exception:  # a warm-up only: the run itself says what fails
                    pass
            _warm_up_estimator(vision)

    def run(self, idle_exit: float | None = None) -> int:
        try:
            while True:
                self.step(0.05)
                if (
                    idle_exit is not None
                    and self._last_imu is not None
                    and self.clock() - self._last_imu > idle_exit
                ):  # the vehicle stopped streaming (a simulated throw ended)
                    break
        except KeyboardInterrupt:
            pass
        finally:
            self.close()
        return 0

    def step(self, wait: float) -> None:
        now = self.clock()
        if now - self._last_heartbeat >= 1.0:
            self.conn.mav.heartbeat_send(
                mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE
            )
            self._last_heartbeat = now
        self._sequence(now)
        if self.frames is None:
            msg = self.conn.recv_match(blocking=True, timeout=wait)
        else:
            msg = self._recv_with_frames(wait)
        now = self.clock()
        if self._last_imu is not None and not self.lost and now - self._last_imu > self.silence_timeout:
            self.lost = True
            self._event(now, "link_lost", f"no IMU sample for {now - self._last_imu:.3f} s: not commanding")
        if msg is None or msg.get_type() == "BAD_DATA":
            return
        self._last_msg = now
        self._log_message(msg)
        kind = msg.get_type()
        if kind == self.imu_message:
            self._imu(msg, now)
        elif kind in IMU_MESSAGES:
            if not self._ignored_imu:
                self._ignored_imu = True
                self._event(now, "imu_message_ignored", f"{kind} arrives; reading {self.imu_message} only")
        elif kind == "DISTANCE_SENSOR":
            self._range(msg)
        elif kind == "HEARTBEAT" and msg.get_srcComponent() == mav.MAV_COMP_ID_AUTOPILOT1:
            self.vehicle = (msg.get_srcSystem(), msg.get_srcComponent())
            self.armed = bool(msg.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
        elif kind == "COMMAND_ACK" and msg.result == mav.MAV_RESULT_ACCEPTED:
            self._acked.add(msg.command)
        elif kind == "COMMAND_LONG" and msg.target_component in (0, self.conn.mav.srcComponent):
            if msg.command == mav.MAV_CMD_DO_FLIGHTTERMINATION and msg.param1 >= 0.5:
                self.kill(now)
            elif msg.command == FLIP_COMMAND:
                self._take_command(msg)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED" and msg.target_component in (
            0,
            self.conn.mav.srcComponent,
        ):
            self._take_command(msg)

    def kill(self, now: float, name: str = "killed", why: str = "flight termination") -> None:
        """Stop for good: a forced disarm to the flight controller, no setpoint from now on;
        the event ``name`` says ``why``."""
        if self.killed:
            return
        self.killed = True
        self._event(now, name, f"{why}: forced disarm sent, setpoints stopped")
        if self.vehicle is not None:
            s, c = self.vehicle
            self.conn.mav.command_long_send(
                s, c, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0.0, FORCE_DISARM, 0, 0, 0, 0, 0
            )

    def close(self) -> None:
        if self.frames is not None:
            self.frames.close()
        if self._log is not None:
            self._log.close()
            self._log = None

    # ---- what arrives ----------------------------------------------------------------------

    def _imu(self, msg, now: float) -> None:
        if self.lost:
            self.lost = False
            self._event(now, "link_back", "IMU samples again: commanding")
        self._last_imu = now
        if self.killed:
            return
        t_us, gyro, acc = imu_of(msg)
        self._sensor_stamp(t_us)
        t = self._t_imu = t_us * 1e-6
        self._give_commands(t)
        out = self.stack.update_imu(ImuSample(t, gyro * FLU_FRD, acc * FLU_FRD))
        self.n_imu += 1
        self._send_events()
        if self._stage_timed_out(t, now):
            return
        if self.n_imu % self.telemetry_every == 0:
            tel = self.stack.telemetry()
            data = [float(tel.get(k, math.nan)) for k in self._keys]
            for i in range(0, len(data), ARRAY_SIZE):
                part = data[i : i + ARRAY_SIZE]
                part += [0.0] * (ARRAY_SIZE - len(part))
                self.conn.mav.debug_float_array_send(
                    time_usec(t), TELEMETRY_NAME.encode(), i // ARRAY_SIZE, part
                )
        w = out.omega_B * FLU_FRD
        s, c = self.vehicle or (1, 1)
        self.conn.mav.set_attitude_target_send(
            time_ms(t),
            s,
            c,
            ATTITUDE_IGNORE,
            [1.0, 0.0, 0.0, 0.0],
            float(w[0]),
            float(w[1]),
            float(w[2]),
            float(out.thrust),
        )
        self.n_setpoints += 1

    def _stage_timed_out(self, t: float, now: float) -> bool:
        """After the sample at ``t`` (IMU clock): has the stack stayed in a timed stage too
        long? Then it stops as a kill does (module doc) and True."""
        sup = self.stack.supervisor
        stage = sup.stage_index
        limit = self.stage_timeouts.get(stage)
        if limit is None or t - sup.t_entry <= limit:
            return False
        self.kill(now, "stage_timeout", f"stage {stage} for {t - sup.t_entry:.3f} s > {limit:g} s")
        return True

    def _range(self, msg) -> None:
        if self.killed:
            return
        self._sensor_stamp(msg.time_boot_ms * 1000)
        self._give_commands(msg.time_boot_ms * 1e-3)
        bad = msg.signal_quality == NO_READING_QUALITY or msg.current_distance > msg.max_distance
        d = math.nan if bad else msg.current_distance / 100.0
        self.stack.update_range(RangeSample(msg.time_boot_ms * 1e-3, d))

    def _take_command(self, msg) -> None:
        """Queue a ground-station command for the next sample; after a kill, refuse it now."""
        if self.killed:
            self._event(self.clock(), "command_rejected", "killed: no command is taken")
            self._answer(msg, False)
        else:
            self._commands.append(msg)

    def _give_commands(self, t: float) -> None:
        """The queued ground-station commands to the stack at ``t`` s (module doc)."""
        while self._commands:
            msg = self._commands.popleft()
            cmd, why = command_of(msg, t)
            if cmd is None:
                ok = False
                self._event(self.clock(), "command_rejected", why)
            else:
                ok = self.stack.command(cmd)
            self._answer(msg, ok)

    def _answer(self, msg, ok: bool) -> None:
        """A flip's COMMAND_ACK to its sender (a move has none in MAVLink)."""
        if msg.get_type() == "COMMAND_LONG":
            result = mav.MAV_RESULT_ACCEPTED if ok else mav.MAV_RESULT_DENIED
            self.conn.mav.command_ack_send(
                msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
            )

    # ---- camera frames ----------------------------------------------------------------------

    def _recv_with_frames(self, wait: float):
        """The next MAVLink message (or None), waiting up to ``wait`` s on the link and the
        frame transport at once; frames that arrived meanwhile are read and acknowledged."""
        msg = self.conn.recv_match(blocking=False)
        if msg is not None:
            return msg
        fds = [self.conn.fd] if getattr(self.conn, "fd", None) is not None else []
        if self.frames.connect():
            fds.append(self.frames.fileno())
        if fds:
            try:
                select.select(fds, [], [], wait)
            except (OSError, ValueError):
                pass
        else:
            time.sleep(min(wait, 0.002))
        self._take_frames()
        return self.conn.recv_match(blocking=False)

    def _take_frames(self) -> None:
        for f in self.frames.poll():
            self._pending.append(f)
        self._feed_frames(self._t_seen_us)

    def _sensor_stamp(self, t_us: int) -> None:
        """Before an IMU or range sample stamped ``t_us``: the frames sent before it."""
        if self.frames is not None:
            self._take_frames()
            self._feed_frames(t_us)
            self._t_seen_us = max(self._t_seen_us, t_us)

    def _feed_frames(self, t_us: int) -> None:
        """Feed, in order, the pending frames sent before a sensor stamp ``t_us`` (module doc)."""
        while self._pending and self._pending[0].t_sent_us < t_us:
            f = self._pending.popleft()
            if self.killed:
                continue
            self.stack.update_image(ImageFrame(f.t_capture_us * 1e-6, f.image))
            self.n_frames += 1

    # ---- what it sends ---------------------------------------------------------------------

    def _sequence(self, now: float) -> None:
        """Steps 2 and 4 of the module doc, each retried every second until acknowledged."""
        if self.vehicle is None or self.killed:
            return
        s, c = self.vehicle
        need = [
            (IMU_MESSAGE_IDS[self.imu_message], IMU_INTERVAL_US),
            (mav.MAVLINK_MSG_ID_DISTANCE_SENSOR, RANGE_INTERVAL_US),
        ]
        if mav.MAV_CMD_SET_MESSAGE_INTERVAL not in self._acked and now - self._requested_at >= 1.0:
            for msg_id, us in need:
                self.conn.mav.command_long_send(
                    s, c, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, us, 0, 0, 0, 0, 0
                )
            self._requested_at = now
        if not self.arm or self.n_setpoints < SAMPLES_BEFORE_OFFBOARD:
            return
        if mav.MAV_CMD_DO_SET_MODE not in self._acked:
            if now - self._mode_at >= 1.0:
                mode = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                self.conn.mav.command_long_send(
                    s, c, mav.MAV_CMD_DO_SET_MODE, 0, mode, PX4_CUSTOM_MAIN_MODE_OFFBOARD, 0, 0, 0, 0, 0
                )
                self._mode_at = now
        elif mav.MAV_CMD_COMPONENT_ARM_DISARM not in self._acked and now - self._arm_at >= 1.0:
            self.conn.mav.command_long_send(s, c, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1.0, 0, 0, 0, 0, 0, 0)
            self._arm_at = now

    def _send_events(self) -> None:
        """The stack's new events as STATUSTEXT "t name: detail", chunked (MAVLink 2) past 50 chars."""
        events = self.stack.events
        for t, name, detail in events[self._n_events_sent :]:
            self._statustext(f"{t:.6f} {name}: {detail}")
        self._n_events_sent = len(events)

    def _statustext(self, text: str) -> None:
        self._statustext_id = self._statustext_id % 65535 + 1
        data = text.encode()[: 50 * 20]
        chunks = [data[i : i + 50] for i in range(0, len(data), 50)] or [b""]
        if len(chunks[-1]) == 50:
            chunks.append(b"")  # a full last chunk: an empty one ends the text
        for seq, chunk in enumerate(chunks):
            self.conn.mav.statustext_send(mav.MAV_SEVERITY_INFO, chunk, self._statustext_id, seq)

    def _event(self, now: float, name: str, detail: str) -> None:
        """The companion's own event: logged with the last IMU sample's time (the vehicle's clock)."""
        self.events.append((now, name, detail))
        if name == "frame_error":
            print(f"onboard: {detail}", file=sys.stderr, flush=True)
        self._statustext(f"{self._t_imu:.6f} {name}: {detail}")

    def _log_message(self, msg) -> None:
        """One received or sent message into the .tlog (8-byte big-endian µs, then the frame)."""
        if self._log is not None:
            self._log.write(struct.pack(">Q", int(time.time() * 1e6)) + msg.get_msgbuf())
