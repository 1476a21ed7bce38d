"""The wire between companion and flight controller: MAVLink 2 (``pymavlink``, common dialect).

Flight controller → companion: ``HEARTBEAT`` (quadrotor; armed flag, custom mode),
``HIGHRES_IMU`` (``time_usec`` µs, accelerometer m/s² and gyro rad/s in body FRD, at the IMU
rate), ``DISTANCE_SENSOR`` (``time_boot_ms``, ``current_distance`` cm, downward
(``orientation`` 25), ``signal_quality`` 1 = no reading), ``COMMAND_ACK``.

Companion → flight controller: ``HEARTBEAT`` (onboard controller), ``COMMAND_LONG``
(``SET_MESSAGE_INTERVAL``, ``DO_SET_MODE``, ``COMPONENT_ARM_DISARM``), per IMU sample
``SET_ATTITUDE_TARGET`` (attitude ignored; body rates rad/s FRD; thrust normalised [0, 1];
``time_boot_ms`` = the IMU sample's time, so a lock-step vehicle knows which sample it
answers), and, for the simulation's judgement and logs only, ``DEBUG_FLOAT_ARRAY`` "qr_tel"
(``telemetry_keys``, in as many messages as it takes) before it and ``STATUSTEXT`` "t name: detail" per stack event.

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
