"""Vehicle parameters and the allocation (6)–(7)."""

import math

import numpy as np
import pytest

from quadrecover.config import ConfigError, from_mapping, to_mapping
from quadrecover.vehicle import G, VehicleParams, load_vehicle


def test_defaults_load_and_are_like_the_papers_vehicle():
    v = load_vehicle()
    assert v.mass < 0.45  # required: below 450 g (params/vehicle.yaml)
    assert 4 * v.thrust_max > 1.5 * v.mass * G  # can climb
    assert v.c_idle < G


def test_eq6_7_allocation_round_trip():
    v = load_vehicle()
    alloc = v.allocation
    rng = np.random.default_rng(0)
    for _ in range(20):
        f = rng.uniform(0.1, 2.0, size=4)
        c, tau = alloc.wrench(f)
        np.testing.assert_allclose(alloc.thrusts(c, tau), f, atol=1e-12)


def test_eq7_signs_follow_fig3():
    v = load_vehicle()
    a = math.sqrt(2) / 2 * v.arm_length
    c, tau = v.allocation.wrench(np.array([1.0, 0.0, 0.0, 0.0]))
    assert c == pytest.approx(1.0 / v.mass)
    np.testing.assert_allclose(tau, [a, -a, v.kappa])  # rotor 1 front-left


def test_bad_value_names_the_field():
    data = to_mapping(load_vehicle())
    data["mass"] = -1.0
    with pytest.raises(ConfigError, match="mass"):
        from_mapping(VehicleParams, data, "vehicle")
    data = to_mapping(load_vehicle())
    del data["kappa"]
    with pytest.raises(ConfigError, match="vehicle.kappa"):
        from_mapping(VehicleParams, data, "vehicle")


def test_load_yaml_parses_once_but_sees_edits_and_returns_copies(tmp_path):
    """load_yaml keeps parsed texts per process: a caller changing its copy changes nothing
    for the next caller, and an edited file is parsed again."""
    from quadrecover.config import ConfigError, load_yaml

    f = tmp_path / "p.yaml"
    f.write_text("a:\n  b: 1.0\n")
    first = load_yaml(f)
    first["a"]["b"] = 99.0
    assert load_yaml(f) == {"a": {"b": 1.0}}
    f.write_text("a:\n  b: 2.5\n")
    assert load_yaml(f) == {"a": {"b": 2.5}}
    f.write_text("a: [1, 2\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_yaml(f)
    with pytest.raises(ConfigError, match="not found"):
        load_yaml(tmp_path / "missing.yaml")
