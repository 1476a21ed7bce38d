"""Quaternion helpers against closed forms (Sec. II-A conventions: Hamilton, [w, x, y, z])."""

import math

import numpy as np
import pytest

from quadrecover import geometry as g


def random_q(rng):
    q = rng.normal(size=4)
    return q / np.linalg.norm(q)


def test_rotate_matches_matrix_and_inverse():
    rng = np.random.default_rng(1)
    for _ in range(50):
        q = random_q(rng)
        v = rng.normal(size=3)
        np.testing.assert_allclose(g.q_rotate(q, v), g.q_to_rot(q) @ v, atol=1e-12)
        np.testing.assert_allclose(g.q_rotate_inv(q, g.q_rotate(q, v)), v, atol=1e-12)


def test_quarter_turn_about_z_maps_x_to_y():
    q = g.q_from_axis_angle([0, 0, 1], math.pi / 2)
    np.testing.assert_allclose(g.q_rotate(q, np.array([1.0, 0, 0])), [0, 1, 0], atol=1e-12)


def test_product_composes_rotations():
    rng = np.random.default_rng(2)
    q1, q2 = random_q(rng), random_q(rng)
    np.testing.assert_allclose(g.q_to_rot(g.q_mul(q1, q2)), g.q_to_rot(q1) @ g.q_to_rot(q2), atol=1e-12)


def test_rot_to_q_round_trip_including_half_turns():
    rng = np.random.default_rng(3)
    qs = [random_q(rng) for _ in range(50)] + [
        np.array([0.0, 1, 0, 0]),
        np.array([0.0, 0, 1, 0]),
        np.array([0.0, 0, 0, 1]),
    ]
    for q in qs:
        assert g.q_angle(g.rot_to_q(g.q_to_rot(q)), q) < 1e-9


def test_eq5_lambda_equals_half_q_times_omega():
    rng = np.random.default_rng(4)
    q, w = random_q(rng), rng.normal(size=3)
    np.testing.assert_allclose(g.lambda_matrix(w) @ q, g.q_dot(q, w), atol=1e-12)


def test_exp_log_round_trip_and_antipodal_equal():
    rng = np.random.default_rng(5)
    for _ in range(20):
        v = rng.normal(size=3)
        v *= min(1.0, 3.0 / np.linalg.norm(v))
        np.testing.assert_allclose(g.q_log(g.q_exp(v)), v, atol=1e-10)
    q = random_q(rng)
    assert g.q_angle(q, -q) == pytest.approx(0.0, abs=1e-7)


def test_tilt_and_body_z():
    assert g.tilt_angle(g.IDENTITY_Q) == 0.0
    upside_down = g.q_from_axis_angle([1, 0, 0], math.pi)
    assert g.tilt_angle(upside_down) == pytest.approx(math.pi)
    q = g.q_from_rpy(0.3, -0.2, 1.0)
    np.testing.assert_allclose(g.body_z(q), g.q_rotate(q, g.E_Z), atol=1e-12)
    np.testing.assert_allclose(g.roll_pitch_yaw(q), (0.3, -0.2, 1.0), atol=1e-12)
