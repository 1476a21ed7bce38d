"""The simulated world: vehicle dynamics, the hand, and the sensors on one clock.

``World(scenario, vehicle, sensors, rng, physics_rate_hz=1000.0, initial_state=None)``
runs the paper's model (1)–(7) plus motor lag, rotor drag, wind and ground (``dynamics.py``)
at a fixed RK4 step, lets the hand of a scenario (``scenario.py``) move the vehicle until
release, and samples the sensors (``sensor.py`` describes the plug-in interface).

Used by the simulation loop as::

    world = World(scenario, vehicle, default_sensors(), rng)
    while world.t < t_end:
        for msg in world.step(thrust_cmd_N):   # one physics step, messages due in it
            ...                                # ImuSample / RangeSample / ImageFrame
        truth = world.truth                    # TruthState at world.t (for the log only)

``world.phase`` is "held", "push" or "free"; ``world.t_release`` is known from the
scenario (inf for handling, 0 without one). ``world.ground_contact`` says whether the free
vehicle touches the ground now (always False while the hand holds it), ``world.impacts``
lists (t, downward speed) of each touch-down. While held or pushed the hand sets the state
kinematically; the motors still follow the commands through their lag. A release inside a
step is handled exactly: the hand's state at ``t_release`` (also kept as
``world.release_truth``) starts the free flight for the rest of that step.

Speed: the whole simulation state is one float vector (layout ``dynamics.S_*``) and a free
step is one compiled call (``dynamics.physics_step``); the sensors' maths is compiled too.

Randomness: the hand's tremor and each sensor draw from their own generator spawned from
``rng`` (hand first, then sensors in the order added), so the same seed gives the same run
bit for bit, and adding a sensor does not change the others' noise.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config import PARAMS_DIR, check_positive, from_mapping, load_yaml
from ..vehicle import VehicleParams
from . import dynamics as dyn
from .dynamics import GroundParams, WindParams
from .imu import Imu, load_imu_params
from .rangefinder import Rangefinder, load_rangefinder_params
from .scenario import HandlingScenario, HandParams, ThrowScenario
from .sensor import Sensor
from .truth import TruthState

__all__ = ["World", "WorldParams", "TruthState", "Sensor", "load_world_params", "default_sensors"]


@dataclass(frozen=True, slots=True)
class WorldParams:
    """Everything around the vehicle; defaults and sources in params/world.yaml."""

    ground: GroundParams
    wind: WindParams
    hand: HandParams


def load_world_params(path: str | Path | None = None) -> WorldParams:
    return from_mapping(WorldParams, load_yaml(path or PARAMS_DIR / "world.yaml"), "world")


def default_sensors() -> list:
    """The IMU and the range sensor with their default parameters (params/sensors.yaml)."""
    return [Imu(load_imu_params()), Rangefinder(load_rangefinder_params())]


_F64 = np.dtype(np.float64)


def _as_command(cmd) -> np.ndarray:
    """Rotor thrust commands as the float64 array the compiled step reads (no copy if it is one)."""
    if type(cmd) is not np.ndarray or cmd.dtype is not _F64:
        cmd = np.asarray(cmd, dtype=np.float64)
    return cmd


class _Scheduled:
    __slots__ = ("sensor", "rng", "t0", "period", "n", "t_next")

    def __init__(self, sensor, rng, t0: float):
        check_positive("sensor rate_hz", sensor.rate_hz)
        self.sensor, self.rng, self.t0 = sensor, rng, t0
        self.period = 1.0 / sensor.rate_hz
        self.n = 1
        self.t_next = t0 + self.period


class World:
    def __init__(
        self,
        scenario: ThrowScenario | HandlingScenario | None,
        vehicle: VehicleParams,
        sensors: Sequence[Sensor] = (),
        rng: np.random.Generator | None = None,
        physics_rate_hz: float = 1000.0,
        initial_state: TruthState | None = None,
        params: WorldParams | None = None,
    ):
        check_positive("physics_rate_hz", physics_rate_hz)
        if rng is None:
            raise ValueError("World needs a numpy Generator (rng): randomness must be seeded by the run")
        self.vehicle = vehicle
        self.params = params or load_world_params()
        self.scenario = scenario
        self.dt = 1.0 / physics_rate_hz
        wind = self.params.wind
        self._gusty = any(wind.gust_W)  # constant wind: set once, no per-step evaluation
        self._contact_height = self.params.ground.contact_height
        self._k = dyn.Coeffs.of(vehicle, self.dt, self.params.ground)
        self._kv = self._k.vec
        tm = vehicle.motor_time_constant
        self._lag_step = math.exp(-self.dt / tm) if tm > 0.0 else 0.0  # motor lag over one step while held
        self._rng = rng
        (hand_rng,) = rng.spawn(1)
        self._n = 0  # physics steps taken; t = n dt
        idle = vehicle.thrust_min
        self._sensors: list[_Scheduled] = []
        self._t_next = math.inf  # s, earliest due time of any sensor
        self._truth: TruthState | None = None
        self.release_truth: TruthState | None = None
        self.ground_contact = False
        self.impacts: list[tuple[float, float]] = []  # (t s, downward speed m/s) of each touch-down
        if scenario is None:
            self._hand = None
            self.t_release = 0.0
            if initial_state is None:
                z = self.params.ground.contact_height
                x, f, t0 = (0.0, 0.0, z, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0), (idle,) * 4, 0.0
            else:
                st = initial_state
                x, f = dyn.state_from_arrays(st.p_W, st.v_W, st.q_WB, st.omega_B), st.thrusts
                self._n = int(round(st.t / self.dt))
                t0 = self.t
            w = self._wind_at(t0)
            self._s = dyn.new_sim_vector(x, f, w, w, self._k)  # state, ẋ, thrusts, wind (dyn.S_*)
            self._free = True
            self.ground_contact = x[2] <= self._contact_height
        else:
            self._hand = scenario.hand_path(self.params.hand, hand_rng)
            self.t_release = self._hand.t_release
            w = self._wind_at(0.0)
            self._s = np.zeros(dyn.S_SIZE)  # held: the state is the hand's; thrusts follow the lag
            self._s[dyn.S_F : dyn.S_F + 4] = idle
            self._s[dyn.S_WIND0 : dyn.S_WIND0 + 3] = w
            self._s[dyn.S_WIND1 : dyn.S_WIND1 + 3] = w
            self._free = False
        self._truth_part = self._s[: dyn.S_WIND0]  # view: state, ẋ, thrusts (what a truth copies)
        for s in sensors:
            self.add_sensor(s)

    # ----------------------------------------------------------------- read-only views

    @property
    def t(self) -> float:
        """s, simulated time at the end of the last step."""
        return self._n * self.dt

    @property
    def phase(self) -> str:
        if self._hand is None:
            return "free"
        return self._hand.phase(self.t)

    @property
    def thrusts(self) -> tuple[float, float, float, float]:
        """N, actual rotor thrusts f_1..f_4."""
        return tuple(self._s[dyn.S_F : dyn.S_F + 4].tolist())

    @property
    def truth(self) -> TruthState:
        """Ground truth at ``world.t`` (built on demand, cached for the step)."""
        if self._truth is None:
            self._truth = self._make_truth()
        return self._truth

    # ----------------------------------------------------------------- sensors

    def add_sensor(self, sensor: Sensor) -> None:
        """Schedule ``sensor`` from now on: samples at t + n / rate_hz (see sensor.py)."""
        (rng,) = self._rng.spawn(1)
        sensor.start(self.t, rng)
        self._sensors.append(_Scheduled(sensor, rng, self.t))
        self._t_next = min(s.t_next for s in self._sensors)

    # ----------------------------------------------------------------- stepping

    def step(self, thrust_cmd_N) -> list:
        """Advance one physics step with rotor thrust commands (N, 4); return the messages due in it."""
        cmd = _as_command(thrust_cmd_N)
        n = self._n
        if self._free:  # one compiled RK4 step with ground contact: the hot loop
            if self._gusty:
                self._set_wind(n * self.dt, (n + 1) * self.dt)
            impact = dyn.physics_step(self._s, cmd, self._kv)
            if impact >= 0.0:
                if not self.ground_contact and impact > 0.0:
                    self.impacts.append(((n + 1) * self.dt, impact))
                self.ground_contact = True
            else:
                self.ground_contact = False
        elif (n + 1) * self.dt < self.t_release - 1e-12:  # the hand holds it; the motors follow the lag
            dyn.motor_lag_into(self._s, cmd, self._kv, self._lag_step)
        else:
            self._release(cmd, n * self.dt, (n + 1) * self.dt)
        self._n = n = n + 1
        self._truth = None
        return self._sample_due(n)

    def advance(self, thrust_cmd_N, t_stop: float = math.inf) -> list:
        """``step`` until a sensor is due, the time reaches ``t_stop`` or the vehicle touches
        the ground (the simulator's loop, whose command changes only at sensor samples); in
        free flight without gusts the steps are one compiled call. Returns the messages due."""
        if not self._free or self._gusty or self._t_next == math.inf:
            return self.step(thrust_cmd_N)
        cmd = _as_command(thrust_cmd_N)
        k, impact = dyn.physics_steps(self._s, cmd, self._kv, self._n, self.dt, self._t_next, t_stop)
        self._n = n = self._n + k
        if impact >= 0.0:  # the last step touched the ground; the ones before did not
            if not (self.ground_contact and k == 1) and impact > 0.0:
                self.impacts.append((n * self.dt, impact))
            self.ground_contact = True
        else:
            self.ground_contact = False
        self._truth = None
        return self._sample_due(n)

    def _sample_due(self, n: int) -> list:
        """The messages of the sensors due at the end of step n (in the order they were added)."""
        t1 = n * self.dt
        t_due = t1 + 1e-9 * self.dt
        if self._t_next > t_due:
            return []
        out = []
        t_next = math.inf
        for s in self._sensors:
            if s.t_next <= t_due:
                msg = s.sensor.sample(self.truth, t1, s.rng)
                if msg is not None:
                    out.append(msg)
                while s.t_next <= t_due:  # a rate above the physics rate samples once per step
                    s.n += 1
                    s.t_next = s.t0 + s.n * s.period
            if s.t_next < t_next:
                t_next = s.t_next
        self._t_next = t_next
        return out

    def _wind_at(self, t: float) -> tuple[float, float, float]:
        return self.params.wind.at(t) if self._gusty else self.params.wind.mean_W

    def _set_wind(self, t0: float, t1: float) -> None:
        self._s[dyn.S_WIND0 : dyn.S_WIND0 + 3] = self._wind_at(t0)
        self._s[dyn.S_WIND1 : dyn.S_WIND1 + 3] = self._wind_at(t1)

    def _release(self, f_cmd: np.ndarray, t0: float, t1: float) -> None:
        """The step in which the hand lets go: lag up to t_release, then free flight for the rest."""
        tau = min(max(self.t_release - t0, 0.0), self.dt)
        tm = self.vehicle.motor_time_constant
        s = self._s
        dyn.motor_lag_into(s, f_cmd, self._kv, math.exp(-tau / tm) if tm > 0.0 else 0.0)
        hs = self._hand.flat(self.t_release)
        s[dyn.S_X : dyn.S_X + 13] = dyn.state_from_arrays(hs[0:3], hs[3:6], hs[9:13], hs[13:16])
        self._free = True
        self.release_truth = self._hand_truth(self.t_release, hs)
        rest = t1 - self.t_release
        if rest > 1e-12:
            self._set_wind(self.t_release, t1)
            dyn.derivative_into(s, self._kv, dyn.S_WIND0)  # ẋ at release (the step's k1)
            k = dyn.Coeffs.of(self.vehicle, rest, self.params.ground)
            impact = dyn.physics_step(s, f_cmd, k.vec)
            if impact > 0.0:
                self.impacts.append((t1, impact))
            self.ground_contact = impact >= 0.0
        else:
            self._set_wind(t1, t1)
            dyn.derivative_into(s, self._kv, dyn.S_WIND1)
            self.ground_contact = False

    # ----------------------------------------------------------------- truth

    def _hand_truth(self, t: float, flat: tuple) -> TruthState:
        b = np.array(flat + self.thrusts)  # [p v a q ω ω̇ f]
        return TruthState(t, b[0:3], b[3:6], b[9:13], b[13:16], b[6:9], b[16:19], b[19:23])

    def _make_truth(self) -> TruthState:
        t = self.t
        if not self._free:
            return self._hand_truth(t, self._hand.flat(t))
        b = self._truth_part.copy()  # [p v q ω | a (3) | q̇ (4, unused) | α (3) | f (4)]
        if self.ground_contact:  # the ground's normal force and friction
            dyn.contact_acceleration(b, self._kv)
        return TruthState(t, b[0:3], b[3:6], b[6:10], b[10:13], b[13:16], b[20:23], b[23:27])
