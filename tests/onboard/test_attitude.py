"""IMU attitude estimator, (22)–(26) of Sec. II-E."""

import math
from dataclasses import replace

import numpy as np
import pytest

from quadrecover import geometry as geo
from quadrecover.config import ConfigError, from_mapping, load_yaml
from quadrecover.messages import ImuSample
from quadrecover.onboard.estimation.attitude import AttitudeEstimator, AttitudeParams
from quadrecover.onboard.estimation.params import DEFAULT_PATH, load_estimation_params

G = 9.81
DT = 0.002  # s, 500 Hz
NO_ACC = np.zeros(3)  # |a| = 0: the correction gate is shut


def params(**kw) -> AttitudeParams:
    return replace(load_estimation_params().attitude, **kw)


def random_q(rng):
    q = rng.normal(size=4)
    return q / np.linalg.norm(q)


def gravity_reading(q_WB):
    """Accelerometer at rest: specific force +g e_z^W in body coordinates."""
    return geo.q_rotate_inv(q_WB, np.array([0.0, 0.0, G]))


def start_at(est: AttitudeEstimator, q, t=0.0):
    est.set_state(replace(est.get_state(), q_WB=tuple(q), initialized=True, t_last=t))


def tilt_error(q1, q2):
    a = geo.q_rotate_inv(q1, geo.E_Z)
    b = geo.q_rotate_inv(q2, geo.E_Z)
    return math.atan2(np.linalg.norm(np.cross(a, b)), a @ b)


@pytest.mark.parametrize("interval_mean", [True, False])
def test_eq22_zero_order_integration_exact_for_constant_rate(interval_mean):
    rng = np.random.default_rng(3)
    est = AttitudeEstimator(params(gyro_interval_mean=interval_mean))
    q0 = random_q(rng)
    omega = np.array([3.0, -7.0, 11.0])  # rad/s, 13.4 rad/s: a tumbling throw
    start_at(est, q0)
    est.set_state(
        replace(est.get_state(), omega_last_B=tuple(omega))
    )  # the previous sample had the same rate
    n = 500
    for k in range(1, n + 1):
        est.update_imu(ImuSample(k * DT, omega, NO_ACC))
    expected = geo.q_mul(q0, geo.q_exp(omega * n * DT))
    assert geo.q_angle(est.q_WB, expected) < 1e-9
    assert abs(np.linalg.norm(est.q_WB) - 1.0) < 1e-12


def test_eq22_zero_rate_keeps_estimate_constant():
    rng = np.random.default_rng(4)
    est = AttitudeEstimator(params())
    q0 = random_q(rng)
    start_at(est, q0)
    for k in range(1, 200):
        est.update_imu(ImuSample(k * DT, np.zeros(3), NO_ACC))
    np.testing.assert_array_equal(est.q_WB, q0 / np.linalg.norm(q0))


def test_first_gated_sample_initialises_gravity_direction_from_any_attitude():
    rng = np.random.default_rng(5)
    for q_true in [random_q(rng) for _ in range(20)] + [geo.q_from_axis_angle([1, 0, 0], math.pi)]:
        est = AttitudeEstimator(params())
        assert not est.initialized
        # moving too fast first: no initialisation
        est.update_imu(ImuSample(0.0, np.array([0.0, 2.0, 0.0]), gravity_reading(q_true)))
        assert not est.initialized
        est.update_imu(ImuSample(DT, np.zeros(3), gravity_reading(q_true)))
        assert est.initialized
        assert tilt_error(est.q_WB, q_true) < 1e-9


def test_upside_down_at_rest_gives_tilt_pi():
    est = AttitudeEstimator(params())
    est.update_imu(ImuSample(0.0, np.zeros(3), np.array([0.0, 0.0, -G])))
    assert est.initialized
    assert abs(est.tilt() - math.pi) < 1e-9


def test_eq23_26_correction_turns_a_fraction_k_of_the_angle():
    k = 0.05
    est = AttitudeEstimator(params(k_corr=k, acc_lowpass_hz=0.0, bias_gain=0.0))
    start_at(est, geo.IDENTITY_Q)
    beta = math.radians(10.0)
    q_true = geo.q_from_axis_angle([1.0, 1.0, 0.0], beta)
    est.update_imu(ImuSample(DT, np.zeros(3), gravity_reading(q_true)))
    assert est.last_corrected
    assert abs(tilt_error(est.q_WB, q_true) - (1.0 - k) * beta) < 1e-9
    # (26) is a right-multiplied body rotation: the heading (yaw about world z) is untouched
    assert abs(geo.roll_pitch_yaw(est.q_WB)[2]) < 1e-3


def test_in_flight_correction_uses_the_flight_gain():
    """Beyond the paper: after launch the stack sets in_flight, and (25) uses k_corr_flight."""
    k, k_flight = 0.05, 0.005
    est = AttitudeEstimator(params(k_corr=k, k_corr_flight=k_flight, acc_lowpass_hz=0.0, bias_gain=0.0))
    start_at(est, geo.IDENTITY_Q)
    est.in_flight = True
    beta = math.radians(10.0)
    q_true = geo.q_from_axis_angle([0.0, 1.0, 0.0], beta)
    est.update_imu(ImuSample(DT, np.zeros(3), gravity_reading(q_true)))
    assert abs(tilt_error(est.q_WB, q_true) - (1.0 - k_flight) * beta) < 1e-9
    est.reset()
    assert not est.in_flight
    with pytest.raises(ConfigError, match="k_corr_flight"):
        params(k_corr=0.01, k_corr_flight=0.02)


@pytest.mark.parametrize(
    "gyro, acc_norm",
    [([0.0, 0.0, 0.51], G), ([0.3, 0.3, 0.3], G), ([0.0, 0.0, 0.0], G + 1.01), ([0.0, 0.0, 0.0], G - 1.01)],
)
def test_correction_gated_on_rate_and_acc_norm(gyro, acc_norm):
    est = AttitudeEstimator(params(acc_lowpass_hz=0.0))
    start_at(est, geo.IDENTITY_Q)
    acc = acc_norm * np.array([math.sin(0.2), 0.0, math.cos(0.2)])
    est.update_imu(ImuSample(DT, np.array(gyro), acc))
    assert not est.last_corrected


def test_outlier_directions_rejected_until_they_persist():
    """Beyond the paper: a gated sample far from the estimate (a shaken IMU) is not used,
    unless outlier_reinit_samples of them in a row say the estimate is wrong."""
    p = params(acc_lowpass_hz=0.0, bias_gain=0.0)
    est = AttitudeEstimator(p)
    start_at(est, geo.IDENTITY_Q)
    q_true = geo.q_from_axis_angle([0.0, 1.0, 0.0], math.radians(60.0))
    for k in range(1, p.outlier_reinit_samples):
        est.update_imu(ImuSample(k * DT, np.zeros(3), gravity_reading(q_true)))
        assert not est.last_corrected
    assert est.tilt() == 0.0 and est.n_outliers == p.outlier_reinit_samples - 1
    est.update_imu(ImuSample(p.outlier_reinit_samples * DT, np.zeros(3), gravity_reading(q_true)))
    assert est.last_corrected and est.n_relevelled == 1
    assert tilt_error(est.q_WB, q_true) < 1e-9


def test_no_relevelling_in_flight():
    """In flight a sustained offset is thrust tilted to brake (or drag), not gravity: the
    outlier re-levelling is off, so a 21 deg braking tilt is not taken for level."""
    p = params(acc_lowpass_hz=0.0, bias_gain=0.0)
    est = AttitudeEstimator(p)
    start_at(est, geo.IDENTITY_Q)
    est.in_flight = True
    q_true = geo.q_from_axis_angle([0.0, 1.0, 0.0], math.radians(60.0))
    for k in range(1, 3 * p.outlier_reinit_samples):
        est.update_imu(ImuSample(k * DT, np.zeros(3), gravity_reading(q_true)))
    assert est.n_relevelled == 0 and est.tilt() == 0.0


def test_correction_levels_an_upside_down_estimate():
    """Globally valid: an antipodal initial estimate converges to the truth under rest."""
    est = AttitudeEstimator(params(k_corr=0.05, acc_lowpass_hz=0.0))
    start_at(est, geo.q_from_axis_angle([1, 0, 0], math.pi))
    for k in range(1, 600):
        est.update_imu(ImuSample(k * DT, np.zeros(3), np.array([0.0, 0.0, G])))
    assert est.tilt() < math.radians(0.1)


def test_noisy_rotation_then_rest_converges_seeded():
    rng = np.random.default_rng(7)
    est = AttitudeEstimator(params())
    q_true = geo.IDENTITY_Q.copy()
    t = 0.0
    for k in range(5000):  # 10 s: 2 s rest, 3 s rotating at 2 rad/s, 5 s rest
        omega = np.array([1.2, -1.6, 0.5]) if 1000 <= k < 2500 else np.zeros(3)
        q_true = geo.q_mul(q_true, geo.q_exp(omega * DT))
        gyro = omega + rng.normal(0.0, 0.002, 3) + np.array([0.003, -0.002, 0.001])
        acc = gravity_reading(q_true) + rng.normal(0.0, 0.05, 3)
        est.update_imu(ImuSample(t, gyro, acc))
        t += DT
    assert tilt_error(est.q_WB, q_true) < math.radians(0.5)


def test_rest_bias_estimate_converges_to_the_gyro_bias():
    rng = np.random.default_rng(8)
    est = AttitudeEstimator(params())
    bias = np.array([0.004, -0.003, 0.006])
    for k in range(3000):
        est.update_imu(
            ImuSample(
                k * DT, bias + rng.normal(0, 0.001, 3), np.array([0.0, 0.0, G]) + rng.normal(0, 0.02, 3)
            )
        )
    np.testing.assert_allclose(est.bias_B, bias, atol=3e-4)
    np.testing.assert_allclose(est.omega_B, est.get_state().omega_last_B - est.bias_B)


def rest_samples(rng, bias, n, t0=0.0, rate=(0.0, 0.0, 0.0)):
    """n samples of a vehicle turning at ``rate`` (body, about a fixed axis) from level, its gyro
    reading bias + rate + noise, its accelerometer the rotated gravity + noise."""
    for k in range(n):
        q = geo.q_exp(np.asarray(rate) * k * DT)
        yield ImuSample(
            t0 + k * DT,
            bias + np.asarray(rate) + rng.normal(0, 0.0014, 3),
            gravity_reading(q) + rng.normal(0, 0.02, 3),
        )


@pytest.mark.parametrize("gate", ["raw", "steady"])
def test_a_switch_on_bias_above_the_raw_gate_is_learned_at_rest_only_by_the_steady_gate(gate):
    """0.05 rad/s per axis (|b| = 0.087 > rest_omega_max = 0.02): the raw gate never opens."""
    rng = np.random.default_rng(21)
    est = AttitudeEstimator(params(rest_gate=gate, bias_gain_motion=0.0))  # the rest gates alone
    bias = np.array([0.05, -0.05, 0.05])
    for sample in rest_samples(rng, bias, 1500):  # 3 s on the ground
        est.update_imu(sample)
    if gate == "steady":
        np.testing.assert_allclose(est.bias_B, bias, atol=1e-3)
        assert est.get_state().rest_seen
        assert est.tilt() < math.radians(0.2)
    else:
        np.testing.assert_array_equal(est.bias_B, np.zeros(3))


def vibrating_samples(rng, bias, n, in_hand_rate=0.3):
    """n samples of a vehicle held in the hand with its motors idling: a slow wobble about a
    horizontal axis (0.05 rad amplitude at ``in_hand_rate`` Hz), 120 Hz vibration of 3 m/s² on
    the accelerometer (which shuts the steady rest gate), the gyro reading bias + rate + noise."""
    for k in range(n):
        t = k * DT
        angle = 0.05 * math.sin(2 * math.pi * in_hand_rate * t)
        rate = 0.05 * 2 * math.pi * in_hand_rate * math.cos(2 * math.pi * in_hand_rate * t)
        q = geo.q_exp(np.array([angle, 0.0, 0.0]))
        vib = 3.0 * math.sqrt(2) * math.sin(2 * math.pi * 120.0 * t + 0.3) * np.array([0.8, 0.6, 0.0])
        yield ImuSample(
            t, bias + np.array([rate, 0.0, 0.0]) + rng.normal(0, 0.0014, 3), gravity_reading(q) + vib
        )


def test_with_idling_motors_the_bias_is_learned_from_the_corrections_only():
    """Vibration keeps the steady rest gate shut; the corrections' integral learns the bias's
    horizontal part (its vertical part does not tilt the estimate and is not observable). With
    k_corr 0.003 and 1e-4 per sample at 500 Hz the slow pole of the loop is ~30 s: after a
    minute in the hand about 86 % is learned."""
    bias = np.array([0.03, -0.03, 0.02])
    learned = {}
    for ki in (0.0, 1e-4):
        est = AttitudeEstimator(params(bias_gain_motion=ki))
        for sample in vibrating_samples(np.random.default_rng(26), bias, 30000):  # 60 s in the hand
            est.update_imu(sample)
        assert not est.get_state().rest_seen  # the steady gate never opened
        learned[ki] = est.bias_B.copy()
    np.testing.assert_array_equal(learned[0.0], np.zeros(3))
    np.testing.assert_allclose(learned[1e-4][:2], bias[:2], atol=0.008)
    assert abs(learned[1e-4][2]) <= abs(bias[2]) + 0.008


def test_the_corrections_integral_is_off_in_flight_and_clamped():
    est = AttitudeEstimator(params(bias_gain_motion=1e-4))
    est.update_imu(ImuSample(0.0, np.zeros(3), gravity_reading(np.array([1.0, 0.0, 0.0, 0.0]))))
    est.in_flight = True
    tilted = geo.q_exp(np.array([0.1, 0.0, 0.0]))
    for k in range(1, 500):
        est.update_imu(ImuSample(k * DT, np.zeros(3), gravity_reading(tilted)))
    np.testing.assert_array_equal(est.bias_B, np.zeros(3))  # corrected, but nothing learned
    est = AttitudeEstimator(params(bias_gain_motion=0.1, rest_bias_max=0.01))
    est.update_imu(ImuSample(0.0, np.zeros(3), gravity_reading(np.array([1.0, 0.0, 0.0, 0.0]))))
    for k in range(1, 500):
        est.update_imu(ImuSample(k * DT, np.zeros(3), gravity_reading(tilted)))
    assert np.abs(est.bias_B).max() == pytest.approx(0.01)


def test_the_steady_gate_does_not_learn_a_slow_tilting_rotation_as_bias():
    """Turned about a horizontal axis at 0.05 rad/s (held and slowly tilted): the specific force
    moves away from its low-pass, so nothing is learned; about the vertical the same rate is
    indistinguishable from a yaw bias and is learned, which does not tilt the estimate."""
    rng = np.random.default_rng(22)
    for rate, learned in (([0.05, 0.0, 0.0], False), ([0.0, 0.0, 0.05], True)):
        est = AttitudeEstimator(params(rest_gate="steady"))
        for sample in rest_samples(rng, np.zeros(3), 1500, rate=np.array(rate)):
            est.update_imu(sample)
        assert est.get_state().rest_seen is learned
        assert np.linalg.norm(est.bias_B - (np.array(rate) if learned else 0.0)) < 2e-3


def test_the_steady_gate_ignores_an_implausible_bias_and_restarts_after_motion():
    rng = np.random.default_rng(23)
    est = AttitudeEstimator(params(rest_gate="steady", rest_bias_max=0.35))
    for sample in rest_samples(rng, np.array([0.5, 0.0, 0.0]), 1000):  # above the datasheet's 20 deg/s
        est.update_imu(sample)
    assert not est.get_state().rest_seen and est.get_state().rest_count == 0
    est = AttitudeEstimator(params(rest_gate="steady"))
    bias = np.array([0.03, 0.0, -0.04])
    samples = list(rest_samples(rng, bias, 1000))
    for sample in samples[:60]:  # 0.12 s still, fewer than rest_samples
        est.update_imu(sample)
    est.update_imu(ImuSample(samples[60].t, bias + np.array([1.0, 0.0, 0.0]), samples[60].acc_B))  # a knock
    assert est.get_state().rest_count == 0 and not est.get_state().rest_seen
    for sample in samples[61:]:
        est.update_imu(sample)
    np.testing.assert_allclose(est.bias_B, bias, atol=1e-3)


def test_accelerometer_lowpass_keeps_vibrating_hover_level():
    """Raw motor vibration (about 6 m/s² per axis at rotor frequencies, as in the real logs)
    passes the norm gate on biased directions; the low-pass averages it out."""
    rng = np.random.default_rng(9)
    errs = {}
    f = np.array([143.0, 171.0, 197.0])  # Hz, rotor harmonics
    phase = rng.uniform(0, 2 * np.pi, (3, 3))
    for lp in (0.0, 20.0):
        est = AttitudeEstimator(params(acc_lowpass_hz=lp))
        for k in range(5000):
            t = k * DT
            vib = 6.0 * np.sin(2 * np.pi * f[None, :] * t + phase).sum(axis=1) / np.sqrt(1.5)
            acc = np.array([0.0, 0.0, G]) + vib + rng.normal(0, 0.3, 3)
            est.update_imu(ImuSample(t, rng.normal(0, 0.02, 3), acc))
        errs[lp] = est.tilt()
    assert errs[20.0] < math.radians(1.0)
    assert errs[0.0] > 3 * errs[20.0]


def test_nan_and_bad_time_samples_are_skipped_and_counted():
    est = AttitudeEstimator(params())
    est.update_imu(ImuSample(0.0, np.zeros(3), np.array([0.0, 0.0, G])))
    q = est.q_WB
    est.update_imu(ImuSample(DT, np.array([np.nan, 0.0, 0.0]), np.array([0.0, 0.0, G])))
    est.update_imu(ImuSample(2 * DT, np.array([1.0, 0.0, 0.0]), np.array([np.nan, 0.0, G])))
    est.update_imu(ImuSample(2 * DT, np.zeros(3), np.array([0.0, 0.0, G])))  # same time stamp
    est.update_imu(ImuSample(float("nan"), np.zeros(3), np.array([0.0, 0.0, G])))
    s = est.get_state()
    assert s.n_skipped_nonfinite_gyro == 1
    assert s.n_skipped_nonfinite_acc == 1
    assert s.n_skipped_time == 2
    assert np.all(np.isfinite(est.q_WB))
    assert geo.q_angle(est.q_WB, q) > 0.0  # the finite gyro sample was integrated


def test_split_run_equals_one_run_bit_for_bit():
    rng = np.random.default_rng(10)
    samples = [
        ImuSample(k * DT, rng.normal(0, 0.3, 3), np.array([0.0, 0.0, G]) + rng.normal(0, 0.5, 3))
        for k in range(400)
    ]
    one = AttitudeEstimator(params())
    for s in samples:
        one.update_imu(s)
    first = AttitudeEstimator(params())
    for s in samples[:150]:
        first.update_imu(s)
    second = AttitudeEstimator(params())
    second.set_state(first.get_state())
    for s in samples[150:]:
        second.update_imu(s)
    assert second.get_state() == one.get_state()
    second.reset()
    assert not second.initialized and second.get_state().n_samples == 0


def test_params_reject_k_corr_of_one_and_missing_key():
    with pytest.raises(ConfigError, match="k_corr"):
        params(k_corr=1.0)
    data = load_yaml(DEFAULT_PATH)["attitude"]
    del data["omega_max"]
    with pytest.raises(ConfigError, match="attitude.omega_max"):
        from_mapping(AttitudeParams, data, "attitude")


def test_paper_gates_are_the_defaults():
    p = load_estimation_params().attitude
    assert p.omega_max == 0.5 and p.acc_tolerance == 1.0 and p.g == 9.81 and 0.0 < p.k_corr < 1.0


def test_estimator_benchmarks_run():
    from quadrecover.onboard.estimation.bench import run_benchmarks

    results = run_benchmarks(n=50)
    assert len(results) == 4 and all(r.unit == "us" and r.median > 0.0 for r in results)
