"""analysis/best_flight: the search finds a recovery where one is obvious, and none where
physics forbids it; the flight it reports is the simulator's own."""

import math

import numpy as np
import pytest

from quadrecover.analysis.best_flight import best_flight
from quadrecover.geometry import q_from_axis_angle
from quadrecover.vehicle import load_vehicle
from quadrecover.world.spec import world_spec
from quadrecover.world.truth import TruthState

V = load_vehicle()


def release(z, vz, tilt=0.0):
    q = q_from_axis_angle(np.array([1.0, 0.0, 0.0]), tilt)
    zero = np.zeros(3)
    return TruthState(
        0.0,
        np.array([0.0, 0.0, z]),
        np.array([0.0, 0.0, vz]),
        np.asarray(q, float),
        zero.copy(),
        zero.copy(),
        zero.copy(),
        np.full(4, V.thrust_min),
    )


def test_a_level_release_at_rest_is_held_near_its_height():
    b = best_flight(release(1.5, 0.0), V, horizon=0.6, max_iter=15)
    assert b.recovered and not b.touches_ground
    assert b.lowest_height > 1.4
    assert b.commands.shape == (20, 4) and ((V.thrust_min <= b.commands) & (b.commands <= V.thrust_max)).all()


def test_an_inverted_release_falling_fast_just_above_the_ground_cannot_be_recovered():
    # stopping 5 m/s within 0.25 m needs 50 m/s^2; the rotors give at most 4 f_max / m - g = 12
    b = best_flight(release(0.3, -5.0, tilt=math.pi), V, horizon=0.6, max_iter=10)
    assert b.touches_ground and not b.recovered


def test_idle_time_keeps_the_rotors_at_idle_first():
    # falling level at rest from 1.5 m with the rotors idle for 0.3 s loses about g t^2 / 2
    b = best_flight(release(1.5, 0.0), V, horizon=0.6, idle_time=0.3, max_iter=5)
    assert b.idle_time == pytest.approx(0.3)
    assert b.lowest_height < 1.5 - 0.3
    with pytest.raises(ValueError, match="shape"):
        best_flight(release(1.5, 0.0), V, horizon=0.6, starts=[np.zeros((3, 4))])


def test_cli_names_what_is_missing(tmp_path, capsys):
    from quadrecover.cli.main import main

    assert main(["best-flight"]) == 2
    assert "--index" in capsys.readouterr().err
    assert main(["best-flight", "--campaign", str(tmp_path)]) == 2
    assert "campaign.json" in capsys.readouterr().err
    assert main(["best-flight", "--index", "3", "--workers", "0"]) == 2
    assert "--workers" in capsys.readouterr().err


def test_release_state_is_the_one_a_throw_flies_from():
    from quadrecover.analysis.best_flight import release_state
    from quadrecover.sim import build_world, throw_seed
    from quadrecover.world.scenario import throw_for_index

    sc = throw_for_index("outdoor", 0, 5)
    seed = throw_seed(0, 5)
    world, _ = build_world(sc, world_spec(), np.random.default_rng(seed), camera=False)
    while world.release_truth is None:
        world.step(np.full(4, V.thrust_min))
    ours = release_state(sc, seed, V)
    for name in ("p_W", "v_W", "q_WB", "omega_B"):
        np.testing.assert_array_equal(getattr(ours, name), getattr(world.release_truth, name))


def test_heights_are_above_the_true_worlds_sloped_ground():
    # 10 deg falling towards +x: the ground below x = 2 m lies 2 tan(10 deg) = 0.35 m below z = 0.
    # A held hover's lowest point is its first instants, so its lowest height is that much larger
    # than on level ground (later the search may drift along the slope, where heights differ)
    r = release(1.0, 0.0)
    r = TruthState(0.0, np.array([2.0, 0.0, 1.0]), r.v_W, r.q_WB, r.omega_B, r.a_W, r.alpha_B, r.thrusts)
    flat = best_flight(r, V, horizon=0.6, max_iter=15, world=world_spec().world)
    sloped = best_flight(r, V, horizon=0.6, max_iter=15, world=world_spec({"ground.slope_deg": 10.0}).world)
    drop = 2.0 * math.tan(math.radians(10.0))
    assert flat.recovered and sloped.recovered
    assert sloped.lowest_height - flat.lowest_height == pytest.approx(drop, abs=0.02)


def test_a_throw_of_a_spread_campaign_is_searched_in_its_true_world():
    from quadrecover.analysis.best_flight import best_flight_of_throw, release_state
    from quadrecover.campaign.flight import scenario_for, world_for
    from quadrecover.campaign.spec import CampaignSpec
    from quadrecover.sim import run_throw, throw_seed

    spec = CampaignSpec("outdoor", 4, 10, vo="none", vehicle_spread="realistic")
    index = 2
    world = world_for(spec, index)
    assert world.vehicle != V and world.world.hand.ground_rest > 0.0  # a vehicle and a rest apart
    # the release the search starts from is the one the campaign's flight released at
    seed = throw_seed(10, index)
    ours = release_state(scenario_for(spec, index), seed, world.vehicle, world)
    flown = run_throw(scenario_for(spec, index), seed=seed, vo="none", duration=0.1, record=True, world=world)
    assert ours.t == pytest.approx(flown.t_release)
    at = flown.log.iloc[int(np.argmin(np.abs(flown.log["t"].to_numpy() - flown.t_release)))]
    np.testing.assert_allclose(ours.p_W, at[["x", "y", "z"]].to_numpy(float), atol=0.02)
    row = best_flight_of_throw("indoor", 0, index, campaign=spec, horizons=(1.2,), max_iter=10)
    g = world.vehicle
    assert row["world"] == "campaign's true world"
    assert row["thrust_to_weight"] == pytest.approx(sum(g.thrust_gain) * g.thrust_max / (g.mass * 9.81))
    assert row["thrust_to_weight"] != pytest.approx(4 * V.thrust_max / (V.mass * 9.81), rel=1e-3)
