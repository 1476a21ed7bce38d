"""Physical limit: bang-bang lower bounds on levelling and stopping, and unrecoverability."""

import dataclasses
import math

import numpy as np
import pytest

from quadrecover.analysis.limits import (
    LimitParams,
    ReleaseState,
    alpha_max,
    physically_unrecoverable,
    recovery_bound,
    time_to_level,
)
from quadrecover.geometry import q_from_axis_angle
from quadrecover.vehicle import G, load_vehicle
from quadrecover.world.scenario import ThrowScenario

VEHICLE = load_vehicle()
ALPHA = alpha_max(VEHICLE)
LEVEL = (1.0, 0.0, 0.0, 0.0)
UPSIDE_DOWN = (0.0, 1.0, 0.0, 0.0)


def state(q=LEVEL, omega=(0.0, 0.0, 0.0), vz=0.0, height=1.5):
    return ReleaseState(height, (0.0, 0.0, vz), q, omega)


def test_eq7_alpha_max_is_the_allocations_largest_roll_torque_over_inertia():
    f_min, f_max = VEHICLE.thrust_min, VEHICLE.thrust_max
    tau = VEHICLE.allocation.A @ np.array([f_max, f_min, f_min, f_max])  # rotors 1, 4 full: +τ_x
    assert ALPHA == pytest.approx(tau[1] / min(VEHICLE.inertia[:2]), rel=1e-12)
    # no vertex of the thrust box gives more roll/pitch torque
    for bits in range(16):
        f = np.array([f_max if bits >> i & 1 else f_min for i in range(4)])
        t = VEHICLE.allocation.A @ f
        assert abs(t[1]) + abs(t[2]) <= tau[1] + 1e-12


def test_level_and_at_rest_bound_is_zero():
    b = recovery_bound(state(), VEHICLE)
    assert b.t_level == 0.0 and b.t_stage2 == 0.0
    assert b.t_stop == 0.0 and not b.unrecoverable


def test_bigger_rate_takes_longer_to_stop_when_level():
    times = [recovery_bound(state(omega=(w, 0.0, 0.0)), VEHICLE).t_level for w in (0.0, 5.0, 10.0, 14.0)]
    assert times == sorted(times) and times[0] == 0.0
    assert times[-1] == pytest.approx(14.0 / ALPHA)  # just braking the rotation at α_max


def test_yaw_rate_alone_needs_no_levelling():
    assert recovery_bound(state(omega=(0.0, 0.0, 14.0)), VEHICLE).t_level == 0.0


def test_upside_down_at_rest_is_a_pi_rotation_under_max_torque():
    b = recovery_bound(state(q=UPSIDE_DOWN), VEHICLE)
    assert b.t_level == pytest.approx(2.0 * math.sqrt(math.pi / ALPHA), rel=1e-12)
    for axis in ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.6, 0.8, 0.0)):  # any upside-down attitude
        q = tuple(q_from_axis_angle(np.array(axis), math.pi))
        assert recovery_bound(state(q=q), VEHICLE).t_level >= 2.0 * math.sqrt(math.pi / ALPHA) - 1e-9


def test_time_to_level_general_case_agrees_with_closed_form():
    for tilt, rate in [(math.pi, 0.0), (2.0, 5.0), (1.0, 30.0), (0.3, 0.0)]:
        closed = time_to_level(tilt, rate, ALPHA)
        general = time_to_level(tilt, rate, ALPHA, 0.0, 1e-12)  # takes the bisection path
        assert general == pytest.approx(closed, rel=1e-6, abs=1e-9)


def test_looser_targets_give_shorter_bounds():
    assert time_to_level(math.pi, 3.0, ALPHA, math.radians(20), 10.0) < time_to_level(math.pi, 3.0, ALPHA)


def test_falling_level_vehicle_without_drag_matches_closed_form():
    no_drag = dataclasses.replace(VEHICLE, rotor_drag=(0.0, 0.0), vertical_drag=0.0)
    a_up = 4.0 * VEHICLE.thrust_max / VEHICLE.mass - G
    v = -5.0
    b = recovery_bound(state(vz=v, height=3.0), no_drag, LimitParams(dt=1e-4))
    assert b.z_min_upper == pytest.approx(3.0 - v * v / (2.0 * a_up), abs=2e-3)
    assert b.t_z_min == pytest.approx(-v / a_up, abs=1e-3)
    assert not b.unrecoverable


def test_fast_fall_close_to_the_ground_is_unrecoverable():
    bad, detail = physically_unrecoverable(state(vz=-8.0, height=1.0), VEHICLE)
    assert bad and detail["best-case lowest height (m)"] < 0.0
    ok, _ = physically_unrecoverable(state(vz=-1.0, height=1.5), VEHICLE)
    assert not ok


def test_upside_down_is_worse_than_level_for_the_same_fall():
    level = recovery_bound(state(vz=-3.0, height=1.2), VEHICLE)
    flipped = recovery_bound(state(q=UPSIDE_DOWN, vz=-3.0, height=1.2), VEHICLE)
    assert flipped.z_min_upper < level.z_min_upper
    assert flipped.t_stop > level.t_stop


def test_physically_unrecoverable_takes_a_throw_scenario():
    sc = ThrowScenario.build(1.0, UPSIDE_DOWN, (0.0, 0.0, 0.0), (0.0, 0.0, -6.0))
    bad, detail = physically_unrecoverable(sc, VEHICLE)
    assert bad and detail["release height (m)"] == 1.0
