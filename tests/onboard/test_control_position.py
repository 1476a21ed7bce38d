"""Position controller (8)-(9): the PD law, its stage masks and the thrust projection."""

import dataclasses
import math

import numpy as np
import pytest

from quadrecover.config import ConfigError
from quadrecover.geometry import body_z, q_from_axis_angle, q_from_rpy
from quadrecover.onboard.control.position import (
    FULL_MASK,
    AccelerationLimits,
    GainMask,
    PositionGains,
    collective_thrust,
    desired_acceleration,
    limit_acceleration,
)
from quadrecover.vehicle import G

GAINS = PositionGains(
    p_xy=10.0,
    p_z=15.0,
    d_xy=4.0,
    d_z=6.0,
    max_position_error_xy=100.0,
    max_position_error_z=100.0,
    max_velocity_error_xy=100.0,
    max_velocity_error_z=100.0,
    d_z_quadratic=0.0,
    i_xy=0.0,
    max_integral_xy=3.0,
    i_z=0.0,
    max_integral_z=2.0,
)
NAN3 = (math.nan, math.nan, math.nan)


def test_eq8_matches_the_matrix_form():
    # GIVEN random references and estimates, WHEN (8) runs unsaturated, THEN it equals
    # P_pos (r_ref - r) + D_pos (v_ref - v) + a_ref - g with the diagonal gain matrices
    rng = np.random.default_rng(1)
    P = np.diag([GAINS.p_xy, GAINS.p_xy, GAINS.p_z])
    D = np.diag([GAINS.d_xy, GAINS.d_xy, GAINS.d_z])
    g = np.array([0.0, 0.0, -G])
    for _ in range(20):
        r_ref, r, v_ref, v, a_ref = rng.normal(size=(5, 3))
        expected = P @ (r_ref - r) + D @ (v_ref - v) + a_ref - g
        got = desired_acceleration(r_ref, r, v_ref, v, a_ref, GAINS, FULL_MASK)
        np.testing.assert_allclose(got, expected, atol=1e-12)


def test_eq8_zero_errors_give_gravity_compensation():
    a = desired_acceleration((1, 2, 3), (1, 2, 3), (0, 0, 0), (0, 0, 0), (0, 0, 0), GAINS)
    assert a == pytest.approx((0.0, 0.0, G))


def test_eq8_masked_terms_do_not_read_their_estimates():
    # stage 2 mask: only d_z; the unknown position and horizontal velocity are NaN
    mask = GainMask(p_xy=False, p_z=False, d_xy=False, d_z=True)
    a = desired_acceleration(NAN3, NAN3, (0, 0, 0), (math.nan, math.nan, -1.0), (0, 0, 0), GAINS, mask)
    assert a == pytest.approx((0.0, 0.0, G + GAINS.d_z * 1.0))


def test_eq8_each_mask_switches_exactly_its_term():
    r_ref, r, v_ref, v = (1.0, 2.0, 3.0), (0.0, 0.0, 0.0), (0.5, 0.5, 0.5), (0.0, 0.0, 0.0)
    base = (0.0, 0.0, G)
    cases = {
        GainMask(True, False, False, False): (GAINS.p_xy * 1, GAINS.p_xy * 2, 0.0),
        GainMask(False, True, False, False): (0.0, 0.0, GAINS.p_z * 3),
        GainMask(False, False, True, False): (GAINS.d_xy * 0.5, GAINS.d_xy * 0.5, 0.0),
        GainMask(False, False, False, True): (0.0, 0.0, GAINS.d_z * 0.5),
    }
    for mask, term in cases.items():
        a = desired_acceleration(r_ref, r, v_ref, v, (0, 0, 0), GAINS, mask)
        assert a == pytest.approx(tuple(b + t for b, t in zip(base, term))), mask


def test_eq8_errors_saturate_before_the_gains():
    gains = PositionGains(10.0, 15.0, 4.0, 6.0, 0.6, 0.3, 1.0, 0.75, 0.0, 0.0, 3.0, 0.0, 2.0)
    a = desired_acceleration(
        (10.0, 0.0, 10.0),
        (0, 0, 0),
        (0, 0, -10.0),
        (0, 0, 0),
        (0, 0, 0),
        gains,
        GainMask(True, True, False, True),
    )
    assert a[0] == pytest.approx(10.0 * 0.6)
    assert a[2] == pytest.approx(G + 15.0 * 0.3 - 6.0 * 0.75)
    # horizontal errors saturate as a vector, keeping direction
    a = desired_acceleration(
        (3.0, 4.0, 0.0),
        (0, 0, 0),
        (0, 0, 0),
        (0, 0, 0),
        (0, 0, 0),
        gains,
        GainMask(True, False, False, False),
    )
    assert math.hypot(a[0], a[1]) == pytest.approx(10.0 * 0.6)
    assert a[1] / a[0] == pytest.approx(4.0 / 3.0)


def test_acceleration_limit_never_points_the_thrust_axis_down():
    lim = AccelerationLimits(a_z_min=2.0, tilt_max=math.radians(35))
    a = limit_acceleration((0.0, 0.0, -30.0), lim)  # braking a fast climb
    assert a == (0.0, 0.0, 2.0)
    a = limit_acceleration((50.0, 0.0, 9.81), lim)
    assert math.atan2(math.hypot(a[0], a[1]), a[2]) == pytest.approx(math.radians(35))
    assert a[2] == 9.81
    a = limit_acceleration((1.0, -1.0, 9.81), lim)  # inside the cone: unchanged
    assert a == (1.0, -1.0, 9.81)


def test_eq9_projects_on_the_current_body_z_axis():
    rng = np.random.default_rng(2)
    for _ in range(20):
        q = q_from_rpy(*rng.uniform(-math.pi, math.pi, 3))
        a = rng.normal(size=3) * 5
        assert collective_thrust(a, q) == pytest.approx(float(a @ body_z(q)), abs=1e-12)
    # level: c = a_z; 90 deg roll: vertical a_des gives no thrust
    assert collective_thrust((0, 0, G), (1.0, 0.0, 0.0, 0.0)) == pytest.approx(G)
    assert collective_thrust((0, 0, G), q_from_axis_angle([1, 0, 0], math.pi / 2)) == pytest.approx(
        0.0, abs=1e-12
    )


def test_gains_reject_negative_or_nonfinite_values():
    with pytest.raises(ConfigError):
        PositionGains(-1.0, 15.0, 4.0, 6.0, 0.6, 0.3, 1.0, 0.75, 0.0, 0.0, 3.0, 0.0, 2.0)
    with pytest.raises(ConfigError):
        PositionGains(10.0, float("nan"), 4.0, 6.0, 0.6, 0.3, 1.0, 0.75, 0.0, 0.0, 3.0, 0.0, 2.0)
    with pytest.raises(ConfigError):
        AccelerationLimits(a_z_min=0.0, tilt_max=0.5)
    with pytest.raises(ConfigError):
        AccelerationLimits(a_z_min=1.0, tilt_max=2.0)


def test_stage2_quadratic_braking_adds_e_abs_e_only_without_the_height_term():
    # GIVEN k_q = 2 and a vertical velocity error e = +2 m/s (falling at 2 m/s, v_ref = 0)
    gains = dataclasses.replace(GAINS, d_z_quadratic=2.0)
    stage2 = GainMask(p_xy=False, p_z=False, d_xy=False, d_z=True)
    stage3 = GainMask(p_xy=False, p_z=True, d_xy=False, d_z=True)
    v_hat = (math.nan, math.nan, -2.0)
    r_hat = (math.nan, math.nan, 1.0)
    # WHEN stage 2 runs (no height term) THEN a_z = g + d_z e + k_q e|e|
    a2 = desired_acceleration(NAN3, r_hat, (0, 0, 0), v_hat, (0, 0, 0), gains, stage2)
    assert a2[2] == pytest.approx(G + 6.0 * 2.0 + 2.0 * 4.0)
    # the sign follows e: climbing at 2 m/s brakes downwards by the same amount
    a2_up = desired_acceleration(NAN3, r_hat, (0, 0, 0), (math.nan, math.nan, 2.0), (0, 0, 0), gains, stage2)
    assert a2_up[2] == pytest.approx(G - 6.0 * 2.0 - 2.0 * 4.0)
    # WHEN the height term is on (stage 3) THEN (8) is the paper's, k_q unused
    a3 = desired_acceleration((0, 0, 1.0), r_hat, (0, 0, 0), v_hat, (0, 0, 0), gains, stage3)
    assert a3[2] == pytest.approx(G + 6.0 * 2.0)
    # k_q = 0 is the paper's stage 2
    a0 = desired_acceleration(NAN3, r_hat, (0, 0, 0), v_hat, (0, 0, 0), GAINS, stage2)
    assert a0[2] == pytest.approx(G + 6.0 * 2.0)


def test_stage2_quadratic_braking_uses_the_clipped_error():
    gains = dataclasses.replace(GAINS, d_z_quadratic=2.0, max_velocity_error_z=1.0)
    stage2 = GainMask(p_xy=False, p_z=False, d_xy=False, d_z=True)
    a = desired_acceleration(NAN3, (0, 0, 1.0), (0, 0, 0), (0, 0, -5.0), (0, 0, 0), gains, stage2)
    assert a[2] == pytest.approx(G + 6.0 * 1.0 + 2.0 * 1.0)
