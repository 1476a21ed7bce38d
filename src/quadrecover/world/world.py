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

Speed: everything the world remembers, with its IMU and range sensor, is one float vector,
``world.kernel`` (layout ``WORLD``: the clock ``W``, the simulation vector ``dynamics.S_*``,
the sensors' schedules, touch-downs, the IMU's and the range sensor's state and noise blocks,
and the last samples). ``world_advance`` is the world's compiled step in free flight: physics
until the next sensor sample, touch-down, the schedule, the truth and the compiled sensors'
samples. ``World.advance`` and ``World.step`` call the same kernels (sensor scheduling and
touch-down exist once, here), and so does the compiled flight loop (``simloop``).

Randomness: the hand's tremor and each sensor draw from their own generator spawned from
``rng`` (hand first, then sensors in the order added), so the same seed gives the same run
bit for bit, and adding a sensor does not change the others' noise.
"""

from __future__ import annotations

import math
from collections import namedtuple
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numba import njit

from ..config import PARAMS_DIR, check_positive, from_mapping, load_yaml
from ..messages import ImuSample, RangeSample
from ..statevec import slot_view, slots, views
from ..vehicle import VehicleParams
from . import dynamics as dyn
from . import imu as imu_mod
from . import rangefinder as rf_mod
from .dynamics import GroundParams, WindParams
from .imu import Imu, imu_sample, load_imu_params
from .rangefinder import Rangefinder, load_rangefinder_params, range_sample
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


# ---- the world's compiled state: one float vector (docs/ARCHITECTURE.md)

MAX_SENSORS = 8  # sensors one world schedules
IMPACT_ROWS = 8  # touch-downs kept until the owner takes them (one per advance at most)

# The clock: physics steps taken (t = n dt), dt (s), the earliest due time of any sensor (s),
# in ground contact now, touch-downs not yet taken, sensors scheduled, and the schedule rows
# of the compiled IMU and range sensor (−1: none).
W = slots("world clock", n=1, dt=1, t_next=1, ground=1, n_impacts=1, n_sensors=1, imu=1, range=1)
WORLD = slots(
    "world kernel",
    clock=W.size,
    s=dyn.S_SIZE,  # the simulation vector (dynamics.S_*)
    kv=dyn.K_SIZE,  # the dynamics' coefficients (dynamics.K_*)
    sched=(MAX_SENSORS, 4),  # per sensor: t0 (s), period (s), samples so far, next due time (s)
    due=MAX_SENSORS,  # 1.0: the sensor was due at the end of the last advance
    impacts=(IMPACT_ROWS, 2),  # touch-downs: t (s), downward speed (m/s)
    truth=dyn.S_WIND0,  # the truth at the last sample: [p v q ω | a | q̇ | α | f] (SI)
    imu=imu_mod.SIZE,  # the IMU's state (world.imu: lever arm, biases, noise row)
    imu_noise=(imu_mod.BLOCK, 12),
    imu_out=6,  # its last sample: gyro (rad/s), acc (m/s²)
    range=rf_mod.G_SIZE,  # the range sensor's vector (world.rangefinder G_*)
    range_uniforms=(rf_mod.BLOCK, 4),
    range_out=1,  # its last reading (m, NaN = none)
)
WorldParts = namedtuple("WorldParts", [f for f in WORLD._fields if f != "size"])


@njit(cache=True, inline="always")
def world_parts(b):
    """The slots of a world vector as arrays (layout ``WORLD``), for compiled code only
    (``statevec.slot_view``)."""
    L = WORLD
    return WorldParts(
        slot_view(b, L.clock, W.size),
        slot_view(b, L.s, dyn.S_SIZE),
        slot_view(b, L.kv, dyn.K_SIZE),
        slot_view(b, L.sched, (MAX_SENSORS, 4)),
        slot_view(b, L.due, MAX_SENSORS),
        slot_view(b, L.impacts, (IMPACT_ROWS, 2)),
        slot_view(b, L.truth, dyn.S_WIND0),
        slot_view(b, L.imu, imu_mod.SIZE),
        slot_view(b, L.imu_noise, (imu_mod.BLOCK, 12)),
        slot_view(b, L.imu_out, 6),
        slot_view(b, L.range, rf_mod.G_SIZE),
        slot_view(b, L.range_uniforms, (rf_mod.BLOCK, 4)),
        slot_view(b, L.range_out, 1),
    )


@njit(cache=True, inline="always")
def record_contact(w, steps, impact):
    """After ``steps`` physics steps, the last of which met the ground with downward speed
    ``impact`` (m/s; < 0: no contact, 0: resting): a touch-down is one that was not already
    in contact on the step before."""
    c = w.clock
    if impact >= 0.0:
        if not (c[W.ground] != 0.0 and steps == 1) and impact > 0.0:
            j = int(c[W.n_impacts])
            if j < w.impacts.shape[0]:  # the owner takes them after every advance
                w.impacts[j, 0], w.impacts[j, 1] = int(c[W.n]) * c[W.dt], impact
                c[W.n_impacts] = j + 1
        c[W.ground] = 1.0
    else:
        c[W.ground] = 0.0


@njit(cache=True, inline="always")
def sensors_due(w):
    """Mark the sensors due at the end of the last step (``w.due``) and move their schedules
    on: the k-th sample of a sensor is due at t0 + k period, sampled at the end of the step
    in which that time falls (a rate above the physics rate samples once per step). Returns
    how many are due."""
    c = w.clock
    t_due = int(c[W.n]) * c[W.dt] + 1e-9 * c[W.dt]
    if c[W.t_next] > t_due:
        return 0
    k = 0
    t_next = math.inf
    sched = w.sched  # rows [t0, period, samples so far, next due time]
    for i in range(int(c[W.n_sensors])):
        if sched[i, 3] <= t_due:
            w.due[i] = 1.0
            k += 1
            while sched[i, 3] <= t_due:
                sched[i, 2] += 1.0
                sched[i, 3] = sched[i, 0] + sched[i, 2] * sched[i, 1]
        else:
            w.due[i] = 0.0
        if sched[i, 3] < t_next:
            t_next = sched[i, 3]
    c[W.t_next] = t_next
    return k


@njit(cache=True, inline="always")
def free_truth(w):
    """The truth of a free vehicle at the end of the last step into ``w.truth``: the state,
    its derivative and the thrusts, with the ground's normal force and friction in contact."""
    truth, s = w.truth, w.s
    for i in range(dyn.S_WIND0):  # a loop: a slice copy between views of one vector allocates
        truth[i] = s[i]
    if w.clock[W.ground] != 0.0:
        dyn.contact_acceleration(w.truth, w.kv)


@njit(cache=True, inline="always")
def sample_compiled_sensors(w):
    """The samples of the compiled IMU and range sensor, if due, from ``w.truth``."""
    b, c = w.truth, w.clock
    i, j = int(c[W.imu]), int(c[W.range])
    q = (b[6], b[7], b[8], b[9])
    if i >= 0 and w.due[i] != 0.0:
        a, omega, alpha = (b[13], b[14], b[15]), (b[10], b[11], b[12]), (b[20], b[21], b[22])
        imu_sample(w.imu, w.imu_noise, q, a, omega, alpha, w.imu_out)
    if j >= 0 and w.due[j] != 0.0:
        w.range_out[0] = range_sample(w.range, w.range_uniforms, q, (b[0], b[1], b[2]))


@njit(cache=True, inline="always")
def blocks_used_up(w):
    """A compiled sensor's block of random numbers is used up (the owner draws the next)."""
    c = w.clock
    if c[W.imu] >= 0.0 and w.imu[imu_mod.ROW] >= imu_mod.BLOCK:
        return True
    return c[W.range] >= 0.0 and w.range[rf_mod.G_ROW] >= rf_mod.BLOCK


ADVANCE_REFILL = -1  # what world_advance returns when a block of random numbers is used up


@njit(cache=True, inline="always")
def advance_parts(w, kv, cmd, t_stop):
    """``world_advance`` on the slots of a world vector, with ``kv`` a copy of its coefficients:
    a view of the same vector as the state would make the compiled step reload every
    coefficient after every store (it cannot tell they do not alias), about 3 µs a sample."""
    if blocks_used_up(w):
        return ADVANCE_REFILL
    c = w.clock
    n0 = int(c[W.n])
    steps, impact = dyn.physics_steps(w.s, cmd, kv, n0, c[W.dt], c[W.t_next], t_stop)
    c[W.n] = n0 + steps
    record_contact(w, steps, impact)
    k = sensors_due(w)
    if k > 0:
        free_truth(w)
        sample_compiled_sensors(w)
    return k


@njit(cache=True)
def world_advance(b, cmd, t_stop):
    """The world's step in free flight (world vector ``b``, rotor commands
    ``cmd`` in N): physics steps until a sensor is due, t ≥ ``t_stop`` or a touch-down; then
    the touch-down, the schedules, the truth and the compiled sensors' samples. Returns how
    many sensors are due (0: t_stop or a touch-down came first), or ADVANCE_REFILL (nothing
    done) when a sensor's block of random numbers must be drawn first."""
    w = world_parts(b)
    return advance_parts(w, w.kv.copy(), cmd, t_stop)


@njit(cache=True)
def world_contact(b, steps, impact):
    """``record_contact`` on a world vector (the steps the hand and ``step`` make from Python)."""
    record_contact(world_parts(b), steps, impact)


@njit(cache=True)
def world_sample(b, free):
    """The sensors due now (``sensors_due``): the truth if ``free`` (else the caller wrote the
    hand's truth into the truth slot first) and the compiled sensors' samples. Returns how many
    are due, or ADVANCE_REFILL (nothing done) as ``world_advance``."""
    w = world_parts(b)
    if blocks_used_up(w):
        return ADVANCE_REFILL
    k = sensors_due(w)
    if k > 0:
        if free:
            free_truth(w)
        sample_compiled_sensors(w)
    return k


# the hand's truth [p v a q ω ω̇ f] into the truth slot's layout [p v q ω | a | q̇ | α | f]
_HAND_TO_FREE = np.array([0, 1, 2, 3, 4, 5, 9, 10, 11, 12, 13, 14, 15, 6, 7, 8, 16, 17, 18, 19, 20, 21, 22])
_FREE_FROM_HAND = np.array([0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 20, 21, 22, 23, 24, 25, 26])


class _Scheduled:
    """A sensor the world samples in Python (a camera, a plug-in); its schedule is a row of
    the world vector."""

    __slots__ = ("sensor", "rng", "row")

    def __init__(self, sensor, rng, row: int):
        self.sensor, self.rng, self.row = sensor, rng, row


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
        self._gusty = self.params.wind.gusty  # constant wind: set once, no per-step evaluation
        self._compilable = False  # the sensors an IMU then a range sensor (add_sensor)
        # everything the compiled step reads and writes (layout WORLD); the names below are views
        self.kernel = np.zeros(WORLD.size)
        v = views(WORLD, self.kernel)
        self._parts = v
        self._clock, self._s, self._truth_b = v["clock"], v["s"], v["truth"]
        self._sched, self._due = v["sched"], v["due"]
        self._clock[W.dt] = self.dt
        self._clock[W.t_next] = math.inf  # s, earliest due time of any sensor
        self._clock[W.imu] = self._clock[W.range] = -1.0
        self._k = dyn.Coeffs.of(vehicle, self.dt, self.params.ground, self.params.wind)
        v["kv"][:] = self._k.vec
        self._kv = v["kv"]
        tm = vehicle.motor_time_constant
        self._lag_step = math.exp(-self.dt / tm) if tm > 0.0 else 0.0  # motor lag over one step while held
        self._rng = rng
        (hand_rng,) = rng.spawn(1)
        idle = vehicle.thrust_min
        self._sensors: list = []  # per schedule row: the sensor, or a _Scheduled (Python-sampled)
        self._truth: TruthState | None = None
        self.release_truth: TruthState | None = None
        self.impacts: list[tuple[float, float]] = []  # (t s, downward speed m/s) of each touch-down
        if scenario is None:
            self._hand = None
            self.t_release = 0.0
            if initial_state is None:
                z = self.params.ground.contact_height / self.params.ground.normal[2]  # on the ground
                x, f, t0 = (0.0, 0.0, z, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0), (idle,) * 4, 0.0
            else:
                st = initial_state
                x, f = dyn.state_from_arrays(st.p_W, st.v_W, st.q_WB, st.omega_B), st.thrusts
                self._clock[W.n] = int(round(st.t / self.dt))
                t0 = self.t
            w = self._wind_at(t0)
            self._s[:] = dyn.new_sim_vector(x, f, w, w, self._k)  # state, ẋ, thrusts, wind (dyn.S_*)
            self._free = True
            n = self.params.ground.normal
            self._clock[W.ground] = float(
                n[0] * x[0] + n[1] * x[1] + n[2] * x[2] <= self.params.ground.contact_height
            )
        else:
            self._hand = scenario.hand_path(self.params.hand, hand_rng, self.params.ground)
            self.t_release = self._hand.t_release
            w = self._wind_at(0.0)
            # held: the state is the hand's; thrusts follow the lag
            self._s[dyn.S_F : dyn.S_F + 4] = idle
            self._s[dyn.S_WIND0 : dyn.S_WIND0 + 3] = w
            self._s[dyn.S_WIND1 : dyn.S_WIND1 + 3] = w
            self._free = False
        for s in sensors:
            self.add_sensor(s)

    # ----------------------------------------------------------------- read-only views

    @property
    def t(self) -> float:
        """s, simulated time at the end of the last step."""
        return int(self._clock[W.n]) * self.dt

    @property
    def phase(self) -> str:
        if self._hand is None:
            return "free"
        return self._hand.phase(self.t)

    @property
    def ground_contact(self) -> bool:
        """Whether the free vehicle touches the ground now (always False while the hand holds it)."""
        return self._clock[W.ground] != 0.0

    def height_above_ground(self, p_W) -> float:
        """m, height of p_W above the ground straight below it (world z; the judgement's height)."""
        return dyn.height_above_ground(float(p_W[0]), float(p_W[1]), float(p_W[2]), self._kv)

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

    @property
    def flies_compiled(self) -> bool:
        """Whether ``world_advance`` on ``kernel`` is all the world does from now on: free
        flight (gusts included), and the sensors an IMU and a range sensor, added in that order
        (no camera). A compiled flight loop may then run it by itself; ``refill`` draws the
        random numbers it needs and ``after_compiled_flight`` takes back."""
        return self._free and self._compilable

    # ----------------------------------------------------------------- sensors

    def add_sensor(self, sensor: Sensor) -> None:
        """Schedule ``sensor`` from now on: samples at t + n / rate_hz (see sensor.py). The
        first IMU and the first range sensor run compiled (their state moves into ``kernel``)."""
        check_positive("sensor rate_hz", sensor.rate_hz)
        i = len(self._sensors)
        if i >= MAX_SENSORS:
            raise ValueError(f"a world schedules at most {MAX_SENSORS} sensors")
        (rng,) = self._rng.spawn(1)
        if hasattr(sensor, "see_ground"):  # a sensor that looks at the ground sees this one
            sensor.see_ground(self.params.ground)
        sensor.start(self.t, rng)
        c, v = self._clock, self._parts
        if type(sensor) is Imu and c[W.imu] < 0.0:  # its vectors become the world's (same values)
            v["imu"][:], v["imu_noise"][:] = sensor.st, sensor.noise
            sensor.st, sensor.noise = v["imu"], v["imu_noise"]
            c[W.imu] = i
            self._sensors.append(_Scheduled(sensor, rng, i))
        elif type(sensor) is Rangefinder and c[W.range] < 0.0:
            v["range"][:], v["range_uniforms"][:] = sensor.st, sensor.uniforms
            sensor.st, sensor.uniforms = v["range"], v["range_uniforms"]
            c[W.range] = i
            self._sensors.append(_Scheduled(sensor, rng, i))
        else:
            self._sensors.append(_Scheduled(sensor, rng, i))
        period = 1.0 / sensor.rate_hz
        self._sched[i] = (self.t, period, 1.0, self.t + period)
        c[W.n_sensors] = i + 1
        c[W.t_next] = min(c[W.t_next], self._sched[i, 3])
        # the IMU first, then the range sensor: the order the Python loop reads them
        self._compilable = i == 1 and c[W.imu] == 0.0 and c[W.range] == 1.0

    def scale_rotor_thrust(self, rotor: int, factor: float) -> None:
        """From now on rotor ``rotor`` (0-3) gives ``factor`` times its thrust per command (a
        motor fault, world/faults.py; 0 stops it). The world's truth only."""
        if not 0 <= rotor < 4 or not 0.0 <= factor <= 1.0:
            raise ValueError(f"rotor must be 0-3 and factor in [0, 1], got {rotor}, {factor}")
        self._kv[dyn.K_GAIN + rotor] *= factor

    def refill(self) -> None:
        """Draw the next block of random numbers of a compiled sensor whose block is used up."""
        c = self._clock
        if c[W.imu] >= 0.0:
            s = self._sensors[int(c[W.imu])]
            s.sensor.ensure_noise(s.rng)
        if c[W.range] >= 0.0:
            s = self._sensors[int(c[W.range])]
            s.sensor.ensure_uniforms(s.rng)

    def after_compiled_flight(self) -> None:
        """Take back from a compiled flight loop: its touch-downs into ``impacts``."""
        self._truth = None
        if self._clock[W.n_impacts]:
            self._take_impacts()

    def _take_impacts(self) -> None:
        rows = self._parts["impacts"][: int(self._clock[W.n_impacts])]
        self.impacts.extend((float(t), float(v)) for t, v in rows)
        self._clock[W.n_impacts] = 0.0

    # ----------------------------------------------------------------- stepping

    def step(self, thrust_cmd_N) -> list:
        """Advance one physics step with rotor thrust commands (N, 4); return the messages due in it."""
        cmd = _as_command(thrust_cmd_N)
        c = self._clock
        n = int(c[W.n])
        if self._free:  # one compiled RK4 step with ground contact
            if self._gusty:
                dyn.set_wind(self._s, self._kv, n * self.dt, (n + 1) * self.dt)
            impact = dyn.physics_step(self._s, cmd, self._kv)
            c[W.n] = n + 1
            world_contact(self.kernel, 1, impact)
        elif (n + 1) * self.dt < self.t_release - 1e-12:  # the hand holds it; the motors follow the lag
            dyn.motor_lag_into(self._s, cmd, self._kv, self._lag_step)
            c[W.n] = n + 1
        else:
            c[W.n] = n + 1
            self._release(cmd, n * self.dt, (n + 1) * self.dt)
        self._truth = None
        if c[W.n_impacts]:
            self._take_impacts()
        return self._sample_due()

    def advance(self, thrust_cmd_N, t_stop: float = math.inf) -> list:
        """``step`` until a sensor is due, the time reaches ``t_stop`` or the vehicle touches
        the ground (the simulator's loop, whose command changes only at sensor samples); in
        free flight that is one compiled call (``world_advance``). Returns the
        messages due."""
        c = self._clock
        if not self._free or c[W.t_next] == math.inf:
            return self.step(thrust_cmd_N)
        cmd = _as_command(thrust_cmd_N)
        k = world_advance(self.kernel, cmd, t_stop)
        if k == ADVANCE_REFILL:
            self.refill()
            k = world_advance(self.kernel, cmd, t_stop)
        self._truth = None
        if c[W.n_impacts]:
            self._take_impacts()
        return self._messages() if k > 0 else []

    def _sample_due(self) -> list:
        """The messages of the sensors due at the end of the last step (in the order they were added)."""
        c = self._clock
        if c[W.t_next] > self.t + 1e-9 * self.dt:  # nothing due (the common case while held)
            return []
        if not self._free:  # the hand's truth, in the free layout of the truth slot
            self._truth_b[_FREE_FROM_HAND] = self._hand_vector()[_HAND_TO_FREE]
        k = world_sample(self.kernel, self._free)
        if k == ADVANCE_REFILL:
            self.refill()
            k = world_sample(self.kernel, self._free)
        return self._messages() if k > 0 else []

    def _messages(self) -> list:
        """The messages of the sensors ``world_sample`` / ``world_advance`` marked due."""
        t = self.t
        out = []
        c, v = self._clock, self._parts
        imu, rng_ = int(c[W.imu]), int(c[W.range])
        for s in self._sensors:
            i = s.row
            if self._due[i] == 0.0:
                continue
            if i == imu:
                b = v["imu_out"].copy()
                msg = ImuSample(t, b[:3], b[3:])
            elif i == rng_:
                msg = RangeSample(t, float(v["range_out"][0]))
            else:
                msg = s.sensor.sample(self.truth, t, s.rng)
            if msg is not None:
                out.append(msg)
        return out

    def _wind_at(self, t: float) -> tuple[float, float, float]:
        return self.params.wind.at(t) if self._gusty else self.params.wind.mean_W

    def _set_wind(self, t0: float, t1: float) -> None:
        dyn.set_wind(self._s, self._kv, t0, t1)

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
            k = dyn.Coeffs.of(self.vehicle, rest, self.params.ground)  # calm: the wind is set above
            world_contact(self.kernel, 1, dyn.physics_step(s, f_cmd, k.vec))  # never in contact before
        else:
            self._set_wind(t1, t1)
            dyn.derivative_into(s, self._kv, dyn.S_WIND1)
            self._clock[W.ground] = 0.0

    # ----------------------------------------------------------------- truth

    def _hand_vector(self) -> np.ndarray:
        """The hand's truth now as one vector [p v a q ω ω̇ f] (the one ``truth`` views)."""
        if self._truth is None:
            self._truth = self._make_truth()
        return self._hand_b

    def _hand_truth(self, t: float, flat: tuple) -> TruthState:
        b = self._hand_b = np.array(flat + self.thrusts)  # [p v a q ω ω̇ f]
        return TruthState(t, b[0:3], b[3:6], b[9:13], b[13:16], b[6:9], b[16:19], b[19:23])

    def _make_truth(self) -> TruthState:
        t = self.t
        if not self._free:
            return self._hand_truth(t, self._hand.flat(t))
        b = self._s[: dyn.S_WIND0].copy()  # [p v q ω | a (3) | q̇ (4, unused) | α (3) | f (4)]
        if self.ground_contact:  # the ground's normal force and friction
            dyn.contact_acceleration(b, self._kv)
        return TruthState(t, b[0:3], b[3:6], b[6:10], b[10:13], b[13:16], b[20:23], b[23:27])
