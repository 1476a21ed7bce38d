"""Dynamics (1)–(7), motor lag, rotor drag, wind and ground (world/dynamics.py via World)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from quadrecover.geometry import q_from_axis_angle, q_to_rot
from quadrecover.vehicle import G
from quadrecover.world import dynamics as dyn
from quadrecover.world.imu import Imu, ImuParams
from quadrecover.world.world import World, load_world_params

from .conftest import KDT, truth


def quiet_imu(lever_arm=(0.0, 0.0, 0.0)) -> Imu:
    return Imu(ImuParams(500.0, 0.0, 0.0, 0.0, 100.0, 0.0, 0.0, 0.0, 1000.0, lever_arm, 250.0))


def test_eq1_2_ballistic_fall_after_1s_matches_closed_form_within_1mm(bare_vehicle):
    # GIVEN a tumbling body thrown with motors off, no drag
    p0, v0 = np.array([0.3, -0.2, 20.0]), np.array([1.5, -2.0, 4.0])
    imu = quiet_imu()
    w = World(
        None,
        bare_vehicle,
        [imu],
        np.random.default_rng(0),
        initial_state=truth(p0, v0, q=(0.8, 0.2, -0.3, 0.1), w=(4.0, -3.0, 6.0)),
    )
    msgs = []
    # WHEN it falls for 1 s (1000 steps at 1 kHz)
    for _ in range(1000):
        msgs += w.step(np.zeros(4))
    # THEN r(1) = r0 + v0 + g/2 and the accelerometer (at the centre of mass) reads ~0
    expected = p0 + v0 * 1.0 + 0.5 * np.array([0.0, 0.0, -G])
    assert w.t == pytest.approx(1.0)
    assert np.abs(w.truth.p_W - expected).max() < 1e-3
    assert np.abs(w.truth.p_W - expected).max() < 1e-9  # RK4 is exact on a parabola
    acc = np.array([m.acc_B for m in msgs])
    assert np.abs(acc).max() < 1e-9


def test_free_fall_spinning_imu_reads_only_the_lever_arm_term(bare_vehicle):
    # the real logs' observation: a spinning vehicle's IMU reads m/s² in free fall
    r = np.array([0.02, 0.0, 0.0])
    imu = quiet_imu(tuple(r))
    omega = np.array([0.0, 0.0, 12.9])  # about the principal z axis: steady spin
    w = World(None, bare_vehicle, [imu], np.random.default_rng(0), initial_state=truth(w=omega))
    msgs = [m for _ in range(100) for m in w.step(np.zeros(4))]
    expected = np.cross(omega, np.cross(omega, r))  # ω × (ω × r), centripetal
    for m in msgs:
        np.testing.assert_allclose(m.acc_B, expected, atol=1e-9)
    assert np.linalg.norm(expected) == pytest.approx(12.9**2 * 0.02)  # 3.3 m/s²


def test_hover_at_hover_thrust_stays_put(vehicle):
    f = np.full(4, vehicle.hover_thrust)
    w = World(None, vehicle, [], np.random.default_rng(0), initial_state=truth(p=(1.0, 2.0, 3.0), f=f))
    for _ in range(2000):
        w.step(f)
    np.testing.assert_allclose(w.truth.p_W, [1.0, 2.0, 3.0], atol=1e-9)
    np.testing.assert_allclose(w.truth.v_W, 0.0, atol=1e-9)
    np.testing.assert_allclose(w.truth.omega_B, 0.0, atol=1e-12)


def test_below_hover_thrust_it_sinks(vehicle):
    f = np.full(4, 0.9 * vehicle.hover_thrust)
    w = World(None, vehicle, [], np.random.default_rng(0), initial_state=truth(f=f))
    for _ in range(500):
        w.step(f)
    assert w.truth.v_W[2] < -0.4


def test_eq6_7_rotor_wrench_reproduces_allocation(vehicle):
    k = dyn.Coeffs.of(vehicle, KDT)
    alloc = vehicle.allocation
    rng = np.random.default_rng(1)
    for _ in range(20):
        f = rng.uniform(0.1, 2.0, 4)
        c, tau = alloc.wrench(f)
        np.testing.assert_allclose(dyn.rotor_wrench(f, k), [c, *tau], rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(
            alloc.thrusts(*dyn.rotor_wrench(f, k)[:1], np.array(dyn.rotor_wrench(f, k)[1:])), f, atol=1e-12
        )


def test_eq7_roll_torque_from_thrust_difference_rolls_the_body(vehicle):
    # rotors 1 and 4 (left side) stronger: positive τ_x, positive roll rate
    f = np.array([1.2, 1.0, 1.0, 1.2]) * vehicle.hover_thrust
    w = World(None, vehicle, [], np.random.default_rng(0), initial_state=truth(f=f))
    for _ in range(10):
        w.step(f)
    p, q, r = w.truth.omega_B
    assert p > 0.0 and abs(q) < 1e-9 and abs(r) < 1e-6


def test_eq4_torque_free_rotation_conserves_momentum_and_energy_over_10s(bare_vehicle):
    J = bare_vehicle.J
    w0 = np.array([3.0, -2.0, 5.0])  # not about a principal axis: it precesses
    w = World(None, bare_vehicle, [], np.random.default_rng(0), initial_state=truth(p=(0, 0, 1000.0), w=w0))
    L0 = q_to_rot(w.truth.q_WB) @ J @ w0
    E0 = 0.5 * w0 @ J @ w0
    worst_L = worst_E = 0.0
    for i in range(10000):
        w.step(np.zeros(4))
        if i % 100 == 99:
            s = w.truth
            L = q_to_rot(s.q_WB) @ J @ s.omega_B
            worst_L = max(worst_L, np.linalg.norm(L - L0) / np.linalg.norm(L0))
            worst_E = max(worst_E, abs(0.5 * s.omega_B @ J @ s.omega_B - E0) / E0)
    assert w.t == pytest.approx(10.0)
    assert worst_L < 1e-6
    assert worst_E < 1e-6
    assert np.linalg.norm(w.truth.omega_B - w0) > 0.1  # it did precess (the test is not trivial)


def test_quaternion_stays_normalised(bare_vehicle):
    w = World(None, bare_vehicle, [], np.random.default_rng(0), initial_state=truth(w=(20.0, -15.0, 30.0)))
    for _ in range(2000):
        w.step(np.zeros(4))
    assert abs(np.linalg.norm(w.truth.q_WB) - 1.0) < 1e-14


def test_axisymmetric_drag_form_equals_general_rotation(vehicle):
    k = dyn.Coeffs.of(dataclasses.replace(vehicle, vertical_drag=0.2), KDT)
    assert k.dx == k.dy  # so general=False takes the body-z-axis form
    rng = np.random.default_rng(2)
    rounded_differently = 0
    for _ in range(50):
        q = rng.standard_normal(4)
        args = (
            *rng.standard_normal(3),
            *(q / np.linalg.norm(q)),
            *rng.standard_normal(3),
            9.0,
            *rng.standard_normal(3) * 0.01,
            *rng.standard_normal(3),
        )
        fast, general = dyn.body_derivative(*args, k.vec, False), dyn.body_derivative(*args, k.vec, True)
        np.testing.assert_allclose(fast, general, atol=1e-12)
        rounded_differently += fast != general
    assert rounded_differently > 0  # two different computations, not one path twice


def test_rotor_drag_opposes_in_plane_body_velocity_and_acts_on_air_velocity(vehicle):
    k = dyn.Coeffs.of(vehicle, KDT)
    hover = (vehicle.hover_thrust,) * 4
    # level, flying forward at 2 m/s: decelerates by d_x v / m
    d = dyn.derivative((0, 0, 1, 2.0, 0, 0, 1, 0, 0, 0, 0, 0, 0), hover, (0, 0, 0), k)
    assert d[3] == pytest.approx(-vehicle.rotor_drag[0] * 2.0 / vehicle.mass)
    assert d[5] == pytest.approx(0.0, abs=1e-12)
    # the same with a 2 m/s tail wind: no air speed, no drag
    d = dyn.derivative((0, 0, 1, 2.0, 0, 0, 1, 0, 0, 0, 0, 0, 0), hover, (2.0, 0, 0), k)
    assert d[3] == pytest.approx(0.0, abs=1e-12)
    # yawed 90°: the world-x velocity is body −y, still opposed
    q = q_from_axis_angle([0, 0, 1], math.pi / 2)
    d = dyn.derivative((0, 0, 1, 2.0, 0, 0, *q, 0, 0, 0), hover, (0, 0, 0), k)
    assert d[3] == pytest.approx(-vehicle.rotor_drag[1] * 2.0 / vehicle.mass)


def test_wind_gust_profile_is_one_minus_cosine():
    wind = dyn.WindParams((1.0, 0.0, 0.0), (0.0, 2.0, 0.0), 1.0, 2.0)
    assert wind.at(0.5) == (1.0, 0.0, 0.0)
    assert wind.at(2.0) == pytest.approx((1.0, 2.0, 0.0))
    assert wind.at(3.5) == (1.0, 0.0, 0.0)


def test_motor_lag_is_first_order_and_saturates(vehicle):
    tm = vehicle.motor_time_constant
    f0 = np.full(4, vehicle.hover_thrust)
    w = World(None, vehicle, [], np.random.default_rng(0), initial_state=truth(p=(0, 0, 100.0), f=f0))
    cmd = np.array([10.0, -5.0, float("nan"), vehicle.hover_thrust])  # above max, below idle, NaN, in range
    n = int(round(tm / KDT))
    for _ in range(n):
        w.step(cmd)
    f = np.array(w.thrusts)
    e = math.exp(-n * KDT / tm)
    target = np.array([vehicle.thrust_max, vehicle.thrust_min, vehicle.thrust_min, vehicle.hover_thrust])
    np.testing.assert_allclose(f, target + (f0 - target) * e, rtol=1e-12)
    for _ in range(1000):
        w.step(cmd)
    assert max(w.thrusts) <= vehicle.thrust_max and min(w.thrusts) >= vehicle.thrust_min


def test_ground_stops_a_falling_vehicle_and_records_the_impact(bare_vehicle):
    hc = load_world_params().ground.contact_height
    imu = quiet_imu()
    w = World(
        None, bare_vehicle, [imu], np.random.default_rng(0), initial_state=truth(p=(0, 0, 1.0), v=(1.0, 0, 0))
    )
    lowest = 10.0
    msgs = []
    for _ in range(2000):
        msgs += w.step(np.zeros(4))
        lowest = min(lowest, w.truth.p_W[2])
    assert lowest >= hc  # never below the ground
    assert w.ground_contact
    assert len(w.impacts) == 1
    assert w.impacts[0][1] == pytest.approx(math.sqrt(2 * G * (1.0 - hc)), rel=1e-2)
    np.testing.assert_allclose(w.truth.v_W, 0.0, atol=1e-6)  # friction stopped it
    np.testing.assert_allclose(msgs[-1].acc_B, [0.0, 0.0, G], atol=1e-6)  # at rest on the ground: reads +g


def test_thrust_lifts_off_the_ground(vehicle):
    w = World(None, vehicle, [], np.random.default_rng(0))
    assert w.ground_contact
    for _ in range(500):
        w.step(np.full(4, vehicle.thrust_max))
    assert not w.ground_contact and w.truth.p_W[2] > 0.5
