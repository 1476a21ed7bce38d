"""The simulated down-looking camera: exact plane geometry, sky, texture, faults, timing."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from quadrecover.config import PARAMS_DIR, ConfigError, from_mapping, load_yaml
from quadrecover.geometry import q_from_axis_angle, q_from_rpy
from quadrecover.onboard.vision.frontend import R_BC as R_BC_ONBOARD
from quadrecover.onboard.vision.frontend import load_vision_config
from quadrecover.world.camera import (
    R_BC,
    Camera,
    CameraFaults,
    CameraParams,
    GroundTexture,
    Renderer,
    _pyramid_level_down,
    build_ground_texture,
    camera_pose,
    load_camera_config,
    make_renderer,
    project_world_point,
)
from quadrecover.world.dynamics import GroundParams
from quadrecover.world.truth import TruthState

BLOB_W = np.array([0.37, -0.21, 0.0])  # m, the marked ground point


def _blob_texture(px_per_m: float = 256.0, n: int = 1024, sigma_m: float = 0.015) -> GroundTexture:
    """Uniform grey ground with one bright Gaussian spot at BLOB_W (periodic atlas of n texels)."""
    c = np.arange(n) / px_per_m - 0.5 * n / px_per_m  # world coordinate of the texel centres
    gx = np.exp(-0.5 * ((c - BLOB_W[0]) / sigma_m) ** 2)
    gy = np.exp(-0.5 * ((c - BLOB_W[1]) / sigma_m) ** 2)
    img = np.clip(np.rint(40.0 + 200.0 * np.outer(gy, gx)), 0, 255).astype(np.uint8)
    levels = [img]
    while levels[-1].shape[0] >= 64:
        levels.append(_pyramid_level_down(levels[-1]))
    return GroundTexture(tuple(levels), px_per_m, 40.0)


def _centroid(img: np.ndarray, guess: np.ndarray, half: int = 20) -> np.ndarray:
    u0, v0 = int(round(guess[0])), int(round(guess[1]))
    win = img[v0 - half : v0 + half + 1, u0 - half : u0 + half + 1].astype(float) - 40.0
    win = np.clip(win, 0.0, None)
    vv, uu = np.mgrid[v0 - half : v0 + half + 1, u0 - half : u0 + half + 1]
    return np.array([(uu * win).sum() / win.sum(), (vv * win).sum() / win.sum()])


POSES = [
    (np.array([0.35, -0.20, 1.5]), q_from_rpy(0.0, 0.0, 0.0)),
    (np.array([0.10, -0.40, 1.2]), q_from_rpy(0.15, -0.10, 0.7)),
    (np.array([0.70, 0.10, 2.5]), q_from_rpy(-0.20, 0.25, -2.0)),
    (np.array([0.40, -0.15, 0.6]), q_from_rpy(0.05, 0.05, 3.0)),
]


@pytest.mark.parametrize("p_W,q_WB", POSES)
def test_renderer_reprojects_ground_point_within_half_pixel(p_W, q_WB):
    cam, _, _ = load_camera_config()
    cam = dataclasses.replace(cam, noise_std=0.0, binning=1)  # the sensor image
    r = Renderer(cam, _blob_texture())
    img = r.render_pose(p_W, q_WB)
    p_WC, R_WC = camera_pose(p_W, q_WB, np.array(cam.t_BC))
    uv = project_world_point(cam.K, p_WC, R_WC, BLOB_W)
    assert uv is not None and 30 < uv[0] < cam.width - 30 and 30 < uv[1] < cam.height - 30
    err = np.linalg.norm(_centroid(img, uv) - uv)
    assert err < 0.5, f"blob at {_centroid(img, uv)}, pinhole says {uv}: {err:.3f} px"


@pytest.mark.parametrize("p_W,q_WB", POSES)
def test_a_binned_camera_sees_a_ground_point_at_the_mean_of_its_sensor_pixels(p_W, q_WB):
    """2x2 binning: the point the full-resolution sensor sees at u lies in the binned image at
    (u - 0.5) / 2 (binned pixel j is the mean of sensor pixels 2j and 2j + 1), within 0.5
    binned px; the principal point of ``image()`` puts it there, not at u / 2."""
    cam, _, _ = load_camera_config()
    cam = dataclasses.replace(cam, noise_std=0.0, binning=2)
    binned = cam.image()
    assert (binned.width, binned.height, binned.binning) == (cam.width // 2, cam.height // 2, 1)
    r = Renderer(binned, _blob_texture())
    img = r.render_pose(p_W, q_WB)
    assert img.shape == (cam.height // 2, cam.width // 2)
    p_WC, R_WC = camera_pose(p_W, q_WB, np.array(cam.t_BC))
    uv_sensor = project_world_point(cam.K, p_WC, R_WC, BLOB_W)  # the full-resolution pinhole
    expected = (uv_sensor - 0.5) / 2.0
    found = _centroid(img, expected, half=10)
    assert np.linalg.norm(found - expected) < 0.5, f"blob at {found}, sensor law says {expected}"


def test_a_binned_frame_is_the_sensor_frame_averaged_2x2():
    """The binned render matches the full-resolution render reduced by 2x2 means (INTER_AREA):
    no shift between them (phase correlation), and the same content; its noise is the mean of
    four sensor pixels' (std / 2)."""
    import cv2

    cam, ground, _ = load_camera_config()
    p_W, q_WB = POSES[1]
    full = make_renderer(dataclasses.replace(cam, noise_std=0.0), ground).render_pose(p_W, q_WB)
    binned = make_renderer(dataclasses.replace(cam, noise_std=0.0, binning=2), ground).render_pose(p_W, q_WB)
    mean2x2 = cv2.resize(full, (cam.width // 2, cam.height // 2), interpolation=cv2.INTER_AREA)
    (dx, dy), response = cv2.phaseCorrelate(mean2x2.astype(np.float32), binned.astype(np.float32))
    assert response > 0.3 and abs(dx) < 0.1 and abs(dy) < 0.1, (dx, dy, response)
    assert np.corrcoef(mean2x2.ravel(), binned.ravel())[0, 1] > 0.9
    noisy = Camera(dataclasses.replace(cam, binning=2), ground)
    assert noisy.params.noise_std == pytest.approx(cam.noise_std / 2.0)
    rng = np.random.default_rng(0)
    noisy.start(0.0, rng)
    truth = TruthState(0.0, p_W, np.zeros(3), q_WB, np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(4))
    diff = noisy.expose(truth, 0.0, rng).astype(float) - binned
    assert diff.std() == pytest.approx(cam.noise_std / 2.0, rel=0.15)


def test_a_binning_the_camera_does_not_support_is_refused_naming_the_field():
    cam, _, _ = load_camera_config()
    with pytest.raises(ConfigError, match="camera.binning"):
        dataclasses.replace(cam, binning=3)
    with pytest.raises(ConfigError, match="camera.binning 4 must divide"):
        dataclasses.replace(cam, width=750, binning=4)
    cal = load_vision_config().calibration
    with pytest.raises(ConfigError, match="calibration.binning"):
        dataclasses.replace(cal, binning=0)
    with pytest.raises(ValueError, match="image"):
        Renderer(dataclasses.replace(cam, binning=2), _blob_texture())


def test_a_camera_mounted_off_its_calibration_renders_from_its_true_mount():
    """mount_rotation (the world's truth) turns the camera about its own axes: the ground point
    reprojects within 0.5 px through the true mount, and lands several pixels away from where
    the nominal mount (the stack's calibration) puts it."""
    from quadrecover.world.camera import R_BC

    cam, _, _ = load_camera_config()
    cam = dataclasses.replace(cam, noise_std=0.0, binning=1, mount_rotation=(0.02, -0.015, 0.01))
    r = Renderer(cam, _blob_texture())
    p_W, q_WB = POSES[0]
    img = r.render_pose(p_W, q_WB)
    p_WC, R_WC = camera_pose(p_W, q_WB, np.array(cam.t_BC), cam.R_BC)
    uv = project_world_point(cam.K, p_WC, R_WC, BLOB_W)
    assert np.linalg.norm(_centroid(img, uv) - uv) < 0.5
    _, R_nominal = camera_pose(p_W, q_WB, np.array(cam.t_BC), R_BC)
    assert np.linalg.norm(project_world_point(cam.K, p_WC, R_nominal, BLOB_W) - uv) > 3.0


_SLOPE = GroundParams(0.05, 20.0, 20.0, slope_deg=5.0, slope_azimuth_deg=40.0)  # world.dynamics


@pytest.mark.parametrize(
    "p_W,rpy",
    [
        ((0.35, -0.20, 1.5), (0.0, 0.0, 0.0)),
        ((0.10, -0.40, 1.2), (0.15, -0.10, 0.7)),
        ((0.7, 0.1, 2.5), (-0.2, 0.25, -2.0)),
    ],
)
def test_a_ground_point_on_the_sloped_plane_reprojects_within_half_a_pixel(p_W, rpy):
    # GIVEN the marked texture on a ground sloped 5 deg; the marked point in world axes
    cam, _, _ = load_camera_config()
    cam = dataclasses.replace(cam, noise_std=0.0, binning=1)
    r = Renderer(cam, _blob_texture())
    X_W = _SLOPE.R_WG @ BLOB_W  # the texture lies in the ground's own x-y plane
    assert abs(np.array(_SLOPE.normal) @ X_W) < 1e-15
    q = q_from_rpy(*rpy)
    p_W = np.array(p_W)
    # WHEN the camera renders it; THEN the blob is where the pinhole puts the world point
    img = r.render_pose(p_W, q, R_WG=_SLOPE.R_WG)
    p_WC, R_WC = camera_pose(p_W, q, np.array(cam.t_BC), cam.R_BC)
    uv = project_world_point(cam.K, p_WC, R_WC, X_W)
    assert uv is not None and 30 < uv[0] < cam.width - 30 and 30 < uv[1] < cam.height - 30
    err = np.linalg.norm(_centroid(img, uv) - uv)
    assert err < 0.5, f"{err:.3f} px"


def test_the_camera_sensor_renders_the_ground_the_world_gives_it():
    cam_p, ground_tex, _ = load_camera_config()
    cam = Camera(dataclasses.replace(cam_p, noise_std=0.0), ground_tex)
    z3 = np.zeros(3)
    s = TruthState(0.0, np.array([0.3, -0.2, 1.4]), z3, q_from_rpy(0.1, 0.05, 0.3), z3, z3, z3, np.zeros(4))
    level = cam.expose(s, 0.0, np.random.default_rng(0))
    cam.see_ground(_SLOPE)
    sloped = cam.expose(s, 0.0, np.random.default_rng(0))
    expected = cam.renderer.render_pose(s.p_W, s.q_WB, R_WG=_SLOPE.R_WG)
    assert np.array_equal(sloped, expected) and not np.array_equal(sloped, level)


def test_renderer_with_radial_distortion_reprojects_through_the_distortion_model():
    cam, _, _ = load_camera_config()
    cam = dataclasses.replace(cam, noise_std=0.0, binning=1, k1=-0.25, k2=0.05)
    r = Renderer(cam, _blob_texture())
    p_W, q_WB = np.array([0.9, 0.3, 1.3]), q_from_rpy(0.05, -0.05, 0.4)
    img = r.render_pose(p_W, q_WB)
    p_WC, R_WC = camera_pose(p_W, q_WB, np.array(cam.t_BC))
    X_C = R_WC.T @ (BLOB_W - p_WC)
    x, y = X_C[0] / X_C[2], X_C[1] / X_C[2]
    r2 = x * x + y * y
    f = 1.0 + cam.k1 * r2 + cam.k2 * r2 * r2
    uv = np.array([cam.fx * x * f + cam.cx, cam.fy * y * f + cam.cy])
    ideal = project_world_point(cam.K, p_WC, R_WC, BLOB_W)
    assert np.linalg.norm(uv - ideal) > 5.0  # the distortion matters at this point
    assert np.linalg.norm(_centroid(img, uv) - uv) < 0.5


def test_camera_tilted_past_the_horizon_shows_sky_above_it():
    cam, ground, _ = load_camera_config()
    cam = dataclasses.replace(cam, binning=1)  # the sensor's intrinsics below
    r = make_renderer(cam, ground)
    # Nose up by 100 deg: the optical axis (body -z) points 10 deg above the horizon; image
    # up (body x) points up, so the horizon is a row below the image centre.
    elevation = np.deg2rad(10.0)
    q = q_from_axis_angle(np.array([0.0, 1.0, 0.0]), -np.deg2rad(100.0))
    img = r.render_pose(np.array([0.0, 0.0, 1.5]), q)
    # The ray through row v has elevation e - atan((v - cy)/fy) (camera y points down in the image).
    v_h = cam.cy + cam.fy * np.tan(elevation)
    rows_sky = np.arange(0, int(v_h) - 2)
    rows_ground = np.arange(int(v_h) + 3, cam.height)
    assert np.all(img[rows_sky] == cam.sky_value)
    assert img[int(cam.cy), int(cam.cx)] == cam.sky_value  # the optical axis sees sky
    assert not np.any(img[rows_ground[-20:]] == cam.sky_value)  # near ground at the bottom
    # Level camera: no sky at all.
    level = r.render_pose(np.array([0.0, 0.0, 1.5]), q_from_rpy(0.0, 0.0, 0.0))
    assert not np.any(level == cam.sky_value) or level.std() > 10.0
    assert (level == cam.sky_value).mean() < 0.01


def test_ground_texture_is_seamless_and_multiscale():
    _, ground, _ = load_camera_config()
    tex = build_ground_texture(ground).levels[0].astype(float)
    inner = np.abs(np.diff(tex, axis=1)).mean()
    wrap = np.abs(tex[:, 0] - tex[:, -1]).mean()  # across the periodic seam
    assert wrap < 1.3 * inner
    inner_v = np.abs(np.diff(tex, axis=0)).mean()
    wrap_v = np.abs(tex[0, :] - tex[-1, :]).mean()
    assert wrap_v < 1.3 * inner_v
    # Detail at several scales: block means over 1 m vary (coarse layer), and fine texture is strong.
    s = int(ground.px_per_m)
    blocks = tex[: (tex.shape[0] // s) * s, : (tex.shape[1] // s) * s]
    blocks = blocks.reshape(tex.shape[0] // s, s, -1, s).mean(axis=(1, 3))
    assert blocks.std() > 5.0
    assert tex.std() > 25.0


def test_textureless_patch_is_uniform_grey_in_the_image():
    cam, ground, _ = load_camera_config()
    faults = CameraFaults(textureless_patch=(-3.0, -3.0, 3.0, 3.0))
    r = make_renderer(dataclasses.replace(cam, noise_std=0.0), ground)
    img = r.render_pose(np.array([0.0, 0.0, 1.5]), q_from_rpy(0.0, 0.0, 0.0), faults.patches())
    assert img.std() < 1.0


def test_textureless_patch_edge_is_where_the_pinhole_puts_it_also_when_seen_to_the_horizon():
    # Ground x >= 0.5 m is grey. Level camera at 1.5 m: the patch edge's image is the projection
    # of the ground line x = 0.5; tilted 80 deg towards +x the patch reaches past the near plane
    # and must still be clipped to what is in front of the camera (no wrap-around fill).
    cam, ground, _ = load_camera_config()
    cam = dataclasses.replace(cam, noise_std=0.0, binning=1)
    r = make_renderer(cam, ground)
    patch = (np.array([[0.5, -50.0], [60.0, -50.0], [60.0, 50.0], [0.5, 50.0]]),)
    p_W = np.array([0.0, 0.0, 1.5])
    q = q_from_rpy(0.0, 0.0, 0.0)
    img = r.render_pose(p_W, q, patch).astype(float)
    plain = r.render_pose(p_W, q).astype(float)
    changed = np.abs(img - plain) > 0
    p_WC, R_WC = camera_pose(p_W, q, np.asarray(cam.t_BC))
    inside = project_world_point(cam.K, p_WC, R_WC, np.array([0.8, 0.0, 0.0]))
    outside = project_world_point(cam.K, p_WC, R_WC, np.array([0.2, 0.0, 0.0]))
    ui, vi = np.round(inside).astype(int)
    uo, vo = np.round(outside).astype(int)
    patch_grey = int(round(r.texture.mean_level))
    assert img[vi - 5 : vi + 5, ui - 5 : ui + 5].std() < 1.0 and abs(img[vi, ui] - patch_grey) <= 1
    assert plain[vi - 5 : vi + 5, ui - 5 : ui + 5].std() > 5.0  # textured without the patch
    assert not changed[vo - 5 : vo + 5, uo - 5 : uo + 5].any()
    tilted = q_from_rpy(0.0, -np.deg2rad(80.0), 0.0)  # camera (body -z) towards +x
    img_t = r.render_pose(p_W, tilted, patch)
    plain_t = r.render_pose(p_W, tilted)
    sky = plain_t == cam.sky_value
    assert sky.any() and (img_t[sky] == cam.sky_value).all()  # sky stays sky
    assert (img_t != plain_t).any()


def _truth(t, p=(0.0, 0.0, 1.5)):
    return TruthState(
        t,
        np.array(p, float),
        np.zeros(3),
        np.array([1.0, 0, 0, 0]),
        np.zeros(3),
        np.zeros(3),
        np.zeros(3),
        np.zeros(4),
    )


def test_the_camera_is_polled_only_where_its_frames_can_fall_and_delivers_the_same_frames():
    """The world asks the camera on its events' grid (event_poll_rate): 20 ms frames and 10 ms
    latency on the 1 ms grid need a poll every 10 ms; a latency off the grid keeps 1 kHz. Polled
    every 10 ms, the camera delivers the frames (times and images) it delivers polled every 1 ms."""
    from quadrecover.world.camera import event_poll_rate

    cam, ground, _ = load_camera_config()
    assert event_poll_rate(cam) == 100.0
    assert event_poll_rate(dataclasses.replace(cam, latency=0.0125)) == cam.poll_rate_hz
    assert event_poll_rate(dataclasses.replace(cam, frame_rate_hz=30.0)) == cam.poll_rate_hz
    assert Camera(cam, ground).rate_hz == 100.0

    def delivered(step_ms):
        camera = Camera(cam, ground)
        rng = np.random.default_rng(5)
        camera.start(0.0, rng)
        out = []
        for k in range(step_ms, 501, step_ms):
            t = k * 1e-3
            m = camera.sample(_truth(t), t, rng)
            if m is not None:
                out.append((round(t, 9), m.t, m.image))
        return out

    every, events = delivered(1), delivered(10)
    assert len(every) == len(events) == 24
    for (ta, ma, ia), (tb, mb, ib) in zip(every, events):
        assert ta == tb and ma == mb and np.array_equal(ia, ib)


def test_camera_sensor_delivers_frames_at_rate_after_latency():
    cam, ground, _ = load_camera_config()
    camera = Camera(cam, ground)
    rng = np.random.default_rng(3)
    camera.start(0.0, rng)
    got = []
    for k in range(1, 1001):  # 1 s polled at 1 kHz
        t = k * 1e-3
        m = camera.sample(_truth(t), t, rng)
        if m is not None:
            got.append((t, m))
    assert len(got) == 50 - 1 or len(got) == 50  # 50 Hz; the last may still be in flight
    for t_delivered, m in got:
        assert m.image.shape == (cam.image().height, cam.image().width) and m.image.dtype == np.uint8
        assert t_delivered - m.t == pytest.approx(cam.latency, abs=1.01e-3)
    stamps = np.array([m.t for _, m in got])
    assert np.allclose(np.diff(stamps), 1.0 / cam.frame_rate_hz, atol=1.01e-3)


def test_a_frame_is_rendered_when_read_and_unread_frames_keep_the_random_stream():
    """Frames from ``Camera.sample`` render their pixels when first read: the same pixels as
    exposing at once from the same state (the pose at exposure, not at reading; a patch laid
    after the exposure is not in it), and a frame never read leaves the next frames unchanged."""
    cam, ground, _ = load_camera_config()

    def frames(read_first: bool):
        camera, rng = Camera(cam, ground), np.random.default_rng(4)
        camera.start(0.0, rng)
        out = []
        for k in range(1, 121):
            t = k * 1e-3
            m = camera.sample(_truth(t, p=(0.3 * t, 0.0, 1.5)), t, rng)
            rng.random()  # another user of the stream between exposure and reading
            if m is not None:
                out.append(m)
                if len(out) == 1:
                    camera.add_textureless_patch([(-5.0, -5.0), (5.0, -5.0), (5.0, 5.0), (-5.0, 5.0)])
                    if read_first:
                        m.image  # noqa: B018 (read at once)
        return out

    lazy, eager = frames(False), frames(True)
    assert len(lazy) == len(eager) >= 4
    for a, b in zip(lazy, eager):
        assert a.t == b.t and np.array_equal(a.image, b.image)
    at_once = Camera(cam, ground)
    rng = np.random.default_rng(4)
    at_once.start(0.0, rng)
    # the stream as the runs above used it up to the first exposure
    for _ in range(1, round(lazy[0].t * 1e3)):
        rng.random()
    first = at_once.expose(_truth(lazy[0].t, p=(0.3 * lazy[0].t, 0.0, 1.5)), lazy[0].t, rng)
    assert np.array_equal(lazy[0].image, first)  # textured: the patch came after its exposure
    assert lazy[-1].image.std() < 3.0  # the later frames see the uniform patch (noise only)


def test_camera_noise_is_seeded_and_faults_apply():
    cam, ground, _ = load_camera_config()
    faults = CameraFaults(blackout=(0.1, 0.2))
    a, b = Camera(cam, ground, faults), Camera(cam, ground, faults)
    ra, rb = np.random.default_rng(9), np.random.default_rng(9)
    a.start(0.0, ra)
    b.start(0.0, rb)
    ia, ib = a.expose(_truth(0.05), 0.05, ra), b.expose(_truth(0.05), 0.05, rb)
    assert np.array_equal(ia, ib)
    clean = make_renderer(dataclasses.replace(cam, noise_std=0.0), ground).render_pose(
        np.array([0, 0, 1.5]), np.array([1.0, 0, 0, 0])
    )
    noise = ia.astype(float) - clean
    assert 1.0 < noise.std() < 3.0  # noise_std = 2 DN
    assert not a.expose(_truth(0.15), 0.15, ra).any()  # blacked out
    ramp = Camera(cam, ground, CameraFaults(gain_ramp=(0.3, 0.4, 0.5, 1.5)))
    ramp.start(0.0, ra)
    dark = ramp.expose(_truth(0.25), 0.25, ra).mean()
    bright = ramp.expose(_truth(0.45), 0.45, ra).mean()
    assert bright > 2.0 * dark  # dark-to-bright ramp, gain 0.5 -> 1.5


def test_motion_blur_smooths_the_image():
    cam, ground, _ = load_camera_config()
    sharp = Camera(dataclasses.replace(cam, noise_std=0.0), ground)
    blurred = Camera(dataclasses.replace(cam, noise_std=0.0, blur_samples=5, exposure=0.01), ground)
    rng = np.random.default_rng(0)
    sharp.start(0.0, rng)
    blurred.start(0.0, rng)
    truth = _truth(0.0)
    truth.omega_B = np.array([0.0, 0.0, 8.0])  # fast yaw: about 25 px of motion at the image edge
    s = sharp.expose(truth, 0.0, rng).astype(float)
    b = blurred.expose(truth, 0.0, rng).astype(float)

    def grad(im):
        return np.abs(np.diff(im, axis=1)).mean()

    assert grad(b) < 0.8 * grad(s)


def test_config_missing_key_and_bad_values_are_errors():
    data = load_yaml(PARAMS_DIR / "camera.yaml")["camera"]
    broken = dict(data)
    del broken["fx"]
    with pytest.raises(ConfigError, match="camera.fx"):
        from_mapping(CameraParams, broken, "camera")
    with pytest.raises(ConfigError):
        from_mapping(CameraParams, {**data, "frame_rate_hz": 120.0}, "camera")
    with pytest.raises(ConfigError):
        CameraFaults(blackout=(2.0, 1.0))


def test_onboard_calibration_equals_the_simulated_camera():
    cam, _, _ = load_camera_config()
    cal = load_vision_config().calibration
    for name in ("width", "height", "fx", "fy", "cx", "cy", "k1", "k2", "binning"):
        assert getattr(cal, name) == getattr(cam, name), name
    for b in (1, 2, 4):  # the delivered image's intrinsics: one law on both sides
        assert (
            dataclasses.astuple(dataclasses.replace(cal, binning=b).image())[:6]
            == dataclasses.astuple(dataclasses.replace(cam, binning=b).image())[:6]
        )
    assert tuple(cal.t_BC) == tuple(cam.t_BC)
    assert np.array_equal(R_BC, R_BC_ONBOARD)
    assert np.allclose(R_BC @ R_BC.T, np.eye(3)) and np.linalg.det(R_BC) == pytest.approx(1.0)
    assert np.array_equal(R_BC[:, 2], [0.0, 0.0, -1.0])  # optical axis along body -z


def test_a_patch_laid_down_during_the_run_blanks_the_following_frames():
    cam, ground, _ = load_camera_config()
    camera = Camera(dataclasses.replace(cam, noise_std=0.0), ground)
    rng = np.random.default_rng(0)
    camera.start(0.0, rng)
    before = camera.expose(_truth(0.1), 0.1, rng)
    assert before.std() > 10.0
    camera.add_textureless_patch([(-5.0, -5.0), (5.0, -5.0), (5.0, 5.0), (-5.0, 5.0)])
    after = camera.expose(_truth(0.2), 0.2, rng)
    assert after.std() < 1.0
    for bad in ([(0.0, 0.0), (1.0, 0.0)], [(0.0, 0.0, 0.0)] * 3, [(0.0, np.nan), (1.0, 0.0), (1.0, 1.0)]):
        with pytest.raises(ConfigError, match="textureless patch"):
            camera.add_textureless_patch(bad)


def test_footprint_along_body_x_spans_the_image_from_edge_to_edge():
    cam, ground, _ = load_camera_config()
    camera = Camera(cam, ground)
    p_W, q = np.array([0.0, 0.0, 1.5]), np.array([1.0, 0.0, 0.0, 0.0])
    p_WC, R_WC = camera_pose(p_W, q, np.asarray(cam.t_BC))
    fp = camera.footprint_along_body_x(float(p_WC[2]))
    ends = [
        project_world_point(cam.K, p_WC, R_WC, np.array([p_WC[0] + s * fp / 2, p_WC[1], 0.0]))
        for s in (1.0, -1.0)
    ]
    assert sorted(e[1] for e in ends) == pytest.approx(
        [cam.cy - cam.height / 2, cam.cy + cam.height / 2], abs=1e-6
    )
