"""Named throw faults and what they do to the camera and the range sensor."""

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
    assert rangefinder_params(throw_for_index("outdoor", 0, 1), load_rangefinder_params()) == load_rangefinder_params()
