"""Both VO back-ends behind the one front-end: initialise in flight, track, lose, recover.

Scale alignment: none is fitted. The front-end fixes the metric scale once, at
initialisation, from the height hint (paper Sec. III-B, stage 3); the estimate p_V is then
compared directly with the true body position expressed in V (the body frame of the first
keyframe), so the error includes the scale error of the height-hint initialisation.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadrecover.messages import ImageFrame
from quadrecover.onboard.vision.frontend import TrackingState, VisualFrontend, VisualMeasurement
from quadrecover.world.camera import CameraFaults

from ._sequences import blackout_sequence, drift_sequence, render_sequence, run_frontend

BACKENDS = ["own", "svo"]


def _first_keyframe_index(frontend, seq) -> int:
    # V is the body frame of the session's first keyframe, whose time the front-end reports.
    return int(np.flatnonzero(seq.t == frontend.t_session_keyframe)[0])


@pytest.mark.parametrize("backend", BACKENDS)
def test_backend_initialises_on_constant_height_drift_and_tracks_5s_within_3_percent(backend):
    seq = drift_sequence()
    fe = VisualFrontend(backend=backend)
    out = run_frontend(fe, seq)
    idx = [i for i, (_, m) in enumerate(out) if m is not None]
    assert idx, "never produced a measurement"
    assert seq.t[idx[0]] < 1.0, f"initialisation took {seq.t[idx[0]]:.2f} s"
    assert len(idx) > 0.9 * (len(seq.t) - idx[0])  # tracked almost every frame after init
    assert fe.session == 1
    p_true, R_true = seq.truth_in_first_body_frame(_first_keyframe_index(fe, seq))
    est = np.array([out[i][1].p_V for i in idx])
    err = np.linalg.norm(est - p_true[idx], axis=1)
    travelled = float(np.sum(np.linalg.norm(np.diff(seq.p_W[idx[0] :], axis=0), axis=1)))
    assert travelled > 3.0
    assert err.max() < 0.03 * travelled, f"max error {err.max():.3f} m over {travelled:.2f} m"
    m = out[idx[-1]][1]
    assert isinstance(m, VisualMeasurement) and m.session == 1
    assert m.n_features >= 25 and 0.0 < m.quality <= 1.0
    assert math.isfinite(m.scale) and abs(m.scale - 1.5) < 0.2  # about the camera height in native units
    if backend == "own":  # full 6-DoF: the attitude in V too
        for i in idx[::10]:
            R_est = _rot(out[i][1].q_V)
            ang = np.degrees(np.arccos(np.clip((np.trace(R_est.T @ R_true[i]) - 1.0) / 2.0, -1.0, 1.0)))
            assert ang < 1.0
    else:
        assert m.q_V is None  # the SVO binding gives no rotation


def _rot(q):
    from quadrecover.geometry import q_to_rot

    return q_to_rot(np.asarray(q))


@pytest.mark.parametrize("backend", BACKENDS)
def test_backend_waits_for_a_height_hint_before_initialising(backend):
    seq = drift_sequence()
    fe = VisualFrontend(backend=backend)
    for frame in seq.frames[:40]:
        assert fe.update(frame, math.nan) is None
    assert fe.state is TrackingState.NOT_INITIALIZED and fe.session == 0


@pytest.mark.parametrize("backend", BACKENDS)
def test_blackout_goes_lost_then_tracks_again(backend):
    seq = blackout_sequence()  # black frames for exposures in [1.5, 2.0) s
    fe = VisualFrontend(backend=backend)
    out = run_frontend(fe, seq)
    states = [s for s, _ in out]
    black = [i for i, t in enumerate(seq.t) if 1.5 <= t < 2.0]
    assert states[black[0] - 1] is TrackingState.TRACKING
    assert TrackingState.LOST in [states[i] for i in black]
    assert all(out[i][1] is None for i in black)  # no measurement from a black frame
    after = [i for i, t in enumerate(seq.t) if t >= 4.0]
    assert all(states[i] is TrackingState.TRACKING for i in after)
    # Back on track: either relocalised in the same map (session 1) or re-initialised (session 2).
    m = out[after[-1]][1]
    assert m is not None and m.session in (1, 2)
    if m.session == 1:  # same V frame: the pose is still right
        p_true, _ = seq.truth_in_first_body_frame(_first_keyframe_index(fe, seq))
        assert np.linalg.norm(m.p_V - p_true[after[-1]]) < 0.1


@pytest.mark.parametrize("backend", BACKENDS)
def test_textureless_patch_loses_tracking_or_lowers_quality(backend):
    # Drift at 1 m/s along x into uniform grey ground starting at x = 2 m; the whole image is
    # grey once x > 2 + 1.2 m (half the footprint along the image's vertical at 1.5 m).
    faults = CameraFaults(textureless_patch=(2.0, -5.0, 5.9, 5.0))

    def pose(t):
        return (np.array([1.0 * t, 0.0, 1.5]), np.array([1.0, 0.0, 0.0, 0.0]))

    seq = render_sequence(4.4, faults, seed=2, pose=pose)
    fe = VisualFrontend(backend=backend)
    out = run_frontend(fe, seq)
    early = [i for i, t in enumerate(seq.t) if 0.8 <= t < 1.2]
    assert any(out[i][1] is not None for i in early)  # tracked over texture
    late = [i for i, t in enumerate(seq.t) if t >= 3.6]
    for i in late:
        state, m = out[i]
        assert state is not TrackingState.TRACKING or m is None or m.quality < 0.2


@pytest.mark.parametrize("backend", BACKENDS)
def test_bad_frames_do_not_crash_and_tracking_continues(backend):
    seq = drift_sequence()
    fe = VisualFrontend(backend=backend)
    rng = np.random.default_rng(5)
    for i in range(60):
        fe.update(seq.frames[i], float(seq.p_W[i, 2]), seq.q_WB[i])
    assert fe.state is TrackingState.TRACKING
    t = seq.t[59]
    bad = [
        ImageFrame(t + 0.001, np.zeros((100, 100), np.uint8)),  # wrong size
        ImageFrame(t + 0.002, seq.frames[60].image.astype(np.float32)),  # wrong dtype
        ImageFrame(t + 0.003, np.stack([seq.frames[60].image] * 3, axis=-1)),  # 3 channels
        ImageFrame(t + 0.004, None),
        ImageFrame(float("nan"), seq.frames[60].image),  # no time
        ImageFrame(t - 1.0, seq.frames[60].image),  # time going back
    ]
    for frame in bad:
        assert fe.update(frame, 1.5, seq.q_WB[60]) is None
    assert fe.state is TrackingState.TRACKING  # ignored, not fatal
    garbage = rng.integers(0, 256, size=seq.frames[60].image.shape, dtype=np.uint8)
    fe.update(ImageFrame(t + 0.005, garbage), 1.5, np.array([np.nan, 0, 0, 0]))  # NaN-free garbage
    fe.update(ImageFrame(t + 0.006, np.zeros_like(garbage)), float("inf"), None)
    for i in range(60, 150):
        fe.update(seq.frames[i], float(seq.p_W[i, 2]), seq.q_WB[i])
    assert fe.state is TrackingState.TRACKING
    assert fe.events  # the drops were logged


@pytest.mark.parametrize("backend", BACKENDS)
def test_reset_starts_a_new_session(backend):
    seq = drift_sequence()
    fe = VisualFrontend(backend=backend)

    def run(lo, hi):
        return [fe.update(seq.frames[i], float(seq.p_W[i, 2]), seq.q_WB[i]) for i in range(lo, hi)]

    run(0, 50)
    assert fe.session == 1
    fe.reset()
    assert fe.state is TrackingState.NOT_INITIALIZED
    ms = [m for m in run(50, 120) if m is not None]
    assert fe.session == 2 and ms and ms[-1].session == 2
    # The new V is the body frame at the new first keyframe (frame 50).
    assert fe.t_session_keyframe == pytest.approx(seq.t[50])
    assert np.linalg.norm(ms[0].p_V) < 0.5
    q = fe.q_WB_session
    assert q is not None and np.allclose(np.abs(q @ seq.q_WB[50]), 1.0, atol=1e-9)


def test_own_backend_is_deterministic():
    seq = drift_sequence()
    a = run_frontend(VisualFrontend(backend="own"), seq)
    b = run_frontend(VisualFrontend(backend="own"), seq)
    for (sa, ma), (sb, mb) in zip(a[:120], b[:120]):
        assert sa is sb
        assert (ma is None) == (mb is None)
        if ma is not None:
            assert np.array_equal(ma.p_V, mb.p_V)


def test_own_backend_tracks_through_a_distorted_lens_with_its_calibration():
    import dataclasses

    from quadrecover.onboard.vision.frontend import load_vision_config

    k1, k2 = -0.12, 0.015  # moderate barrel distortion
    seq = render_sequence(3.0, seed=4, k1=k1, k2=k2)
    cfg = load_vision_config()
    cfg = dataclasses.replace(cfg, calibration=dataclasses.replace(cfg.calibration, k1=k1, k2=k2))
    fe = VisualFrontend(cfg, backend="own")
    out = run_frontend(fe, seq)
    idx = [i for i, (_, m) in enumerate(out) if m is not None]
    assert idx and seq.t[idx[0]] < 1.0 and fe.session == 1
    p_true, _ = seq.truth_in_first_body_frame(_first_keyframe_index(fe, seq))
    err = max(np.linalg.norm(out[i][1].p_V - p_true[i]) for i in idx)
    travelled = float(np.sum(np.linalg.norm(np.diff(seq.p_W[idx[0] :], axis=0), axis=1)))
    assert err < 0.03 * travelled, f"max error {err:.3f} m over {travelled:.2f} m"


@pytest.mark.parametrize("binning", [1, 2])
def test_own_backend_tracks_binned_and_full_frames_in_sensor_pixels(binning):
    """752x480 (tracked at half resolution) and 2x2 binning (376x240 frames, tracked as
    delivered): the own VO keeps sensor-pixel coordinates either way; the same 3 % bound, and
    its points spread over the sensor's 752x480."""

    from quadrecover.onboard.vision.frontend import load_vision_config

    seq = render_sequence(5.0, binning=binning)
    assert seq.frames[0].image.shape == (480 // binning, 752 // binning)
    cfg = load_vision_config()
    cfg = cfg.binned(binning)
    fe = VisualFrontend(cfg, backend="own")
    out = run_frontend(fe, seq)
    assert not [e for e in fe.events if "dropped" in e[1]]
    idx = [i for i, (_, m) in enumerate(out) if m is not None]
    assert idx and seq.t[idx[0]] < 1.0 and fe.session == 1
    assert len(idx) > 0.9 * (len(seq.t) - idx[0])
    p_true, _ = seq.truth_in_first_body_frame(_first_keyframe_index(fe, seq))
    err = max(np.linalg.norm(out[i][1].p_V - p_true[i]) for i in idx)
    travelled = float(np.sum(np.linalg.norm(np.diff(seq.p_W[idx[0] :], axis=0), axis=1)))
    assert err < 0.03 * travelled, f"max error {err:.3f} m over {travelled:.2f} m"
    px = fe.backend._px
    assert len(px) and px[:, 0].max() > 376 and px[:, 1].max() > 240  # sensor pixels, not the image's


def test_a_frame_of_the_unbinned_size_is_dropped_by_a_binned_calibration():

    from quadrecover.onboard.vision.frontend import load_vision_config

    cfg = load_vision_config()
    cfg = cfg.binned(2)
    fe = VisualFrontend(cfg, backend="own")
    assert fe.update(ImageFrame(0.02, np.zeros((480, 752), np.uint8)), 1.0) is None
    assert "expected uint8 (240, 376)" in fe.events[-1][1]


def _own_vo():
    from quadrecover.onboard.vision.frontend import load_vision_config
    from quadrecover.onboard.vision.own_vo import OwnVo

    cfg = load_vision_config()
    return OwnVo(cfg.calibration, cfg.own)


def _ground_points_and_pixels(vo, rng, rvec, tvec, n=150):
    X = np.column_stack(
        (rng.uniform(-1.5, 1.5, n), rng.uniform(-1.0, 1.0, n), 1.5 + rng.normal(0.0, 0.01, n))
    )
    px = vo._project(X, rvec, tvec) + rng.normal(0.0, 0.2, (n, 2))
    return X, px


@pytest.mark.parametrize("outlier_share", [0.05, 0.35])
def test_own_pose_from_the_prediction_with_few_outliers_and_by_ransac_with_many(outlier_share, monkeypatch):
    import cv2

    from quadrecover.onboard.vision import own_vo

    vo = _own_vo()
    rng = np.random.default_rng(11)
    r_true, t_true = np.array([0.02, -0.03, 0.1]), np.array([0.1, -0.05, 0.02])
    X, px = _ground_points_and_pixels(vo, rng, r_true, t_true)
    bad = rng.random(len(X)) < outlier_share
    px[bad] += rng.uniform(8.0, 40.0, (int(bad.sum()), 2)) * rng.choice([-1.0, 1.0], (int(bad.sum()), 2))
    ransac_calls = []
    real_ransac = cv2.solvePnPRansac
    monkeypatch.setattr(
        own_vo.cv2, "solvePnPRansac", lambda *a, **k: ransac_calls.append(1) or real_ransac(*a, **k)
    )
    prior_r, prior_t = r_true + np.array([0.01, -0.01, 0.01]), t_true + np.array([0.02, 0.02, -0.01])
    ok, rvec, tvec, mask = vo._pnp(X, px, prior_r, prior_t)
    assert ok
    assert np.abs(rvec - r_true).max() < 2e-3 and np.abs(tvec - t_true).max() < 2e-3
    assert not mask[bad].any() and mask[~bad].mean() > 0.95
    # few outliers: the LM-refined prediction is the pose; many: RANSAC decides
    assert len(ransac_calls) == (1 if outlier_share > 1.0 - vo.p.pnp_fast_inliers else 0)


def test_own_motion_model_extrapolates_constant_velocity_to_the_frame_time():
    import cv2

    vo = _own_vo()
    # the camera repeats one frame-to-frame motion x_C <- dR x_C + dt (constant velocity in its frame)
    dR, _ = cv2.Rodrigues(np.array([0.004, -0.002, 0.01]))
    dt = np.array([0.008, -0.004, 0.001])

    def step(rvec, tvec):
        R, _ = cv2.Rodrigues(rvec)
        r, _ = cv2.Rodrigues(dR @ R)
        return r.ravel(), dR @ tvec + dt

    r0, t0 = np.array([0.01, 0.02, 0.3]), np.array([0.1, -0.2, 1.5])
    r1, t1 = step(r0, t0)
    r2, t2 = step(r1, t1)
    vo._last_pose, vo._t_pose, vo._rvec, vo._tvec = (0.0, r0, t0), 0.02, r1, t1
    vo._t = 0.04  # the next frame
    r_pred, t_pred = vo._predicted_pose()
    assert np.abs(r_pred - r2).max() < 1e-9 and np.abs(t_pred - t2).max() < 1e-9
    vo._t = 0.05  # after a dropped half period: 1.5 steps (rotation exact, translation to first order)
    r_pred, t_pred = vo._predicted_pose()
    R1, _ = cv2.Rodrigues(r1)
    w, _ = cv2.Rodrigues(dR)
    R15, _ = cv2.Rodrigues(1.5 * w)
    r_true, _ = cv2.Rodrigues(R15 @ R1)
    assert np.abs(r_pred - r_true.ravel()).max() < 1e-9
    assert np.abs(t_pred - t1).max() > 0.01 and np.abs(t_pred - (R15 @ t1 + 1.5 * dt)).max() < 1e-9
    vo._t = 0.2  # too far ahead of the last step for the model: no prediction
    assert vo._predicted_pose() is None
    vo._t = 0.04
    X, px = _ground_points_and_pixels(vo, np.random.default_rng(2), r2, t2)
    vo._X, vo._pid, vo._px = X, np.arange(len(X)), px.astype(np.float32)
    guess = vo._predicted_px(*vo._predicted_pose())
    assert np.abs(guess - vo._project(X, r2, t2)).max() < 1e-3  # px (tracks are float32)
