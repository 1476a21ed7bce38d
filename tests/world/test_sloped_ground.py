"""A sloped ground (world.yaml ``ground.slope_deg``): the range sensor and the contact see the
plane the camera renders (tests/vision/test_camera_render.py), and the judgement measures height
above it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from quadrecover.config import ConfigError
from quadrecover.geometry import q_from_rpy
from quadrecover.world.dynamics import GroundParams
from quadrecover.world.rangefinder import Rangefinder, load_rangefinder_params, true_range
from quadrecover.world.world import World, load_world_params

from .conftest import truth

SLOPE = GroundParams(0.05, 20.0, 20.0, slope_deg=5.0, slope_azimuth_deg=40.0)


def _world_params(ground: GroundParams):
    return dataclasses.replace(load_world_params(), ground=ground)


def test_the_ground_normal_and_frame_fall_towards_the_azimuth():
    n = np.array(SLOPE.normal)
    np.testing.assert_allclose(SLOPE.R_WG @ [0.0, 0.0, 1.0], n, atol=1e-15)
    assert np.degrees(np.arccos(n[2])) == pytest.approx(5.0)
    downhill = np.array([np.cos(np.radians(40.0)), np.sin(np.radians(40.0)), 0.0])
    # a point on the plane 1 m along the azimuth lies below the origin's height
    x = downhill - (n @ downhill) / n[2] * np.array([0.0, 0.0, 1.0])
    assert x[2] == pytest.approx(-np.tan(np.radians(5.0)))
    with pytest.raises(ConfigError, match="slope_deg"):
        GroundParams(0.05, 20.0, 20.0, slope_deg=-1.0)


@pytest.mark.parametrize(
    "p,rpy,tilt",
    [
        ((0.8, 0.5, 1.5), (0.0, 0.0, 0.0), (0.0, 0.0)),
        ((1.3, -0.7, 2.2), (0.3, -0.2, 1.1), (0.0, 0.0)),
        ((-2.0, 1.5, 0.8), (-0.25, 0.15, -2.5), (0.02, -0.015)),
    ],
)
def test_the_range_sensor_reads_the_ray_length_to_the_sloped_plane(p, rpy, tilt):
    # GIVEN a sensor 3 cm off the centre of mass, its beam tilted by `tilt`, over the sloped plane
    params = dataclasses.replace(load_rangefinder_params(), offset_B=(0.02, -0.01, -0.03), mount_tilt=tilt)
    q = q_from_rpy(*rpy)
    s = truth(p=p, q=q)
    # WHEN it measures; THEN the reading is where the ray from the sensor meets n·x = 0 (numpy, scipy)
    R = Rotation.from_quat([q[1], q[2], q[3], q[0]]).as_matrix()
    origin = np.array(p) + R @ np.array(params.offset_B)
    beam = R @ np.array(params.beam_B)
    n = np.array(SLOPE.normal)
    expected = -(n @ origin) / (n @ beam)
    assert true_range(s, params, SLOPE) == pytest.approx(expected, rel=1e-12)
    assert abs(n @ (origin + expected * beam)) < 1e-12
    # and the level ground reads differently there (the slope is seen, not ignored)
    assert abs(true_range(s, params) - expected) > 1e-3


def test_a_world_gives_its_sloped_ground_to_the_range_sensor_it_flies():
    # GIVEN a world on the slope with a noise-free range sensor, vehicle held level at 1.5 m over (1, 1)
    params = dataclasses.replace(
        load_rangefinder_params(), noise_std=0.0, resolution=0.0, outlier_prob=0.0, dropout_prob=0.0
    )
    start = truth(p=(1.0, 1.0, 1.5))
    w = World(
        None,
        dataclasses.replace(_vehicle(), thrust_min=0.0),
        [Rangefinder(params)],
        np.random.default_rng(0),
        initial_state=start,
        params=_world_params(SLOPE),
    )
    msgs = []
    while not msgs:
        msgs = w.step(np.zeros(4))
    # THEN its reading is the distance to the sloped plane, compiled world and all
    assert msgs[0].distance == pytest.approx(true_range(w.truth, params, SLOPE), abs=1e-12)
    assert abs(msgs[0].distance - w.truth.p_W[2]) > 0.05  # 1.41 m from the origin: 0.12 m of slope


def _vehicle():
    from quadrecover.vehicle import load_vehicle

    return load_vehicle()


def test_a_vehicle_dropped_on_the_slope_rests_on_it_and_does_not_fall_through(bare_vehicle):
    # GIVEN a body with its motors off dropped from 1 m over the slope
    w = World(
        None,
        bare_vehicle,
        [],
        np.random.default_rng(0),
        initial_state=truth(p=(0.5, 0.0, 1.0)),
        params=_world_params(SLOPE),
    )
    n = np.array(SLOPE.normal)
    heights = []
    for _ in range(3000):
        w.step(np.zeros(4))
        heights.append(n @ w.truth.p_W)
    # THEN it touches down once, then stays on the plane at its contact height (along the normal)
    assert len(w.impacts) == 1 and w.impacts[0][1] > 3.0
    assert min(heights) >= SLOPE.contact_height - 1e-12
    assert heights[-1] == pytest.approx(SLOPE.contact_height, abs=1e-9)
    # sliding downhill slowly: friction holds it to g sin(s) / friction_rate along the plane
    v = w.truth.v_W
    assert abs(n @ v) < 1e-9
    assert np.linalg.norm(v) == pytest.approx(9.81 * np.sin(np.radians(5.0)) / SLOPE.friction_rate, rel=0.05)
    # the truth's acceleration in contact points nowhere into the ground
    assert n @ w.truth.a_W >= -1e-9
    # and the judgement's height is the height above the ground below it (the contact height / cos s)
    assert w.height_above_ground(w.truth.p_W) == pytest.approx(SLOPE.contact_height / n[2], abs=1e-9)
