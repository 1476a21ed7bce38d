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
        np.testing.assert_allclose(body_torque(w_des, w, J, GAINS), Jm @ P @ (w_des - w) + np.cross(w, Jm @ w), atol=1e-12)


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
