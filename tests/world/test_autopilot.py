"""The autopilot model a rates_thrust stack commands (world/autopilot.py): mixer, rate loop,
armed idle; and the stack's rates_thrust output flown through it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from quadrecover.vehicle import load_vehicle
from quadrecover.world.autopilot import Autopilot, load_autopilot_params, mix
from quadrecover.world.world import World

from .conftest import truth


def test_an_unsaturated_mix_is_the_inverse_of_7():
    # GIVEN a collective and torques that fit; THEN the outputs are (7) inverted, in output units
    u, sat = mix(0.4, 0.05, -0.03, 0.02)
    assert not sat
    np.testing.assert_allclose(
        u,
        [
            0.4 + 0.05 + 0.03 + 0.02,
            0.4 - 0.05 + 0.03 - 0.02,
            0.4 - 0.05 - 0.03 + 0.02,
            0.4 + 0.05 - 0.03 - 0.02,
        ],
    )


def test_the_mixer_keeps_roll_and_pitch_first_then_the_collective_then_yaw():
    # roll/pitch at zero collective: the collective is raised just enough (airmode), all of it kept
    u, sat = mix(0.0, 0.2, 0.0, 0.0)
    assert sat and u.min() == pytest.approx(0.0) and (u[0] - u[1]) == pytest.approx(0.4)
    # near full collective it is lowered instead
    u, _ = mix(1.0, 0.0, 0.2, 0.0)
    assert u.max() == pytest.approx(1.0) and (u[2] - u[1]) == pytest.approx(0.4)
    # roll/pitch wider than the output range: scaled down, direction kept
    u, _ = mix(0.5, 0.6, 0.3, 0.0)
    assert u.max() - u.min() == pytest.approx(1.0)
    d_roll, d_pitch = (u[0] + u[3]) - (u[1] + u[2]), (u[2] + u[3]) - (u[0] + u[1])
    assert d_roll / d_pitch == pytest.approx(2.0)
    # yaw gives way to what fits
    u, sat = mix(0.95, 0.0, 0.0, 0.2)
    assert sat and u.max() <= 1.0 and u[0] - u[1] == pytest.approx(0.1)


def test_zero_thrust_is_armed_idle_with_no_torque_and_no_memory():
    ap = Autopilot(load_autopilot_params())
    for k in range(50):  # a rate error integrated in flight
        ap.update(0.002 * k, np.zeros(3), (1.0, 0.0, 0.0, 0.5))
    assert ap._integral[0] > 0.0
    f = ap.update(0.1, np.array([2.0, 0.0, 0.0]), (0.0, 0.0, 0.0, 0.0))
    np.testing.assert_array_equal(f, np.full(4, ap.params.thrust_min))
    assert not ap._integral.any()
    # a non-finite setpoint is idle too
    np.testing.assert_array_equal(ap.update(0.102, np.zeros(3), (np.nan, 0, 0, 0.5)), ap.idle())


def test_the_rate_loop_follows_a_roll_rate_step_on_the_true_vehicle():
    # GIVEN a vehicle hovering in the world, heavier and with slower motors than the autopilot
    # is configured for; the autopilot flying it on noise-free true rates
    true = dataclasses.replace(load_vehicle(), mass=0.47, motor_time_constant=0.04)
    ap = Autopilot(load_autopilot_params())
    w = World(
        None,
        true,
        [],
        np.random.default_rng(0),
        initial_state=truth(p=(0, 0, 20.0), f=(true.hover_thrust,) * 4),
    )
    hover = (true.hover_thrust - ap.params.thrust_min) / (ap.params.thrust_max - ap.params.thrust_min)
    rates = []
    for k in range(300):  # 0.3 s: 0.1 s level, then a 2 rad/s roll-rate step
        sp = (0.0 if k < 100 else 2.0, 0.0, 0.0, hover)
        f = ap.update(w.t, w.truth.omega_B, sp)
        w.step(f)
        rates.append(w.truth.omega_B.copy())
    rates = np.array(rates)
    # THEN roll rate reaches 90 % of the step within 0.1 s, stays near it, and the other axes stay quiet
    assert np.all(np.abs(rates[:100]) < 1e-6)
    first = np.argmax(rates[100:, 0] > 1.8)
    assert 0 < first < 100
    assert rates[-1, 0] == pytest.approx(
        2.0, abs=0.25
    )  # a PI loop: some overshoot, the integral bleeds it off
    assert np.abs(rates[:, 1:]).max() < 0.2


def test_a_rates_thrust_throw_flies_through_the_autopilot_and_recovers(monkeypatch):
    """``stack.output: rates_thrust``: the link carries setpoints, the autopilot model turns them
    into rotor thrusts in the Python loop (never the compiled one), and the throw recovers."""
    from quadrecover import sim
    from quadrecover.world.scenario import throw_for_index

    monkeypatch.setattr(sim, "fly_free", lambda *a: pytest.fail("the compiled loop has no autopilot"))
    updates = []
    original = Autopilot.update
    monkeypatch.setattr(Autopilot, "update", lambda self, *a: updates.append(a[0]) or original(self, *a))
    r = sim.run_throw(
        throw_for_index("outdoor", 0, 3),
        seed=3,
        duration=4.0,
        config_overrides={"stack.output": "rates_thrust"},
    )
    assert r.outcome is sim.Outcome.RECOVERED, r.summary()
    # once per IMU sample (500 Hz) from power-on to the end
    assert len(updates) == pytest.approx(500 * (4.0 + r.t_release), abs=2)
