"""Named faults a throw can carry (``ThrowScenario.faults``), and what they do to the world.

A fault is a string ``name`` or ``name:arg:arg`` (times in s after release), so that a
campaign can name it on the command line (``--faults camera_blackout``) and a store can keep
it as text:

``camera_blackout[:start:duration]``
    the camera delivers black frames from ``start`` to ``start + duration`` after release
    (default 4.0 s and 0.5 s: after the paper's 2–3 s to position lock).
``camera_gain_ramp[:start:duration:gain]``
    a dark-to-bright transition (the paper names it): image gain ramps from 1 to ``gain``
    (default 4.0 s, 0.3 s, 3.0).
``range_sunlight[:outlier_prob:dropout_prob]``
    sunlight disturbing the TeraRanger (the paper's outdoor failures, Sec. IV-C): each range
    sample is an outlier (uniform over the range) or missing with these probabilities
    (default 0.05 and 0.2; assumption, the paper gives no rate).

Sensor faults change what the stack receives, not the world (``SensorFaults``):

``imu_spike[:start:value]``
    one IMU sample, the first at or after ``start``, reads ``value`` on every gyro (rad/s)
    and accelerometer (m/s²) axis (default 2.0 s, 1e6: far beyond full scale).
``imu_time_glitch[:start:offset]``
    one IMU sample's time stamp is ``offset`` s off (default 2.0 s, 100 s; may be negative).
``imu_clock_jump[:start:offset]``
    every IMU time stamp from ``start`` on is ``offset`` s off (default 2.0 s, 10 s).
``imu_dropout[:start:duration]``
    no IMU samples reach the stack for ``duration`` (default 0.1 s, 0.05 s: in stage 1).
``imu_bias_step[:start:rate]``
    every gyro axis reads ``rate`` rad/s more from ``start`` on (default 2.0 s, 0.05).
``range_dropout[:start:duration]``
    no range samples for ``duration`` (default 2.0 s, 0.5 s: in stage 3).

Two faults change the vehicle in flight (``motor_faults``, the world's truth only):

``motor_degradation[:rotor:fraction:start]``
    rotor ``rotor`` (0-3, the mixer's order) loses ``fraction`` of its thrust from ``start``
    s after release on (default rotor 0, 0.3, 5.0 s: in stage 5).
``motor_failure[:rotor:start]``
    rotor ``rotor`` stops at ``start`` (default 0, 5.0 s). The stack is not built to fly on
    three rotors; a throw with it is classified ``motor_failure`` (not a failure of recovery).

Three faults change the world's truth instead (``world_overrides_for``, as ``--world-set``
would; a ``--world-set`` of the same key wins):

``wind[:speed:azimuth]``
    a steady wind of ``speed`` m/s blowing towards ``azimuth`` degrees from world x towards y
    (default 3.0 m/s, 0°).
``gust[:peak:azimuth:start:duration]``
    a (1 − cos) gust of ``peak`` m/s towards ``azimuth`` degrees from ``start`` s after release
    for ``duration`` s (default 3.0 m/s, 0°, 3.0 s, 1.0 s).
``link_delay[:ms]``
    the on-board command reaches the motors ``ms`` milliseconds later (default 20 ms).

Two faults are flights that make vision fail on purpose; the simulator sends their
ground-station command (``scheduled_commands``) at ``start`` s after release:

``flip[:start:direction]``
    a commanded aggressive flip about body x (``messages.FlipCommand``; default 5.0 s, +1).
``pitch_flip[:start:direction]``
    the same flip about body y (the camera's image then sweeps along its short side).
``textureless_patch[:start:near:cover:width]``
    at ``start`` the ground from ``near`` m ahead of the vehicle's true position, for
    ``cover`` times the camera's along-track ground footprint at its true height (the image's
    vertical: 1.52 x height for the default camera) and ``width`` m across, becomes uniform
    grey, and the vehicle is commanded forward to ``near`` m beyond the patch
    (``messages.MoveCommand``). Default 5.0 s, 1.0 m, 1.2, 8.0 m: at every height the
    image goes completely blank for a fifth of a footprint of travel; with a longer patch
    the vehicle, drifting in stage 3 after the loss, can stop over it and never see texture
    again (cover 2.0, before the stack's parallax push existed, stopped 3 of 3 indoor
    throws there).
"""

from __future__ import annotations

import dataclasses
import math

from ..config import ConfigError

FAULTS = {
    "camera_blackout": (4.0, 0.5),
    "camera_gain_ramp": (4.0, 0.3, 3.0),
    "range_sunlight": (0.05, 0.2),
    "flip": (5.0, 1.0),
    "pitch_flip": (5.0, 1.0),
    "textureless_patch": (5.0, 1.0, 1.2, 8.0),
    "imu_spike": (2.0, 1e6),
    "imu_time_glitch": (2.0, 100.0),
    "imu_clock_jump": (2.0, 10.0),
    "imu_dropout": (0.1, 0.05),
    "imu_bias_step": (2.0, 0.05),
    "range_dropout": (2.0, 0.5),
    "wind": (3.0, 0.0),
    "gust": (3.0, 0.0, 3.0, 1.0),
    "link_delay": (20.0,),
    "motor_degradation": (0.0, 0.3, 5.0),
    "motor_failure": (0.0, 5.0),
}
SIGNED = {"flip", "pitch_flip", "imu_spike", "imu_time_glitch", "imu_clock_jump", "imu_bias_step"}
AZIMUTH = {"wind": 1, "gust": 1}  # argument index of an azimuth (degrees, any sign)
IMU_FAULTS = ("imu_spike", "imu_time_glitch", "imu_clock_jump", "imu_dropout", "imu_bias_step")
FLIP_AXES = {"flip": "roll", "pitch_flip": "pitch"}  # flip faults -> FlipCommand axis


def parse_fault(text: str) -> tuple[str, tuple[float, ...]]:
    """("name", args) of a fault string, with the defaults filled in."""
    name, *args = str(text).split(":")
    if name not in FAULTS:
        raise ConfigError(f"unknown fault {name!r}; known: {', '.join(sorted(FAULTS))}")
    defaults = FAULTS[name]
    if len(args) > len(defaults):
        raise ConfigError(f"fault {text!r}: at most {len(defaults)} arguments")
    try:
        values = tuple(float(a) for a in args) + defaults[len(args) :]
    except ValueError:
        raise ConfigError(f"fault {text!r}: arguments must be numbers") from None
    flip = name in FLIP_AXES
    if not all(math.isfinite(v) for v in values):
        raise ConfigError(f"fault {text!r}: arguments must be finite")
    unsigned = values[:1] if name in SIGNED else values  # a direction or offset may be negative
    if name in AZIMUTH:
        unsigned = tuple(v for i, v in enumerate(values) if i != AZIMUTH[name])
    if any(v < 0 for v in unsigned):
        raise ConfigError(f"fault {text!r}: arguments must be >= 0")
    if flip and values[1] not in (1.0, -1.0):
        raise ConfigError(f"fault {text!r}: the flip direction must be 1 or -1")
    if name in ("motor_degradation", "motor_failure") and values[0] not in (0.0, 1.0, 2.0, 3.0):
        raise ConfigError(f"fault {text!r}: the rotor must be 0, 1, 2 or 3")
    if name == "motor_degradation" and values[1] > 1.0:
        raise ConfigError(f"fault {text!r}: the thrust fraction lost must be in [0, 1]")
    if name == "textureless_patch" and (values[2] <= 0 or values[3] <= 0):
        raise ConfigError(f"fault {text!r}: patch cover and width must be > 0")
    return name, values


def with_faults(scenario, faults) -> object:
    """``scenario`` with ``faults`` added (checked now, so a bad name fails before flying)."""
    for f in faults:
        parse_fault(f)
    return dataclasses.replace(scenario, faults=tuple(scenario.faults) + tuple(str(f) for f in faults))


def camera_faults(scenario, base):
    """The camera's ``CameraFaults`` for this throw: ``base`` plus the scenario's camera faults."""
    t_release = float(scenario.t_release)
    out = base
    for f in getattr(scenario, "faults", ()):
        name, v = parse_fault(f)
        if name == "camera_blackout":
            out = dataclasses.replace(out, blackout=(t_release + v[0], t_release + v[0] + v[1]))
        elif name == "camera_gain_ramp":
            out = dataclasses.replace(out, gain_ramp=(t_release + v[0], t_release + v[0] + v[1], 1.0, v[2]))
    return out


def rangefinder_params(scenario, base):
    """The range sensor's parameters for this throw: ``base`` with the scenario's range faults."""
    out = base
    for f in getattr(scenario, "faults", ()):
        name, v = parse_fault(f)
        if name == "range_sunlight":
            out = dataclasses.replace(out, outlier_prob=min(1.0, v[0]), dropout_prob=min(1.0, v[1]))
    return out


def motor_faults(scenario) -> list[tuple[float, int, float]]:
    """(sim time, rotor, thrust factor) of the scenario's motor faults, in time order."""
    out = []
    for f in getattr(scenario, "faults", ()):
        name, v = parse_fault(f)
        if name == "motor_degradation":
            out.append((float(scenario.t_release) + v[2], int(v[0]), 1.0 - v[1]))
        elif name == "motor_failure":
            out.append((float(scenario.t_release) + v[1], int(v[0]), 0.0))
    return sorted(out)


def world_overrides_for(scenario) -> dict:
    """The ``--world-set`` overrides of the scenario's world faults (wind, gust, link_delay)."""
    out: dict = {}
    for f in getattr(scenario, "faults", ()):
        name, v = parse_fault(f)
        if name in ("wind", "gust"):
            az = math.radians(v[1])
            w = [v[0] * math.cos(az), v[0] * math.sin(az), 0.0]
            if name == "wind":
                out["wind.mean_W"] = w
            else:
                out["wind.gust_W"] = w
                out["wind.gust_start"] = float(scenario.t_release) + v[2]
                out["wind.gust_duration"] = v[3]
        elif name == "link_delay":
            out["link.latency"] = v[0] * 1e-3
    return out


# s after a fault's end until the stack has recovered from it: vision runs re-lock (the p90
# of the measured trigger-to-lock times, README: 3.6 s after a flip, 5.9 s after the patch;
# 3 s left 4 of 30 indoor blackout throws without a complete hold), stage-3 runs return to
# stage 3 (assumption)
RECOVERY_TIME = {"vision": 5.0, "height": 1.0}
FLIP_TIME = 1.0  # s, a commanded flip's manoeuvre (mission.yaml's flip takes well under this)


def fault_end(name: str, v: tuple[float, ...]) -> float:
    """s after release when fault ``name`` (with arguments ``v``) is over; 0 for faults that
    last the whole run (range_sunlight) or end when the stack says so (textureless_patch:
    its move ends with the stack's move_done)."""
    if name in ("camera_blackout", "camera_gain_ramp", "imu_dropout", "range_dropout"):
        return v[0] + v[1]
    if name in FLIP_AXES:
        return v[0] + FLIP_TIME
    if name == "gust":
        return v[2] + v[3]
    if name == "motor_degradation":
        return v[2]
    if name in IMU_FAULTS:
        return v[0]
    return 0.0


def last_scheduled(faults) -> float:
    """s after release of the last scheduled change the faults make to a run: a window's end, a
    one-shot's or a step's time, a flip's end, a command's send (``textureless_patch``; its
    move then ends when the stack says so), a rotor's stop; 0 for faults that stay the same
    for the whole run (range_sunlight, wind, link_delay). A run is not decided before it
    (``sim.run_throw``, ``stop_when_decided``)."""
    out = 0.0
    for f in faults:
        name, v = parse_fault(f)
        if name == "motor_failure":
            t = v[1]
        elif name == "textureless_patch":
            t = v[0]
        else:
            t = fault_end(name, v)
        out = max(out, t)
    return out


def min_duration(faults, vision: bool, hold: float) -> float:
    """The shortest run (s after release) in which a throw can be judged after its last
    fault: the fault's end, the recovery from it, and a full hold (``hold`` s)."""
    ends = [fault_end(*parse_fault(f)) for f in faults]
    if not ends or max(ends) == 0.0:
        return 0.0
    return max(ends) + RECOVERY_TIME["vision" if vision else "height"] + hold


class SensorFaults:
    """What the scenario's sensor faults make of each sample before the stack gets it
    (``imu``, ``range``: the sample, changed, or None when it does not arrive). The world
    and its monitors keep the true samples."""

    def __init__(self, t_release: float, faults: list[tuple[str, tuple[float, ...]]]):
        self.t_release = float(t_release)
        self.faults = faults
        self._fired: set[int] = set()  # one-shot faults already applied

    @staticmethod
    def of(scenario) -> SensorFaults | None:
        """The scenario's sensor faults, or None if it has none."""
        faults = [parse_fault(f) for f in getattr(scenario, "faults", ())]
        mine = [(n, v) for n, v in faults if n in IMU_FAULTS or n == "range_dropout"]
        return SensorFaults(scenario.t_release, mine) if mine else None

    def imu(self, sample):
        from ..messages import ImuSample

        t_rel = sample.t - self.t_release
        t, gyro, acc = sample.t, sample.gyro_B, sample.acc_B
        for i, (name, v) in enumerate(self.faults):
            if t_rel < v[0]:
                continue
            if name == "imu_dropout":
                if t_rel < v[0] + v[1]:
                    return None
            elif name == "imu_clock_jump":
                t = t + v[1]
            elif name == "imu_bias_step":
                gyro = gyro + v[1]
            elif name in ("imu_spike", "imu_time_glitch") and i not in self._fired:
                self._fired.add(i)
                if name == "imu_spike":
                    gyro, acc = gyro * 0.0 + v[1], acc * 0.0 + v[1]
                else:
                    t = t + v[1]
        if t is sample.t and gyro is sample.gyro_B and acc is sample.acc_B:
            return sample
        return ImuSample(t, gyro, acc)

    def range(self, sample):
        t_rel = sample.t - self.t_release
        for name, v in self.faults:
            if name == "range_dropout" and v[0] <= t_rel < v[0] + v[1]:
                return None
        return sample


def sends_command(name: str) -> bool:
    """Whether the fault ``name`` is a ground-station command (a flip, a move over a patch)."""
    return name in FLIP_AXES or name == "textureless_patch"


def scheduled_commands(scenario) -> list[tuple[float, str, tuple[float, ...]]]:
    """(time, fault name, args) of every ground-station command the scenario's faults send."""
    t_release = float(scenario.t_release)
    out = []
    for f in getattr(scenario, "faults", ()):
        name, v = parse_fault(f)
        if sends_command(name):
            out.append((t_release + v[0], name, v))
    return sorted(out)


def command_for(name: str, args: tuple[float, ...], t: float, p_W, yaw: float, footprint: float = 0.0):
    """The command of a scheduled fault, sent at ``t`` to a vehicle truly at ``p_W`` with
    true heading ``yaw``, and the textureless ground polygon it lays down (or None).
    ``footprint``: m, the camera's along-track ground footprint at the vehicle's height."""
    from ..messages import FlipCommand, MoveCommand

    if name in FLIP_AXES:
        return FlipCommand(t, FLIP_AXES[name], int(args[1])), None
    _, near, cover, width = args
    length = cover * footprint
    c, s = math.cos(yaw), math.sin(yaw)
    corners = []
    for fwd, left in (
        (near, -width / 2),
        (near + length, -width / 2),
        (near + length, width / 2),
        (near, width / 2),
    ):
        corners.append((p_W[0] + c * fwd - s * left, p_W[1] + s * fwd + c * left))
    return MoveCommand(t, forward=2.0 * near + length), corners
