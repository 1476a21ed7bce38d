"""Body-rate controller (21)."""

import numpy as np
import pytest

from quadrecover.config import ConfigError
from quadrecover.onboard.control.rates import RateGains, body_torque
from quadrecover.vehicle import load_vehicle

GAINS = RateGains(p_pq=20.0, p_r=5.0)
J = (2.5e-3, 2.8e-3, 4.6e-3)


def test_eq21_zero_rate_error_leaves_gyroscopic_term():
    omega = np.array([3.0, -2.0, 7.0])
    tau = body_torque(omega, omega, J, GAINS)
    Jm = np.diag(J)
    np.testing.assert_allclose(tau, np.cross(omega, Jm @ omega), atol=1e-15)


def test_eq21_at_rest_is_J_P_att_times_the_rate_error():
    tau = body_torque((1.0, -2.0, 0.5), (0.0, 0.0, 0.0), J, GAINS)
    np.testing.assert_allclose(tau, [J[0] * 20.0 * 1.0, J[1] * 20.0 * -2.0, J[2] * 5.0 * 0.5])


def test_eq21_matches_the_matrix_form():
    rng = np.random.default_rng(0)
    Jm = np.diag(J)
    P = np.diag([GAINS.p_pq, GAINS.p_pq, GAINS.p_r])
    for _ in range(20):
        w_des, w = rng.normal(size=(2, 3)) * 10
        np.testing.assert_allclose(
            body_torque(w_des, w, J, GAINS), Jm @ P @ (w_des - w) + np.cross(w, Jm @ w), atol=1e-12
        )


def test_eq21_feedback_linearises_the_rotational_dynamics_of_eq4():
    # with tau of (21) in (4), omega_dot = P_att (omega_des - omega): the gyroscopic term cancels
    v = load_vehicle()
    Jm = v.J
    rng = np.random.default_rng(1)
    for _ in range(10):
        w_des, w = rng.normal(size=(2, 3)) * 10
        tau = np.array(body_torque(w_des, w, v.inertia, GAINS))
        w_dot = np.linalg.solve(Jm, tau - np.cross(w, Jm @ w))  # (4)
        np.testing.assert_allclose(w_dot, [20.0, 20.0, 5.0] * (w_des - w), atol=1e-9)


def test_rate_gains_are_validated():
    with pytest.raises(ConfigError):
        RateGains(p_pq=-1.0, p_r=5.0)
    with pytest.raises(ConfigError):
        RateGains(p_pq=20.0, p_r=float("inf"))


def test_spin_lead_zero_is_the_paper_cascade_and_rotates_by_minus_r_T():
    from quadrecover.onboard.control.rates import spin_lead

    assert spin_lead((1.0, 2.0, 3.0), 10.0, 0.0) == (1.0, 2.0, 3.0)
    p, q, r = spin_lead((1.0, 0.0, 0.5), 10.0, 0.05)  # spinning +10 rad/s: lead by -0.5 rad
    assert (p, q, r) == pytest.approx((np.cos(-0.5), np.sin(-0.5), 0.5))
    assert np.hypot(p, q) == pytest.approx(1.0)  # magnitude kept


def test_stage1_thrust_paper_and_tilt_shaped():
    import math

    from quadrecover.onboard.control.thrust import ThrustParams, stage1_thrust
    from quadrecover.vehicle import G

    paper = ThrustParams(
        c_max=20.0,
        c_max_recovery=20.0,
        stage1_thrust="paper",
        stage1_tilt_exponent=1.0,
        stage1_brake_gain=6.0,
    )
    shaped = ThrustParams(
        c_max=20.0,
        c_max_recovery=20.0,
        stage1_thrust="tilt_shaped",
        stage1_tilt_exponent=1.0,
        stage1_brake_gain=6.0,
    )
    step = ThrustParams(
        c_max=20.0,
        c_max_recovery=20.0,
        stage1_thrust="tilt_shaped",
        stage1_tilt_exponent=0.0,
        stage1_brake_gain=6.0,
    )
    c_idle = 1.116
    for cos_t in (1.0, 0.3, 0.0, -1.0):
        assert stage1_thrust(cos_t, paper, c_idle) == G  # Sec. III-B 1: c = g
    assert stage1_thrust(1.0, shaped, c_idle) == pytest.approx(G)
    assert stage1_thrust(0.5, shaped, c_idle) == pytest.approx(G * 0.5)
    assert stage1_thrust(0.05, shaped, c_idle) == pytest.approx(c_idle)  # never below idle
    assert stage1_thrust(-0.7, shaped, c_idle) == c_idle  # thrust axis down: idle
    assert stage1_thrust(math.cos(1.5), step, c_idle) == pytest.approx(G)  # k = 0: g above the horizon
    assert stage1_thrust(math.cos(1.7), step, c_idle) == c_idle
    with pytest.raises(ConfigError):
        ThrustParams(
            c_max=20.0,
            c_max_recovery=20.0,
            stage1_thrust="fast",
            stage1_tilt_exponent=1.0,
            stage1_brake_gain=6.0,
        )


def test_the_damping_term_is_minus_J_d_pq_times_the_angular_acceleration_about_x_and_y():
    from quadrecover.onboard.control.rates import body_torque_k

    w_des, w, w_dot = (1.0, -2.0, 0.5), (0.3, 0.2, -0.1), (40.0, -25.0, 100.0)
    plain = np.array(body_torque_k(w_des, w, J, 20.0, 5.0, (0.0, 0.0, 0.0), 0.0))
    damped = np.array(body_torque_k(w_des, w, J, 20.0, 5.0, w_dot, 1.5))
    np.testing.assert_allclose(damped - plain, [-J[0] * 1.5 * 40.0, -J[1] * 1.5 * -25.0, 0.0], atol=1e-15)


def _rate_step_overshoot(p_pq, d_pq, motor_tau, dt=0.0005, t_end=0.5):
    """Roll-rate step response of (21) with the damping term through first-order motors."""
    from quadrecover.onboard.control.rates import body_torque_k

    w = w_prev = tau_act = 0.0
    peak = 0.0
    for _ in range(int(t_end / dt)):
        w_dot = (w - w_prev) / dt
        tau = body_torque_k((1.0, 0.0, 0.0), (w, 0.0, 0.0), J, p_pq, 5.0, (w_dot, 0.0, 0.0), d_pq)[0]
        tau_act += dt / motor_tau * (tau - tau_act)
        w_prev, w = w, w + dt * tau_act / J[0]
        peak = max(peak, w)
    return peak - 1.0, w


def test_the_damping_term_keeps_a_rate_step_damped_on_motors_twice_as_slow_as_believed():
    # T s^2 + (1 + d_pq) s + p_pq: at 60 ms, 30/s alone overshoots by about 30 %; d_pq = 1 with
    # p_pq = 45 (control.yaml) has damping 0.61, about 9 %, and settles as well
    slow_paper, end_paper = _rate_step_overshoot(30.0, 0.0, 0.06)
    slow_damped, end_damped = _rate_step_overshoot(45.0, 1.0, 0.06)
    assert slow_paper > 0.25
    assert slow_damped < 0.12
    assert end_damped == pytest.approx(1.0, abs=0.01) and end_paper == pytest.approx(1.0, abs=0.02)
