"""The sensor plug-in point of the world: how a sensor model is scheduled and sampled.

A sensor is any object with

``rate_hz: float``
    samples per simulated second (at most the physics rate);
``start(t0: float, rng: numpy.random.Generator) -> None``
    called once by ``World.add_sensor``: draw initial biases etc. from ``rng`` and forget
    earlier state. ``rng`` is the sensor's own generator, spawned from the world's, so
    adding a sensor never changes the noise of the others;
``see_ground(ground: dynamics.GroundParams) -> None`` (optional)
    called by ``World.add_sensor`` before ``start`` on a sensor that looks at the ground (the
    range sensor, the camera), so that it sees the world's plane, level or sloped;
``sample(truth: TruthState, t: float, rng: numpy.random.Generator) -> message | None``
    one measurement of the true state ``truth`` at time ``t`` (always ``t == truth.t``),
    returned as a typed message from ``quadrecover.messages`` (``ImuSample``,
    ``RangeSample``, ``ImageFrame``, ...), or ``None`` if the sensor emits nothing this time.

Scheduling (done by the world, not the sensor): the n-th sample is due at
``t0 + n / rate_hz`` (n = 1, 2, ...), with ``t0`` the world time at ``add_sensor``.
Sensors are sampled at the end of the physics step in which a due time falls, on the
state at that step's end, and the message carries that time. With the default 1 kHz
physics, rates that divide 1000 Hz (IMU 500 Hz, range 200 Hz) are sampled exactly on
time; others (a 30 Hz camera) are late by less than one physics step (1 ms), and the
message time says when the sample really was taken. ``World.step`` returns the messages
of all sensors that fired in that step, in the order the sensors were added.

A sensor that must know what happened between its samples (an IMU that averages, a
rolling-shutter camera) keeps that itself; the world gives it the state at sample times
only. ``truth`` carries ``a_W`` and ``alpha_B`` so that accelerometers need no
differentiation.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from .truth import TruthState


@runtime_checkable
class Sensor(Protocol):
    rate_hz: float

    def start(self, t0: float, rng: np.random.Generator) -> None: ...

    def sample(self, truth: TruthState, t: float, rng: np.random.Generator) -> object | None: ...
