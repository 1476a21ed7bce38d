"""Attitude controller (10)-(20): error quaternions, the two rate laws and their special cases."""

import math

import numpy as np
import pytest

from quadrecover.geometry import (
    body_z,
    q_exp,
    q_from_axis_angle,
    q_from_rpy,
    q_mul,
    q_normalize,
    q_rotate,
    q_rotate_inv,
    q_to_rot,
    rot_to_q,
    tilt_angle,
)
from quadrecover.onboard.control import _quat
from quadrecover.onboard.control.attitude import (
    AttitudeGains,
    attitude_rates,
    attitude_rates_composed,
    desired_attitude,
    desired_body_z,
    predict_attitude,
    prediction_horizon,
    roll_pitch_error,
    roll_pitch_rates,
    yaw_error,
    yaw_rate,
)

GAINS = AttitudeGains(p_rp=12.0, p_yaw=5.0, omega_xy_max=1e3, omega_z_max=1e3)
LEVEL = np.array([1.0, 0.0, 0.0, 0.0])


def random_q(rng):
    return q_normalize(rng.normal(size=4))


def random_unit(rng):
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def test_fast_quaternion_helpers_agree_with_geometry():
    rng = np.random.default_rng(0)
    for _ in range(50):
        a, b = random_q(rng), random_q(rng)
        v = rng.normal(size=3)
        np.testing.assert_allclose(_quat.qmul(a, b), q_mul(a, b), atol=1e-14)
        np.testing.assert_allclose(_quat.rotate(a, v), q_rotate(a, v), atol=1e-12)
        np.testing.assert_allclose(_quat.rotate_inv(a, v), q_rotate_inv(a, v), atol=1e-12)
        np.testing.assert_allclose(_quat.body_z(a), body_z(a), atol=1e-14)
        assert _quat.tilt(a) == pytest.approx(tilt_angle(a), abs=1e-12)
        R = q_to_rot(a)
        np.testing.assert_allclose(_quat.from_axes(R[:, 0], R[:, 1], R[:, 2]), rot_to_q(R), atol=1e-12)


def test_eq10_desired_body_z_is_the_unit_a_des():
    assert desired_body_z((0.0, 3.0, 4.0)) == pytest.approx((0.0, 0.6, 0.8))
    assert desired_body_z((0.0, 0.0, 0.0)) == (0.0, 0.0, 1.0)  # no direction asked: stay level


def test_eq14_q_e_rp_has_zero_z():
    rng = np.random.default_rng(1)
    for _ in range(200):
        q_e = roll_pitch_error(random_q(rng), random_unit(rng))
        assert q_e[3] == 0.0
        assert math.fsum(c * c for c in q_e) == pytest.approx(1.0, abs=1e-12)


def test_eq11_14_q_e_rp_rotates_body_z_onto_the_desired_axis():
    rng = np.random.default_rng(2)
    for _ in range(200):
        q = random_q(rng)
        ez_des = random_unit(rng)
        q_e = np.array(roll_pitch_error(q, ez_des))
        np.testing.assert_allclose(body_z(q_mul(q, q_e)), ez_des, atol=1e-9)


def test_eq11_13_body_frame_shortcut_equals_the_world_frame_construction():
    # (11)-(13) as written: alpha from the dot product, n in the world frame, then rotated
    rng = np.random.default_rng(3)
    for _ in range(100):
        q = random_q(rng)
        ez_des = random_unit(rng)
        ez = body_z(q)
        alpha = math.acos(np.clip(ez @ ez_des, -1.0, 1.0))  # (11)
        n = np.cross(ez, ez_des)
        n /= np.linalg.norm(n)  # (12)
        n_B = q_rotate_inv(q, n)  # (13)
        expected = np.concatenate([[math.cos(alpha / 2)], n_B * math.sin(alpha / 2)])  # (14)
        np.testing.assert_allclose(roll_pitch_error(q, ez_des), expected, atol=1e-9)


def test_eq14_alpha_zero_gives_the_identity():
    rng = np.random.default_rng(4)
    for _ in range(20):
        q = random_q(rng)
        assert roll_pitch_error(q, body_z(q)) == (1.0, 0.0, 0.0, 0.0)


def test_eq14_alpha_pi_rotates_about_the_body_x_axis():
    upside_down = q_from_axis_angle([1.0, 1.0, 0.0], math.pi)
    q_e = roll_pitch_error(upside_down, (0.0, 0.0, 1.0))
    assert q_e == (0.0, 1.0, 0.0, 0.0)
    np.testing.assert_allclose(body_z(q_mul(upside_down, np.array(q_e))), [0, 0, 1], atol=1e-12)
    p, q = roll_pitch_rates(q_e, GAINS.p_rp)
    assert (p, q) == (2.0 * GAINS.p_rp, 0.0)


def test_eq15_sign_flip_for_negative_w():
    rng = np.random.default_rng(5)
    for _ in range(50):
        q_e = roll_pitch_error(random_q(rng), random_unit(rng))
        neg = tuple(-c for c in q_e)  # the same rotation
        assert roll_pitch_rates(neg, GAINS.p_rp) == pytest.approx(roll_pitch_rates(q_e, GAINS.p_rp))
    # a rotation by 270 deg about x (w < 0) is commanded the short way: -90 deg about x
    q_e = q_from_axis_angle([1.0, 0.0, 0.0], 1.5 * math.pi)
    assert q_e[0] < 0
    p, q = roll_pitch_rates(q_e, GAINS.p_rp)
    assert p < 0 and q == pytest.approx(0.0)


def test_eq15_small_errors_give_rates_proportional_to_the_angle():
    angle = 1e-3
    q = q_from_axis_angle([0.0, 1.0, 0.0], angle)  # pitched by +angle
    p, qd = roll_pitch_rates(roll_pitch_error(q, (0.0, 0.0, 1.0)), GAINS.p_rp)
    assert p == pytest.approx(0.0, abs=1e-12)
    assert qd == pytest.approx(-GAINS.p_rp * angle, rel=1e-6)


def test_eq16_19_desired_attitude_has_the_desired_body_z_and_heading():
    rng = np.random.default_rng(6)
    for _ in range(100):
        ez_des = random_unit(rng)
        psi = rng.uniform(-math.pi, math.pi)
        q_des = desired_attitude(ez_des, psi)
        R = q_to_rot(np.array(q_des))
        np.testing.assert_allclose(R[:, 2], ez_des, atol=1e-9)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)
        assert np.linalg.det(R) == pytest.approx(1.0)
        # (18): the desired x axis lies in the plane of e_x^C and e_z^W, and projects onto +e_x^C
        ex_c = np.array([math.cos(psi), math.sin(psi), 0.0])
        ey_c = np.array([-math.sin(psi), math.cos(psi), 0.0])
        assert R[:, 0] @ ey_c == pytest.approx(0.0, abs=1e-9)
        assert R[:, 0] @ ex_c > 0.0
        assert _quat.heading(q_des) == pytest.approx(psi, abs=1e-9)


def test_eq18_downward_desired_z_axis_negates_the_x_axis():
    psi = 0.3
    ez_des = np.array([0.2, -0.1, -0.9])
    ez_des /= np.linalg.norm(ez_des)
    R = q_to_rot(np.array(desired_attitude(ez_des, psi)))
    ex_c = np.array([math.cos(psi), math.sin(psi), 0.0])
    ey_c = np.array([-math.sin(psi), math.cos(psi), 0.0])
    raw = np.cross(ey_c, ez_des)
    assert raw @ ex_c < 0  # what (18) alone gives
    assert R[:, 0] @ ex_c > 0  # after the negation
    np.testing.assert_allclose(R[:, 0], -raw / np.linalg.norm(raw), atol=1e-9)
    np.testing.assert_allclose(R[:, 2], ez_des, atol=1e-9)


def test_eq18_zero_cross_product_gives_zero_yaw_rate():
    psi = 0.7
    ey_c = (-math.sin(psi), math.cos(psi), 0.0)
    assert desired_attitude(ey_c, psi) is None
    # body z already on e_y^C: no roll/pitch error, and r_des = 0 although heading is set
    q = rot_to_q(np.column_stack([[math.cos(psi), math.sin(psi), 0.0], [0.0, 0.0, -1.0], ey_c]))
    np.testing.assert_allclose(body_z(q), ey_c, atol=1e-12)
    rates = attitude_rates(q, np.array(ey_c) * 9.81, psi, GAINS)
    assert rates == pytest.approx((0.0, 0.0, 0.0), abs=1e-6)


def test_eq20_yaw_error_has_zero_xy():
    rng = np.random.default_rng(7)
    for _ in range(200):
        q = random_q(rng)
        ez_des = random_unit(rng)
        psi = rng.uniform(-math.pi, math.pi)
        q_e_rp = roll_pitch_error(q, ez_des)
        q_e_y = yaw_error(q, q_e_rp, desired_attitude(ez_des, psi))
        assert q_e_y[1] == pytest.approx(0.0, abs=1e-9)
        assert q_e_y[2] == pytest.approx(0.0, abs=1e-9)


def test_eq20_yaw_law_turns_towards_the_reference_heading_the_short_way():
    level_heading_0 = LEVEL
    r = yaw_rate(
        yaw_error(level_heading_0, (1.0, 0.0, 0.0, 0.0), desired_attitude((0, 0, 1), 0.5)), GAINS.p_yaw
    )
    assert r == pytest.approx(2 * GAINS.p_yaw * math.sin(0.25))
    # 350 deg away is 10 deg the other way
    q = q_from_axis_angle([0, 0, 1], math.radians(175))
    r = attitude_rates(q, (0, 0, 9.81), math.radians(-175), GAINS)[2]
    assert r > 0 and r == pytest.approx(2 * GAINS.p_yaw * math.sin(math.radians(5)), rel=1e-6)


def test_attitude_rates_heading_free_gives_zero_yaw_rate_and_limits_apply():
    q = q_from_rpy(0.4, -0.3, 1.0)
    assert attitude_rates(q, (1.0, 2.0, 9.0), math.nan, GAINS)[2] == 0.0
    lim = AttitudeGains(p_rp=12.0, p_yaw=5.0, omega_xy_max=3.0, omega_z_max=0.5)
    p, qr, r = attitude_rates(q_from_axis_angle([1, 0, 0], 2.0), (0, 0, 9.81), 2.5, lim)
    assert math.hypot(p, qr) == pytest.approx(3.0)
    assert abs(r) <= 0.5


def test_eq10_20_perfect_rate_tracking_converges_from_any_attitude():
    # GIVEN the body rates followed exactly, WHEN integrating (3) from random attitudes
    # (including exactly upside down), THEN body z reaches e_z,des and the heading psi_ref
    rng = np.random.default_rng(8)
    starts = [random_q(rng) for _ in range(8)] + [
        q_from_axis_angle([1, 0, 0], math.pi),
        q_from_axis_angle([0.3, -1, 0], math.pi),
    ]
    dt = 0.002
    for q in starts:
        psi = rng.uniform(-math.pi, math.pi)
        for _ in range(1200):
            w = attitude_rates(q, (0.0, 0.0, 9.81), psi, GAINS)
            q = _quat.qnormalize(_quat.qmul(q, q_exp(np.array(w) * dt)))
        assert tilt_angle(q) < 1e-3
        assert _quat.heading(q) == pytest.approx(psi, abs=1e-3)


def test_fused_attitude_rates_equal_the_per_equation_composition():
    rng = np.random.default_rng(9)
    lim = AttitudeGains(p_rp=12.0, p_yaw=5.0, omega_xy_max=20.0, omega_z_max=3.0)
    cases = [(random_q(rng), rng.normal(size=3) * 5, rng.uniform(-4, 4)) for _ in range(300)]
    cases += [
        (q_from_axis_angle([1, 1, 0], math.pi), (0, 0, 9.81), 0.2),
        (LEVEL, (0, 0, 9.81), math.nan),
        (LEVEL, (0, 0, 0), 1.0),
    ]
    for q, a, psi in cases:
        for gains in (GAINS, lim):
            np.testing.assert_allclose(
                attitude_rates(q, a, psi, gains), attitude_rates_composed(q, a, psi, gains), atol=1e-9
            )


def test_predicted_attitude_is_the_constant_rate_rotation_ahead():
    q = q_from_rpy(0.4, -1.2, 2.0)
    w = np.array([3.0, -7.0, 9.5])
    T = 0.05
    assert np.allclose(predict_attitude(q, w, T), q_mul(q, q_exp(w * T)), atol=1e-12)
    assert predict_attitude(q, w, 0.0) == tuple(q)
    assert predict_attitude(q, (0.0, 0.0, 0.0), T) == tuple(q)
    # tumbling back towards level at 10 rad/s from 100 deg of roll: 0.05 s ahead is 71.4 deg
    q_roll = q_from_rpy(math.radians(100.0), 0.0, 0.0)
    assert math.degrees(
        tilt_angle(np.array(predict_attitude(q_roll, (-10.0, 0.0, 0.0), T)))
    ) == pytest.approx(100.0 - math.degrees(0.5))


def test_prediction_horizon_is_full_below_the_horizon_and_fades_to_zero_near_level():
    lo = math.radians(20.0)
    assert prediction_horizon(math.radians(170.0), 0.05, lo) == 0.05
    assert prediction_horizon(math.pi / 2, 0.05, lo) == pytest.approx(0.05)
    assert prediction_horizon(math.radians(55.0), 0.05, lo) == pytest.approx(
        0.025
    )  # halfway from 20 to 90 deg
    assert prediction_horizon(math.radians(20.0), 0.05, lo) == 0.0
    assert prediction_horizon(math.radians(5.0), 0.05, lo) == 0.0
