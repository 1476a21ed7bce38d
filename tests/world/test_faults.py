"""Named throw faults and what they do to the camera and the range sensor."""

import math

import pytest

from quadrecover.config import ConfigError
from quadrecover.world.camera import load_camera_config
from quadrecover.world.faults import camera_faults, parse_fault, rangefinder_params, with_faults
from quadrecover.world.rangefinder import load_rangefinder_params
from quadrecover.world.scenario import throw_for_index


def test_parse_fills_defaults_and_rejects_bad_faults():
    assert parse_fault("camera_blackout") == ("camera_blackout", (4.0, 0.5))
    assert parse_fault("camera_blackout:2:1.5") == ("camera_blackout", (2.0, 1.5))
    for bad in ("gremlins", "camera_blackout:a", "camera_blackout:1:2:3", "camera_blackout:-1"):
        with pytest.raises(ConfigError):
            parse_fault(bad)


def test_camera_blackout_is_placed_after_release():
    sc = with_faults(throw_for_index("indoor", 0, 3), ["camera_blackout:2.0:0.5"])
    _, _, base = load_camera_config()
    f = camera_faults(sc, base)
    assert f.blackout == pytest.approx((sc.t_release + 2.0, sc.t_release + 2.5))
    assert f.blacked_out(sc.t_release + 2.2) and not f.blacked_out(sc.t_release + 2.6)


def test_range_sunlight_sets_outliers_and_dropouts():
    sc = with_faults(throw_for_index("outdoor", 0, 1), ["range_sunlight:0.1:0.3"])
    p = rangefinder_params(sc, load_rangefinder_params())
    assert (p.outlier_prob, p.dropout_prob) == (0.1, 0.3)
    assert (
        rangefinder_params(throw_for_index("outdoor", 0, 1), load_rangefinder_params())
        == load_rangefinder_params()
    )


def test_flip_and_patch_faults_schedule_their_commands_after_release():
    from quadrecover.world.faults import scheduled_commands

    sc = with_faults(throw_for_index("indoor", 0, 3), ["flip:5.5:-1", "textureless_patch", "camera_blackout"])
    cmds = scheduled_commands(sc)
    assert [(name, t - sc.t_release) for t, name, _ in cmds] == [
        ("textureless_patch", pytest.approx(5.0)),
        ("flip", pytest.approx(5.5)),
    ]
    assert parse_fault("flip:2:-1") == ("flip", (2.0, -1.0))
    assert parse_fault("pitch_flip:3:-1") == ("pitch_flip", (3.0, -1.0))
    for bad in (
        "flip:1:0",
        "flip:1:2",
        "flip:-1:1",
        "pitch_flip:1:0.5",
        "textureless_patch:4:1:0:8",
        "textureless_patch:4:-1",
    ):
        with pytest.raises(ConfigError):
            parse_fault(bad)


def test_patch_lies_across_the_true_path_ahead_and_the_move_crosses_it():
    import math

    import numpy as np
    from matplotlib.path import Path

    from quadrecover.messages import FlipCommand, MoveCommand
    from quadrecover.world.faults import command_for

    yaw = math.radians(30.0)
    p = np.array([2.0, -1.0, 1.5])
    cmd, poly = command_for("textureless_patch", (4.0, 1.0, 2.0, 8.0), 7.0, p, yaw, footprint=2.28)
    assert isinstance(cmd, MoveCommand) and cmd.t == 7.0 and cmd.left == 0.0
    length = 2.0 * 2.28
    assert cmd.forward == pytest.approx(1.0 + length + 1.0)

    def ahead(d, left=0.0):
        return (
            p[0] + d * math.cos(yaw) - left * math.sin(yaw),
            p[1] + d * math.sin(yaw) + left * math.cos(yaw),
        )

    patch = Path(np.array(poly))
    assert patch.contains_point(ahead(1.1)) and patch.contains_point(ahead(1.0 + length - 0.1, left=3.9))
    assert not patch.contains_point(ahead(0.9)) and not patch.contains_point(ahead(1.0 + length + 0.1))
    assert not patch.contains_point(ahead(2.0, left=4.1))
    cmd, poly = command_for("flip", (4.0, -1.0), 7.0, p, yaw)
    assert cmd == FlipCommand(7.0, "roll", -1) and poly is None
    cmd, poly = command_for("pitch_flip", (4.0, 1.0), 7.0, p, yaw)
    assert cmd == FlipCommand(7.0, "pitch", 1) and poly is None


def _imu_stream(sf, t_release, n=2000, dt=0.002):
    import numpy as np

    from quadrecover.messages import ImuSample

    out = []
    for k in range(n):
        s = ImuSample(t_release + k * dt, np.zeros(3), np.array([0.0, 0.0, 9.81]))
        out.append((s, sf.imu(s)))
    return out


def _sensor_faults(*faults):
    from quadrecover.world.faults import SensorFaults

    sc = with_faults(throw_for_index("outdoor", 0, 0), list(faults))
    return SensorFaults.of(sc), sc.t_release


@pytest.mark.parametrize("name", ["imu_spike", "imu_time_glitch"])
def test_one_shot_imu_faults_change_exactly_one_sample(name):
    sf, t_rel = _sensor_faults(f"{name}:1.0")
    changed = [(s, o) for s, o in _imu_stream(sf, t_rel) if o is not s]
    assert len(changed) == 1
    s, o = changed[0]
    assert s.t - t_rel >= 1.0 and s.t - t_rel < 1.0 + 0.002 + 1e-9
    if name == "imu_spike":
        assert o.gyro_B.max() == o.acc_B.max() == 1e6 and o.t == s.t
    else:
        assert o.t == pytest.approx(s.t + 100.0) and (o.gyro_B == s.gyro_B).all()


def test_clock_jump_shifts_every_later_stamp_and_dropout_removes_a_window():
    sf, t_rel = _sensor_faults("imu_clock_jump:1.0:-5", "imu_dropout:2.0:0.1")
    stream = _imu_stream(sf, t_rel, n=2000)
    for s, o in stream:
        t = s.t - t_rel
        if 2.0 <= t < 2.1:
            assert o is None
        elif t >= 1.0:
            assert o.t == pytest.approx(s.t - 5.0)
        else:
            assert o is s
    assert sum(o is None for _, o in stream) in (50, 51)  # 0.1 s at 500 Hz, ends rounded


def test_bias_step_and_range_dropout():
    from quadrecover.messages import RangeSample

    sf, t_rel = _sensor_faults("imu_bias_step:1.0:0.05", "range_dropout:0.5:0.5")
    for s, o in _imu_stream(sf, t_rel, n=1000):
        assert (o.gyro_B == (0.05 if s.t - t_rel >= 1.0 else 0.0)).all()
    got = [sf.range(RangeSample(t_rel + k * 0.005, 1.0)) for k in range(400)]
    assert sum(g is None for g in got) in (100, 101)  # 0.5 s at 200 Hz, ends rounded


def test_sensor_fault_arguments_are_checked():
    with pytest.raises(ConfigError, match="finite"):
        parse_fault("imu_spike:1:inf")
    with pytest.raises(ConfigError, match=">= 0"):
        parse_fault("imu_dropout:1:-0.1")
    assert parse_fault("imu_time_glitch:2:-50") == ("imu_time_glitch", (2.0, -50.0))


def test_world_faults_become_the_worlds_truth_and_never_the_stacks():
    import math

    from quadrecover.campaign import CampaignSpec
    from quadrecover.campaign.flight import world_for
    from quadrecover.world.faults import world_overrides_for

    sc = with_faults(throw_for_index("outdoor", 0, 0), ["wind:3:90", "gust:2:180:1.5:0.5", "link_delay:25"])
    o = world_overrides_for(sc)
    assert o["wind.mean_W"] == pytest.approx([0.0, 3.0, 0.0], abs=1e-12)
    assert o["wind.gust_W"] == pytest.approx([-2.0, 0.0, 0.0], abs=1e-12)
    assert o["wind.gust_start"] == pytest.approx(sc.t_release + 1.5) and o["wind.gust_duration"] == 0.5
    assert o["link.latency"] == pytest.approx(0.025)
    spec = CampaignSpec(envelope="outdoor", throws=1, seed=0, faults=("wind:3:90", "link_delay:25"))
    w = world_for(spec, 0)
    assert w.link_latency == pytest.approx(0.025)
    assert list(w.world.wind.mean_W) == pytest.approx([0.0, 3.0, 0.0], abs=1e-12)
    # a --world-set of the same key wins over the fault
    w2 = world_for(dataclasses_replace(spec, world_overrides={"link.latency": 0.01}), 0)
    assert w2.link_latency == pytest.approx(0.01) and math.isfinite(w2.link_latency)
    assert parse_fault("wind:3:-45") == ("wind", (3.0, -45.0))  # an azimuth may be negative
    with pytest.raises(ConfigError, match=">= 0"):
        parse_fault("wind:-3:0")


def dataclasses_replace(obj, **kw):
    import dataclasses

    return dataclasses.replace(obj, **kw)


def test_motor_faults_are_scheduled_after_release_and_checked():
    from quadrecover.world.faults import motor_faults

    sc = with_faults(throw_for_index("outdoor", 0, 0), ["motor_degradation:2:0.3:4", "motor_failure:1:6"])
    assert motor_faults(sc) == [
        (pytest.approx(sc.t_release + 4.0), 2, pytest.approx(0.7)),
        (pytest.approx(sc.t_release + 6.0), 1, 0.0),
    ]
    with pytest.raises(ConfigError, match="rotor must be"):
        parse_fault("motor_failure:4:1")
    with pytest.raises(ConfigError, match="fraction"):
        parse_fault("motor_degradation:0:1.5:1")


@pytest.mark.parametrize("rotor", [0, 1, 2, 3])
def test_a_stopped_rotor_is_detected_on_board_within_a_tenth_of_a_second(rotor):
    """Closed loop, outdoor seed 10 (the detector was tuned on seed 0): the stack names
    the stopped rotor within 0.1 s and logs it; the throw is classed motor_failure."""
    from quadrecover import sim
    from quadrecover.campaign.spec import run_seed

    sc = throw_for_index("outdoor", 10, rotor)
    stopped = sim.run_throw(
        with_faults(sc, [f"motor_failure:{rotor}:3"]), seed=run_seed(10, rotor), vo="none", duration=6.0
    )
    assert not stopped.recovered and stopped.failure_class == "motor_failure"
    assert stopped.metrics["rotor_failed"] == rotor
    assert 0.0 < stopped.metrics["rotor_failure_latency"] <= 0.1
    assert [e for e in stopped.events if e[1] == "rotor_failed" and f"rotor {rotor} stopped" in e[2]]


def test_a_weak_rotor_flies_on_and_is_not_called_failed():
    from quadrecover import sim
    from quadrecover.campaign.spec import run_seed

    sc = throw_for_index("outdoor", 0, 1)
    weak = sim.run_throw(
        with_faults(sc, ["motor_degradation:0:0.3:3"]), seed=run_seed(0, 1), vo="none", duration=6.0
    )
    assert weak.recovered  # 30 % of one rotor: the integral and the thrust estimate carry it
    assert math.isnan(weak.metrics["rotor_failed"])
