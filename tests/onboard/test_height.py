"""Height filter, (27)–(28) of Sec. II-F."""

import math
from dataclasses import replace

import numpy as np
import pytest

from quadrecover import geometry as geo
from quadrecover.config import ConfigError
from quadrecover.messages import RangeSample
from quadrecover.onboard.estimation.height import HeightFilter, HeightParams, steady_state_gain
from quadrecover.onboard.estimation.params import load_estimation_params

G = 9.81
DT_IMU = 0.002  # s, 500 Hz
LEVEL = geo.IDENTITY_Q


def params(**kw) -> HeightParams:
    return replace(load_estimation_params().height, **kw)


def test_fixed_gain_is_the_steady_state_of_the_kalman_recursion():
    """K from the Riccati equation equals the gain a time-varying Kalman filter settles to."""
    sa, sr, T = 1.0, 0.02, 0.005
    F = np.array([[1.0, T], [0.0, 1.0]])
    Gm = np.array([[0.5 * T * T], [T]])
    Q = Gm @ Gm.T * sa**2
    H = np.array([[1.0, 0.0]])
    P = np.eye(2)
    for _ in range(5000):
        P = F @ P @ F.T + Q
        K = P @ H.T / (H @ P @ H.T + sr**2)
        P = (np.eye(2) - K @ H) @ P
    np.testing.assert_allclose(steady_state_gain(sa, sr, T), K.ravel(), rtol=1e-8)
    assert params(acc_noise_std=sa, range_noise_std=sr, range_period=T).K == pytest.approx(tuple(K.ravel()))


def test_eq27_prediction_exact_for_constant_acceleration():
    hf = HeightFilter(params())
    hf.initialize(2.0, 0.0, z_dot=3.0)
    for _ in range(250):  # 0.5 s of free fall: acc_z_W = -g
        hf.predict(-G, DT_IMU)
    t = 0.5
    assert hf.z == pytest.approx(2.0 + 3.0 * t - 0.5 * G * t * t, abs=1e-12)
    assert hf.z_dot == pytest.approx(3.0 - G * t, abs=1e-12)


def test_eq28_converges_on_noisy_constant_height_seeded():
    rng = np.random.default_rng(11)
    p = params()
    hf = HeightFilter(p)
    hf.initialize(1.0, 0.0)  # 0.5 m off the truth
    z_true = 1.5
    n_range = round(p.range_period / DT_IMU * 2) / 2  # IMU samples per range sample (2.5)
    zs = []
    for k in range(1, 2001):  # 4 s
        hf.predict(rng.normal(0.0, 0.5), DT_IMU)
        if k % 5 in (0, 3):  # 200 Hz range, on the 500 Hz IMU clock
            hf.update_range(RangeSample(k * DT_IMU, z_true + rng.normal(0.0, 0.02)), LEVEL)
        zs.append((hf.z, hf.z_dot))
    assert n_range == 2.5
    z_last = np.array(zs[-500:])  # last second
    assert abs(z_last[:, 0].mean() - z_true) < 0.01
    assert np.sqrt(np.mean((z_last[:, 0] - z_true) ** 2)) < 0.02  # below the raw range noise
    assert np.abs(z_last[:, 1]).max() < 0.3  # the stage 2->3 threshold of |z_dot|


def test_tracks_a_ballistic_throw_seeded():
    rng = np.random.default_rng(12)
    hf = HeightFilter(params())
    z0, v0 = 1.2, 4.0
    hf.initialize(z0, 0.0, 0.0)  # 4 m/s wrong initial velocity: the filter needs ~0.5 s
    err = []
    for k in range(1, 476):  # 0.95 s, down to 0.6 m
        t = k * DT_IMU
        z = z0 + v0 * t - 0.5 * G * t * t
        hf.predict(-G + rng.normal(0, 0.3), DT_IMU)
        if k % 5 in (0, 3):
            hf.update_range(RangeSample(t, z + rng.normal(0, 0.02)), LEVEL)
        if t > 0.6:
            err.append((hf.z - z, hf.z_dot - (v0 - G * t)))
    err = np.abs(np.array(err))
    assert err[:, 0].max() < 0.03 and err[:, 1].max() < 0.3


def test_tilt_compensated_reading():
    q = geo.q_from_axis_angle([1.0, 0.0, 0.0], math.radians(20.0))
    assert HeightFilter.tilt_compensated(2.0, q) == pytest.approx(2.0 * math.cos(math.radians(20.0)))
    assert math.isnan(HeightFilter.tilt_compensated(float("nan"), q))
    assert math.isnan(HeightFilter.tilt_compensated(2.0, geo.q_from_axis_angle([0, 1, 0], math.pi)))


def test_rejects_missing_out_of_range_tilted_and_outlier_readings():
    hf = HeightFilter(params())
    assert not hf.update_range(RangeSample(0.0, 1.0), LEVEL)  # not initialised yet
    hf.initialize(1.0, 0.0)
    tilted = geo.q_from_axis_angle([0.0, 1.0, 0.0], math.radians(40.0))
    assert not hf.update_range(RangeSample(0.01, float("nan")), LEVEL)
    assert not hf.update_range(RangeSample(0.02, 0.05), LEVEL)
    assert not hf.update_range(RangeSample(0.03, 30.0), LEVEL)
    assert not hf.update_range(RangeSample(0.04, 1.0), tilted)
    assert not hf.update_range(RangeSample(0.05, 2.5), LEVEL)
    assert hf.z == 1.0 and hf.z_dot == 0.0
    s = hf.get_state()
    assert (s.n_rejected_missing, s.n_rejected_range, s.n_rejected_tilt, s.n_rejected_outlier) == (1, 2, 1, 1)
    assert hf.update_range(RangeSample(0.06, 1.01), LEVEL) and s.n_accepted == 0


def test_reinitialises_after_consecutive_outliers():
    p = params(max_consecutive_rejections=5)
    hf = HeightFilter(p)
    hf.initialize(2.0, 0.0)
    results = [hf.update_range(RangeSample(0.01 * k, 1.0), LEVEL) for k in range(5)]  # flew off a 1 m table
    assert results == [False] * 4 + [True]
    assert hf.z == 1.0 and hf.get_state().n_reinitialized == 1


def test_nan_prediction_is_skipped_and_counted():
    hf = HeightFilter(params())
    hf.predict(-G, DT_IMU)  # before initialisation: ignored
    hf.initialize(1.0, 0.0)
    hf.predict(float("nan"), DT_IMU)
    hf.predict(0.0, float("nan"))
    hf.predict(0.0, -1.0)
    assert hf.z == 1.0 and hf.get_state().n_skipped_predict == 3
    hf.initialize(float("nan"), 0.0)  # refused: keeps the old state
    assert hf.z == 1.0


def test_vertical_acceleration_is_zero_at_rest_in_any_attitude():
    rng = np.random.default_rng(13)
    for _ in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        acc_B = geo.q_rotate_inv(q, np.array([0.0, 0.0, G]))
        assert HeightFilter.vertical_acceleration(acc_B, q, G) == pytest.approx(0.0, abs=1e-12)


def test_initialize_from_range_and_state_roundtrip():
    hf = HeightFilter(params())
    assert not hf.initialize_from_range(RangeSample(0.0, float("nan")), LEVEL)
    assert hf.initialize_from_range(RangeSample(0.1, 1.3), LEVEL)
    assert hf.initialized and hf.z == 1.3 and hf.t_init == 0.1
    other = HeightFilter(params())
    other.set_state(hf.get_state())
    assert other.get_state() == hf.get_state()
    hf.reset()
    assert not hf.initialized


def test_params_validation():
    with pytest.raises(ConfigError, match="range_min"):
        params(range_min=20.0)
    with pytest.raises(ConfigError, match="max_tilt"):
        params(max_tilt=2.0)
