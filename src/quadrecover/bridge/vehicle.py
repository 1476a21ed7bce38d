"""The simulated world as a MAVLink vehicle (``quadrecover world --mavlink URL``): what a
PX4-like flight controller shows a companion computer, for ``sim.run_throw``.

``RemoteStack`` stands in for the on-board stack in ``run_throw``: each IMU sample the world
gives it goes out as ``HIGHRES_IMU`` (``imu_message``; or ``SCALED_IMU``, as ArduPilot streams
it: integer mG, mrad/s and ms), each range sample as ``DISTANCE_SENSOR``; the companion's
``SET_ATTITUDE_TARGET`` comes back as the ``RatesThrustCommand`` the world's autopilot model
(``world/autopilot.py``) flies, its ``DEBUG_FLOAT_ARRAY`` as the telemetry the judgement reads
and its ``STATUSTEXT`` as the event log. The vehicle side also sends heartbeats (quadrotor,
PX4; the armed flag) and ``ATTITUDE`` at 50 Hz from its own estimate (``mavlink.py``), and
acknowledges ``SET_MESSAGE_INTERVAL``, ``DO_SET_MODE`` and
``COMPONENT_ARM_DISARM``: setpoints act only while armed in offboard mode (else armed idle).
A ground station's commands of the run (a flip, a move over a patch: ``command``) it forwards
to the companion as a flight controller routes them (``mavlink.send_command``).

Lock-step (``lockstep=True``, as PX4's simulator lock-step): after each IMU sample the world
waits for the setpoint that answers it (``time_boot_ms`` = the sample's), so a run is
deterministic; a companion silent for ``timeout`` s of wall time leaves the last setpoint. A
companion that disarms the vehicle after arming it (a kill, a stage timeout) sends no setpoint
again: from then on the world no longer waits (disarmed: rotors idle).
Real time: the world runs at the wall clock's pace and flies the latest setpoint that has
arrived; ``latencies`` collects, per answered sample, the wall time from sending it to the
answer (s), however late it comes (a sample still unanswered after ``ANSWER_HORIZON`` s is
forgotten); ``n_samples`` counts the samples sent.

Camera frames (vision runs): ``update_image`` sends each frame the world delivers over the
frame transport (``frames.py``, loopback TCP), stamped with its mid-exposure time and the
newest IMU/range stamp sent before it; in lock-step it waits for the companion's ack, so the
frame is there before the next sample (a reproducible order).

``log_path``: the vehicle's own ``.tlog`` of the wire (both ways, the companion's format), for
a companion started by hand.
"""

from __future__ import annotations

import contextlib
import math
import socket
import struct
import subprocess
import sys
import time

import numpy as np

from ..messages import RatesThrustCommand
from .mavlink import (
    ARRAY_SIZE,
    ATTITUDE_RATE_HZ,
    FLU_FRD,
    NO_READING_QUALITY,
    PX4_CUSTOM_MAIN_MODE_OFFBOARD,
    RANGE_ORIENTATION_DOWN,
    TELEMETRY_NAME,
    mav,
    send_attitude,
    send_command,
    send_imu,
    telemetry_keys,
    time_ms,
)

_IDLE = RatesThrustCommand(0.0, np.zeros(3), 0.0)
ANSWER_HORIZON = 1.0  # s of wall time a real-time sample waits for its setpoint's latency to count


class RemoteStack:
    """The stack's interface for ``run_throw`` (update_imu, update_range, telemetry, events),
    answered by a companion over MAVLink (module doc). ``config`` is the companion's
    configuration (the same ``--set``), so that the run knows it flies rates and thrust."""

    flies_compiled = False

    def __init__(
        self,
        conn,
        config,
        *,
        lockstep=True,
        timeout=10.0,
        clock=time.monotonic,
        alive=None,
        frames=None,
        exposure=None,
        imu_message="HIGHRES_IMU",
        log_path=None,
    ):
        self.conn, self.config, self.clock = conn, config, clock
        self.imu_message = imu_message  # bridge.mavlink.IMU_MESSAGES
        self._log = open(log_path, "wb") if log_path else None  # noqa: SIM115 (closed in close())
        if self._log is not None:
            conn.mav.set_send_callback(self._log_message)
        self.frames, self.exposure = frames, exposure  # a frames.FrameSender or None; s or None
        self._t_sent_us = -1  # µs, the newest IMU/range stamp sent (frames.py's t_sent_us)
        self.lockstep, self.timeout = lockstep, timeout  # s of wall time for one setpoint
        self.alive = alive  # None, or a callable: False once the companion's process has ended
        self._silent = False  # lock-step: the companion missed its deadline; no waiting until it speaks
        self.events: list[tuple[float, str, str]] = []
        self.armed = self.offboard = False
        self.disarmed = False  # disarmed by the companion after it armed (module doc)
        self.latencies: list[float] = []
        self.n_samples = 0
        self.n_timeouts = 0
        self._keys = telemetry_keys(config)
        self._tel = {k: math.nan for k in self._keys} | {"stage": 0.0}  # idle until it says otherwise
        self._sp = _IDLE
        self._sent: dict[int, float] = {}  # time_boot_ms of an IMU sample -> wall time sent
        self._text: dict[int, list[bytes]] = {}  # STATUSTEXT chunks by id
        self._last_heartbeat = -math.inf
        self._t0_wall: float | None = None
        self._n_frame_events = 0
        self._companion = (1, mav.MAV_COMP_ID_ONBOARD_COMPUTER)  # (system, component), from its heartbeat
        # the autopilot's own attitude estimate for ATTITUDE (an autopilot streams its EKF's):
        # the paper's estimator (22)-(26) on the IMU samples this vehicle sends, never the truth
        from ..onboard.estimation.attitude import AttitudeEstimator
        from ..onboard.estimation.params import load_estimation_params

        self._attitude = AttitudeEstimator(load_estimation_params().attitude)
        self._t_attitude = -math.inf

    def wait_for_companion(self, timeout: float = 20.0) -> None:
        """Block until the companion's heartbeat arrives (a udpin vehicle learns its address
        from it), then answer with the vehicle's; TimeoutError after ``timeout`` s."""
        deadline = self.clock() + timeout
        while self.clock() < deadline:
            msg = self._recv(0.1)
            if (
                msg is not None
                and msg.get_type() == "HEARTBEAT"
                and msg.type == mav.MAV_TYPE_ONBOARD_CONTROLLER
            ):
                self._companion = (msg.get_srcSystem(), msg.get_srcComponent())
                self._heartbeat(force=True)
                return
            if msg is not None:
                self._handle(msg, None)
        raise TimeoutError(f"no companion heartbeat within {timeout:g} s")

    # ---- the stack's interface -----------------------------------------------------------

    def update_imu(self, sample) -> RatesThrustCommand:
        now = self.clock()
        if self._t0_wall is None:
            self._t0_wall = now - sample.t
        if not self.lockstep:  # at the wall clock's pace, reading what arrives meanwhile (on time)
            while (lag := self._t0_wall + sample.t - self.clock()) > 0.0:
                self._handle(self._recv(lag), None)
        self._heartbeat()
        if self.frames is not None:
            self.frames.flush()  # the rest of a frame the socket did not take at once (real time)
        g, a = np.asarray(sample.gyro_B) * FLU_FRD, np.asarray(sample.acc_B) * FLU_FRD
        ms = time_ms(sample.t)
        self._sent[ms] = self.clock()
        self.n_samples += 1
        t_us = send_imu(self.conn, self.imu_message, sample.t, g, a)
        self._t_sent_us = max(self._t_sent_us, t_us)  # as the wire carries it
        self._attitude.update_imu(sample)
        if sample.t >= self._t_attitude + 1.0 / ATTITUDE_RATE_HZ - 1e-9 and self._attitude.initialized:
            self._t_attitude = sample.t
            send_attitude(self.conn, sample.t, self._attitude.q_WB, self._attitude.omega_B)
        if self.alive is not None and not self.alive():
            raise RuntimeError("the companion process has ended")
        if self.lockstep and not self._silent and not self.disarmed:
            deadline = self.clock() + self.timeout
            while not self._handle(self._recv(0.05), ms):
                if self.disarmed:  # in flight, by the companion: no setpoint will come
                    break
                if self.alive is not None and not self.alive():
                    raise RuntimeError("the companion process has ended")
                if self.clock() > deadline:
                    self.n_timeouts += 1
                    self._silent = True
                    self.events.append(
                        (sample.t, "companion_timeout", f"no setpoint within {self.timeout:.1f} s")
                    )
                    break
        else:
            while self._handle(self._recv(None), None) is not None:
                pass
        if self.lockstep:
            self._sent.pop(ms, None)
        else:  # a late answer still counts its latency: forget only samples older than the horizon
            cutoff = self.clock() - ANSWER_HORIZON
            while self._sent and next(iter(self._sent.values())) < cutoff:
                del self._sent[next(iter(self._sent))]
        if not (self.armed and self.offboard):
            return RatesThrustCommand(sample.t, np.zeros(3), 0.0)
        return RatesThrustCommand(sample.t, self._sp.omega_B, self._sp.thrust)

    def update_range(self, sample) -> None:
        d = sample.distance
        ok = d == d and 0.0 <= d * 100.0 < 65535.0
        self._t_sent_us = max(self._t_sent_us, time_ms(sample.t) * 1000)  # as the wire carries it
        self.conn.mav.distance_sensor_send(
            time_ms(sample.t),
            20,
            1400,
            round(d * 100.0) if ok else 65535,
            mav.MAV_DISTANCE_SENSOR_LASER,
            0,
            RANGE_ORIENTATION_DOWN,
            255,
            0.0,
            0.0,
            [1.0, 0.0, 0.0, 0.0],
            100 if ok else NO_READING_QUALITY,
        )

    def update_image(self, frame) -> None:
        if self.frames is None:
            raise RuntimeError("no frame transport: camera frames need remote_stack(vo=...)")
        self.frames.send(
            frame.image,
            frame.t,
            t_sent=self._t_sent_us * 1e-6 if self._t_sent_us >= 0 else None,
            exposure=self.exposure,
            wait_ack=self.lockstep,
        )
        for ev in self.frames.events[self._n_frame_events :]:
            self.events.append(ev)
        self._n_frame_events = len(self.frames.events)

    def command(self, cmd) -> bool:
        """A ground station's ``FlipCommand`` or ``MoveCommand``, forwarded to the companion
        (``mavlink.send_command``) before the next sample: True once sent. The stack's answer
        (flip_start, move, command_rejected) comes back as its event; a flip's COMMAND_ACK is
        in the wire log."""
        send_command(self.conn, self._companion, cmd)
        return True

    def telemetry(self) -> dict[str, float]:
        return dict(self._tel)

    def close(self) -> None:
        if self._log is not None:
            self._log.close()
            self._log = None

    # ---- what arrives --------------------------------------------------------------------

    def _recv(self, timeout: float | None):
        """The next message (``timeout`` None: do not wait), logged."""
        if timeout is None:
            msg = self.conn.recv_match(blocking=False)
        else:
            msg = self.conn.recv_match(blocking=True, timeout=timeout)
        if msg is not None and msg.get_type() != "BAD_DATA":
            self._log_message(msg)
        return msg

    def _log_message(self, msg) -> None:
        """One received or sent message into the .tlog (8-byte big-endian µs, then the frame)."""
        if self._log is not None:
            self._log.write(struct.pack(">Q", int(time.time() * 1e6)) + msg.get_msgbuf())

    def _handle(self, msg, waiting_ms: int | None):
        """Handle one message; True when it is the setpoint answering ``waiting_ms``, None when
        there was none, else False."""
        if msg is None:
            return None
        self._silent = False  # it speaks again: lock-step waits for it again
        kind = msg.get_type()
        if kind == "SET_ATTITUDE_TARGET":
            w = np.array([msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate]) * FLU_FRD
            self._sp = RatesThrustCommand(msg.time_boot_ms * 1e-3, w, float(msg.thrust))
            sent = self._sent.pop(msg.time_boot_ms, None)
            if sent is not None:
                self.latencies.append(self.clock() - sent)
            return msg.time_boot_ms == waiting_ms
        if kind == "DEBUG_FLOAT_ARRAY" and msg.name == TELEMETRY_NAME:
            keys = self._keys[msg.array_id * ARRAY_SIZE : (msg.array_id + 1) * ARRAY_SIZE]
            self._tel.update(zip(keys, (float(x) for x in msg.data)))
        elif kind == "STATUSTEXT":
            self._statustext(msg)
        elif kind == "COMMAND_LONG":
            self._command(msg)
        return False

    def _statustext(self, msg) -> None:
        text = msg.text.encode() if isinstance(msg.text, str) else bytes(msg.text)
        parts = self._text.setdefault(msg.id, [])
        parts.append(text.rstrip(b"\0"))
        if len(text.rstrip(b"\0")) == 50 and msg.id != 0:
            return  # more chunks follow
        line = b"".join(self._text.pop(msg.id)).decode(errors="replace")
        stamp, _, rest = line.partition(" ")
        name, _, detail = rest.partition(": ")
        try:
            t = float(stamp)
        except ValueError:
            t = math.nan
        self.events.append((t, name, detail))

    def _command(self, msg) -> None:
        c = msg.command
        ok = mav.MAV_RESULT_ACCEPTED
        if c == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            was_armed, self.armed = self.armed, msg.param1 >= 0.5
            self.disarmed = not self.armed and (self.disarmed or was_armed)
        elif c == mav.MAV_CMD_DO_SET_MODE:
            self.offboard = int(msg.param2) == PX4_CUSTOM_MAIN_MODE_OFFBOARD
        elif c != mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            ok = mav.MAV_RESULT_UNSUPPORTED
        self.conn.mav.command_ack_send(c, ok)
        self._heartbeat(force=True)

    def _heartbeat(self, force: bool = False) -> None:
        now = self.clock()
        if force or now - self._last_heartbeat >= 1.0:
            base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
                mav.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0
            )
            self.conn.mav.heartbeat_send(
                mav.MAV_TYPE_QUADROTOR,
                mav.MAV_AUTOPILOT_PX4,
                base,
                6 << 16 if self.offboard else 0,
                mav.MAV_STATE_ACTIVE,
            )
            self._last_heartbeat = now


@contextlib.contextmanager
def remote_stack(
    overrides: dict,
    *,
    url: str | None = None,
    lockstep: bool = True,
    arm: bool = True,
    log_path=None,
    vo: str = "none",
    frames_url: str | None = None,
    exposure: float | None = None,
    imu_message: str = "HIGHRES_IMU",
    connect_timeout: float = 180.0,
    binning: int | None = None,
):
    """A ``RemoteStack`` connected to a companion: with ``url`` (``udpin:...``) one started by
    hand (the vehicle writes the wire log to ``log_path`` itself; ``connect_timeout`` s for
    its first heartbeat); else a free port on 127.0.0.1 and ``quadrecover onboard`` started for
    it (``--set`` ``overrides``, ``--arm``, ``--imu-message imu_message``, its wire log to
    ``log_path``), stopped on exit (at most 10 s). The vehicle streams ``imu_message``. In
    lock-step a pause of the simulation (a kernel compiling) is no link loss: its silence
    timeout is 60 s then. The stack's configuration is the companion's: ``overrides`` with
    ``stack.output: rates_thrust``. With ``vo`` other than "none" the vehicle also listens for
    the companion on the frame transport (``frames_url`` tcp://127.0.0.1:PORT, default a free
    port; the started companion gets ``--vo vo --frames URL``, and ``--binning`` if given) and
    sends it the camera frames
    (``exposure`` s in their header); a lock-step setpoint may then wait up to 120 s (vision
    kernels compile on the first frame)."""
    from ..onboard.stack import OnboardConfig
    from .frames import FrameSender, parse_url
    from .mavlink import connect

    overrides = {**overrides, "stack.output": "rates_thrust"}
    config = OnboardConfig.load(overrides=overrides)
    sender = None
    if vo != "none":
        sender = FrameSender(parse_url(frames_url)[1] if frames_url else 0)
    cmd = None
    if url is None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        url = f"udpin:127.0.0.1:{port}"
        cmd = [
            sys.executable,
            "-m",
            "quadrecover.cli.main",
            "onboard",
            "--mavlink",
            f"udpout:127.0.0.1:{port}",
        ]
        # idle exit: a safety net only (it is stopped at the end); the world may pause for
        # a minute when it compiles a kernel on its first call
        cmd += ["--telemetry-every", "1", "--idle-exit", "300"] + (["--arm"] if arm else [])
        cmd += ["--imu-message", imu_message]
        cmd += ["--silence-timeout", "60" if lockstep else "0.2"] + (
            ["--log", str(log_path)] if log_path else []
        )
        if sender is not None:
            cmd += ["--vo", vo, "--frames", sender.url]
            cmd += ["--binning", str(binning)] if binning is not None else []
        cmd += ["--set", *(f"{k}={v}" for k, v in overrides.items())]
    conn = connect(url, mav.MAV_COMP_ID_AUTOPILOT1)
    proc = subprocess.Popen(cmd) if cmd is not None else None
    remote = None
    try:
        alive = (lambda: proc.poll() is None) if proc is not None else None
        timeout = 120.0 if sender is not None and lockstep else 10.0
        remote = RemoteStack(
            conn,
            config,
            lockstep=lockstep,
            timeout=timeout,
            alive=alive,
            frames=sender,
            exposure=exposure,
            imu_message=imu_message,
            log_path=log_path if cmd is None else None,
        )
        remote.wait_for_companion(connect_timeout)  # its first start compiles kernels: minutes if busy
        if sender is not None and not sender.accept(60.0):
            raise TimeoutError(f"no companion on the frame transport {sender.url} within 60 s")
        yield remote
    finally:
        if remote is not None:
            remote.close()
        conn.close()
        if sender is not None:
            sender.close()
        if proc is not None:
            proc.terminate()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
