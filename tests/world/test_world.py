"""The World: clock, sensor scheduling and plug-in point, reproducibility (world/world.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadrecover.config import PARAMS_DIR, ConfigError, from_mapping, load_yaml
from quadrecover.messages import ImuSample, RangeSample
from quadrecover.world.imu import Imu, load_imu_params
from quadrecover.world.scenario import handling_scenario, throw_for_index
from quadrecover.world.world import World, WorldParams, default_sensors, load_world_params

from .conftest import truth


def commands(t: float, vehicle) -> np.ndarray:
    """A deterministic, busy command sequence."""
    h = vehicle.hover_thrust
    return h * (1.0 + 0.3 * np.sin(np.array([7.0, 11.0, 13.0, 17.0]) * t))


def run(seed: int, vehicle, steps: int = 1600):
    sc = throw_for_index("outdoor", 99, 5)
    w = World(sc, vehicle, default_sensors(), np.random.default_rng(seed))
    log, msgs = [], []
    for _ in range(steps):
        msgs += w.step(commands(w.t, vehicle))
        s = w.truth
        log.append(np.concatenate([[s.t], s.p_W, s.v_W, s.q_WB, s.omega_B, s.a_W, s.thrusts]))
    return np.array(log), msgs


def _flat(msgs):
    out = []
    for m in msgs:
        if isinstance(m, ImuSample):
            out += [m.t, *m.gyro_B, *m.acc_B]
        else:
            out += [m.t, m.distance]
    return np.array(out)


def test_same_seed_gives_the_same_run_bit_for_bit(vehicle):
    a, ma = run(3, vehicle)
    b, mb = run(3, vehicle)
    assert a.shape[0] == 1600
    assert np.array_equal(a, b)  # bit for bit, NaN-free truth
    fa, fb = _flat(ma), _flat(mb)
    assert fa.shape == fb.shape and np.array_equal(np.nan_to_num(fa, nan=-1.0), np.nan_to_num(fb, nan=-1.0))
    c, mc = run(4, vehicle)
    assert not np.array_equal(_flat(ma)[:100], _flat(mc)[:100])  # another seed: other noise and tremor


def test_sensors_are_sampled_at_their_rates_on_the_clock(vehicle):
    w = World(
        None, vehicle, default_sensors(), np.random.default_rng(0), initial_state=truth(p=(0.0, 0.0, 2.0))
    )
    msgs = [m for _ in range(1000) for m in w.step(np.full(4, vehicle.hover_thrust))]
    imu = [m for m in msgs if isinstance(m, ImuSample)]
    rng_ = [m for m in msgs if isinstance(m, RangeSample)]
    assert len(imu) == 500 and len(rng_) == 200
    np.testing.assert_allclose([m.t for m in imu], np.arange(1, 501) * 0.002, atol=1e-12)
    np.testing.assert_allclose([m.t for m in rng_], np.arange(1, 201) * 0.005, atol=1e-12)


class CountingCamera:
    """A stand-in for the camera: any object with rate_hz, start and sample plugs in."""

    rate_hz = 30.0

    def __init__(self):
        self.started_at = None
        self.seen = []

    def start(self, t0, rng):
        self.started_at = t0

    def sample(self, truth, t, rng):
        assert truth.t == t
        self.seen.append((t, float(truth.p_W[2]), rng.random()))
        return ("frame", t)


def test_a_plugged_in_sensor_is_scheduled_and_does_not_change_the_others(vehicle):
    def world(with_camera):
        w = World(
            None,
            vehicle,
            [Imu(load_imu_params())],
            np.random.default_rng(1),
            initial_state=truth(p=(0.0, 0.0, 2.0)),
        )
        cam = CountingCamera()
        if with_camera:
            w.add_sensor(cam)
        msgs = [m for _ in range(1000) for m in w.step(np.full(4, vehicle.hover_thrust))]
        return w, cam, msgs

    _, _, plain = world(False)
    w, cam, msgs = world(True)
    frames = [m for m in msgs if isinstance(m, tuple)]
    imu = [m for m in msgs if isinstance(m, ImuSample)]
    assert cam.started_at == 0.0
    assert len(frames) == 30
    due = np.arange(1, 31) / 30.0
    late = np.array([t for t, _, _ in cam.seen]) - due
    assert late.min() >= -1e-12 and late.max() < w.dt  # within one physics step of the schedule
    assert np.array_equal(np.array([m.acc_B for m in imu]), np.array([m.acc_B for m in plain]))


def test_messages_of_a_step_have_that_steps_time(vehicle):
    w = World(throw_for_index("indoor", 1, 1), vehicle, default_sensors(), np.random.default_rng(0))
    for _ in range(300):
        for m in w.step(np.full(4, vehicle.thrust_min)):
            assert m.t == w.t


def test_handling_world_stays_held_for_a_long_time(vehicle):
    w = World(
        handling_scenario(5.0, np.random.default_rng(2)), vehicle, default_sensors(), np.random.default_rng(0)
    )
    assert math.isinf(w.t_release)
    for _ in range(2000):
        w.step(np.full(4, vehicle.thrust_min))
    assert w.phase == "held" and w.release_truth is None


def test_world_needs_a_seeded_generator(vehicle):
    with pytest.raises(ValueError):
        World(None, vehicle, [], None)


def test_world_params_load_and_a_missing_key_names_itself():
    p = load_world_params()
    assert p.ground.contact_height >= 0.0 and p.wind.mean_W == (0.0, 0.0, 0.0)
    data = load_yaml(PARAMS_DIR / "world.yaml")
    del data["ground"]["friction_rate"]
    with pytest.raises(ConfigError, match="ground.friction_rate"):
        from_mapping(WorldParams, data, "world")


@pytest.mark.parametrize("rate", [2000.0, 1250.0])
def test_physics_rate_is_configurable_and_sensors_keep_their_rates(bare_vehicle, rate):
    w = World(
        None,
        bare_vehicle,
        default_sensors(),
        np.random.default_rng(0),
        physics_rate_hz=rate,
        initial_state=truth(p=(0.0, 0.0, 20.0), v=(0.0, 0.0, 1.0)),
    )
    msgs = []
    while w.t < 1.0 - 1e-9:
        msgs += w.step(np.zeros(4))
    assert w.dt == 1.0 / rate and w.t == pytest.approx(1.0)
    imu = [m for m in msgs if isinstance(m, ImuSample)]
    assert len(imu) == 500
    late = np.array([m.t for m in imu]) - np.arange(1, 501) * 0.002
    assert late.min() >= -1e-12 and late.max() < w.dt
    assert w.truth.p_W[2] == pytest.approx(20.0 + 1.0 - 0.5 * 9.81, abs=1e-9)


def test_a_gust_pushes_the_vehicle_only_while_it_blows(vehicle):
    # GIVEN a hovering vehicle, calm or with a 3 m/s (1 − cos) gust along world y from 0.2 s to 0.7 s
    import dataclasses

    from quadrecover.world.dynamics import WindParams

    calm = load_world_params()
    gusty = dataclasses.replace(calm, wind=WindParams((0.0, 0.0, 0.0), (0.0, 3.0, 0.0), 0.2, 0.5))
    f = np.full(4, vehicle.hover_thrust)

    def fly(params, steps):
        w = World(
            None,
            vehicle,
            [],
            np.random.default_rng(0),
            initial_state=truth(p=(0.0, 0.0, 5.0), f=f),
            params=params,
        )
        for _ in range(steps):
            w.step(f)
        return w.truth

    # WHEN both fly; THEN before the gust they are the same bit for bit, after it the gusty one drifts along y
    assert np.array_equal(fly(calm, 200).p_W, fly(gusty, 200).p_W)
    a, b = fly(calm, 1000), fly(gusty, 1000)
    assert b.v_W[1] > 0.1 and abs(b.v_W[0]) < 1e-9
    # and it keeps only the momentum the drag gave it: no air speed after the gust, so drag slows it down
    c = fly(gusty, 1500)
    assert 0.0 < c.v_W[1] < b.v_W[1]
    np.testing.assert_allclose(a.v_W, 0.0, atol=1e-9)


def test_a_rotor_fault_scales_that_rotors_thrust_per_command_only(vehicle):
    from quadrecover.world import dynamics as dyn

    w = World(throw_for_index("outdoor", 0, 0), vehicle, default_sensors(), np.random.default_rng(0))
    before = w._kv[dyn.K_GAIN : dyn.K_GAIN + 4].copy()
    w.scale_rotor_thrust(2, 0.7)
    after = w._kv[dyn.K_GAIN : dyn.K_GAIN + 4]
    assert after[2] == pytest.approx(0.7 * before[2]) and np.array_equal(
        np.delete(after, 2), np.delete(before, 2)
    )
    for bad in ((4, 0.5), (0, 1.5), (0, -0.1)):
        with pytest.raises(ValueError):
            w.scale_rotor_thrust(*bad)
