"""Visual-inertial EKF (onboard/estimation/vio.py) on synthetic, seeded sensor streams.

The streams are generated here from a known smooth trajectory, independent of the world
simulator: IMU samples at 500 Hz with MPU-6000-like white noise and constant biases, VO
measurements at 50 Hz as the true camera pose seen through a known scale and vision-to-world
alignment (with noise and a capture-to-arrival latency), range samples at 100 Hz.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import pytest

from quadrecover import geometry as geo
from quadrecover.config import PARAMS_DIR, ConfigError, from_mapping, load_yaml
from quadrecover.messages import ImuSample, RangeSample
from quadrecover.onboard.estimation import vio
from quadrecover.onboard.estimation.vio import DivergenceReason, VioParams, VisualInertialEkf, load_vio_params
from quadrecover.onboard.vision.frontend import VisualMeasurement
from quadrecover.vehicle import G

IMU_RATE = 500.0  # Hz, the paper's estimator rate
VO_RATE = 50.0  # Hz, camera default
RANGE_RATE = 100.0  # Hz
GYRO_DENSITY = 8.7e-5  # rad/s/√Hz, MPU-6000 datasheet 0.005 °/s/√Hz
ACC_DENSITY = 3.9e-3  # m/s²/√Hz, MPU-6000 datasheet 400 µg/√Hz


# --- vectorised quaternion helpers for generating truth --------------------------------


def _qmul(a, b):
    w1, x1, y1, z1 = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    w2, x2, y2, z2 = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ],
        axis=-1,
    )


def _qconj(q):
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def _rotate(q, v):
    qv = np.concatenate([np.zeros(v.shape[:-1] + (1,)), v], axis=-1)
    return _qmul(_qmul(q, qv), _qconj(q))[..., 1:]


def _q_rpy(roll, pitch, yaw):
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    return np.stack(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ],
        axis=-1,
    )


@dataclass(frozen=True)
class Trajectory:
    """p(t) = p0 + Σ A sin(2π f t + φ) per axis; roll, pitch, yaw likewise around a mean."""

    p0: tuple = (0.3, -0.2, 1.0)
    pos_amp: tuple = (0.02, 0.02, 0.01)  # m
    pos_freq: tuple = (0.31, 0.23, 0.17)  # Hz
    att_mean: tuple = (0.0, 0.0, 0.4)  # rad
    att_amp: tuple = (0.02, 0.02, 0.02)  # rad
    att_freq: tuple = (0.41, 0.37, 0.11)  # Hz
    drift: tuple = (0.0, 0.0, 0.0)  # m/s, constant velocity added (stage-3 drift)

    def position(self, t):
        t = np.asarray(t)[..., None]
        w = 2 * np.pi * np.array(self.pos_freq)
        return np.array(self.p0) + np.array(self.drift) * t + np.array(self.pos_amp) * np.sin(w * t + 0.3)

    def velocity(self, t):
        t = np.asarray(t)[..., None]
        w = 2 * np.pi * np.array(self.pos_freq)
        return np.array(self.drift) + np.array(self.pos_amp) * w * np.cos(w * t + 0.3)

    def acceleration(self, t):
        t = np.asarray(t)[..., None]
        w = 2 * np.pi * np.array(self.pos_freq)
        return -np.array(self.pos_amp) * w * w * np.sin(w * t + 0.3)

    def attitude(self, t):
        t = np.asarray(t)[..., None]
        w = 2 * np.pi * np.array(self.att_freq)
        a = np.array(self.att_mean) + np.array(self.att_amp) * np.sin(w * t + 1.1)
        return _q_rpy(a[..., 0], a[..., 1], a[..., 2])

    def body_rate(self, t):
        h = 1e-5
        q = self.attitude(t)
        qd = (self.attitude(np.asarray(t) + h) - self.attitude(np.asarray(t) - h)) / (2 * h)
        return 2.0 * _qmul(_qconj(q), qd)[..., 1:]  # ω_B = 2 (q⁻¹ ⊗ q̇)_vec


MOTION = Trajectory(
    pos_amp=(0.6, 0.5, 0.25),
    pos_freq=(0.23, 0.31, 0.19),
    att_amp=(0.15, 0.12, 0.3),
    att_freq=(0.29, 0.33, 0.07),
)


@dataclass(frozen=True)
class Truth:
    """How the VO sees the body: V is the body frame at t_ref (frontend.py), scaled by λ."""

    scale: float = 1.04  # VO units per metre: metric at VO initialisation, 4 % off (height hint error)
    t_ref: float = 0.8  # s, the session's first keyframe
    session: int = 1


@dataclass
class Streams:
    events: list  # (arrival time, kind, message), in arrival order
    traj: Trajectory
    truth: Truth
    q_WV: np.ndarray
    t_imu: np.ndarray


def make_streams(
    seed: int,
    duration: float,
    traj: Trajectory = Trajectory(),
    truth: Truth = Truth(),
    *,
    latency: float = 0.03,
    rotation: bool = True,
    vo_std: float = 0.005,
    vo_rot_std: float = 0.01,
    gyro_bias=(0.004, -0.003, 0.002),
    acc_bias=(0.05, -0.04, 0.08),
    with_range: bool = True,
    world_imu: bool = False,
) -> Streams:
    rng = np.random.default_rng(seed)
    # IMU
    t_imu = np.arange(1, int(duration * IMU_RATE) + 1) / IMU_RATE
    q = traj.attitude(t_imu)
    acc_W = traj.acceleration(t_imu) - np.array([0.0, 0.0, -G])
    acc_B = (
        _rotate(_qconj(q), acc_W)
        + np.array(acc_bias)
        + rng.normal(0, ACC_DENSITY * math.sqrt(IMU_RATE), acc_W.shape)
    )
    gyro_B = (
        traj.body_rate(t_imu)
        + np.array(gyro_bias)
        + rng.normal(0, GYRO_DENSITY * math.sqrt(IMU_RATE), acc_W.shape)
    )
    events = [(t, 0, "imu", ImuSample(float(t), gyro_B[i], acc_B[i])) for i, t in enumerate(t_imu)]
    if world_imu:  # the simulated world's IMU model (noise, random biases, lever arm) on the same truth
        from quadrecover.world.imu import Imu, load_imu_params
        from quadrecover.world.truth import TruthState

        imu = Imu(load_imu_params())
        imu_rng = np.random.default_rng(seed + 1000)
        imu.start(0.0, imu_rng)
        omega = traj.body_rate(t_imu)
        h = 1e-4
        alpha = (traj.body_rate(t_imu + h) - traj.body_rate(t_imu - h)) / (2 * h)
        a_W = traj.acceleration(t_imu)  # v̇, the kinematic acceleration (TruthState.a_W)
        p_W, v_W = traj.position(t_imu), traj.velocity(t_imu)
        events = [
            (
                t,
                0,
                "imu",
                imu.sample(
                    TruthState(float(t), p_W[i], v_W[i], q[i], omega[i], a_W[i], alpha[i], np.zeros(4)),
                    float(t),
                    imu_rng,
                ),
            )
            for i, t in enumerate(t_imu)
        ]
    # VO
    q_WV = traj.attitude(truth.t_ref)
    p_WV = traj.position(truth.t_ref)
    t_vo = np.arange(1, int(duration * VO_RATE) + 1) / VO_RATE
    qv = traj.attitude(t_vo)
    q_VW = np.broadcast_to(geo.q_conj(q_WV), qv.shape)
    p_V = truth.scale * _rotate(q_VW, traj.position(t_vo) - p_WV)
    p_V = p_V + rng.normal(0, vo_std * truth.scale, p_V.shape)
    q_V = _qmul(q_VW, qv)
    for i, t in enumerate(t_vo):
        qm = geo.q_mul(q_V[i], geo.q_exp(rng.normal(0, vo_rot_std, 3))) if rotation else None
        meas = VisualMeasurement(float(t), p_V[i].copy(), qm, 120, 0.9, truth.session, 1.0)
        events.append((t + latency, 1, "vision", meas))
    # range
    if with_range:
        t_r = (
            np.arange(1, int(duration * RANGE_RATE)) / RANGE_RATE + 0.003
        )  # not synchronised with the camera
        qr = traj.attitude(t_r)
        cos_tilt = 1.0 - 2.0 * (qr[:, 1] ** 2 + qr[:, 2] ** 2)
        d = traj.position(t_r)[:, 2] / cos_tilt + rng.normal(0, 0.02, len(t_r))
        events += [(t, 2, "range", RangeSample(float(t), float(d[i]))) for i, t in enumerate(t_r)]
    events.sort(key=lambda e: (e[0], e[1]))
    return Streams(events, traj, truth, q_WV, t_imu)


@dataclass
class RunResult:
    t: np.ndarray
    p_err: np.ndarray  # m, |p̂ − p| per IMU sample after init
    v_err: np.ndarray  # m/s
    att_err: np.ndarray  # rad
    p_est: np.ndarray
    scale: np.ndarray
    ready: np.ndarray  # ekf.ready per sample
    ekf: VisualInertialEkf
    posterior: dict  # capture time -> p_W at that time right after fusing that VO measurement


def run(
    streams: Streams,
    *,
    t_init: float = 1.0,
    scale_guess: float | None = None,
    params: VioParams | None = None,
    mutate=None,
    ekf: VisualInertialEkf | None = None,
    init_vo_before: float = math.inf,
) -> RunResult:
    """Feed the streams in arrival order; initialise at t_init from noisy truth + the last VO
    (captured before ``init_vo_before``)."""
    ekf = ekf or VisualInertialEkf(params or load_vio_params())
    traj, truth = streams.traj, streams.truth
    t_all = streams.t_imu
    p_true, v_true, q_true = traj.position(t_all), traj.velocity(t_all), traj.attitude(t_all)
    last_vo = None
    idx, ps, vs, qs, sc, rd = [], [], [], [], [], []
    posterior = {}
    i_imu = -1
    for t_arr, _, kind, msg in streams.events:
        if kind == "imu":
            i_imu += 1
        if mutate is not None:
            msg = mutate(kind, msg)
            if msg is None:
                continue
        if kind == "imu":
            ekf.update_imu(msg)
            if not ekf.initialized and t_arr >= t_init and last_vo is not None:
                q_err = geo.q_exp(
                    np.array([0.02, -0.015, 0.03])
                )  # about 2 deg from the IMU attitude estimator
                ekf.initialize(
                    msg.t,
                    geo.q_mul(q_true[i_imu], q_err),
                    float(p_true[i_imu, 2] + 0.02),
                    float(v_true[i_imu, 2] - 0.03),
                    last_vo,
                    scale_guess if scale_guess is not None else truth.scale,
                    p_xy=p_true[i_imu, :2],
                )
            if ekf.initialized:
                idx.append(i_imu)
                ps.append(ekf.p_W)
                vs.append(ekf.v_W)
                qs.append(ekf.q_WB)
                sc.append(ekf.scale)
                rd.append(ekf.ready)
        elif kind == "vision":
            if msg.t < init_vo_before:
                last_vo = msg
            if ekf.update_vision(msg):
                past = ekf.state_at(msg.t)
                if past is not None:  # None right after a re-alignment (the buffer restarts)
                    posterior[msg.t] = past[0]
        else:
            ekf.update_range(msg)
    idx = np.array(idx, dtype=int)
    ps, vs, qs = np.array(ps), np.array(vs), np.array(qs)
    att = np.array([geo.q_angle(a, b) for a, b in zip(qs, q_true[idx])])
    return RunResult(
        t_all[idx],
        np.linalg.norm(ps - p_true[idx], axis=1),
        np.linalg.norm(vs - v_true[idx], axis=1),
        att,
        ps,
        np.array(sc),
        np.array(rd),
        ekf,
        posterior,
    )


def _shift_vision(t_from: float, offset, t_to: float = math.inf):
    """A mutate hook adding ``offset`` (VO units) to p_V of measurements captured in [t_from, t_to)."""
    offset = np.asarray(offset, dtype=float)

    def mutate(kind, msg):
        if kind == "vision" and t_from <= msg.t < t_to:
            return dataclasses.replace(msg, p_V=msg.p_V + offset)
        return msg

    return mutate


# --- parameters and pure laws ----------------------------------------------------------


def test_params_load_from_yaml_and_missing_key_is_an_error():
    params = load_vio_params()
    assert params.buffer_length >= 16 and params.gate_chi2_position > 0
    data = dict(load_yaml(PARAMS_DIR / "vio.yaml")["vio"])
    del data["gate_chi2_range"]
    with pytest.raises(ConfigError, match="vio.gate_chi2_range"):
        from_mapping(VioParams, data, "vio")
    with pytest.raises(ConfigError):
        dataclasses.replace(
            params, max_velocity_std=params.init_velocity_xy_std
        )  # bound below the initial std


def test_vision_jacobians_match_finite_differences():
    rng = np.random.default_rng(3)
    p_W, p_WV, p_BS = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3) * 0.1
    q_WB, q_WV, q_BS = (geo.q_normalize(rng.normal(size=4)) for _ in range(3))
    lam = 0.8
    p0, q0, H_p, H_q = vio.vision_prediction(p_W, q_WB, lam, q_WV, p_WV, p_BS, q_BS)
    eps = 1e-6
    num_p = np.zeros((3, vio.N_ERR))
    num_q = np.zeros((3, vio.N_ERR))
    for i in range(vio.N_ERR):
        d = np.zeros(vio.N_ERR)
        d[i] = eps
        p1, q1, _, _ = vio.vision_prediction(
            p_W + d[0:3],
            geo.q_mul(q_WB, geo.q_exp(d[6:9])),
            lam + d[15],
            geo.q_mul(q_WV, geo.q_exp(d[16:19])),
            p_WV + d[19:22],
            p_BS,
            q_BS,
        )
        num_p[:, i] = (p1 - p0) / eps
        num_q[:, i] = geo.q_log(geo.q_mul(geo.q_conj(q0), q1)) / eps
    np.testing.assert_allclose(H_p, num_p, atol=1e-5)
    np.testing.assert_allclose(H_q, num_q, atol=1e-5)


def _bare_row(q=geo.IDENTITY_Q, gyro=(0.0, 0.0, 0.0), acc=(0.0, 0.0, G)):
    aw = vio._world_acc(*q, *acc)
    return (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, *q, *gyro, *acc, *aw)


def test_eq22_propagation_at_rest_keeps_the_state():
    row = _bare_row()
    for k in range(1, 501):
        row = vio.propagate_nominal(row, k / IMU_RATE, (0.0, 0.0, 0.0), (0.0, 0.0, G), (0.0,) * 3, (0.0,) * 3)
    np.testing.assert_allclose(row[1:7], [0.0, 0.0, 1.0, 0.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(row[7:11], geo.IDENTITY_Q, atol=1e-12)


def test_eq22_propagation_matches_closed_forms_for_constant_rate_and_force():
    # level body, specific force (1, 0, g): constant a_W = (1, 0, 0) -> p = ½ a t²; and a pure yaw rate
    row = _bare_row(acc=(1.0, 0.0, G))
    for k in range(1, 501):
        row = vio.propagate_nominal(row, k / IMU_RATE, (0.0, 0.0, 0.0), (1.0, 0.0, G), (0.0,) * 3, (0.0,) * 3)
    np.testing.assert_allclose(row[1:7], [0.5, 0.0, 1.0, 1.0, 0.0, 0.0], atol=1e-12)
    row = _bare_row(gyro=(0.0, 0.0, 1.1))
    bias = (0.0, 0.0, 0.1)
    for k in range(1, 501):
        row = vio.propagate_nominal(row, k / IMU_RATE, (0.0, 0.0, 1.1), (0.0, 0.0, G), bias, (0.0,) * 3)
    assert geo.q_angle(np.array(row[7:11]), geo.q_from_axis_angle([0, 0, 1], 1.0)) < 1e-9


# --- the filter on synthetic streams ---------------------------------------------------


@pytest.mark.parametrize("rotation", [True, False], ids=["pose", "position_only"])
def test_hover_10s_position_error_below_0_1_m_and_velocity_below_0_1_mps(rotation):
    streams = make_streams(11, 12.0, rotation=rotation)
    r = run(streams)
    i0 = int(np.argmax(r.ready))
    assert r.ready[i0] and r.t[i0] - r.t[0] < 0.6  # converged within 0.6 s of initialisation
    window = (r.t >= r.t[i0]) & (r.t <= r.t[i0] + 10.0)
    assert r.t[window][-1] - r.t[i0] > 9.99
    assert r.ready[window].all()
    assert r.p_err[window].max() < 0.1
    assert r.v_err[window].max() < 0.1
    assert r.att_err[window].max() < math.radians(4.0)  # includes the heading gauge set at initialisation
    assert r.ekf.counters.vision_rejected == 0 and not r.ekf.diverged


@pytest.mark.parametrize("factor", [0.8, 1.2])
def test_scale_converges_from_20_percent_wrong_initial_guess_under_motion(factor):
    streams = make_streams(5, 16.0, MOTION, rotation=False)
    true_scale = streams.truth.scale
    r = run(streams, scale_guess=factor * true_scale)
    assert abs(r.scale[0] - factor * true_scale) < 1e-9
    late = r.t > 11.0
    assert np.abs(r.scale[late] / true_scale - 1.0).max() < 0.02
    assert r.p_err[late].max() < 0.1
    assert not r.ekf.diverged


def test_delayed_measurements_give_the_undelayed_result():
    """40 ms camera latency, fused at the capture time, matches zero latency; ignoring it does not."""

    # both runs initialise at 1.0 s from the frame captured at 0.94 s and skip the frames of
    # [0.95, 1.0), which only the delayed run would receive after initialising
    def same_frames(kind, m):
        return None if kind == "vision" and 0.95 <= m.t < 1.0 else m

    undelayed = run(make_streams(7, 8.0, MOTION, latency=0.0), init_vo_before=0.95, mutate=same_frames)
    delayed = run(make_streams(7, 8.0, MOTION, latency=0.04), init_vo_before=0.95, mutate=same_frames)
    # the same streams, but each measurement stamped with its arrival time (delay ignored)
    naive = run(
        make_streams(7, 8.0, MOTION, latency=0.04),
        init_vo_before=0.95,
        mutate=lambda kind, m: (
            dataclasses.replace(m, t=m.t + 0.04) if kind == "vision" and m.t >= 1.0 else same_frames(kind, m)
        ),
    )
    assert delayed.ekf.counters.vision_late == 0 and delayed.ekf.counters.vision_accepted > 300
    # the posterior at each capture time is the same with and without latency ...
    common = sorted(set(undelayed.posterior) & set(delayed.posterior))
    assert len(common) > 300
    gap = max(np.linalg.norm(undelayed.posterior[t] - delayed.posterior[t]) for t in common)
    assert gap < 1e-3
    # ... and the current estimate differs only by the last 40 ms of information
    n = min(len(undelayed.t), len(delayed.t))
    settle = undelayed.t[:n] > 2.5
    assert np.linalg.norm(undelayed.p_est[:n] - delayed.p_est[:n], axis=1)[settle].max() < 0.05
    assert naive.v_err[naive.t > 2.5].max() > 2.0 * delayed.v_err[delayed.t > 2.5].max()


def test_single_outlier_is_rejected_by_the_gate():
    streams = make_streams(2, 6.0)
    r = run(streams, mutate=_shift_vision(4.0, [0.0, 0.3, 0.0], 4.01))  # one frame 30 cm off
    ekf = r.ekf
    assert ekf.counters.vision_rejected == 1
    assert any(e.kind == "vision_rejected" for e in ekf.events)
    assert not ekf.diverged and ekf.ready
    assert r.p_err.max() < 0.1


def test_vo_jump_triggers_diverged_with_rejected_innovations():
    streams = make_streams(2, 7.0)
    r = run(streams, mutate=_shift_vision(4.0, [0.5, 0.0, 0.0]))  # the VO jumps by 50 cm and stays there
    ekf = r.ekf
    assert ekf.diverged and not ekf.ready
    assert ekf.divergence_reason is DivergenceReason.REJECTED_INNOVATIONS
    t_div = next(e.t for e in ekf.events if e.kind == "diverged")
    assert 4.0 < t_div < 4.0 + (ekf.params.max_rejected_in_row + 1) / VO_RATE
    assert r.p_err[r.t < 4.0 + 0.03].max() < 0.1  # the jump never entered the estimate


def test_lost_vision_stream_triggers_diverged_by_timeout():
    streams = make_streams(4, 7.0)
    r = run(streams, mutate=lambda kind, m: None if kind == "vision" and m.t > 4.0 else m)
    ekf = r.ekf
    assert ekf.diverged and ekf.divergence_reason in (
        DivergenceReason.VISION_TIMEOUT,
        DivergenceReason.COVARIANCE,
    )
    t_div = next(e.t for e in ekf.events if e.kind == "diverged")
    assert 4.0 < t_div < 4.0 + ekf.params.vision_timeout + 0.1


def test_corrupt_vo_measurements_are_dropped_not_fused():
    def corrupt(kind, m):
        if kind == "vision" and 3.0 <= m.t < 3.1:
            return dataclasses.replace(m, p_V=np.array([np.nan, 0.0, 0.0]))
        if kind == "vision" and 3.1 <= m.t < 3.2:
            return dataclasses.replace(m, n_features=3)
        return m

    r = run(make_streams(3, 5.0), mutate=corrupt)
    ekf = r.ekf
    assert ekf.counters.vision_dropped >= 10  # 5 NaN + 5 feature-poor (plus those before initialisation)
    assert ekf.counters.vision_rejected == 0 and not ekf.diverged
    assert np.isfinite(r.p_est).all() and r.p_err.max() < 0.1


def test_nan_imu_sample_is_dropped_and_counted_without_crashing():
    def poison(kind, m):
        if kind == "imu" and m.t in (2.0, 3.002):
            return ImuSample(m.t, np.array([np.nan, 0.0, 0.0]), m.acc_B)
        if kind == "imu" and m.t == 3.5:
            return ImuSample(m.t, m.gyro_B, np.array([0.0, np.inf, G]))
        return m

    r = run(make_streams(6, 5.0), mutate=poison)
    ekf = r.ekf
    assert ekf.counters.imu_dropped == 3
    assert sum(e.kind == "imu_dropped" for e in ekf.events) == 3
    assert ekf.ready and np.isfinite(ekf.p_W).all() and r.p_err.max() < 0.1
    ekf.update_imu(ImuSample(ekf.t, np.zeros(3), np.zeros(3)))  # repeated time: dropped too
    ekf.update_imu(ImuSample(ekf.t + 0.002, None, np.zeros(3)))  # malformed
    assert ekf.counters.imu_dropped == 5


def test_initialize_refuses_non_finite_input():
    ekf = VisualInertialEkf()
    meas = VisualMeasurement(0.0, np.zeros(3), None, 100, 1.0)
    assert not ekf.initialize(0.0, np.array([np.nan, 0, 0, 0]), 1.0, 0.0, meas)
    assert not ekf.initialize(
        0.0, geo.IDENTITY_Q, 1.0, 0.0, VisualMeasurement(0.0, np.full(3, np.nan), None, 100, 1.0)
    )
    assert not ekf.initialized and not ekf.ready
    assert np.isnan(ekf.p_W).all()


def test_new_vo_session_realigns_and_the_estimate_continues():
    """The VO re-initialises at 4 s: a new V frame (rotated, moved) and a new scale."""
    first = make_streams(8, 4.0)
    second = make_streams(8, 9.0, truth=Truth(scale=0.9, t_ref=3.9, session=2))
    events = [e for e in first.events] + [e for e in second.events if e[2] == "vision" and e[3].t > 4.0]
    events += [e for e in second.events if e[2] != "vision" and e[0] > 4.0]
    events.sort(key=lambda e: (e[0], e[1]))
    r = run(Streams(events, second.traj, second.truth, second.q_WV, second.t_imu))
    ekf = r.ekf
    assert any(e.kind == "realigned" for e in ekf.events)
    assert not ekf.diverged and ekf.ready
    late = r.t > 5.0
    assert r.p_err[late].max() < 0.1 and r.v_err[late].max() < 0.1
    assert abs(ekf.scale / 0.9 - 1.0) < 0.1


def test_split_run_with_get_and_set_state_equals_one_run():
    streams = make_streams(9, 4.0)
    whole = run(streams)
    ekf = VisualInertialEkf()
    half = [e for e in streams.events if e[0] <= 2.5]
    run(Streams(half, streams.traj, streams.truth, streams.q_WV, streams.t_imu), ekf=ekf)
    snapshot = ekf.get_state()
    other = VisualInertialEkf()
    other.set_state(snapshot)
    for _, _, kind, msg in streams.events[len(half) :]:
        {"imu": other.update_imu, "vision": other.update_vision, "range": other.update_range}[kind](msg)
    np.testing.assert_array_equal(other.p_W, whole.ekf.p_W)
    np.testing.assert_array_equal(other.covariance, whole.ekf.covariance)
    assert other.counters == whole.ekf.counters


def test_range_height_update_corrects_a_wrong_initial_height():
    """Position-only VO says nothing about absolute height; the range sensor does."""
    streams = make_streams(10, 5.0, rotation=False)
    ekf = VisualInertialEkf()
    traj = streams.traj
    for t_arr, _, kind, msg in streams.events:
        if kind == "imu":
            ekf.update_imu(msg)
            if not ekf.initialized and t_arr >= 1.0:
                vo = [e[3] for e in streams.events if e[2] == "vision" and e[0] <= t_arr][-1]
                ekf.initialize(
                    msg.t, traj.attitude(msg.t), float(traj.position(msg.t)[2]) + 0.1, 0.0, vo, 1.04
                )
        elif kind == "vision":
            ekf.update_vision(msg)
        else:
            ekf.update_range(msg)
    assert abs(ekf.p_W[2] - traj.position(ekf.t)[2]) < 0.03
    assert ekf.counters.range_accepted > 60  # 20 Hz height updates over 4 s


@pytest.mark.parametrize("rotation", [True, False])
@pytest.mark.parametrize("lever", [False, True])
def test_filter_measurement_rows_agree_with_the_pure_vision_model(rotation, lever):
    rng = np.random.default_rng(12)
    params = load_vio_params()
    if lever:
        params = dataclasses.replace(
            params,
            sensor_position_B=(0.06, 0.01, -0.03),
            sensor_rotation_BS=tuple(geo.q_normalize(rng.normal(size=4))),
        )
    ekf = VisualInertialEkf(params)
    q_WB, q_WV = geo.q_normalize(rng.normal(size=4)), geo.q_normalize(rng.normal(size=4))
    meas = VisualMeasurement(
        0.0, rng.normal(size=3), geo.q_normalize(rng.normal(size=4)) if rotation else None, 100, 1.0
    )
    assert ekf.initialize(0.0, q_WB, 1.2, 0.1, meas, 0.9, q_WV=q_WV)
    row = ekf._rows[0]
    r, H, R, _ = ekf._vision_rows(row, meas, 0.0)
    p_hat, q_hat, H_p, H_q = vio.vision_prediction(
        np.array(row[1:4]),
        np.array(row[7:11]),
        ekf.scale,
        ekf.q_WV,
        ekf.p_WV,
        np.array(params.sensor_position_B),
        np.array(params.sensor_rotation_BS),
    )
    np.testing.assert_allclose(r[:3], meas.p_V - p_hat, atol=1e-12)
    np.testing.assert_allclose(H[:3], H_p, atol=1e-12)
    if rotation:
        np.testing.assert_allclose(H[3:], H_q, atol=1e-12)
        np.testing.assert_allclose(r[3:], geo.q_log(geo.q_mul(geo.q_conj(q_hat), meas.q_V)), atol=1e-12)
    else:
        assert H.shape == (3, vio.N_ERR)


def test_initialisation_while_drifting_fast_learns_velocity_and_keeps_the_scale():
    """Stage 3 after a throw: the vehicle still drifts at about 2.7 m/s when vision initialises."""
    drifting = Trajectory(drift=(2.2, -1.5, 0.0))
    r = run(make_streams(13, 5.0, drifting, truth=Truth(scale=1.0), rotation=False))
    i0 = int(np.argmax(r.ready))
    assert r.ready[i0] and r.t[i0] - r.t[0] < 1.0
    # at 2.7 m/s the metric velocity is as uncertain as the scale (a few %), see VisualInertialEkf.converged
    assert r.v_err[r.t >= r.t[i0]].max() < 0.2
    assert np.abs(r.scale - 1.0).max() < 0.05  # the unknown 2.7 m/s does not leak into the scale
    assert not r.ekf.diverged


def test_hover_with_the_world_imu_model_position_and_velocity_errors():
    """Same acceptance with the world's IMU (MPU-6000 densities, random biases, lever arm)."""
    r = run(make_streams(21, 12.0, world_imu=True))
    i0 = int(np.argmax(r.ready))
    assert r.ready[i0] and r.t[i0] - r.t[0] < 0.6
    window = (r.t >= r.t[i0]) & (r.t <= r.t[i0] + 10.0)
    assert r.p_err[window].max() < 0.1 and r.v_err[window].max() < 0.1
    assert not r.ekf.diverged


def test_bad_range_readings_are_dropped_and_a_step_is_gated_out():
    def bad_range(kind, m):
        if kind == "range" and 3.0 <= m.t < 3.3:
            return RangeSample(m.t, math.nan if m.t < 3.1 else (50.0 if m.t < 3.2 else m.distance - 0.5))
        return m

    r = run(make_streams(14, 5.0), mutate=bad_range)
    ekf = r.ekf
    assert ekf.counters.range_rejected >= 1  # the 0.5 m step (a box under the vehicle)
    assert ekf.ready and r.p_err.max() < 0.1


def test_measurement_later_than_the_fusion_lag_is_still_used():
    params = load_vio_params()
    latency = params.fusion_lag + 0.03  # beyond the range queue's wait
    r = run(make_streams(15, 5.0, latency=latency), params=params)
    ekf = r.ekf
    assert ekf.counters.vision_late > 100 and ekf.counters.vision_rejected == 0
    assert ekf.ready and r.p_err.max() < 0.1 and r.v_err[r.ready].max() < 0.15


def test_long_outage_without_any_measurement_diverges_and_a_new_session_recovers():
    """No VO and no range for 2 s (covariance catch-up path), then the VO re-initialises."""
    first = make_streams(16, 3.0, with_range=False)
    second = make_streams(16, 8.0, truth=Truth(scale=1.1, t_ref=5.0, session=2), with_range=False)
    events = first.events + [e for e in second.events if e[0] > 3.0 and (e[2] != "vision" or e[3].t > 5.0)]
    r = run(Streams(events, second.traj, second.truth, second.q_WV, second.t_imu))
    ekf = r.ekf
    kinds = [e.kind for e in ekf.events]
    assert "diverged" in kinds and "realigned" in kinds
    assert kinds.index("diverged") < kinds.index("realigned")
    assert ekf.ready and not ekf.diverged and np.isfinite(ekf.covariance).all()
    assert r.v_err[r.t > 6.5].max() < 0.1


def test_reset_forgets_everything():
    r = run(make_streams(17, 2.0))
    ekf = r.ekf
    assert ekf.initialized
    ekf.reset()
    assert not ekf.initialized and not ekf.ready and not ekf.diverged
    assert np.isnan(ekf.p_W).all() and ekf.counters == vio.VioCounters()
    assert not ekf.update_vision(VisualMeasurement(3.0, np.zeros(3), None, 100, 1.0))


def test_initialize_at_the_newest_imu_time_with_an_older_frame_anchors_at_the_frame():
    streams = make_streams(18, 1.2)
    ekf = VisualInertialEkf()
    vo = None
    for t_arr, _, kind, msg in streams.events:
        if kind == "imu":
            ekf.update_imu(msg)
        elif kind == "vision" and t_arr <= 1.2:
            vo = msg
    t_now = ekf.t_imu
    assert t_now == pytest.approx(1.2) and vo.t < t_now - 0.02  # the newest frame is 30 ms old
    traj = streams.traj
    assert ekf.initialize(
        t_now,
        traj.attitude(t_now),
        float(traj.position(t_now)[2]),
        float(traj.velocity(t_now)[2]),
        vo,
        1.04,
        p_xy=traj.position(t_now)[:2],
        v_xy=traj.velocity(t_now)[:2],
    )
    assert ekf.t == pytest.approx(t_now)  # re-propagated to now
    p_then, _, q_then = ekf.state_at(vo.t)
    np.testing.assert_allclose(p_then, traj.position(vo.t), atol=2e-3)
    assert geo.q_angle(q_then, traj.attitude(vo.t)) < 2e-3  # attitude integrated back with the gyro
