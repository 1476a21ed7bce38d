"""Recovery supervisor (Sec. III-B): guards, transitions, skipping, entry actions, fallbacks."""

import math

import pytest

from quadrecover.config import ConfigError
from quadrecover.onboard.control.position import FULL_MASK, GainMask
from quadrecover.onboard.recovery.supervisor import (
    STAGE_GAIN_MASKS,
    Observation,
    Stage,
    Supervisor,
    SupervisorParams,
    attitude_is_level,
    attitude_is_lost,
    horizontal_velocity_is_small,
    vertical_velocity_is_small,
    vision_is_initialised,
)

P = SupervisorParams(
    tilt_threshold=math.radians(20),
    rate_xy_threshold=10.0,
    z_dot_threshold=0.3,
    v_xy_threshold=0.2,
    height_settle_time=0.3,
    fallback_tilt=math.radians(60),
)


def tumbling(t, **kw):
    """A just-launched vehicle: upside down and spinning, nothing else known."""
    base = dict(t=t, launched=True, attitude_ok=True, tilt=math.radians(170), omega_xy=14.0)
    base.update(kw)
    return Observation(**base)


def level(t, **kw):
    base = dict(
        t=t, launched=True, attitude_ok=True, tilt=math.radians(5), omega_xy=1.0, height_ok=False, z_dot=2.0
    )
    base.update(kw)
    return Observation(**base)


def test_paper_thresholds_as_guards():
    assert attitude_is_level(math.radians(19.9), 9.9, P)
    assert not attitude_is_level(math.radians(20.1), 1.0, P)
    assert not attitude_is_level(math.radians(5), 10.1, P)
    assert vertical_velocity_is_small(-0.29, True, P)
    assert not vertical_velocity_is_small(0.31, True, P)
    assert not vertical_velocity_is_small(0.0, False, P)  # an unsettled filter is not trusted
    assert not vertical_velocity_is_small(math.nan, True, P)
    assert vision_is_initialised(True, False) and not vision_is_initialised(True, True)
    assert horizontal_velocity_is_small(0.19, P) and not horizontal_velocity_is_small(0.21, P)
    assert not horizontal_velocity_is_small(math.nan, P)
    assert attitude_is_lost(math.radians(61), P) and not attitude_is_lost(math.radians(59), P)
    assert attitude_is_lost(math.nan, P)


def test_stage_gain_masks_are_exactly_section_IIIB():
    assert STAGE_GAIN_MASKS[Stage.ATTITUDE] is None  # c = g, no position controller
    assert STAGE_GAIN_MASKS[Stage.VERTICAL_VELOCITY] == GainMask(p_xy=False, p_z=False, d_xy=False, d_z=True)
    assert STAGE_GAIN_MASKS[Stage.HEIGHT] == GainMask(p_xy=False, p_z=True, d_xy=False, d_z=True)
    assert STAGE_GAIN_MASKS[Stage.VELOCITY] == GainMask(p_xy=False, p_z=True, d_xy=True, d_z=True)
    assert STAGE_GAIN_MASKS[Stage.POSITION] == FULL_MASK


def test_waits_in_idle_until_launch_and_attitude():
    s = Supervisor(P)
    assert (
        s.update(Observation(t=0.0, launched=False, attitude_ok=True, tilt=0.0, omega_xy=0.0)) == Stage.IDLE
    )
    assert (
        s.update(Observation(t=0.1, launched=True, attitude_ok=False, tilt=0.0, omega_xy=0.0)) == Stage.IDLE
    )
    assert s.events == []
    assert math.isnan(s.time_in_stage(0.2))


def test_full_sequence_and_events():
    """The stage machine alone (its entry actions are the stack's compiled tick's:
    tests/onboard/test_stack.py checks them in flight)."""
    s = Supervisor(P)
    assert s.update(tumbling(1.0)) == Stage.ATTITUDE
    assert s.update(tumbling(1.1)) == Stage.ATTITUDE
    assert s.time_in_stage(1.1) == pytest.approx(0.1)
    assert s.update(level(1.3)) == Stage.VERTICAL_VELOCITY
    assert s.entries[-1] == (1.3, Stage.VERTICAL_VELOCITY)
    assert s.update(level(1.5, height_ok=True, z_dot=0.5)) == Stage.VERTICAL_VELOCITY
    assert s.update(level(1.7, height_ok=True, z_dot=-0.2)) == Stage.HEIGHT
    assert s.entries[-1] == (1.7, Stage.HEIGHT)
    assert s.update(level(2.0, height_ok=True, z_dot=0.0, vision_ready=False)) == Stage.HEIGHT
    assert s.update(level(2.5, height_ok=True, z_dot=0.0, vision_ready=True, v_xy=1.5)) == Stage.VELOCITY
    assert s.update(level(2.9, height_ok=True, z_dot=0.0, vision_ready=True, v_xy=0.1)) == Stage.POSITION
    assert [(t, st) for t, st in s.entries] == [
        (1.0, Stage.ATTITUDE),
        (1.3, Stage.VERTICAL_VELOCITY),
        (1.7, Stage.HEIGHT),
        (2.5, Stage.VELOCITY),
        (2.9, Stage.POSITION),
    ]
    names = [name for _, name, _ in s.events]
    assert names == ["stage 1", "stage 2", "stage 3", "stage 4", "stage 5"]
    assert "tilt 5.0 deg" in s.events[1][2]


def test_stage1_is_skipped_when_launched_level_and_slow():
    s = Supervisor(P)
    assert s.update(level(0.5)) == Stage.VERTICAL_VELOCITY
    assert [st for _, st in s.entries] == [Stage.ATTITUDE, Stage.VERTICAL_VELOCITY]
    assert all(t == 0.5 for t, _ in s.entries)


def test_stage4_is_skipped_when_already_slow():
    s = Supervisor(P)
    s.update(level(0.5))
    s.update(level(1.0, height_ok=True, z_dot=0.0))
    assert s.stage == Stage.HEIGHT
    assert s.update(level(1.5, height_ok=True, z_dot=0.0, vision_ready=True, v_xy=0.05)) == Stage.POSITION
    assert [st for _, st in s.entries][-2:] == [Stage.VELOCITY, Stage.POSITION]


def test_stage2_needs_a_settled_height_filter_and_never_skips_on_its_initial_zero_velocity():
    s = Supervisor(P)
    s.update(level(0.5, z_dot=0.0, height_ok=False))  # filter just initialised: z_dot = 0
    assert s.stage == Stage.VERTICAL_VELOCITY


def test_without_vision_stays_in_stage3():
    s = Supervisor(P)
    s.update(level(0.5))
    s.update(level(1.0, height_ok=True, z_dot=0.0))
    for k in range(100):
        s.update(level(1.0 + 0.1 * k, height_ok=True, z_dot=0.0))
    assert s.stage == Stage.HEIGHT


def to_stage5(s):
    s.update(level(0.5))
    s.update(level(1.0, height_ok=True, z_dot=0.0))
    s.update(level(1.5, height_ok=True, z_dot=0.0, vision_ready=True, v_xy=0.05))
    assert s.stage == Stage.POSITION


def test_vision_lost_in_stage5_drops_to_stage3():
    s = Supervisor(P)
    to_stage5(s)
    assert s.update(level(2.0, height_ok=True, z_dot=0.0, vision_ready=False)) == Stage.HEIGHT
    assert s.entries[-1] == (2.0, Stage.HEIGHT) and "<- 5 POSITION" in s.events[-1][2]
    assert "vision lost" in s.events[-1][2]
    # and climbs again once vision is back
    assert s.update(level(3.0, height_ok=True, z_dot=0.0, vision_ready=True, v_xy=0.5)) == Stage.VELOCITY
    assert s.update(level(3.5, height_ok=True, z_dot=0.0, vision_ready=True, v_xy=0.1)) == Stage.POSITION


def test_vision_diverged_with_bad_attitude_drops_to_stage1():
    s = Supervisor(P)
    to_stage5(s)
    obs = level(
        2.0,
        tilt=math.radians(40),
        omega_xy=12.0,
        height_ok=True,
        z_dot=0.0,
        vision_ready=True,
        vision_diverged=True,
    )
    assert s.update(obs) == Stage.ATTITUDE
    assert "vision diverged" in s.events[-1][2] and "<- 5 POSITION" in s.events[-1][2]
    # level again: 1 -> 2
    assert s.update(level(2.5)) == Stage.VERTICAL_VELOCITY
    assert s.entries[-1] == (2.5, Stage.VERTICAL_VELOCITY)


def test_large_tilt_in_stages_2_to_5_drops_to_stage1():
    for stage_obs in ([level(0.5)], [level(0.5), level(1.0, height_ok=True, z_dot=0.0)]):
        s = Supervisor(P)
        for o in stage_obs:
            s.update(o)
        assert s.update(tumbling(2.0, tilt=math.radians(90))) == Stage.ATTITUDE
        assert "attitude lost" in s.events[-1][2]


def test_reset_clears_stage_and_events():
    s = Supervisor(P)
    to_stage5(s)
    s.reset()
    assert s.stage == Stage.IDLE and s.events == [] and s.entries == []


def test_params_are_validated():
    with pytest.raises(ConfigError):
        SupervisorParams(math.radians(20), -1.0, 0.3, 0.2, 0.3, 1.0)
    with pytest.raises(ConfigError):  # fallback below the 1 -> 2 threshold would oscillate
        SupervisorParams(math.radians(20), 10.0, 0.3, 0.2, 0.3, math.radians(10))
