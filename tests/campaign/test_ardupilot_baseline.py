"""ArduPilot Throw-mode baseline: detection, spool-up, uprighting at 50 % throttle, height stages."""

import math

import numpy as np
import pytest

from quadrecover.messages import ImuSample, RangeSample
from quadrecover.onboard.baselines.ardupilot_throw import (
    ArduPilotThrowStack,
    ThrowStage,
    attitude_good,
    load_throw_mode_params,
    possible_throw,
)
from quadrecover.onboard.stack import OnboardConfig
from quadrecover.vehicle import G, load_vehicle

DT = 0.002  # s, IMU at 500 Hz
VEHICLE = load_vehicle()
PARAMS = load_throw_mode_params()


def make_stack(**changes):
    import dataclasses

    return ArduPilotThrowStack(VEHICLE, OnboardConfig.load(), dataclasses.replace(PARAMS, **changes))


def feed(stack, t0, duration, acc, gyro=(0.0, 0.0, 0.0), rng=None, acc_std=0.0):
    t = t0
    out = None
    for _ in range(int(round(duration / DT))):
        t += DT
        a = np.array(acc, float) + (rng.normal(0.0, acc_std, 3) if rng is not None else 0.0)
        out = stack.update_imu(ImuSample(t, np.array(gyro, float), a))
    return t, out


def upward_throw(stack, push_acc=20.0, push=0.15, upside_down=False):
    sign = -1.0 if upside_down else 1.0  # body z down: the accelerometer reads gravity on -z
    t, _ = feed(stack, 0.0, 1.0, (0.0, 0.0, sign * G))  # held still
    t, _ = feed(stack, t, push, (0.0, 0.0, sign * (G + push_acc)))  # pushed up
    return t  # released: free fall from here


def test_possible_throw_needs_free_fall_and_rising():
    assert possible_throw(0.0, 0.0, (0.0, 0.0, 1.0), PARAMS)
    assert not possible_throw(0.0, 0.0, (0.0, 0.0, 0.2), PARAMS)  # not rising: an upward throw only
    assert not possible_throw(G, G, (0.0, 0.0, 1.0), PARAMS)  # still pushed
    assert possible_throw(G * 0.5, G * 0.5, (6.0, 0.0, 1.0), PARAMS)  # high speed instead of free fall


def test_uprighted_below_30_degrees():
    assert attitude_good(math.cos(math.radians(29.0)), PARAMS)
    assert not attitude_good(math.cos(math.radians(31.0)), PARAMS)


def test_upward_throw_confirmed_after_a_2_5_m_s_fall_in_velocity():
    stack = make_stack()
    t_rel = upward_throw(stack)
    t, _ = feed(stack, t_rel, 0.5, (0.0, 0.0, 0.0))
    assert stack.t_launch is not None
    assert stack.t_launch - t_rel == pytest.approx(PARAMS.confirm_delta_v / G, abs=2 * DT)
    assert stack.stage == ThrowStage.UPRIGHTING
    assert [e for e in stack.events if e[1] == "stage 1"]


def test_spool_up_then_fixed_50_percent_throttle_while_uprighting():
    stack = make_stack()
    t_rel = upward_throw(stack, upside_down=True)
    t, cmd = feed(stack, t_rel, 0.3, (0.0, 0.0, 0.0))
    assert stack.stage == ThrowStage.UPRIGHTING
    assert np.allclose(cmd.thrusts, VEHICLE.thrust_min)  # spooling: idle
    # upside down and falling: after the spool time the collective is 50 % of full thrust
    t, cmd = feed(stack, t, PARAMS.spool_time, (0.0, 0.0, 0.0))
    assert any(e[1] == "throttle_unlimited" for e in stack.events)
    assert stack.stage == ThrowStage.UPRIGHTING
    c_half = PARAMS.upright_throttle * 4 * VEHICLE.thrust_max / VEHICLE.mass
    assert stack.telemetry()["c_des"] == pytest.approx(c_half, rel=1e-12)
    # full righting torque: the allocation keeps roll/pitch first (rotors at idle and full)
    assert cmd.thrusts.min() == pytest.approx(VEHICLE.thrust_min) and cmd.thrusts.max() == pytest.approx(
        VEHICLE.thrust_max
    )


def test_level_vehicle_goes_to_height_stabilise_and_hold():
    stack = make_stack(spool_time=0.0)
    t_rel = upward_throw(stack)
    t, _ = feed(stack, t_rel, 0.3, (0.0, 0.0, 0.0))  # detected, upright already: stage 2
    assert stack.stage == ThrowStage.HEIGHT_STABILISE
    stack.update_range(RangeSample(t, 1.5))
    assert stack.telemetry()["z_ref"] == pytest.approx(1.5)
    t, _ = feed(stack, t, 0.01, (0.0, 0.0, G))
    assert stack.stage == ThrowStage.HOLD
    stages = [int(e[1].split()[1]) for e in stack.events if e[1].startswith("stage ")]
    assert stages == [1, 2, 3]


def test_no_detection_while_held_with_tremor():
    stack = make_stack()
    rng = np.random.default_rng(3)
    feed(stack, 0.0, 30.0, (0.0, 0.0, G), rng=rng, acc_std=0.5)
    assert stack.t_launch is None and stack.stage == ThrowStage.DETECTING


def test_sideways_throw_is_not_an_upward_throw():
    stack = make_stack()
    t, _ = feed(stack, 0.0, 1.0, (0.0, 0.0, G))
    t, _ = feed(stack, t, 0.15, (20.0, 0.0, G))  # 3 m/s horizontally
    feed(stack, t, 1.0, (0.0, 0.0, 0.0))
    assert stack.t_launch is None  # ArduPilot's "upward" throw type needs climbing


def test_bad_imu_samples_do_not_crash():
    stack = make_stack()
    t, good = feed(stack, 0.0, 0.1, (0.0, 0.0, G))
    cmd = stack.update_imu(ImuSample(t + DT, np.array([math.nan, 0.0, 0.0]), np.array([0.0, 0.0, G])))
    assert np.array_equal(cmd.thrusts, good.thrusts)
    stack.update_imu(ImuSample(t, np.zeros(3), np.array([0.0, 0.0, G])))  # out of order
    assert any(e[1] == "imu_sample_dropped" for e in stack.events)
    assert stack.telemetry()["n_imu_dropped"] == 2.0


def test_throw_mode_overrides_are_split_from_the_stacks():
    from quadrecover.config import ConfigError
    from quadrecover.onboard.baselines.ardupilot_throw import split_overrides

    onboard, mode = split_overrides(
        {"ardupilot_throw.spool_time": 0.0, "ardupilot_throw": {"brake_decel": 5.0}, "control.x": 1}
    )
    assert onboard == {"control.x": 1} and mode == {"spool_time": 0.0, "brake_decel": 5.0}
    assert load_throw_mode_params(overrides=mode).spool_time == 0.0
    with pytest.raises(ConfigError, match="unknown key"):
        load_throw_mode_params(overrides={"spool": 0.0})


def test_height_target_climb_rate_is_braked_to_zero():
    stack = make_stack(spool_time=0.0)
    t_rel = upward_throw(stack)
    t, _ = feed(stack, t_rel, 0.7, (0.0, 0.0, 0.0))  # detected and level: height stabilise
    stack.update_range(RangeSample(t, 2.0))
    vz0 = stack.telemetry()["v_dr_z"]
    assert vz0 < -2.0  # falling when the height loop starts
    z0 = stack.telemetry()["z_ref"]
    t_stop = -vz0 / PARAMS.brake_decel
    t, _ = feed(stack, t, t_stop + 0.1, (0.0, 0.0, G))
    z_ref = stack.telemetry()["z_ref"]
    # the target stops where a fall braked at brake_decel stops, not back at the start height
    assert z_ref == pytest.approx(z0 - vz0 * vz0 / (2 * PARAMS.brake_decel), abs=0.02)
    t, _ = feed(stack, t, 0.5, (0.0, 0.0, G))
    assert stack.telemetry()["z_ref"] == pytest.approx(z_ref, abs=1e-12)
