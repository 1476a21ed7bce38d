"""``--preset paper``: the paper exactly as written, switch by switch (params/presets.yaml)."""

import math

import pytest

from quadrecover.config import ConfigError
from quadrecover.onboard.stack import OnboardConfig, preset_overrides

# Every behaviour beyond the paper and the value that switches it back (README, "Beyond the paper").
PAPER_SWITCHES = {
    "attitude.k_corr_flight": 0.003,
    "attitude.bias_gain": 0.0,
    "attitude.bias_gain_motion": 0.0,
    "attitude.gyro_interval_mean": False,
    "attitude.acc_lowpass_hz": 0.0,
    "attitude.outlier_angle": math.pi,
    "launch.lever_arm_compensation": False,
    "launch.fast_window": 0.0,
    "launch.lever_arm_uncertainty": 0.0,
    "control.position.d_z_quadratic": 0.0,
    "control.position.i_xy": 0.0,
    "control.position.i_z": 0.0,
    "control.rates.d_pq": 0.0,
    "control.rates.p_pq": 30.0,
    "control.thrust.stage1_thrust": "paper",
    "control.thrust.c_max_recovery": 20.0,
    "control.thrust_adaptation.enabled": False,
    "control.allocation.collective_from_yaw": False,
    "supervisor.height_settle_time": 0.0,
    "supervisor.fallback_tilt": math.pi,
    "stack.height_init_velocity": "zero",
    "stack.min_reference_height": 0.0,
    "stack.spin_lead_time": 0.0,
    "stack.attitude_prediction_time": 0.0,
    "stack.parallax_accel": 0.0,
    "stack.lock_frame": "world",
}


def _value(config: OnboardConfig, key: str):
    node = config
    for part in key.split("."):
        node = getattr(node, part)
    return node


def test_the_paper_preset_switches_back_every_behaviour_beyond_the_paper():
    preset = preset_overrides("paper")
    assert set(preset) == set(PAPER_SWITCHES)
    for key, want in PAPER_SWITCHES.items():
        assert preset[key] == (pytest.approx(want) if isinstance(want, float) else want), key
    default, paper = OnboardConfig.load(), OnboardConfig.load(overrides=preset)
    assert paper.control.thrust.c_max_recovery == default.control.thrust.c_max  # one limit, as written
    assert paper.attitude.k_corr_flight == default.attitude.k_corr  # one gain, as written
    for key, want in PAPER_SWITCHES.items():
        got = _value(paper, key)
        assert got == (pytest.approx(want) if isinstance(want, float) else want), key
        assert _value(default, key) != got, f"{key}: the default is already the paper's"


def test_an_unknown_preset_is_refused_by_name(capsys):
    from quadrecover.cli.main import main

    with pytest.raises(ConfigError, match="paper"):
        preset_overrides("gentle")
    assert main(["throw", "--preset", "gentle", "--vo", "none", "--duration", "1"]) == 2
    assert "unknown preset 'gentle'" in capsys.readouterr().err


def test_a_campaign_stores_the_presets_overrides_and_a_later_set_wins():
    from quadrecover.cli.campaign import _spec_from_args
    from quadrecover.cli.main import build_parser

    args = build_parser().parse_args(
        ["campaign", "--throws", "5", "--vo", "none", "--preset", "paper", "--set", "launch.fast_window=0.02"]
    )
    spec = _spec_from_args(args, None)
    assert spec.config_overrides == {**preset_overrides("paper"), "launch.fast_window": 0.02}
