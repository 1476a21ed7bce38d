"""Rotor allocation: (6)-(7) inverted, and saturation that keeps roll/pitch first."""

import math

import numpy as np
import pytest

from quadrecover.config import ConfigError
from quadrecover.onboard.control.allocation import AllocationParams, Mixer, allocate_thrusts
from quadrecover.vehicle import load_vehicle

V = load_vehicle()
MIXER = Mixer.of(V)
A = V.allocation


def wrench(al):
    c, tau = A.wrench(np.array([al.f1, al.f2, al.f3, al.f4]))
    return c, tau


def test_eq6_7_allocation_inverts_when_unsaturated():
    rng = np.random.default_rng(0)
    for _ in range(200):
        f = rng.uniform(V.thrust_min + 0.01, V.thrust_max - 0.01, size=4)
        c, tau = A.wrench(f)
        al = allocate_thrusts(c, tau, MIXER)
        np.testing.assert_allclose([al.f1, al.f2, al.f3, al.f4], f, atol=1e-12)
        assert al.rp_scale == 1.0 and al.yaw_scale == 1.0
        assert al.c == pytest.approx(c)


def test_eq6_7_matches_the_vehicle_inverse():
    c, tau = 9.81, np.array([0.01, -0.02, 0.003])
    al = allocate_thrusts(c, tau, MIXER)
    np.testing.assert_allclose([al.f1, al.f2, al.f3, al.f4], A.thrusts(c, tau), atol=1e-12)


def test_saturation_keeps_every_rotor_within_limits():
    rng = np.random.default_rng(1)
    for _ in range(500):
        c = rng.uniform(-5, 40)
        tau = rng.normal(size=3) * [0.5, 0.5, 0.1]
        al = allocate_thrusts(c, tau, MIXER)
        for f in (al.f1, al.f2, al.f3, al.f4):
            assert V.thrust_min - 1e-12 <= f <= V.thrust_max + 1e-12


def test_saturation_keeps_roll_pitch_torque_and_gives_up_yaw_first():
    # hover collective, a feasible roll/pitch torque and an infeasible yaw torque
    tau = np.array([0.15, -0.1, 0.2])
    al = allocate_thrusts(9.81, tau, MIXER)
    c, got = wrench(al)
    np.testing.assert_allclose(got[:2], tau[:2], atol=1e-12)
    assert al.rp_scale == 1.0
    assert al.yaw_scale < 1.0
    assert got[2] == pytest.approx(al.yaw_scale * tau[2])
    assert got[2] > 0  # same sign, reduced
    assert c == pytest.approx(9.81)  # collective kept where possible


def test_saturation_shifts_the_collective_up_from_idle_to_keep_roll_torque():
    # an upside-down vehicle at idle collective (tilt-shaped stage 1) still gets its torque
    tau = np.array([0.3, 0.0, 0.0])
    al = allocate_thrusts(V.c_idle, tau, MIXER)
    c, got = wrench(al)
    np.testing.assert_allclose(got[:2], tau[:2], atol=1e-12)
    assert c > V.c_idle
    assert min(al.f1, al.f2, al.f3, al.f4) == pytest.approx(V.thrust_min)  # no more than needed


def test_saturation_shifts_the_collective_down_at_full_thrust():
    tau = np.array([0.0, 0.2, 0.0])
    al = allocate_thrusts(25.0, tau, MIXER)
    c, got = wrench(al)
    np.testing.assert_allclose(got[:2], tau[:2], atol=1e-12)
    assert max(al.f1, al.f2, al.f3, al.f4) == pytest.approx(V.thrust_max)
    assert c < 25.0


def test_saturation_scales_roll_pitch_last_keeping_its_direction():
    tau = np.array([3.0, -4.0, 0.05])  # far beyond what the rotors can give
    al = allocate_thrusts(9.81, tau, MIXER)
    _, got = wrench(al)
    assert al.rp_scale < 1.0
    assert 0.0 <= al.yaw_scale < 1.0  # yaw only in what room is left
    np.testing.assert_allclose(
        got[:2] / np.linalg.norm(got[:2]), tau[:2] / np.linalg.norm(tau[:2]), atol=1e-12
    )
    spread = max(al.f1, al.f2, al.f3, al.f4) - min(al.f1, al.f2, al.f3, al.f4)
    assert spread == pytest.approx(V.thrust_max - V.thrust_min)


def test_zero_request_gives_idle_on_all_rotors():
    al = allocate_thrusts(0.0, (0.0, 0.0, 0.0), MIXER)
    assert (al.f1, al.f2, al.f3, al.f4) == (V.thrust_min,) * 4


def test_mixer_rejects_inverted_limits():
    with pytest.raises(ConfigError):
        Mixer(0.43, 1.0, 1.0, 2.0, 1.0)
    assert MIXER.inv_4a == pytest.approx(1.0 / (4 * math.sqrt(2) / 2 * V.arm_length))


PAIRS = Mixer.of(V, AllocationParams(collective_from_yaw=True))


def test_pairwise_allocation_equals_the_default_when_it_fits():
    rng = np.random.default_rng(3)
    for _ in range(200):
        f = rng.uniform(V.thrust_min + 0.01, V.thrust_max - 0.01, size=4)
        c, tau = A.wrench(f)
        a = allocate_thrusts(c, tau, PAIRS)
        b = allocate_thrusts(c, tau, MIXER)
        assert tuple(a) == tuple(b)


def test_pairwise_allocation_keeps_limits_and_roll_pitch_torque():
    rng = np.random.default_rng(4)
    for _ in range(500):
        c = rng.uniform(-5, 40)
        tau = rng.normal(size=3) * [0.3, 0.3, 0.1]
        al = allocate_thrusts(c, tau, PAIRS)
        ref = allocate_thrusts(c, tau, MIXER)
        f = np.array([al.f1, al.f2, al.f3, al.f4])
        assert (f >= V.thrust_min - 1e-12).all() and (f <= V.thrust_max + 1e-12).all()
        got_c, got = A.wrench(f)
        np.testing.assert_allclose(got[:2], al.rp_scale * tau[:2], atol=1e-10)
        assert al.rp_scale == pytest.approx(ref.rp_scale)
        assert got_c == pytest.approx(al.c)
        # the collective is never farther from the request than with the common shift
        assert abs(al.c - c) <= abs(ref.c - c) + 1e-9


def test_pairwise_allocation_diagonal_torque_reaches_lower_collective_with_yaw():
    # GIVEN the largest diagonal torque (rotor 1 full, rotor 3 idle) and an idle collective request
    f_min, f_max = V.thrust_min, V.thrust_max
    _, tau = A.wrench(np.array([f_max, f_min, f_min, f_min]))
    tau = np.array([tau[0], tau[1], 0.0])  # roll/pitch only
    common = allocate_thrusts(V.c_idle, tau, MIXER)
    pairs = allocate_thrusts(V.c_idle, tau, PAIRS)
    # THEN the common shift needs 2 (f_max + f_min), the pairs only f_max + 3 f_min ...
    assert common.c * V.mass == pytest.approx(2.0 * (f_max + f_min))
    assert pairs.c * V.mass == pytest.approx(f_max + 3.0 * f_min)
    # ... at the price of a yaw torque (asked: none)
    _, got = A.wrench(np.array([pairs.f1, pairs.f2, pairs.f3, pairs.f4]))
    np.testing.assert_allclose(got[:2], tau[:2], atol=1e-12)
    assert abs(got[2]) > 0.0


def test_pairwise_allocation_near_full_thrust_gives_more_collective():
    # a diagonal roll/pitch correction while braking at c = 21 m/s^2: only pair (2, 4) needs
    # a spread, so pair (1, 3) may stay at full thrust
    tau = (0.05, 0.05, 0.0)
    common = allocate_thrusts(21.0, tau, MIXER)
    pairs = allocate_thrusts(21.0, tau, PAIRS)
    X = 0.05 * MIXER.inv_4a
    assert common.c * V.mass == pytest.approx(4.0 * (V.thrust_max - 2.0 * X))
    assert pairs.c * V.mass == pytest.approx(4.0 * (V.thrust_max - X))
    assert pairs.rp_scale == common.rp_scale == 1.0


def test_allocation_params_must_be_boolean():
    with pytest.raises(ConfigError):
        AllocationParams(collective_from_yaw="yes")
