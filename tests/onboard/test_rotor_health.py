"""A stopped rotor, detected from the gyro (onboard/estimation/rotor_health.py).

A rigid body's rates under a rate loop like the stack's, with the world's truth (inertia,
motor lag, centre of mass, thrust per rotor) drawn apart from the detector's belief. The
settings were tuned on seed 0 (control.yaml); the closed-loop flights of the
full stack are in tests/test_sim.py (seed 10)."""

import dataclasses
import math

import numpy as np
import pytest

from quadrecover.config import ConfigError
from quadrecover.onboard.estimation.rotor_health import (
    R_FAILED,
    R_LOST,
    R_T_FAILED,
    new_rotor_health_state,
    rotor_health_params,
    rotor_health_update,
)
from quadrecover.onboard.stack import OnboardConfig
from quadrecover.vehicle import load_vehicle

CONFIG = OnboardConfig.load().control.rotor_failure
BELIEF = load_vehicle()
DT = 0.002


def _fly(
    seconds,
    *,
    stop=None,  # (rotor, t, factor): from t on the rotor gives factor × its thrust
    inertia=(1.0, 1.0, 1.0),
    lag=BELIEF.motor_time_constant,
    com=(0.0, 0.0),
    gains=(1.0, 1.0, 1.0, 1.0),
    stage=3,
    rate_steps=0.0,  # rad/s, random rate set-points every 0.2 s (0: hover)
    seed=0,
    params=CONFIG,
):
    """Fly the rates of a hovering vehicle; the detector's state at the end."""
    rng = np.random.default_rng(seed)
    alloc = BELIEF.allocation
    J_b = np.asarray(BELIEF.inertia)
    J_t = J_b * np.asarray(inertia)
    pp = rotor_health_params(params, BELIEF)
    st = new_rotor_health_state()
    hover = BELIEF.mass * 9.81
    w = np.zeros(3)
    f_true = np.full(4, hover / 4)
    cmd = f_true.copy()
    w_des = np.zeros(3)
    gain = np.asarray(gains, dtype=float)
    for k in range(int(seconds / DT)):
        t = k * DT
        if rate_steps and k % 100 == 0:
            w_des = rng.uniform(-rate_steps, rate_steps, 3) * (1.0, 1.0, 0.3)
        if stop is not None and t >= stop[1]:
            gain[stop[0]] = gains[stop[0]] * stop[2]
        # the truth: motors, torque (7) with the centre-of-mass offset, rigid body
        f_true += (1.0 - math.exp(-DT / lag)) * (cmd - f_true)
        T = gain * f_true
        _, tau = alloc.wrench(T)
        tau = tau + np.array([com[1], -com[0], 0.0]) * T.sum()
        w = w + DT * (tau - np.cross(w, J_t * w)) / J_t
        gyro = w + 0.003 * rng.standard_normal(3)
        rotor_health_update(st, pp, t, DT if k else 0.0, stage, *gyro, 1.0, cmd)
        # a rate loop like (21) on the belief, then the allocation, clipped
        tau_des = J_b * 30.0 * (w_des - gyro) + np.cross(gyro, J_b * gyro)
        cmd = np.clip(alloc.thrusts(9.81, tau_des), BELIEF.thrust_min, BELIEF.thrust_max)
    return st


@pytest.mark.parametrize("rotor", [0, 1, 2, 3])
def test_a_stopped_rotor_is_named_within_a_tenth_of_a_second(rotor):
    st = _fly(1.5, stop=(rotor, 1.0, 0.0))
    assert st[R_FAILED] == rotor
    assert 1.0 < st[R_T_FAILED] <= 1.1
    assert st[R_LOST] > 0.5 * BELIEF.mass * 9.81 / 4


def test_a_stopped_rotor_of_a_vehicle_unlike_its_belief_is_named():
    """Inertia 20 % off, motor lag 50 ms, centre of mass 10 mm off: still the right rotor,
    within 0.15 s."""
    st = _fly(1.5, stop=(2, 1.0, 0.0), inertia=(1.2, 0.8, 1.1), lag=0.05, com=(0.007, -0.007))
    assert st[R_FAILED] == 2
    assert 1.0 < st[R_T_FAILED] <= 1.15


@pytest.mark.parametrize(
    "truth",
    [
        dict(inertia=(1.3, 0.7, 1.0), lag=0.06),
        dict(inertia=(0.7, 1.3, 1.3), lag=0.015),
        dict(com=(0.01, 0.01), gains=(1.03, 0.97, 1.03, 0.97)),
        dict(inertia=(1.3, 1.3, 1.3), lag=0.06, com=(-0.01, 0.01)),
    ],
)
def test_a_vehicle_within_what_the_stack_allows_is_never_blamed(truth):
    """Ten seconds of rate steps of ±3 rad/s (the rotors saturate) on a vehicle whose truth is
    inside the detector's declared ranges: no rotor blamed."""
    st = _fly(10.0, rate_steps=3.0, **truth)
    assert st[R_FAILED] == -1


def test_a_rotor_that_loses_a_third_of_its_thrust_is_not_a_failure():
    assert _fly(2.0, stop=(0, 1.0, 0.7))[R_FAILED] == -1


def test_no_detection_before_its_stage_nor_when_off():
    assert _fly(1.5, stop=(0, 1.0, 0.0), stage=CONFIG.from_stage - 1)[R_FAILED] == -1
    off = dataclasses.replace(CONFIG, enabled=False)
    assert _fly(1.5, stop=(0, 1.0, 0.0), params=off)[R_FAILED] == -1


@pytest.mark.parametrize(
    "key, value",
    [
        ("observer_gain", 0.0),
        ("cos_min", 1.5),
        ("min_lost_fraction", math.nan),
        ("motor_time_constant_range", (0.05, 0.01)),
        ("inertia_scale_range", (0.0, 1.3)),
        ("from_stage", 0),
        ("enabled", "yes"),
    ],
)
def test_settings_out_of_range_are_refused_naming_the_key(key, value):
    with pytest.raises(ConfigError, match=key if key != "enabled" else "enabled"):
        dataclasses.replace(CONFIG, **{key: value})
