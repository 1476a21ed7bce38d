"""Launch detection, (29) of Sec. III-A, and the lever-arm-compensated variant (beyond the paper)."""

import math
from dataclasses import replace

import numpy as np
import pytest

from quadrecover.config import ConfigError
from quadrecover.messages import ImuSample
from quadrecover.onboard.estimation.params import load_estimation_params
from quadrecover.onboard.recovery.launch import (
    LaunchDetector,
    LaunchParams,
    estimate_lever_arm,
    launch_condition,
    lever_arm_specific_force,
)

G = 9.81
DT = 0.002  # s, 500 Hz
R_IMU = np.array([-0.01, 0.01, -0.015])  # m, the real quadrotor's lever arm
J = np.array([2.5e-3, 2.8e-3, 4.6e-3])  # kg m², principal inertia (vehicle.yaml)


def detector(p: LaunchParams) -> LaunchDetector:
    """The detector on the believed inertia J (its tumbling test needs it)."""
    return LaunchDetector(p, J)


def params(**kw) -> LaunchParams:
    base = replace(load_estimation_params().launch, c_idle=0.0, lever_arm=tuple(R_IMU))
    return replace(base, **kw)


def feed(det, t, gyro, acc):
    fired = []
    for k in range(len(t)):
        if det.update_imu(ImuSample(float(t[k]), gyro[k], acc[k])):
            fired.append(float(t[k]))
    return fired


def euler_rhs(w):
    """Torque-free rigid body, (4) with τ = 0: ω̇ = J⁻¹(−ω × Jω)."""
    return -np.cross(w, J * w) / J


def tumble(w0, n, dt=DT):
    """Body rates and their derivatives of a torque-free tumble (RK4 on (4))."""
    w = np.empty((n, 3))
    w[0] = w0
    for k in range(1, n):
        x = w[k - 1]
        k1 = euler_rhs(x)
        k2 = euler_rhs(x + 0.5 * dt * k1)
        k3 = euler_rhs(x + 0.5 * dt * k2)
        k4 = euler_rhs(x + dt * k3)
        w[k] = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    w_dot = np.array([euler_rhs(x) for x in w])
    return w, w_dot


def test_eq29_condition_uses_abs_c_idle():
    """(29) as the detector's kernel runs it, on the threshold LaunchParams makes of c_idle."""
    minus, plus = params(c_idle=-1.0, t_launch=2.0), params(c_idle=1.0, t_launch=2.0)
    assert minus.threshold == plus.threshold == 3.0
    assert launch_condition(2.9, minus.threshold) and launch_condition(2.9, plus.threshold)
    assert not launch_condition(3.0, plus.threshold)


def free_fall_after_hold(rng, n=1000, n_hold=500):
    """Held still (|a| = g), then released into free fall at t = 1 s, with sensor noise."""
    t = np.arange(n) * DT
    acc = np.where((t >= n_hold * DT)[:, None], 0.0, G * np.array([0.0, 0.0, 1.0])) + rng.normal(
        0, 0.2, (n, 3)
    )
    return t, rng.normal(0, 0.01, (n, 3)), acc


@pytest.mark.parametrize("compensated", [False, True])
def test_eq29_fires_within_the_window_after_release(compensated):
    rng = np.random.default_rng(20)
    det = detector(params(lever_arm_compensation=compensated, fast_window=0.0))
    t, gyro, acc = free_fall_after_hold(rng)
    fired = feed(det, t, gyro, acc)
    assert len(fired) == 1  # fires once until reset
    latency = fired[0] - 1.0
    # the mean falls below 2 m/s² once ~(g - 2)/g of the window is free fall: ~40 ms
    assert 0.03 < latency <= 0.05
    assert det.launched and det.t_launch == fired[0] and det.fired_by == "eq29"
    det.reset()
    assert not det.launched and det.t_launch is None


def test_fast_window_fires_about_its_window_after_release_before_eq29():
    t, gyro, acc = free_fall_after_hold(np.random.default_rng(20))
    paper = feed(detector(params(fast_window=0.0)), t, gyro, acc)
    det = detector(params(fast_window=0.025, fast_t_launch=1.25))
    fast = feed(det, t, gyro, acc)
    assert len(fast) == 1 and det.fired_by == "fast_window"
    # its mean falls below 1.25 m/s² once ~(g - 1.25)/g of its 25 ms is free fall: ~22 ms
    assert 0.018 < fast[0] - 1.0 <= 0.025
    assert fast[0] < paper[0] - 0.015


def test_fast_window_ignores_a_hand_flick_dip_that_a_free_fall_would_trigger():
    """A fast hand flick dips |a| to ~1 m/s² for 20 ms (BROAD trial 07, data/real): the
    stricter threshold keeps the fast window off it; the same level sustained fires it."""
    t = np.arange(600) * DT
    acc = np.tile([0.0, 0.0, G], (600, 1))
    dip = (t >= 0.5) & (t < 0.52)  # 10 samples at 1 m/s², ramps of 6 ms on either side
    acc[dip, 2] = 1.0
    for k, v in enumerate((7.0, 5.0, 3.0)):
        acc[np.flatnonzero(dip)[0] - 3 + k, 2] = v
        acc[np.flatnonzero(dip)[-1] + 3 - k, 2] = v
    gyro = np.zeros((600, 3))
    p = params(lever_arm_compensation=False, fast_window=0.025, fast_t_launch=1.25)
    assert feed(detector(p), t, gyro, acc) == []
    assert feed(detector(replace(p, fast_t_launch=2.0)), t, gyro, acc)  # (29)'s threshold would fire
    acc[t >= 0.52, 2] = 1.0  # the dip goes on: a release
    fired = feed(detector(p), t, gyro, acc)
    assert fired and 0.5 < fired[0] < 0.53


def test_eq29_with_idle_thrust_fires_on_c_idle_free_fall():
    c_idle = 1.116
    det = detector(params(c_idle=c_idle, lever_arm_compensation=False))
    t = np.arange(600) * DT
    acc = np.where((t >= 0.6)[:, None], [0.0, 0.0, c_idle], [0.0, 0.0, G])  # idling rotors in free fall
    fired = feed(det, t, np.zeros((600, 3)), acc)
    assert fired and fired[0] > 0.6


def hand_motion(rng, duration):
    """Held, carried, swung, lowered and put down: hand accelerations up to ~5 m/s² at
    0.3–3 Hz, hand rotation up to ~3 rad/s, and put-down impacts, with the IMU lever arm."""
    n = int(duration / DT)
    t = np.arange(n) * DT
    a_W = np.zeros((n, 3))
    w_B = np.zeros((n, 3))
    for _ in range(12):
        f = rng.uniform(0.3, 3.0)
        amp = rng.uniform(0.2, 1.5)
        a_W += amp * np.sin(2 * np.pi * f * t[:, None] + rng.uniform(0, 2 * np.pi, 3))
        w_B += rng.uniform(0.05, 0.8) * np.sin(
            2 * np.pi * rng.uniform(0.2, 2.0) * t[:, None] + rng.uniform(0, 2 * np.pi, 3)
        )
    for t_down in rng.uniform(1.0, duration - 1.0, 8):  # put down: brief lowering, then impact
        sel = (t >= t_down) & (t < t_down + 0.15)
        a_W[sel, 2] -= 3.0
        imp = (t >= t_down + 0.15) & (t < t_down + 0.17)
        a_W[imp, 2] += 25.0
    w_dot = np.gradient(w_B, t, axis=0)
    # the orientation only rotates the vector; its norm is what (29) sees
    f_B = a_W + np.array([0.0, 0.0, G])
    acc = f_B + np.cross(w_dot, R_IMU) + np.cross(w_B, np.cross(w_B, R_IMU)) + rng.normal(0, 0.3, (n, 3))
    return t, w_B + rng.normal(0, 0.005, (n, 3)), acc


@pytest.mark.parametrize("compensated", [False, True])
def test_eq29_no_trigger_in_60_s_held_carried_put_down_seeded(compensated):
    rng = np.random.default_rng(21)
    t, gyro, acc = hand_motion(rng, 60.0)
    assert np.linalg.norm(acc, axis=1).max() > 20.0 and np.abs(gyro).max() > 1.0  # not a gentle test
    det = detector(params(lever_arm_compensation=compensated))
    assert feed(det, t, gyro, acc) == []
    assert det.last_mean > 5.0


def test_lever_arm_compensation_fires_in_a_13_rad_s_tumble_where_eq29_does_not():
    rng = np.random.default_rng(22)
    n_rest, n_fall = 500, 150
    w_fall, wd_fall = tumble(np.array([11.0, -6.0, 2.5]), n_fall)  # 12.8 rad/s
    assert 12.0 < np.linalg.norm(w_fall[0]) < 14.0
    gyro = np.vstack([np.zeros((n_rest, 3)), w_fall]) + rng.normal(0, 0.005, (n_rest + n_fall, 3))
    acc_fall = np.array([lever_arm_specific_force(w, wd, R_IMU) for w, wd in zip(w_fall, wd_fall)])
    acc = np.vstack([np.tile([0.0, 0.0, G], (n_rest, 1)), acc_fall]) + rng.normal(
        0, 0.2, (n_rest + n_fall, 3)
    )
    assert np.linalg.norm(acc_fall, axis=1).mean() > 2.5  # what the IMU reads in free fall
    t = np.arange(n_rest + n_fall) * DT
    t_release = n_rest * DT
    assert feed(detector(params(lever_arm_compensation=False)), t, gyro, acc) == []
    fired = feed(detector(params(lever_arm_compensation=True)), t, gyro, acc)
    assert fired and t_release < fired[0] <= t_release + 0.05


def tumble_imu(rng, w0, r_true, n_rest=500, n_fall=150):
    """Rest on the ground, then a torque-free tumble read by an IMU at r_true from the centre."""
    w_fall, wd_fall = tumble(np.array(w0), n_fall)
    gyro = np.vstack([np.zeros((n_rest, 3)), w_fall]) + rng.normal(0, 0.005, (n_rest + n_fall, 3))
    acc_fall = np.array([lever_arm_specific_force(w, wd, r_true) for w, wd in zip(w_fall, wd_fall)])
    acc = np.vstack([np.tile([0.0, 0.0, G], (n_rest, 1)), acc_fall]) + rng.normal(
        0, 0.2, (n_rest + n_fall, 3)
    )
    return np.arange(n_rest + n_fall) * DT, gyro, acc, n_rest * DT


def test_tumbling_test_fires_where_a_2_cm_error_in_r_keeps_the_compensated_eq29_off():
    """The believed r is 1.9 cm off the true one (centre of mass and IMU mounting), across the
    spin axis: at 12.8 rad/s the compensated norm keeps |ω|² δr of 2.5-3 m/s², above (29)'s threshold."""
    rng = np.random.default_rng(24)
    r_true = R_IMU + np.array([0.009, 0.0165, 0.0])  # ⊥ the initial ω
    t, gyro, acc, t_release = tumble_imu(rng, [11.0, -6.0, 2.5], r_true)
    off = detector(params(lever_arm_uncertainty=0.0))
    assert feed(off, t, gyro, acc) == [] and off.last_mean > off.params.threshold + 0.3
    det = detector(params())
    fired = feed(det, t, gyro, acc)
    assert det.params.lever_arm_uncertainty > 0.0 and det.fired_by == "tumbling"
    assert fired and t_release < fired[0] <= t_release + 0.06
    assert det.last_torque_res < det.params.tumble_torque_free_max


def test_tumbling_test_ignores_a_fast_hand_rotation_that_its_widening_alone_would_let_through():
    """A hand turning the IMU back and forth at up to 20 rad/s, 4 Hz, while |a| stays at
    3.5 m/s² (a BROAD 07-like flick, held longer): below the widened threshold, but the
    hand's torque (|ω̇| ≈ 500 rad/s²) is far from a torque-free spin."""
    rng = np.random.default_rng(25)
    n = 1000
    t = np.arange(n) * DT
    axis = np.array([0.6, 0.8, 0.0])
    gyro = np.outer(20.0 * np.sin(2 * np.pi * 4.0 * t), axis) + rng.normal(0, 0.005, (n, 3))
    acc = np.tile([0.0, 0.0, 3.5], (n, 1)) + rng.normal(0, 0.2, (n, 3))
    p = params(lever_arm=(0.0, 0.0, 0.0))
    assert p.threshold < 3.5 < p.threshold + p.tumble_widen_max
    assert feed(detector(p), t, gyro, acc) == []
    ungated = detector(replace(p, tumble_torque_free_max=1e9))
    assert feed(ungated, t, gyro, acc) and ungated.fired_by == "tumbling"


def test_the_tumbling_test_needs_the_inertia_and_is_off_without_the_compensation():
    with pytest.raises(ConfigError, match="inertia"):
        LaunchDetector(params())
    LaunchDetector(params(lever_arm_compensation=False))  # off: no inertia needed
    LaunchDetector(params(lever_arm_uncertainty=0.0))


def test_estimate_lever_arm_recovers_r_from_a_tumble_seeded():
    rng = np.random.default_rng(23)
    w, wd = tumble(np.array([8.0, -9.0, 3.0]), 125)  # 0.25 s ballistic
    acc = np.array([lever_arm_specific_force(a, b, R_IMU) for a, b in zip(w, wd)]) + rng.normal(
        0, 0.3, (125, 3)
    )
    t = np.arange(125) * DT
    fit = estimate_lever_arm(t, w + rng.normal(0, 0.005, (125, 3)), acc)
    np.testing.assert_allclose(fit.r_B, R_IMU, atol=1.5e-3)
    assert fit.rms_after < 0.5 * fit.rms_before and fit.n == 125
    with pytest.raises(ValueError, match="at least 5"):
        estimate_lever_arm(t[:3], w[:3], acc[:3])


@pytest.mark.parametrize("fast_window", [0.0, 0.025])
def test_window_must_be_covered_before_firing_and_after_a_gap(fast_window):
    det = detector(params(lever_arm_compensation=False, fast_window=fast_window))
    assert not det.update_imu(ImuSample(0.0, np.zeros(3), np.zeros(3)))  # first sample: free fall
    t = DT * np.arange(1, 10)
    assert feed(det, t, np.zeros((9, 3)), np.zeros((9, 3))) == []  # 20 ms < 0.9 x 50 ms and 0.9 x 25 ms
    det.reset()
    feed(det, DT * np.arange(100), np.zeros((100, 3)), np.tile([0, 0, G], (100, 1)))
    # a 60 ms gap, then free-fall samples: the window holds only new samples, not yet covering it
    assert not det.update_imu(ImuSample(0.26, np.zeros(3), np.zeros(3)))
    assert math.isnan(det.last_mean) and math.isnan(det.last_fast_mean)


def test_nan_samples_are_skipped_and_counted():
    det = detector(params())
    t = np.arange(200) * DT
    acc = np.tile([0.0, 0.0, G], (200, 1))
    acc[50:60] = np.nan
    gyro = np.zeros((200, 3))
    gyro[100, 1] = np.inf
    assert feed(det, t, gyro, acc) == []
    assert det.n_skipped_nonfinite == 11 and det.n_samples == 189


def test_params_validation():
    with pytest.raises(ConfigError, match="window"):
        params(window=0.0)
    with pytest.raises(ConfigError, match="lever_arm"):
        params(lever_arm=(0.0, 0.0))
    with pytest.raises(ConfigError, match="fast_window"):
        params(fast_window=0.06)  # longer than (29)'s window
    with pytest.raises(ConfigError, match="fast_t_launch"):
        params(fast_t_launch=0.0)
    p = load_estimation_params().launch
    assert p.window == 0.05 and p.t_launch == 2.0  # the paper's values


def test_exact_resum_of_the_ring_buffer_equals_math_fsum():
    """The detector's periodic re-sum (``exact_sum``, compiled) rounds as ``math.fsum`` does,
    on values of mixed magnitudes that start anywhere in the ring and wrap around it."""
    from quadrecover.onboard.recovery.launch import exact_sum

    rng = np.random.default_rng(0)
    cap = 64
    for _ in range(500):
        x = rng.standard_normal(cap) * 10.0 ** rng.integers(-8, 9, cap)
        start, n = int(rng.integers(0, cap)), int(rng.integers(0, cap + 1))
        values = [x[(start + j) % cap] for j in range(n)]
        assert exact_sum(x, start, n) == math.fsum(values)
    # a sum plain left-to-right addition gets wrong
    x = np.array([1e16, 1.0, -1e16, 1.0])
    assert exact_sum(x, 0, 4) == 2.0 and sum(x) != 2.0
