"""Typed messages that cross the boundary between the world and the on-board stack.

The on-board stack sees only these (docs/ARCHITECTURE.md, data flow): it never reads ground truth.
Times are simulated seconds; vectors are float arrays in SI units, frames in the names
(``_B`` body, ``_W`` world).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(slots=True)
class ImuSample:
    t: float  # s, time of the sample
    gyro_B: np.ndarray  # rad/s, measured body rates ω̃, shape (3,)
    acc_B: np.ndarray  # m/s², measured specific force ã (level at rest: (0, 0, +9.81)), shape (3,)


@dataclass(slots=True)
class RangeSample:
    t: float  # s
    distance: float  # m along body -z; NaN means "no reading" (no ground within range)

    @property
    def valid(self) -> bool:
        return self.distance == self.distance  # False for NaN


@dataclass(slots=True)
class ImageFrame:
    t: float  # s, mid-exposure time of the image
    image: np.ndarray  # uint8, shape (height, width), monochrome


@dataclass(slots=True)
class RotorCommand:
    t: float  # s
    thrusts: np.ndarray  # N, desired thrust per rotor f_1..f_4 (paper's Fig. 3 numbering), shape (4,)

    def as_vector(self) -> np.ndarray:
        """The 4 floats that travel to the motors."""
        return self.thrusts


@dataclass(slots=True)
class RatesThrustCommand:
    """For an autopilot that owns the rate loop and the mixer (stack.output "rates_thrust")."""

    t: float  # s
    omega_B: np.ndarray  # rad/s, body-rate setpoint (body FLU), shape (3,)
    thrust: float  # 1, collective normalised to [0, 1] of the thrust range; 0 = armed idle

    def as_vector(self) -> np.ndarray:
        """The 4 floats that travel to the autopilot: ω_x, ω_y, ω_z (rad/s), thrust (1)."""
        return np.array([*self.omega_B.tolist(), self.thrust])


# ---- commands from the ground station (the flights that make vision fail on purpose); the stack answers with an event


@dataclass(frozen=True, slots=True)
class FlipCommand:
    """Fly one open-loop flip about a body axis, then recover from wherever it ends (stages 3–5)."""

    t: float  # s, time the command is received
    axis: str = "roll"  # "roll" (about body x) or "pitch" (about body y)
    direction: int = 1  # +1 or -1: sense of the rotation


@dataclass(frozen=True, slots=True)
class MoveCommand:
    """Shift the locked position by (forward, left) metres in the locked heading (stage 5 only)."""

    t: float  # s, time the command is received
    forward: float  # m, along the locked heading
    left: float = 0.0  # m, 90° to the left of it
