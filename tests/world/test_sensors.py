"""IMU and range sensor models (world/imu.py, world/rangefinder.py)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from quadrecover.config import PARAMS_DIR, ConfigError, from_mapping, load_yaml
from quadrecover.geometry import q_from_axis_angle, q_to_rot
from quadrecover.vehicle import G
from quadrecover.world.imu import Imu, ImuParams, load_imu_params, specific_force_B
from quadrecover.world.rangefinder import Rangefinder, RangefinderParams, load_rangefinder_params, true_range
from quadrecover.world.sensor import Sensor
from quadrecover.world.world import World

from .conftest import truth


def at_rest(q=(1.0, 0.0, 0.0, 0.0), z=1.0):
    return truth(p=(0.0, 0.0, z), q=q)


def test_default_sensor_params_follow_the_datasheets():
    imu = load_imu_params()
    assert imu.gyro_noise_density == pytest.approx(0.005 * math.pi / 180, rel=1e-3)  # MPU-6000
    assert imu.acc_noise_density == pytest.approx(400e-6 * 9.80665, rel=1e-3)
    assert imu.gyro_range == pytest.approx(2000 * math.pi / 180, rel=1e-4)
    assert imu.acc_range == pytest.approx(16 * 9.80665, rel=1e-4)
    rf = load_rangefinder_params()
    assert (rf.min_range, rf.max_range) == (0.2, 14.0)  # TeraRanger One
    assert rf.rate_hz <= 1000.0
    assert isinstance(Imu(imu), Sensor) and isinstance(Rangefinder(rf), Sensor)


def test_missing_sensor_key_is_a_config_error():
    data = dict(load_yaml(PARAMS_DIR / "sensors.yaml")["imu"])
    del data["acc_range"]
    with pytest.raises(ConfigError, match="imu.acc_range"):
        from_mapping(ImuParams, data, "imu")


def test_imu_at_rest_reads_gravity_plus_noise_with_configured_statistics():
    # GIVEN the default IMU without bias random walk (so the bias is constant)
    p = dataclasses.replace(load_imu_params(), gyro_bias_random_walk=0.0, acc_bias_random_walk=0.0)
    imu = Imu(p)
    rng = np.random.default_rng(3)
    imu.start(0.0, rng)
    bg, ba = imu.gyro_bias, imu.acc_bias
    s = at_rest()
    # WHEN it samples a level vehicle at rest for 40 s (20 000 samples at 500 Hz)
    n = 20000
    gyro = np.empty((n, 3))
    acc = np.empty((n, 3))
    for i in range(n):
        m = imu.sample(s, i / p.rate_hz, rng)
        gyro[i], acc[i] = m.gyro_B, m.acc_B
    # THEN the mean is (0, 0, +g) plus the bias, and the spread is density * sqrt(rate)
    se_g = p.gyro_noise_std / math.sqrt(n)
    se_a = p.acc_noise_std / math.sqrt(n)
    np.testing.assert_allclose(gyro.mean(0), bg, atol=5 * se_g)
    np.testing.assert_allclose(acc.mean(0), np.array([0.0, 0.0, G]) + ba, atol=5 * se_a)
    # white noise of density N over bandwidth B: σ = N √B (the datasheet's relation; not the model's own property)
    np.testing.assert_allclose(gyro.std(0), p.gyro_noise_density * math.sqrt(p.noise_bandwidth), rtol=0.03)
    np.testing.assert_allclose(acc.std(0), p.acc_noise_density * math.sqrt(p.noise_bandwidth), rtol=0.03)
    assert p.noise_bandwidth <= p.rate_hz / 2


def test_imu_bias_random_walk_has_the_configured_rate():
    p = dataclasses.replace(
        load_imu_params(),
        gyro_noise_density=0.0,
        acc_noise_density=0.0,
        gyro_bias_random_walk=1e-3,
        acc_bias_random_walk=1e-2,
    )
    rng = np.random.default_rng(4)
    ends_g, ends_a = [], []
    s = at_rest()
    for _ in range(200):  # 200 IMUs, each 1 s (500 samples)
        imu = Imu(p)
        imu.start(0.0, rng)
        b0g, b0a = imu.gyro_bias, imu.acc_bias
        for i in range(500):
            imu.sample(s, i / 500, rng)
        ends_g.append(imu.gyro_bias - b0g)
        ends_a.append(imu.acc_bias - b0a)
    # after T = 1 s the walk has spread σ_b √T
    assert np.std(ends_g) == pytest.approx(1e-3, rel=0.1)
    assert np.std(ends_a) == pytest.approx(1e-2, rel=0.1)


def test_imu_lever_arm_adds_euler_and_centripetal_terms():
    rng = np.random.default_rng(9)
    for _ in range(20):
        q = rng.standard_normal(4)
        s = truth(q=q, w=rng.standard_normal(3) * 5)
        s.a_W[:] = rng.standard_normal(3) * 3
        s.alpha_B[:] = rng.standard_normal(3) * 20
        r = rng.standard_normal(3) * 0.03
        R = q_to_rot(s.q_WB)
        expected = (
            R.T @ (s.a_W - np.array([0.0, 0.0, -G]))
            + np.cross(s.alpha_B, r)
            + np.cross(s.omega_B, np.cross(s.omega_B, r))
        )
        np.testing.assert_allclose(specific_force_B(s, tuple(r)), expected, atol=1e-12)


def test_imu_saturates_at_its_range():
    p = load_imu_params()
    imu = Imu(p)
    rng = np.random.default_rng(0)
    imu.start(0.0, rng)
    s = truth(w=(50.0, -50.0, 1.0))
    s.a_W[:] = (300.0, 0.0, 0.0)
    m = imu.sample(s, 0.0, rng)
    assert m.gyro_B[0] == p.gyro_range and m.gyro_B[1] == -p.gyro_range
    assert m.acc_B[0] == p.acc_range
    assert abs(m.gyro_B[2] - 1.0) < 0.01


def test_imu_upside_down_at_rest_reads_minus_g():
    p = dataclasses.replace(
        load_imu_params(), gyro_noise_density=0.0, acc_noise_density=0.0, acc_bias_std=0.0
    )
    imu = Imu(p)
    imu.start(0.0, np.random.default_rng(0))
    m = imu.sample(at_rest(q=q_from_axis_angle([1, 0, 0], math.pi)), 0.0, np.random.default_rng(0))
    np.testing.assert_allclose(m.acc_B, [0.0, 0.0, -G], atol=1e-9)


def test_imu_scale_factors_and_misalignment_act_as_a_rotated_scaled_sensor():
    """K M of the module doc against scipy's rotation: a rotating, tilted vehicle read through
    an IMU mounted 1.7 deg off with scale factors of a few per cent."""
    from scipy.spatial.transform import Rotation

    mis, kg, ka = (0.01, -0.02, 0.025), (1.02, 0.99, 0.985), (0.98, 1.01, 1.015)
    p = dataclasses.replace(
        load_imu_params(),
        gyro_noise_density=0.0,
        acc_noise_density=0.0,
        gyro_bias_std=0.0,
        acc_bias_std=0.0,
        lever_arm_B=(0.0, 0.0, 0.0),
        gyro_scale=kg,
        acc_scale=ka,
        misalignment=mis,
    )
    imu = Imu(p)
    imu.start(0.0, np.random.default_rng(0))
    q = q_from_axis_angle([1, 2, 0], 0.4)
    w = np.array([1.5, -0.7, 2.0])
    m = imu.sample(truth(q=q, w=w), 0.0, np.random.default_rng(0))
    R_SB = Rotation.from_rotvec(mis).inv()  # body vectors into the sensor's axes
    f_B = q_to_rot(q).T @ np.array([0.0, 0.0, G])  # at rest: the specific force is -g, in body axes
    np.testing.assert_allclose(m.gyro_B, np.asarray(kg) * R_SB.apply(w), atol=1e-12)
    np.testing.assert_allclose(m.acc_B, np.asarray(ka) * R_SB.apply(f_B), atol=1e-12)
    with pytest.raises(ConfigError, match="misalignment"):
        dataclasses.replace(p, misalignment=(0.5, 0.0, 0.0))
    with pytest.raises(ConfigError, match="gyro_scale"):
        dataclasses.replace(p, gyro_scale=(1.0, 2.0, 1.0))


def exact_range(**kw) -> RangefinderParams:
    return dataclasses.replace(load_rangefinder_params(), noise_std=0.0, resolution=0.0, **kw)


@pytest.mark.parametrize("tilt_deg", [0.0, 10.0, 30.0, 60.0, 69.0])
def test_range_reads_height_over_cos_tilt(tilt_deg):
    p = exact_range()
    for axis in ([1, 0, 0], [0, 1, 0], [1, -1, 0]):
        q = q_from_axis_angle(axis, math.radians(tilt_deg))
        d = true_range(at_rest(q=q, z=1.5), p)
        assert d == pytest.approx(1.5 / math.cos(math.radians(tilt_deg)), rel=1e-12)


def test_a_tilted_range_mount_reads_along_its_own_beam():
    """A beam 2 deg off body -z about x: level, it reads h / cos 2 deg; rolled so that the beam
    points straight down, it reads h."""
    tilt = math.radians(2.0)
    p = exact_range(mount_tilt=(tilt, 0.0))
    assert true_range(at_rest(z=1.5), p) == pytest.approx(1.5 / math.cos(tilt), rel=1e-12)
    q = q_from_axis_angle([1, 0, 0], -tilt)
    assert true_range(at_rest(q=q, z=1.5), p) == pytest.approx(1.5, rel=1e-12)
    with pytest.raises(ConfigError, match="mount_tilt"):
        exact_range(mount_tilt=(0.5, 0.0))


def test_range_gives_no_reading_past_its_limits():
    p = exact_range()
    assert math.isnan(true_range(at_rest(q=q_from_axis_angle([1, 0, 0], math.radians(75))), p))  # glancing
    assert math.isnan(true_range(at_rest(q=q_from_axis_angle([1, 0, 0], math.radians(90))), p))  # horizon
    assert math.isnan(
        true_range(at_rest(q=q_from_axis_angle([0, 1, 0], math.radians(160))), p)
    )  # upside down
    assert math.isnan(true_range(at_rest(z=14.5), p))  # too high
    assert math.isnan(true_range(at_rest(z=0.1), p))  # too close
    assert math.isnan(true_range(at_rest(z=-0.1), p))  # below ground
    assert true_range(at_rest(z=13.9), p) == pytest.approx(13.9)
    assert true_range(at_rest(q=q_from_axis_angle([0, 1, 0], math.radians(45)), z=9.8), p) != true_range(
        at_rest(z=9.8), p
    )
    assert math.isnan(
        true_range(at_rest(q=q_from_axis_angle([0, 1, 0], math.radians(45)), z=10.0), p)
    )  # 14.1 m slant


def test_range_noise_dropouts_and_outliers_have_the_configured_rates():
    p = dataclasses.replace(load_rangefinder_params(), dropout_prob=0.2, outlier_prob=0.1, resolution=0.0)
    rf = Rangefinder(p)
    rng = np.random.default_rng(5)
    rf.start(0.0, rng)
    d = np.array([rf.sample(at_rest(z=2.0), 0.0, rng).distance for _ in range(20000)])
    nan = np.isnan(d)
    assert nan.mean() == pytest.approx(0.2, abs=0.015)
    good = d[~nan]
    near = np.abs(good - 2.0) < 0.1
    assert (1.0 - near.mean()) == pytest.approx(0.1 * (1 - 0.1 / 13.8 * 2), abs=0.015)  # outliers mostly far
    assert np.std(good[near]) == pytest.approx(p.noise_std, rel=0.05)
    assert good.min() >= p.min_range and good.max() <= p.max_range


def test_range_sensor_in_the_world_samples_at_its_rate(vehicle):
    rf = Rangefinder(load_rangefinder_params())
    w = World(None, vehicle, [rf], np.random.default_rng(0), initial_state=at_rest(z=3.0))
    msgs = [m for _ in range(1000) for m in w.step(np.full(4, vehicle.thrust_min))]
    assert len(msgs) == int(rf.rate_hz)
    assert all(m.valid for m in msgs[:20])
    assert msgs[0].distance == pytest.approx(3.0, abs=0.1)


def test_range_noise_quantile_equals_pythons_normal_inverse_cdf():
    """The range sensor's compiled probit (AS241) gives what statistics.NormalDist().inv_cdf
    gives, bit for bit, in the centre and in both tails (both branches of the tail formula)."""
    from statistics import NormalDist

    from quadrecover.world.rangefinder import probit

    nd = NormalDist()
    rng = np.random.default_rng(0)
    us = [*rng.random(20000), 0.075, 0.925, 0.0749, 1e-5, 1 - 1e-5, 1e-12, 1e-20, 1e-300, 1.0 - 1e-16]
    for u in us:
        assert probit(u) == nd.inv_cdf(u)
