"""The world's truth apart from the stack's belief: --world-set, the realistic spread, wind."""

import math

import numpy as np
import pytest
from scipy import stats

from quadrecover.campaign.flight import true_columns, world_for
from quadrecover.campaign.spec import CampaignSpec
from quadrecover.config import ConfigError
from quadrecover.vehicle import G, load_vehicle
from quadrecover.world.spec import world_spec

NOMINAL = load_vehicle()


def test_world_set_changes_the_world_and_refuses_bad_keys_by_name():
    w = world_spec({"vehicle.mass": 0.516, "imu.gyro_bias": [0.05, 0.0, 0.0], "link.latency": 0.008})
    assert w.vehicle.mass == 0.516 and w.imu.gyro_bias == (0.05, 0.0, 0.0) and w.link_latency == 0.008
    assert world_spec().vehicle == NOMINAL  # nominal: the same values as the stack's belief
    for bad, word in (
        ({"vehicle.mas": 0.5}, "vehicle.mas"),
        ({"vehicle.mass": -1.0}, "mass"),
        ({"imu.gyro_bias": [0.1, 0.0]}, "gyro_bias"),
        ({"control.thrust.c_max": 3.0}, "control"),
        ({"link.latency": 5.0}, "latency"),
        ({"vehicle.thrust_gain": [1.0, 1.0, 1.0, 9.0]}, "thrust_gain"),
    ):
        with pytest.raises(ConfigError, match=word):
            world_spec(bad)


def _hover_thrust(world, seed=0):
    """Mean true total rotor thrust (N) from 2 s after stage 3 on, of throw 0 (outdoor, no vision)."""
    from quadrecover.sim import run_throw
    from quadrecover.world.scenario import throw_for_index

    r = run_throw(throw_for_index("outdoor", 0, 0), seed=seed, duration=6.0, record=True, world=world)
    t3 = r.t_stage[3]
    log = r.log[r.log.t > t3 + 2.0]
    return float((log.f1 + log.f2 + log.f3 + log.f4).mean()), float(log.est_f1.mean()), r


def test_a_heavier_world_vehicle_needs_more_thrust_while_the_stack_believes_the_nominal_one(monkeypatch):
    """--world-set vehicle.mass=0.516 flies a 20 % heavier vehicle: the true hover thrust is its
    weight, and the stack the run builds still holds the nominal vehicle."""
    from quadrecover import sim

    built = []
    make = sim.make_stack
    monkeypatch.setattr(sim, "make_stack", lambda vehicle, **kw: built.append(vehicle) or make(vehicle, **kw))
    light, _, _ = _hover_thrust(world_spec())
    heavy, _, _ = _hover_thrust(world_spec({"vehicle.mass": 0.516}))
    assert light == pytest.approx(0.43 * G, rel=0.02)
    assert heavy == pytest.approx(0.516 * G, rel=0.02)
    assert built == [NOMINAL, NOMINAL]


def test_nothing_drawn_for_the_world_reaches_the_stack(monkeypatch):
    """The stack of a throw in a spread world is built from the same belief, and starts from
    the same state, as in the nominal world."""
    from quadrecover import sim
    from quadrecover.world.scenario import throw_for_index

    stacks = []
    make = sim.make_stack
    monkeypatch.setattr(
        sim,
        "make_stack",
        lambda vehicle, **kw: stacks.append((vehicle, s := make(vehicle, **kw), s.kernel.copy())) or s,
    )
    sc = throw_for_index("outdoor", 0, 1)
    spread = world_for(CampaignSpec("outdoor", 10, 0, vo="none", vehicle_spread="realistic"), 1)
    assert spread.vehicle.mass != NOMINAL.mass and spread.drawn
    for w in (world_spec(), spread):
        sim.run_throw(sc, seed=3, duration=0.2, world=w)
    (v0, s0, k0), (v1, s1, k1) = stacks
    assert v0 == v1 == NOMINAL and s0.config == s1.config
    assert np.array_equal(k0, k1, equal_nan=True)


def test_the_spread_is_the_same_per_throw_and_differs_between_throws():
    spec = CampaignSpec("outdoor", 10, 0, vo="none", vehicle_spread="realistic")
    a, b, c = world_for(spec, 3), world_for(spec, 3), world_for(spec, 4)
    assert a == b and a.drawn == b.drawn
    assert a.vehicle != c.vehicle and a.drawn != c.drawn
    cols = true_columns(a)
    assert cols["true_vehicle_mass"] == a.vehicle.mass and "true_imu_gyro_bias_2" in cols
    assert world_for(CampaignSpec("outdoor", 10, 0, vo="none"), 3).drawn == {}  # no spread: nominal


def test_the_spread_draws_follow_spread_yaml():
    """2000 draws (throws 0-1999 of one campaign): each parameter as params/spread.yaml says."""
    out = CampaignSpec("outdoor", 2000, 7, vo="none", vehicle_spread="realistic")
    ind = CampaignSpec("indoor", 2000, 7, vo="none", vehicle_spread="realistic")
    ws = [world_for(out, i) for i in range(2000)]
    m = np.array([w.vehicle.mass for w in ws]) / NOMINAL.mass
    jx = np.array([w.vehicle.inertia[0] for w in ws]) / NOMINAL.inertia[0]
    tm = np.array([w.vehicle.motor_time_constant for w in ws])
    bg = np.array([w.imu.gyro_bias[1] for w in ws])
    lat = np.array([w.link_latency for w in ws])
    wind = np.array([math.hypot(*w.world.wind.mean_W[:2]) for w in ws])
    slope = np.array([w.world.ground.slope_deg for w in ws])
    downhill = np.array([w.world.ground.slope_azimuth_deg for w in ws])
    for x, lo, hi in (
        (m, 0.8, 1.2),
        (jx, 0.7, 1.3),
        (tm, 0.015, 0.06),
        (bg, -0.05, 0.05),
        (lat, 0.001, 0.01),
        (wind, 0.0, 3.0),
        (slope, 0.0, 5.0),
        (downhill, -180.0, 180.0),
    ):
        assert stats.kstest(x, stats.uniform(lo, hi - lo).cdf).pvalue > 1e-3
    # the per-rotor thrust gain: a collective U(0.8, 1.1) times N(1, 0.03) per rotor
    g = np.array([w.vehicle.thrust_gain for w in ws])
    spread_between_rotors = g / g.mean(axis=1, keepdims=True)
    assert 0.02 < spread_between_rotors.std() < 0.04
    assert 0.8 * 0.9 < g.min() and g.max() < 1.1 * 1.1
    # the centre of mass moves the true IMU lever arm (measured from it) the other way
    w = ws[0]
    assert w.imu.lever_arm_B[0] == pytest.approx(w.drawn["imu.lever_arm_B[0]"] - w.vehicle.com_offset[0])
    # indoors: no wind, a level floor
    assert all(world_for(ind, i).world.wind.mean_W == (0.0, 0.0, 0.0) for i in range(50))
    assert all(not world_for(ind, i).world.ground.sloped for i in range(50))


def test_a_vehicle_released_at_rest_in_steady_wind_drifts_as_the_drag_model_says():
    """Level, rotors at idle, 3 m/s wind along x: v̇_x = −(d/m)(v_x − w), so
    v_x(t) = w (1 − e^{−(d/m) t}) (the rotor-drag model of world/dynamics.py)."""
    from quadrecover.world.truth import TruthState
    from quadrecover.world.world import World

    spec = world_spec({"wind.mean_W": [3.0, 0.0, 0.0]})
    z = np.zeros(3)
    start = TruthState(
        0.0,
        np.array([0.0, 0.0, 10.0]),
        z,
        np.array([1.0, 0.0, 0.0, 0.0]),
        z,
        z,
        z,
        np.full(4, NOMINAL.thrust_min),
    )
    world = World(None, spec.vehicle, [], np.random.default_rng(0), initial_state=start, params=spec.world)
    k = NOMINAL.rotor_drag[0] / NOMINAL.mass
    for _ in range(1000):
        world.step(np.full(4, NOMINAL.thrust_min))
    t = world.t
    assert world.truth.v_W[0] == pytest.approx(3.0 * (1.0 - math.exp(-k * t)), rel=1e-6)
    assert world.truth.p_W[0] == pytest.approx(3.0 * (t - (1.0 - math.exp(-k * t)) / k), rel=1e-5)
    assert abs(world.truth.v_W[1]) < 1e-12
