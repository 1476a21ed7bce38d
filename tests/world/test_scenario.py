"""The hand, the throw and the sampler (world/scenario.py) and their effect in the World."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadrecover.config import ConfigError
from quadrecover.geometry import body_z, q_angle, q_conj, q_exp, q_log, q_mul
from quadrecover.vehicle import G
from quadrecover.world.imu import specific_force_B
from quadrecover.world.scenario import (
    ELEVATION_RANGE,
    ENVELOPES,
    MIN_PUSH_DURATION,
    ThrowScenario,
    handling_scenario,
    load_hand_params,
    sample_throw,
    throw_for_index,
)
from quadrecover.world.world import World, load_world_params


def run_to_release(sc, vehicle, seed=0):
    w = World(sc, vehicle, [], np.random.default_rng(seed))
    idle = np.full(4, vehicle.thrust_min)
    states = []
    while w.release_truth is None:
        w.step(idle)
        if w.t <= sc.t_release:
            states.append(w.truth)
    return w, states


@pytest.mark.parametrize(
    "envelope,index", [("indoor", 0), ("indoor", 1), ("outdoor", 2), ("outdoor", 3), ("outdoor", 4)]
)
def test_sampled_throw_reproduces_its_release_state_in_world_truth(vehicle, envelope, index):
    sc = throw_for_index(envelope, 1234, index)
    w, states = run_to_release(sc, vehicle)
    r = w.release_truth
    assert r.t == sc.t_release
    assert q_angle(r.q_WB, np.array(sc.release_q_WB)) < 1e-9
    np.testing.assert_allclose(r.omega_B, sc.release_omega_B, atol=1e-9)
    np.testing.assert_allclose(r.v_W, sc.release_v_W, atol=1e-9)
    np.testing.assert_allclose(r.p_W, [0.0, 0.0, sc.release_height], atol=1e-9)
    # the world's state right after the release continues from it (no jump)
    assert w.phase == "free"
    assert np.linalg.norm(w.truth.v_W - r.v_W) < 20.0 * w.dt
    # the hand's rates explain its attitude: integrating the gyro truth over hold and push
    # (midpoint rule on the 1 kHz truth) lands on the release attitude
    q = states[0].q_WB
    for a, b in zip(states[:-1], states[1:]):
        q = q_mul(q, q_exp(0.5 * (a.omega_B + b.omega_B) * (b.t - a.t)))
    q = q_mul(q, q_exp(states[-1].omega_B * (sc.t_release - states[-1].t)))
    assert math.degrees(q_angle(q, r.q_WB)) < 0.2
    # and its accelerations explain its velocity
    v = states[0].v_W + sum(0.5 * (a.a_W + b.a_W) * (b.t - a.t) for a, b in zip(states[:-1], states[1:]))
    assert np.linalg.norm(v - r.v_W) < 0.05


def test_a_throw_released_on_the_grid_is_exact_in_the_step_truth(vehicle):
    sc = ThrowScenario.build(
        1.5, [0.0, 1.0, 0.0, 0.0], [5.0, -3.0, 2.0], [1.0, 0.5, 3.0], hold_duration=0.5, max_push_acc=1e3
    )
    assert sc.push_duration == MIN_PUSH_DURATION  # 0.15 s: release at 0.65 s, on the 1 ms grid
    w = World(sc, vehicle, [], np.random.default_rng(0))
    while w.t < sc.t_release - 1e-9:
        w.step(np.full(4, vehicle.thrust_min))
    s = w.truth
    assert w.t == pytest.approx(sc.t_release, abs=1e-12)
    assert q_angle(s.q_WB, np.array(sc.release_q_WB)) < 1e-9  # upside down, as requested
    np.testing.assert_allclose(s.omega_B, sc.release_omega_B, atol=1e-9)
    np.testing.assert_allclose(s.v_W, sc.release_v_W, atol=1e-9)


def test_phases_follow_the_scenario_and_motors_lag_while_held(vehicle):
    sc = throw_for_index("indoor", 7, 0)
    w = World(sc, vehicle, [], np.random.default_rng(0))
    seen = []
    cmd = np.full(4, vehicle.hover_thrust)
    while w.t < sc.t_release + 0.1:
        w.step(cmd)
        if not seen or seen[-1][0] != w.phase:
            seen.append((w.phase, w.t))
        if w.t == pytest.approx(vehicle.motor_time_constant):
            e = math.exp(-1.0)
            assert w.thrusts[0] == pytest.approx(
                vehicle.hover_thrust + (vehicle.thrust_min - vehicle.hover_thrust) * e
            )
    assert [p for p, _ in seen] == ["held", "push", "free"]
    assert seen[1][1] == pytest.approx(sc.hold_duration, abs=w.dt)
    assert seen[2][1] == pytest.approx(sc.t_release, abs=w.dt)


def test_held_imu_sees_gravity_plus_tremor(vehicle):
    sc = throw_for_index("outdoor", 3, 1)
    hp = sc.hand_path(load_hand_params(), np.random.default_rng(0))
    ts = np.arange(0.0, sc.hold_duration - 0.1, 0.002)
    f = np.array([np.linalg.norm(specific_force_B(_truth_of(hp.state(t), t), (0.0, 0.0, 0.0))) for t in ts])
    w = np.array([np.linalg.norm(hp.state(t).omega_B) for t in ts])
    assert f.mean() == pytest.approx(G, abs=0.1)
    assert 0.05 < f.std() < 1.5  # the hand is not a table, nor a paint shaker
    assert 0.01 < w.mean() < 0.5  # below the attitude estimator's 0.5 rad/s gate most of the time


@pytest.mark.parametrize("kind", ["throw", "handling"])
def test_hand_path_is_kinematically_consistent(kind):
    # GIVEN a hand path; WHEN differentiated numerically; THEN it matches its own v, a, ω, ω̇
    hand = load_hand_params()
    if kind == "throw":
        sc = throw_for_index("outdoor", 7, 3)
    else:
        sc = handling_scenario(30.0, np.random.default_rng(2))
    hp = sc.hand_path(hand, np.random.default_rng(3))
    t_end = sc.t_release if kind == "throw" else 30.0
    e = 1e-6
    for t in np.linspace(0.01, t_end - 0.01, 150):
        a, b, c = hp.state(t - e), hp.state(t + e), hp.state(t)
        np.testing.assert_allclose((b.p_W - a.p_W) / (2 * e), c.v_W, atol=1e-6)
        np.testing.assert_allclose((b.v_W - a.v_W) / (2 * e), c.a_W, atol=1e-5)
        np.testing.assert_allclose(q_log(q_mul(q_conj(a.q_WB), b.q_WB)) / (2 * e), c.omega_B, atol=1e-6)
        np.testing.assert_allclose(
            (b.omega_B - a.omega_B) / (2 * e), c.alpha_B, atol=2e-3
        )  # J̇_r term dropped


def _truth_of(hs, t):
    from quadrecover.world.truth import TruthState

    return TruthState(t, hs.p_W, hs.v_W, hs.q_WB, hs.omega_B, hs.a_W, hs.alpha_B, np.zeros(4))


@pytest.mark.parametrize("name", ["indoor", "outdoor"])
def test_push_peak_acceleration_stays_within_the_envelope(name):
    env = ENVELOPES[name]
    rng = np.random.default_rng(11)
    hand = load_hand_params()
    for i in range(300):
        sc = sample_throw(env, rng)
        assert sc.push_peak_acc <= env.max_push_acc * (1 + 1e-12)
        assert sc.push_duration >= MIN_PUSH_DURATION
        if i < 10:  # the path really peaks at the stored value
            hp = sc.hand_path(hand, np.random.default_rng(i))
            ts = np.linspace(sc.hold_duration, sc.t_release, 401)
            peak = max(np.linalg.norm(hp.state(t).a_W) for t in ts)
            assert peak == pytest.approx(sc.push_peak_acc, rel=1e-4)


def test_sampler_follows_the_fixed_release_distribution():
    env = ENVELOPES["outdoor"]
    rng = np.random.default_rng(5)
    n = 4000
    s = [sample_throw(env, rng) for _ in range(n)]
    h = np.array([x.release_height for x in s])
    rate = np.array([np.linalg.norm(x.release_omega_B) for x in s])
    v = np.array([x.release_v_W for x in s])
    speed = np.linalg.norm(v, axis=1)
    elev = np.arcsin(v[:, 2] / speed)
    ez = np.array([body_z(np.array(x.release_q_WB)) for x in s])
    axis = np.array([np.array(x.release_omega_B) / np.linalg.norm(x.release_omega_B) for x in s])
    assert h.min() >= 1.0 and h.max() <= 2.0 and h.mean() == pytest.approx(1.5, abs=0.02)
    assert rate.max() <= env.max_rate and rate.mean() == pytest.approx(env.max_rate / 2, rel=0.03)
    assert speed.max() <= env.max_speed and speed.mean() == pytest.approx(env.max_speed / 2, rel=0.03)
    assert elev.min() >= ELEVATION_RANGE[0] - 1e-12 and elev.max() <= ELEVATION_RANGE[1] + 1e-12
    assert elev.mean() == pytest.approx(math.radians(30.0), abs=math.radians(1.5))  # uniform in angle
    assert np.std(elev) == pytest.approx(math.radians(100.0) / math.sqrt(12), rel=0.05)
    # attitude uniform over SO(3): the body z axis is uniform on the sphere (upside down as often as upright)
    np.testing.assert_allclose(ez.mean(0), 0.0, atol=0.05)
    assert np.var(ez[:, 2]) == pytest.approx(1 / 3, rel=0.05)
    np.testing.assert_allclose(axis.mean(0), 0.0, atol=0.05)
    assert {x.envelope for x in s} == {"outdoor"} and all(x.faults == () for x in s)


def test_throw_for_index_is_always_the_same_throw():
    a = throw_for_index("indoor", 42, 17)
    assert a == throw_for_index("indoor", 42, 17)
    assert a != throw_for_index("indoor", 42, 18)
    assert a != throw_for_index("indoor", 43, 17)


def test_handling_never_releases_goes_to_the_ground_and_never_looks_like_free_fall(vehicle):
    ground = load_world_params().ground.contact_height
    sc = handling_scenario(60.0, np.random.default_rng(8))
    assert sc.duration >= 60.0 and math.isinf(sc.t_release)
    w = World(sc, vehicle, [], np.random.default_rng(0))
    hp = w._hand
    ts = np.arange(0.0, 60.0, 0.004)  # 250 Hz
    states = [hp.state(t) for t in ts]
    f = np.array(
        [np.linalg.norm(specific_force_B(_truth_of(s, t), (-0.01, -0.01, 0.015))) for s, t in zip(states, ts)]
    )
    z = np.array([s.p_W[2] for s in states])
    tilt = np.array([math.degrees(math.acos(np.clip(body_z(s.q_WB)[2], -1, 1))) for s in states])
    assert all(hp.phase(t) == "held" for t in ts[::50])
    assert z.min() == pytest.approx(ground, abs=1e-9)  # put down on the ground
    assert tilt.max() > 20.0  # tilted by hand
    mean_50ms = np.convolve(f, np.ones(12) / 12, mode="valid")
    assert mean_50ms.min() > 2.0 + vehicle.c_idle + 2.0  # (29) never close to triggering


def test_world_imu_reads_the_hands_specific_force_while_held(vehicle):
    # GIVEN a noise-free IMU with a lever arm, in a world whose hand holds and pushes
    from quadrecover.world.imu import Imu, ImuParams

    r = (-0.01, 0.01, -0.015)
    imu = Imu(ImuParams(500.0, 0.0, 0.0, 0.0, 100.0, 0.0, 0.0, 0.0, 1000.0, r, 250.0))
    sc = throw_for_index("outdoor", 5, 2)
    w = World(sc, vehicle, [imu], np.random.default_rng(0))
    hp = sc.hand_path(load_hand_params(), np.random.default_rng(0).spawn(1)[0])  # the world's hand draw
    n = 0
    while w.t < sc.t_release - 0.01:
        for m in w.step(np.full(4, vehicle.thrust_min)):
            hs = hp.state(m.t)
            # THEN gyro = the hand's body rate and acc = its specific force at the IMU
            np.testing.assert_allclose(m.gyro_B, hs.omega_B, atol=1e-12)
            np.testing.assert_allclose(m.acc_B, specific_force_B(_truth_of(hs, m.t), r), atol=1e-9)
            n += 1
    assert n > 500


def test_a_scaled_envelope_scales_the_push_rate_and_speed_of_the_same_throw():
    """``--envelope-scale``: throw i of a scaled envelope is throw i with its push acceleration
    limit, body rate and release speed times the scale; height and attitude are unchanged."""
    for i in range(5):
        a, b = throw_for_index("outdoor", 3, i), throw_for_index("outdoor", 3, i, scale=1.5)
        np.testing.assert_allclose(b.release_omega_B, 1.5 * np.array(a.release_omega_B), rtol=1e-12)
        np.testing.assert_allclose(b.release_v_W, 1.5 * np.array(a.release_v_W), rtol=1e-12)
        assert b.release_height == a.release_height and b.release_q_WB == a.release_q_WB
        assert b.push_peak_acc <= 1.5 * ENVELOPES["outdoor"].max_push_acc * (1 + 1e-12)
    for bad in (0.0, -1.0, math.inf, math.nan):
        with pytest.raises(ConfigError, match="envelope_scale"):
            throw_for_index("outdoor", 3, 0, scale=bad)


@pytest.mark.parametrize("slope_deg", [0.0, 4.0])
def test_a_throw_that_rests_on_the_ground_first_is_picked_up_and_released_as_drawn(vehicle, slope_deg):
    """hand.ground_rest: still on the (sloped) ground, body z along its normal, with the hold's
    heading; picked up to the hold pose; then the same hold, push and release, later by
    ground_rest + pickup_duration."""
    from dataclasses import replace

    from quadrecover.world.dynamics import GroundParams

    params = load_world_params()
    params = replace(
        params,
        ground=replace(params.ground, slope_deg=slope_deg, slope_azimuth_deg=30.0),
        hand=replace(params.hand, ground_rest=2.0, pickup_duration=2.0),
    )
    ground: GroundParams = params.ground
    drawn = throw_for_index("outdoor", 1234, 2)
    sc = drawn.resting_first(params.hand)
    assert drawn.resting_first(load_hand_params()) is drawn  # the default hand starts held
    assert sc.t_hold == 4.0 and sc.t_release == pytest.approx(4.0 + drawn.t_release)
    w = World(sc, vehicle, [], np.random.default_rng(0), params=params)
    hp = w._hand
    n = np.array(ground.normal)
    for t in np.linspace(0.0, 2.0, 21):
        s = hp.state(t)
        assert n @ s.p_W == pytest.approx(ground.contact_height, abs=1e-9)  # standing on it
        assert math.degrees(math.acos(np.clip(body_z(s.q_WB) @ n, -1, 1))) < 1e-6
        assert np.linalg.norm(s.v_W) < 1e-12 and np.linalg.norm(s.omega_B) < 1e-12
    held = hp.state(sc.t_hold)
    later = drawn.hand_path(params.hand, np.random.default_rng(0)).state(0.0)
    np.testing.assert_allclose(held.p_W[2], later.p_W[2], atol=0.02)  # at the hold pose (+ sway)
    # the pickup is gentle (a person carrying something) and never looks like free fall
    ts = np.arange(0.0, sc.t_hold, 0.004)
    f = np.array(
        [np.linalg.norm(specific_force_B(_truth_of(hp.state(t), t), (-0.01, 0.01, -0.015))) for t in ts]
    )
    assert np.convolve(f, np.ones(12) / 12, mode="valid").min() > G - 3.0
    w2, _ = run_to_release(sc, vehicle)
    r = w2.release_truth
    assert r.t == pytest.approx(sc.t_release)
    np.testing.assert_allclose(r.v_W, sc.release_v_W, atol=1e-9)
    np.testing.assert_allclose(r.omega_B, sc.release_omega_B, atol=1e-9)
