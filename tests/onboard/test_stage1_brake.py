"""Stage-1 "brake" thrust (beyond the paper, control/thrust.py): idle while the thrust axis
points down, stage 2's vertical-velocity law projected on the thrust axis once it points up."""

import math

import pytest

from quadrecover.config import ConfigError
from quadrecover.onboard.control.thrust import ThrustParams, stage1_thrust
from quadrecover.vehicle import G

C_IDLE = 1.116
RECOVERY = 21.8  # m/s², the stage-1/2 limit (above c_max = 20)
BRAKE = ThrustParams(
    c_max=20.0,
    c_max_recovery=RECOVERY,
    stage1_thrust="brake",
    stage1_tilt_exponent=0.0,
    stage1_brake_gain=6.0,
)


def test_brake_is_idle_while_the_thrust_axis_points_down():
    for cos_t in (0.0, -0.3, -1.0):
        for vz in (-5.0, 0.0, 3.0, math.nan):
            assert stage1_thrust(cos_t, BRAKE, C_IDLE, vz) == C_IDLE


def test_brake_level_and_still_is_hover_thrust():
    assert stage1_thrust(1.0, BRAKE, C_IDLE, 0.0) == pytest.approx(G)


def test_brake_vertical_part_is_the_stage2_law():
    # GIVEN tilt 40 deg and falling at 0.5 m/s WHEN braking THEN c cos(tilt) = g + k_b * 0.5
    cos_t = math.cos(math.radians(40.0))
    c = stage1_thrust(cos_t, BRAKE, C_IDLE, -0.5)
    assert c * cos_t == pytest.approx(G + 6.0 * 0.5)


def test_brake_saturates_at_the_recovery_limit_and_idle():
    assert stage1_thrust(0.9, BRAKE, C_IDLE, -3.0) == RECOVERY  # fast fall: full collective, not c_max
    assert stage1_thrust(0.9, BRAKE, C_IDLE, 3.0) == C_IDLE  # fast climb: idle


def test_brake_without_a_velocity_assumes_a_fall():
    assert stage1_thrust(0.05, BRAKE, C_IDLE) == RECOVERY
    assert stage1_thrust(0.05, BRAKE, C_IDLE, math.nan) == RECOVERY


def test_brake_gain_must_be_nonnegative():
    with pytest.raises(ConfigError):
        ThrustParams(
            c_max=20.0,
            c_max_recovery=RECOVERY,
            stage1_thrust="brake",
            stage1_tilt_exponent=0.0,
            stage1_brake_gain=-1.0,
        )
