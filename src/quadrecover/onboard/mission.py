"""Ground-station commands: a commanded flip and a shift of the locked position.

The paper's vehicle only recovers. These are two flights that make vision fail on
purpose, so that the re-initialisation of Sec. III-B can be seen in flight:

- ``FlipCommand`` (stages 3–5): climb at full thrust with the attitude held level for
  ``climb_time``, then rotate open-loop at ``rate`` about the body axis until the gyro has
  turned ``angle``, with a collective of ``thrust · max(0, cos tilt)``. The camera sees sky,
  tracking is lost, and when the flip ends the supervisor recovers from stage 1 as from a
  throw (the supervisor holds stage 1 while the flip flies).
- ``MoveCommand`` (stage 5): the locked position moves by (forward, left) in the locked
  heading, its reference sliding along the line at ``move.speed`` with that velocity as
  (8)'s v_ref.

``Flip`` remembers one flip's progress; the stack asks it, tick by tick, what to fly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from ..config import PARAMS_DIR, ConfigError, check_positive, check_range, from_mapping, load_yaml

MISSION_YAML = PARAMS_DIR / "mission.yaml"


@dataclass(frozen=True, slots=True)
class FlipParams:
    climb_time: float  # s, full-thrust level climb before rotating
    rate: float  # rad/s, commanded rate about the flip axis
    angle: float  # rad, rotation after which recovery takes over
    thrust: float  # m/s², collective while rotating (times max(0, cos tilt))
    max_duration: float  # s, longest rotation phase

    def __post_init__(self) -> None:
        check_range("flip.climb_time", self.climb_time, 0.0, 2.0)
        check_range("flip.rate", self.rate, 1.0, 30.0)  # the gyro saturates at 35 rad/s
        check_range("flip.angle", self.angle, 0.5, 2.0 * math.pi)
        check_range("flip.thrust", self.thrust, 0.0, 30.0)
        check_positive("flip.max_duration", self.max_duration)


@dataclass(frozen=True, slots=True)
class MoveParams:
    max_distance: float  # m, longest shift of the locked position per command
    speed: float  # m/s, speed of the reference along the line

    def __post_init__(self) -> None:
        check_positive("move.max_distance", self.max_distance)
        check_range("move.speed", self.speed, 0.05, 5.0)


@dataclass(frozen=True, slots=True)
class MissionParams:
    flip: FlipParams
    move: MoveParams


def load_mission_data(path: str | Path | None = None) -> dict:
    data = load_yaml(path or MISSION_YAML)
    unknown = set(data) - {"flip", "move"}
    if unknown:
        raise ConfigError(f"mission config: unknown section(s): {', '.join(sorted(unknown))}")
    return data


def mission_params(data: dict) -> MissionParams:
    return from_mapping(MissionParams, data, "mission")


FLIP_AXES = {"roll": 0, "pitch": 1}


class Flip:
    """One commanded flip: phase "climb", then "rotate", then "done"."""

    def __init__(self, params: FlipParams, t_start: float, axis: str, direction: int) -> None:
        if axis not in FLIP_AXES:
            raise ConfigError(f"flip axis must be one of {', '.join(FLIP_AXES)}, got {axis!r}")
        if direction not in (1, -1):
            raise ConfigError(f"flip direction must be +1 or -1, got {direction!r}")
        self.params = params
        self.axis = FLIP_AXES[axis]
        self.sign = float(direction)
        self.t_start = t_start
        self.t_rotate = t_start + params.climb_time
        self.turned = 0.0  # rad, gyro-integrated rotation about the flip axis
        self.done = False
        self.why = ""

    def update(self, t: float, dt: float, omega_B: tuple[float, float, float]) -> str:
        """Advance on one tick; returns the phase to fly now ("climb", "rotate" or "done")."""
        if self.done:
            return "done"
        if t < self.t_rotate:
            return "climb"
        self.turned += self.sign * omega_B[self.axis] * dt
        p = self.params
        if self.turned >= p.angle:
            self.done, self.why = True, f"turned {math.degrees(self.turned):.0f} deg"
        elif t - self.t_rotate > p.max_duration:
            self.done, self.why = True, f"timeout after {math.degrees(self.turned):.0f} deg"
        return "done" if self.done else "rotate"

    def rate_command(self) -> tuple[float, float, float]:
        """ω_des of the rotation phase: the flip rate about its axis, no roll/pitch off it, no yaw."""
        w = [0.0, 0.0, 0.0]
        w[self.axis] = self.sign * self.params.rate
        return (w[0], w[1], w[2])
