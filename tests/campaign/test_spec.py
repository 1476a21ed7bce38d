"""Campaign spec and seeds: throw i is always the same throw, and can be flown again."""

import dataclasses

import pytest

from quadrecover.campaign import CampaignSpec, load_scenario, run_campaign, run_seed
from quadrecover.campaign.fake import FakeFlight
from quadrecover.campaign.flight import flatten, scenario_for, world_for
from quadrecover.config import ConfigError
from quadrecover.world.scenario import throw_for_index
from quadrecover.world.spec import world_spec


def test_run_seed_matches_the_simulators_throw_seed():
    from quadrecover.sim import throw_seed

    for seed, i in [(0, 0), (7, 123), (2**31, 999_999)]:
        assert run_seed(seed, i) == throw_seed(seed, i)


def test_throw_i_does_not_depend_on_campaign_size():
    a = CampaignSpec(envelope="outdoor", throws=10, seed=3)
    b = CampaignSpec(envelope="outdoor", throws=1000, seed=3)
    assert scenario_for(a, 7) == scenario_for(b, 7) == throw_for_index("outdoor", 3, 7)
    assert scenario_for(a, 7) != scenario_for(a, 8)


def test_load_scenario_gives_throw_i_and_its_run_settings(tmp_path):
    spec = CampaignSpec(envelope="indoor", throws=5, seed=9, vo="none", duration=4.0)
    run_campaign(spec, tmp_path, fly=FakeFlight(spec), workers=1, progress=False)
    scenario, settings = load_scenario(tmp_path, 3)
    assert scenario == throw_for_index("indoor", 9, 3)
    world = settings.pop("world")
    assert settings == {
        "seed": run_seed(9, 3),
        "vo": "none",
        "controller": "paper",
        "duration": 4.0,
        "config_overrides": None,
        "binning": None,
    }
    assert world == world_for(spec, 3) == world_spec()  # no --world-set, no spread: the nominal world
    with pytest.raises(ValueError):
        load_scenario(tmp_path, 5)


def test_the_worlds_truth_is_part_of_the_campaign():
    """--world-set and --vehicle-spread are stored in the spec: a resume with others is refused."""
    a = CampaignSpec("outdoor", 5, 1, world_overrides={"vehicle.mass": 0.5}, vehicle_spread="realistic")
    assert CampaignSpec.from_json(a.to_json()) == a
    assert a.same_campaign(CampaignSpec("outdoor", 9, 1, vehicle_spread="realistic")) == ["world_overrides"]
    assert a.same_campaign(CampaignSpec("outdoor", 9, 1, world_overrides={"vehicle.mass": 0.5})) == [
        "vehicle_spread"
    ]
    with pytest.raises(ConfigError, match="vehicle_spread"):
        CampaignSpec("outdoor", 5, 1, vehicle_spread="wild")


def test_the_camera_binning_is_part_of_the_campaign_and_reaches_its_throws(tmp_path):
    a = CampaignSpec("indoor", 2, 1, binning=2)
    assert CampaignSpec.from_json(a.to_json()) == a
    assert a.same_campaign(CampaignSpec("indoor", 2, 1)) == ["binning"]
    run_campaign(a, tmp_path, fly=FakeFlight(a), workers=1, progress=False)
    assert load_scenario(tmp_path, 1)[1]["binning"] == 2
    for bad in (3, 0, True, "2"):
        with pytest.raises(ConfigError, match="binning"):
            CampaignSpec("indoor", 2, 1, binning=bad)


def test_the_envelope_scale_is_part_of_the_campaign_and_scales_its_throws():
    a = CampaignSpec("outdoor", 3, 1, envelope_scale=1.3)
    assert CampaignSpec.from_json(a.to_json()) == a
    assert a.same_campaign(CampaignSpec("outdoor", 3, 1)) == ["envelope_scale"]
    assert (
        scenario_for(a, 2) == throw_for_index("outdoor", 1, 2, scale=1.3) != throw_for_index("outdoor", 1, 2)
    )
    for bad in (0.0, -2.0, float("inf"), True):
        with pytest.raises(ConfigError, match="envelope_scale"):
            CampaignSpec("outdoor", 3, 1, envelope_scale=bad)


def test_faults_are_applied_to_the_scenario():
    spec = CampaignSpec(envelope="outdoor", throws=2, seed=1, faults=("range_sunlight",))
    assert scenario_for(spec, 0).faults == ("range_sunlight",)
    with pytest.raises(ConfigError, match="unknown fault"):
        scenario_for(CampaignSpec(envelope="outdoor", throws=2, seed=1, faults=("gremlins",)), 0)


def test_spec_rejects_unknown_choices():
    with pytest.raises(ConfigError):
        CampaignSpec(envelope="space", throws=1, seed=0)
    with pytest.raises(ConfigError):
        CampaignSpec(envelope="indoor", throws=1, seed=0, controller="pid")
    with pytest.raises(ConfigError):
        CampaignSpec(envelope="indoor", throws=-1, seed=0)


@pytest.mark.parametrize(
    "bad, match",
    [
        ({"faults": ("gremlins",)}, "unknown fault 'gremlins'"),
        ({"faults": ("camera_blackout:abc",)}, "must be numbers"),
        ({"duration": float("inf")}, "duration"),
        ({"duration": float("nan")}, "duration"),
        ({"seed": 2**70}, "seed"),
        ({"seed": -1}, "seed"),
    ],
)
def test_spec_is_validated_before_any_throw_is_flown(bad, match):
    """Issue 17, 5: a bad fault stored every row as 'error' and printed 0 % success; an
    infinite duration hung and wrote Infinity into campaign.json."""
    with pytest.raises(ConfigError, match=match):
        CampaignSpec(**{"envelope": "outdoor", "throws": 2, "seed": 0, **bad})


def test_a_bad_fault_on_the_command_line_is_one_line_and_writes_nothing(tmp_path, capsys):
    from quadrecover.cli.main import main

    out = tmp_path / "c"
    assert main(["campaign", "--throws", "2", "--vo", "none", "--out", str(out), "--faults", "gremlins"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown fault 'gremlins'" in err[0]
    assert not out.exists()


def test_spec_json_round_trip():
    spec = CampaignSpec(
        envelope="indoor", throws=4, seed=2, faults=("flip", "imu_spike:1"), config_overrides={"x.y": 1.0}
    )
    assert CampaignSpec.from_json(spec.to_json()) == spec


def test_flatten_scenario_to_scalar_columns():
    row = {}
    flatten("sc", throw_for_index("outdoor", 0, 0), row)
    assert {
        "sc_release_height",
        "sc_release_q_WB_0",
        "sc_release_q_WB_3",
        "sc_release_v_W_2",
        "sc_envelope",
    } <= set(row)
    assert all(isinstance(v, (int, float, str)) for v in row.values())
    assert dataclasses.is_dataclass(throw_for_index("outdoor", 0, 0))


def test_campaign_set_parses_yaml_values_and_rejects_malformed_items():
    from quadrecover.cli.campaign import parse_overrides
    from quadrecover.cli.main import UserError

    assert parse_overrides(
        ["control.thrust.stage1_thrust=paper", "stack.parallax_accel=0", "a.b=1.5e-1"]
    ) == {"control.thrust.stage1_thrust": "paper", "stack.parallax_accel": 0, "a.b": 0.15}
    for bad in (["nonsense"], ["=3"], ["a.b=[1, 2"]):
        with pytest.raises(UserError):
            parse_overrides(bad)
