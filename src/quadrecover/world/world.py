"""The simulated world: vehicle dynamics, the hand, and the sensors on one clock.

(Work in progress: the ``World`` class lands next. Its API, fixed here so that the sim loop
and the camera can be written against it:)

``World(scenario, vehicle, sensors, rng, physics_rate_hz=1000.0, initial_state=None)``
    ``world.t``, ``world.dt``, ``world.truth`` (a ``TruthState``), ``world.phase``
    ("held" / "push" / "free"), ``world.t_release``, ``world.ground_contact``,
    ``world.add_sensor(sensor)`` (see ``world/sensor.py``),
    ``world.step(thrust_cmd_N) -> list[message]``.
"""

from __future__ import annotations

from .sensor import Sensor
from .truth import TruthState

__all__ = ["Sensor", "TruthState"]
