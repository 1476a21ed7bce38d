"""The wire between companion and flight controller: MAVLink 2 (``pymavlink``, common dialect).

Flight controller → companion: ``HEARTBEAT`` (quadrotor; armed flag, custom mode),
``HIGHRES_IMU`` (``time_usec`` µs, accelerometer m/s² and gyro rad/s in body FRD, at the IMU
rate; PX4) or, as ArduPilot streams it, ``SCALED_IMU`` (``time_boot_ms`` ms, accelerometer
integer mG (1 mG = 9.80665e-3 m/s²) and gyro integer mrad/s, body FRD; ``IMU_MESSAGES``: one of
the two per link, chosen by the companion), ``DISTANCE_SENSOR`` (``time_boot_ms``, ``current_distance`` cm, downward
(``orientation`` 25), ``signal_quality`` 1 = no reading), ``COMMAND_ACK``, and ``ATTITUDE``
at 50 Hz (``time_boot_ms``; roll, pitch, yaw rad of the FRD body in NED; body rates rad/s FRD):
the vehicle's own estimate, which a flight controller streams from its estimator; the
simulated vehicle runs the paper's attitude estimator (22)-(26) on the IMU samples it sends
(heading from where it started), never the truth. The companion logs it and does not use it.

Companion → flight controller: ``HEARTBEAT`` (onboard controller), ``COMMAND_LONG``
(``SET_MESSAGE_INTERVAL``, ``DO_SET_MODE``, ``COMPONENT_ARM_DISARM``), per IMU sample
``SET_ATTITUDE_TARGET`` (attitude ignored; body rates rad/s FRD; thrust normalised [0, 1];
``time_boot_ms`` = the IMU sample's time, so a lock-step vehicle knows which sample it
answers), and, for the simulation's judgement and logs only, ``DEBUG_FLOAT_ARRAY`` "qr_tel"
(``telemetry_keys``, in as many messages as it takes) before it and ``STATUSTEXT`` "t name: detail" per stack event.

Ground station → companion, forwarded by the flight controller (as PX4 and ArduPilot route a
ground station's messages to the components on their other links; ``send_command``,
``command_of``): a flip is ``COMMAND_LONG`` ``MAV_CMD_USER_1`` (``FLIP_COMMAND``; param1 the
axis, 0 roll or 1 pitch; param2 the direction, +1 or −1), the project's own command (MAVLink
leaves USER_1 to USER_5 to the system's integrator), answered with ``COMMAND_ACK``; a move is
``SET_POSITION_TARGET_LOCAL_NED`` in ``MAV_FRAME_BODY_OFFSET_NED`` (ArduPilot's meaning: x
forward and y right of the vehicle in its heading, m; here of the locked position in the
locked heading), z 0, everything but the position ignored. Either takes effect at the next
sensor sample the companion reads, on that sample's clock, and the stack's answer
(``flip_start``, ``move``, ``command_rejected``) comes back as its event.

The project's body axes are FLU and the world's z is up; MAVLink's are FRD and NED: a vector
(x, y, z) is (x, −y, −z) on the wire, both ways (a rotation by π about x).
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink is imported: MAVLink 2 framing

import numpy as np  # noqa: E402
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mav  # noqa: E402

FLU_FRD = np.array([1.0, -1.0, -1.0])  # (x, y, z) FLU ↔ FRD, both ways
NO_READING_QUALITY = 1  # DISTANCE_SENSOR signal_quality: 1 = invalid (MAVLink), 0 = unknown
RANGE_ORIENTATION_DOWN = mav.MAV_SENSOR_ROTATION_PITCH_270  # 25
ATTITUDE_IGNORE = mav.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
PX4_CUSTOM_MAIN_MODE_OFFBOARD = 6  # PX4's custom main mode number of OFFBOARD (px4_custom_mode.h)
TELEMETRY_NAME = "qr_tel"
ARRAY_SIZE = 58  # floats in one DEBUG_FLOAT_ARRAY


def telemetry_keys(config) -> tuple[str, ...]:
    """The stack's telemetry keys (``OnboardStack.telemetry``, SI units, body FLU / world z
    up) in the order the DEBUG_FLOAT_ARRAY messages "qr_tel" carry them, ``ARRAY_SIZE`` per
    message (``array_id`` 0, 1, ...): both ends derive it from the same configuration."""
    from ..onboard.stack import OnboardStack
    from ..vehicle import load_vehicle

    return tuple(OnboardStack(load_vehicle(), config).telemetry())


G0 = 9.80665  # m/s² per g: SCALED_IMU's mG (the MAVLink common set; ArduPilot's GRAVITY_MSS)
INT16 = (-32768, 32767)
# the IMU messages a companion can read (RAW_IMU is not: its raw counts need the sensor's
# scale, which the message does not carry)
IMU_MESSAGES = ("HIGHRES_IMU", "SCALED_IMU")
IMU_MESSAGE_IDS = {"HIGHRES_IMU": mav.MAVLINK_MSG_ID_HIGHRES_IMU, "SCALED_IMU": mav.MAVLINK_MSG_ID_SCALED_IMU}


def imu_of(msg) -> tuple[int, np.ndarray, np.ndarray]:
    """(time µs, gyro rad/s, specific force m/s²) of a ``HIGHRES_IMU`` or ``SCALED_IMU``
    message, body FRD as on the wire (SCALED_IMU: ``time_boot_ms`` × 1000, mrad/s, mG)."""
    if msg.get_type() == "HIGHRES_IMU":
        gyro = np.array([msg.xgyro, msg.ygyro, msg.zgyro], dtype=float)
        return int(msg.time_usec), gyro, np.array([msg.xacc, msg.yacc, msg.zacc], dtype=float)
    gyro = np.array([msg.xgyro, msg.ygyro, msg.zgyro], dtype=float) * 1e-3
    acc = np.array([msg.xacc, msg.yacc, msg.zacc], dtype=float) * (G0 * 1e-3)
    return int(msg.time_boot_ms) * 1000, gyro, acc


def send_imu(conn, kind: str, t: float, gyro_frd, acc_frd) -> int:
    """One IMU sample at ``t`` s (gyro rad/s, specific force m/s², body FRD) as ``kind``
    (``IMU_MESSAGES``); returns its time stamp as the wire carries it (µs). SCALED_IMU rounds
    to integer mG and mrad/s (clipped to int16: ±32 g, ±32.767 rad/s) and to whole ms."""
    g, a = (float(v) for v in gyro_frd), (float(v) for v in acc_frd)
    if kind == "HIGHRES_IMU":
        conn.mav.highres_imu_send(time_usec(t), *a, *g, 0, 0, 0, 0, 0, 0, 0, 0b111111, 0)
        return time_usec(t)
    if kind != "SCALED_IMU":
        raise ValueError(f"IMU message must be one of {', '.join(IMU_MESSAGES)}, got {kind!r}")

    def q(v: float, unit: float) -> int:
        return int(min(max(round(v / unit), INT16[0]), INT16[1]))  # a NaN raises: the world sends none

    ms = time_ms(t)
    conn.mav.scaled_imu_send(ms, *(q(v, G0 * 1e-3) for v in a), *(q(v, 1e-3) for v in g), 0, 0, 0)
    return ms * 1000


ATTITUDE_RATE_HZ = 50.0  # Hz, the vehicle's ATTITUDE stream (PX4's default on a companion link: 50-100 Hz)


def frd_ned_rotation(q_WB):
    """The body attitude in MAVLink's frames: scipy Rotation of FRD body → NED world, from
    q_WB [w, x, y, z] (FLU body → the world's z-up frame). Both flips are a rotation by π about
    x (module doc), so R_NED_FRD = R_x(π) R_WB R_x(π)."""
    from scipy.spatial.transform import Rotation

    w, x, y, z = (float(v) for v in q_WB)
    flip = Rotation.from_rotvec([np.pi, 0.0, 0.0])
    return flip * Rotation.from_quat([x, y, z, w]) * flip


def send_attitude(conn, t: float, q_WB, omega_B) -> None:
    """``ATTITUDE`` at ``t`` s: roll, pitch, yaw (rad, FRD body in NED; ZYX Euler angles) of
    ``q_WB`` and the body rates (rad/s, FRD) of ``omega_B`` (FLU)."""
    yaw, pitch, roll = frd_ned_rotation(q_WB).as_euler("ZYX")
    p, q, r = (float(v) for v in np.asarray(omega_B, float) * FLU_FRD)
    conn.mav.attitude_send(time_ms(t), float(roll), float(pitch), float(yaw), p, q, r)


FLIP_COMMAND = mav.MAV_CMD_USER_1  # the project's flip (module doc)
FLIP_AXIS_CODES = ("roll", "pitch")  # param1 0, 1
MOVE_FRAME = mav.MAV_FRAME_BODY_OFFSET_NED
# SET_POSITION_TARGET_LOCAL_NED's type_mask of a move: the position only
MOVE_TYPE_MASK = (
    mav.POSITION_TARGET_TYPEMASK_VX_IGNORE
    | mav.POSITION_TARGET_TYPEMASK_VY_IGNORE
    | mav.POSITION_TARGET_TYPEMASK_VZ_IGNORE
    | mav.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | mav.POSITION_TARGET_TYPEMASK_AY_IGNORE
    | mav.POSITION_TARGET_TYPEMASK_AZ_IGNORE
    | mav.POSITION_TARGET_TYPEMASK_YAW_IGNORE
    | mav.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
)


def send_command(conn, target: tuple[int, int], cmd) -> None:
    """A ground-station command (``messages.FlipCommand`` or ``MoveCommand``) to the
    companion at ``target`` (system, component), as the wire carries it (module doc)."""
    from ..messages import FlipCommand, MoveCommand

    s, c = target
    if isinstance(cmd, FlipCommand):
        axis = float(FLIP_AXIS_CODES.index(cmd.axis))
        conn.mav.command_long_send(s, c, FLIP_COMMAND, 0, axis, float(cmd.direction), 0, 0, 0, 0, 0)
    elif isinstance(cmd, MoveCommand):
        conn.mav.set_position_target_local_ned_send(
            time_ms(cmd.t),
            s,
            c,
            MOVE_FRAME,
            MOVE_TYPE_MASK,
            float(cmd.forward),
            -float(cmd.left),
            0.0,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
        )
    else:
        raise TypeError(f"not a ground-station command: {type(cmd).__name__}")


def command_of(msg, t: float):
    """(the ``FlipCommand``/``MoveCommand`` a flip or move message asks for at ``t`` s, "") or
    (None, why it cannot be one): a message ``send_command`` may send, checked field by field."""
    from ..messages import FlipCommand, MoveCommand

    if msg.get_type() == "COMMAND_LONG" and msg.command == FLIP_COMMAND:
        axis, direction = msg.param1, msg.param2
        if axis not in (0.0, 1.0):
            return None, f"flip: param1 (axis) must be 0 (roll) or 1 (pitch), got {axis:g}"
        if direction not in (1.0, -1.0):
            return None, f"flip: param2 (direction) must be +1 or -1, got {direction:g}"
        return FlipCommand(t, FLIP_AXIS_CODES[int(axis)], int(direction)), ""
    if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
        if msg.coordinate_frame != MOVE_FRAME:
            return (
                None,
                f"move: coordinate_frame must be {MOVE_FRAME} (BODY_OFFSET_NED), got {msg.coordinate_frame}",
            )
        if msg.type_mask & 0b111 or msg.z != 0.0:
            return None, "move: x, y only (type_mask with x, y, z used and z 0: a height is held)"
        return MoveCommand(t, forward=float(msg.x), left=-float(msg.y)), ""
    return None, f"not a ground-station command: {msg.get_type()}"


SILENCE_TIMEOUT = 0.2  # s of wall time without a message from the other side: the link is lost


def connect(url: str, component: int):
    """A MAVLink 2 connection (``udpin:127.0.0.1:14540``, ``udpout:...``, ``serial:/dev/ttyACM0:921600``,
    ...) as system 1, ``component``; ``serial:DEV:BAUD`` is pymavlink's ``DEV`` at ``BAUD``."""
    kw = {}
    if url.startswith("serial:"):
        _, dev, *baud = url.split(":")
        url, kw = dev, {"baud": int(baud[0]) if baud else 921600}
    return mavutil.mavlink_connection(
        url, source_system=1, source_component=component, dialect="common", autoreconnect=True, **kw
    )


def time_usec(t: float) -> int:
    return max(0, round(t * 1e6))


def time_ms(t: float) -> int:
    return max(0, round(t * 1e3)) & 0xFFFFFFFF
