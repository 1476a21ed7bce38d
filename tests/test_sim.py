"""The README's success definition as implemented by sim.HoldMonitor and sim._classify."""

import math

import numpy as np
import pytest

from quadrecover.sim import HoldMonitor, Outcome, _classify, load_criteria


class _Truth:
    def __init__(self, p):
        self.p_W = np.asarray(p, dtype=float)


def _feed(monitor, samples):
    for t, stage, z_ref, p in samples:
        monitor.update(t, stage, z_ref, _Truth(p), float(p[2]))  # level ground: height = z


def test_stage3_hold_within_tolerance_is_recovered():
    c = load_criteria()
    m = HoldMonitor(c, final_stage=3)
    _feed(m, [(t, 3, 1.0, (0, 0, 1.0 + 0.05 * math.sin(t))) for t in np.arange(1.0, 6.0, 0.01)])
    assert m.held(6.0)
    assert _classify(m, 6.0, {1: 0.1, 2: 0.5, 3: 1.0}, None, False, "") == (Outcome.RECOVERED, "")


def test_stage3_height_error_after_settling_is_not_held():
    c = load_criteria()
    m = HoldMonitor(c, final_stage=3)
    samples = [(t, 3, 1.0, (0, 0, 1.0)) for t in np.arange(1.0, 3.0, 0.01)]
    samples += [(t, 3, 1.0, (0, 0, 1.0 + c.height_tolerance + 0.01)) for t in np.arange(3.0, 4.0, 0.01)]
    _feed(m, samples)
    assert not m.held(4.0)
    assert _classify(m, 4.0, {3: 1.0}, None, False, "")[0] is Outcome.DIVERGED


def test_large_error_during_settling_does_not_count():
    c = load_criteria()
    m = HoldMonitor(c, final_stage=3)
    _feed(
        m,
        [(1.0 + 0.5 * c.settle_time, 3, 1.0, (0, 0, 2.0))]
        + [(t, 3, 1.0, (0, 0, 1.0)) for t in np.arange(1.0 + c.settle_time, 4, 0.01)],
    )
    assert m.held(4.0)


def test_stage5_lock_radius_and_window():
    c = load_criteria()
    m = HoldMonitor(c, final_stage=5)
    _feed(
        m, [(t, 5, 1.0, (0.05 * (t - 2.0), 0, 1.0)) for t in np.arange(2.0, 2.0 + c.hold_window + 0.1, 0.01)]
    )
    assert m.held(2.0 + c.hold_window + 0.1)  # drifts 0.15 m in the window: inside the radius
    m2 = HoldMonitor(c, final_stage=5)
    _feed(m2, [(t, 5, 1.0, (0.5 * (t - 2.0), 0, 1.0)) for t in np.arange(2.0, 5.5, 0.01)])
    assert not m2.held(5.5)
    # not long enough in stage 5 yet
    m3 = HoldMonitor(c, final_stage=5)
    _feed(m3, [(t, 5, 1.0, (0, 0, 1.0)) for t in np.arange(2.0, 3.0, 0.01)])
    assert not m3.held(3.0)
    assert _classify(m3, 3.0, {3: 1.0, 4: 1.5, 5: 2.0}, None, False, "") == (
        Outcome.UNDECIDED,  # the run ended before a hold window fitted: not a failure
        "hold_window_incomplete",
    )


def test_ground_contact_nan_and_error_classes():
    c = load_criteria()
    m = HoldMonitor(c, final_stage=3)
    assert _classify(m, 5.0, {1: 0.1}, 0.8, False, "")[0] is Outcome.CRASHED
    assert _classify(m, 5.0, {1: 0.1}, None, True, "")[0] is Outcome.NAN
    assert _classify(m, 5.0, {1: 0.1}, None, False, "ValueError: x")[0] is Outcome.ERROR
    m5 = HoldMonitor(c, final_stage=5)
    assert _classify(m5, 5.0, {1: 0.1, 2: 0.3, 3: 0.6}, None, False, "") == (
        Outcome.TIMEOUT,
        "vision_never_initialised",
    )


def test_stage5_relock_after_fallback_can_still_recover():
    c = load_criteria()
    m = HoldMonitor(c, final_stage=5)
    samples = [(t, 5, 1.0, (0.0, 0, 1.0)) for t in np.arange(2.0, 2.5, 0.01)]  # locked, then lost
    samples += [(t, 3, 1.0, (1.0, 0, 1.0)) for t in np.arange(2.5, 3.5, 0.01)]  # fell back, drifted
    samples += [(t, 5, 1.0, (1.0, 0, 1.0)) for t in np.arange(3.5, 3.5 + c.hold_window + 0.05, 0.01)]
    _feed(m, samples)
    assert m.n_locks == 2
    assert m.held(7.0)
    assert _classify(m, 7.0, {3: 1.0, 4: 1.5, 5: 2.0}, None, False, "") == (Outcome.RECOVERED, "")


def test_stage5_leaving_radius_while_locked_is_diverged():
    c = load_criteria()
    m = HoldMonitor(c, final_stage=5)
    _feed(m, [(t, 5, 1.0, (0.5 * (t - 2.0), 0, 1.0)) for t in np.arange(2.0, 5.5, 0.01)])
    assert _classify(m, 5.5, {5: 2.0}, None, False, "") == (Outcome.DIVERGED, "left_hold_region")


def test_tilt_error_ignores_heading():
    from quadrecover.geometry import q_from_axis_angle, q_mul
    from quadrecover.simloop import tilt_error as _tilt_error

    tilt = q_from_axis_angle([1.0, 0.0, 0.0], 1.2)
    yawed = q_mul(q_from_axis_angle([0.0, 0.0, 1.0], 2.0), tilt)  # same tilt, another heading
    assert _tilt_error(tilt, yawed) < 1e-9
    assert abs(_tilt_error(tilt, q_from_axis_angle([1.0, 0.0, 0.0], 1.0)) - 0.2) < 1e-9


def test_a_textureless_patch_laid_in_flight_is_kept_for_the_plots():
    from quadrecover.sim import run_throw
    from quadrecover.world.faults import with_faults
    from quadrecover.world.scenario import throw_for_index

    sc = with_faults(throw_for_index("indoor", 0, 0), ["textureless_patch:0.5"])
    result = run_throw(sc, seed=0, vo="own", duration=0.6)
    assert len(result.patches) == 1 and len(result.patches[0]) == 4
    assert result.summary()["textureless_patches"] == [[list(c) for c in result.patches[0]]]
    assert run_throw(throw_for_index("indoor", 0, 0), seed=0, vo="own", duration=0.6).patches == []


def test_binning_configures_the_camera_and_the_stacks_calibration_alike():
    """run_throw(binning=2): the world renders 376x240 frames and the stack's front-end expects
    them (none dropped; the VO initialises); a world's camera unbinned under a stack that
    expects 376x240 has every frame dropped with a logged event."""
    from quadrecover.sim import make_stack, run_throw, with_binning
    from quadrecover.vehicle import load_vehicle
    from quadrecover.world.scenario import throw_for_index
    from quadrecover.world.spec import world_spec

    sc = throw_for_index("indoor", 0, 0)
    stack = make_stack(load_vehicle(), vo="own", controller="paper", config_overrides=None, binning=2)
    assert stack.vision.frontend.config.calibration.image_shape == (240, 376)
    result = run_throw(sc, seed=0, vo="own", duration=1.5, stack=stack, binning=2)
    assert stack.vision.frontend.session >= 1
    assert not [e for e in stack.vision.frontend.events if "dropped" in e[1]]
    assert with_binning(world_spec(), 2).camera.image().width == 376
    assert result.outcome is not None
    alone = make_stack(load_vehicle(), vo="own", controller="paper", config_overrides=None, binning=2)
    run_throw(sc, seed=0, vo="own", duration=1.0, stack=alone, world=with_binning(world_spec(), 1))
    assert alone.vision.frontend.session == 0
    assert any("frame dropped: expected uint8 (240, 376)" in e[1] for e in alone.vision.frontend.events)


@pytest.mark.parametrize(
    "index, overrides, latency",
    [
        (2, None, None),
        (5, {"control.thrust.stage1_thrust": "paper", "control.allocation.collective_from_yaw": False}, None),
        (2, None, 0.05),  # 25 commands on the link at once
    ],
)
def test_compiled_flight_loop_flies_as_the_python_loop(monkeypatch, index, overrides, latency):
    """Without vision run_throw hands free flight to the compiled loop (simloop.fly_free);
    the Python loop must give the same throw bit for bit: outcome, metrics (peaks, heights,
    errors, hold), events. The second case touches the ground (the crash path), the third
    has a long link latency (the vehicle then does not hold its height either)."""
    from dataclasses import replace

    from quadrecover import sim
    from quadrecover.world.scenario import throw_for_index

    scenario = throw_for_index("outdoor", 0, index)
    criteria = load_criteria() if latency is None else replace(load_criteria(), link_latency=latency)
    calls = []
    compiled = sim.fly_free
    monkeypatch.setattr(sim, "fly_free", lambda *a: calls.append(1) or compiled(*a))
    fast = sim.run_throw(scenario, seed=index, duration=3.0, config_overrides=overrides, criteria=criteria)
    assert calls  # the compiled loop flew part of it
    monkeypatch.setattr(sim, "_flies_compiled", lambda *a: False)
    slow = sim.run_throw(scenario, seed=index, duration=3.0, config_overrides=overrides, criteria=criteria)
    assert fast.summary() == slow.summary()
    assert (fast.outcome is Outcome.CRASHED) == (index == 5)
    assert (fast.outcome is Outcome.RECOVERED) == (index == 2 and latency is None)


def test_a_gusty_world_on_a_slope_flies_compiled_as_the_python_loop(monkeypatch):
    """A gust and a sloped ground are in the compiled world step too (dynamics.physics_steps,
    sloped_contact, the range sensor's plane, the judgement's height): the compiled loop gives
    the Python loop's throw bit for bit, and a gust that blows changes the throw."""
    from quadrecover import sim
    from quadrecover.world.scenario import throw_for_index
    from quadrecover.world.spec import world_spec

    scenario = throw_for_index("outdoor", 0, 2)
    windy = {
        "wind.mean_W": [1.0, 0.5, 0.0],
        "wind.gust_W": [0.0, 2.0, 0.0],
        "wind.gust_start": 1.5,
        "wind.gust_duration": 1.0,
        "ground.slope_deg": 4.0,
        "ground.slope_azimuth_deg": 120.0,
    }
    calls = []
    compiled = sim.fly_free
    monkeypatch.setattr(sim, "fly_free", lambda *a: calls.append(1) or compiled(*a))
    fast = sim.run_throw(scenario, seed=2, duration=3.0, world=world_spec(windy))
    assert calls  # the compiled loop flew part of it
    monkeypatch.setattr(sim, "_flies_compiled", lambda *a: False)
    slow = sim.run_throw(scenario, seed=2, duration=3.0, world=world_spec(windy))
    assert fast.summary() == slow.summary()
    calm = sim.run_throw(
        scenario, seed=2, duration=3.0, world=world_spec({**windy, "wind.gust_W": [0, 0, 0]})
    )
    assert calm.summary()["metrics"] != slow.summary()["metrics"]


def test_link_fifo_delivers_every_command_after_the_latency():
    """The autopilot link (simloop.link_*): one command per physics step, each reaches the
    motors exactly ``latency`` later and in order; none is dropped at a long latency."""
    from quadrecover.simloop import link_command, link_deliver, link_send, new_link

    dt, latency = 0.001, 0.05
    link = new_link(latency, dt, np.zeros(4))
    cmd = link_command(link)
    seen = []
    for n in range(1, 400):
        t = n * dt
        link_send(link, t, np.full(4, float(n)))
        link_deliver(link, t)
        seen.append(cmd[0])
    # the command pushed at step n acts from step n + 50 on (0 before the first arrives)
    assert seen[:50] == [0.0] * 50
    assert seen[50:] == [float(n - 50) for n in range(51, 400)]


def test_stage3_stack_that_leaves_stage3_for_good_is_not_recovered():
    """Issue 17, 3: a NaN attitude sat in stage 1 repeating its command, and the throw was
    'recovered' because the last height error happened to be inside the tolerance."""
    c = load_criteria()
    m = HoldMonitor(c, final_stage=3)
    samples = [(t, 3, 1.0, (0, 0, 1.0)) for t in np.arange(1.0, 3.0, 0.01)]
    samples += [(t, 1, math.nan, (0, 0, 1.0)) for t in np.arange(3.0, 6.0, 0.01)]  # frozen in stage 1
    _feed(m, samples)
    assert not m.held(6.0)
    assert _classify(m, 6.0, {1: 0.1, 3: 1.0}, None, False, "")[0] is Outcome.DIVERGED


def test_stage3_nonfinite_reference_after_settling_breaks_the_hold():
    c = load_criteria()
    m = HoldMonitor(c, final_stage=3)
    samples = [(t, 3, 1.0, (0, 0, 1.0)) for t in np.arange(1.0, 3.0, 0.01)]
    samples += [(t, 3, math.nan, (0, 0, 1.0)) for t in np.arange(3.0, 4.0, 0.01)]
    _feed(m, samples)
    assert not m.held(4.0)


def test_stage3_fall_back_and_return_is_judged_on_the_last_window():
    c = load_criteria()
    m = HoldMonitor(c, final_stage=3)
    samples = [(t, 3, 1.0, (0, 0, 1.0)) for t in np.arange(1.0, 3.0, 0.01)]
    samples += [(t, 1, 1.0, (0, 0, 0.6)) for t in np.arange(3.0, 3.5, 0.01)]  # a fault: back to 1
    samples += [(t, 3, 0.8, (0, 0, 0.8)) for t in np.arange(3.5, 6.0, 0.01)]  # back, and held
    _feed(m, samples)
    assert m.held(6.0)
    m2 = HoldMonitor(c, final_stage=3)
    _feed(m2, samples[: -int(2.5 / 0.01) + int(0.5 * c.settle_time / 0.01)])  # ends while settling
    assert not m2.held(3.5 + 0.5 * c.settle_time)


def test_stage5_hold_lost_after_it_was_won_must_be_won_back():
    """Issue 17, 4: the monitor stopped judging after the first completed hold, so a flip
    campaign counted throws that never re-locked after the flip."""
    c = load_criteria()
    m = HoldMonitor(c, final_stage=5)
    t_held = 2.0 + c.hold_window + 0.1
    samples = [(t, 5, 1.0, (0.0, 0, 1.0)) for t in np.arange(2.0, t_held, 0.01)]  # held
    samples += [(t, 1, 1.0, (0.5, 0, 1.2)) for t in np.arange(t_held, t_held + 1.0, 0.01)]  # the flip
    samples += [(t, 3, 1.0, (0.5, 0, 1.0)) for t in np.arange(t_held + 1.0, t_held + 3.0, 0.01)]  # no re-lock
    _feed(m, samples)
    assert not m.held(t_held + 3.0)
    assert _classify(m, t_held + 3.0, {3: 1.0, 4: 1.5, 5: 2.0}, None, False, "")[0] is not Outcome.RECOVERED
    t_relock = t_held + 3.0  # re-locked and held again: recovered
    _feed(m, [(t, 5, 1.0, (0.5, 0, 1.0)) for t in np.arange(t_relock, t_relock + c.hold_window + 0.1, 0.01)])
    assert m.held(t_relock + c.hold_window + 0.1) and m.n_locks == 2
