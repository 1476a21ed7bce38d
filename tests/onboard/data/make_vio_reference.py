"""Writes ``vio_reference.npz``: recorded inputs of the visual-inertial EKF and its outputs.

Generated with the pure-Python filter (``onboard/estimation/vio.py`` as it was before its
numeric core moved into the compiled kernels of ``vio_kernels.py``, issue 20), so that
``tests/onboard/test_vio_compiled.py`` can check that the compiled filter gives the same
results (within 1e-9) on the same inputs. Do not regenerate it except on purpose: a file
written by the filter under test checks nothing. A deliberate change of the filter's
behaviour regenerates it (``python tests/onboard/data/make_vio_reference.py``) in the same
commit and says why.

The inputs are five seeded scenarios, each a list of calls on one ``VisualInertialEkf``:

- ``pose_hover``: the stream of ``vio_bench`` (500 Hz IMU, 50 Hz VO with rotation and 30 ms
  latency, 100 Hz range), plus a VO frame arriving 200 ms late (older than the covariance
  time), two frames swapped in arrival order, an outlier frame (gated out), a frame with too
  few features, a non-finite frame, one older than the buffer, a non-finite and a repeated
  IMU sample, invalid range readings, a range step (gated out), and a snapshot round trip
  (``get_state`` into a new filter's ``set_state``);
- ``position_only_realign``: the bench stream without rotation, and a new VO session (another
  V frame) that re-aligns the filter;
- ``moving_lever_arm``: a swaying, rotating flight with a camera lever arm and rotation, a
  visual scale of 1.08, V rotated and shifted in W, range readings at a tilt;
- ``rejected_in_row``: VO frames shifted by 1 m from 1.6 s on: gated out until the filter
  diverges (``REJECTED_INNOVATIONS``), then a new VO session re-aligns it;
- ``vision_timeout``: VO stops at 1.3 s, range at 1.4 s (the last readings are fused alone);
  the covariance is caught up without measurements (``update_imu``), and the filter diverges
  (``VISION_TIMEOUT``).

Outputs are taken after every VO and initialisation call, after every 50th IMU sample, after
a snapshot round trip and after the last input: the state (p_W, v_W, q_WB, ω_B, b_g, b_a, λ,
q_WV, p_WV, the times), the counters, the flags, the divergence reason, the number of events,
and for a VO call its return value and ``state_at(meas.t)``; the covariance (upper triangle)
of every second record and of the last (the covariances are most of the file); the events at
the end. ``replay`` is also what the test runs.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np

from quadrecover import geometry as geo
from quadrecover.messages import ImuSample, RangeSample
from quadrecover.onboard.estimation.vio import (
    DivergenceReason,
    VioCounters,
    VioParams,
    VisualInertialEkf,
    load_vio_params,
)
from quadrecover.onboard.vision.frontend import VisualMeasurement
from quadrecover.vehicle import G

HERE = Path(__file__).resolve().parent
FIXTURE = HERE / "vio_reference.npz"

IMU_RATE, VO_RATE, RANGE_RATE, LATENCY = 500.0, 50.0, 100.0, 0.03
T_INIT = 0.6  # s, the filter is initialised at the first IMU sample after this
RECORD_EVERY_IMU = 50
COVARIANCE_EVERY = 2  # records; the covariances are most of the file

# one input row: [op, t, ...]; a VO measurement in MEAS: t, p_V, q_V (NaN: None), n_features, session
OP_IMU, OP_VISION, OP_RANGE, OP_INIT, OP_RESTORE = range(5)
WIDTH = 24
MEAS = slice(2, 12)  # t_m, p_V (3), q_V (4), n_features, session
GYRO, ACC, DIST = slice(2, 5), slice(5, 8), 2
INIT_Q, INIT_Z, INIT_ZDOT, INIT_SCALE, INIT_QWV = slice(12, 16), 16, 17, 18, slice(19, 23)

REASONS = list(DivergenceReason)
COUNTER_NAMES = [f.name for f in dataclasses.fields(VioCounters)]
# the scalar outputs of one record, in this order (covariance and events apart)
STATE = (
    ("returned", 1),
    ("t", 1),
    ("t_imu", 1),
    ("p_W", 3),
    ("v_W", 3),
    ("q_WB", 4),
    ("omega_B", 3),
    ("b_g", 3),
    ("b_a", 3),
    ("scale", 1),
    ("q_WV", 4),
    ("p_WV", 3),
    ("covariance_time", 1),
    ("state_at", 10),
    ("counters", 10),
    ("flags", 4),  # initialized, converged, ready, diverged
    ("reason", 1),  # index in DivergenceReason, NaN if none
    ("n_events", 1),
)
STATE_SIZE = sum(n for _, n in STATE)


def field(name: str) -> slice:
    """The columns of ``name`` in a record's state."""
    i = 0
    for key, n in STATE:
        if key == name:
            return slice(i, i + n)
        i += n
    raise KeyError(name)


# --- scenarios ---------------------------------------------------------------------------


def _row(op: int, t: float) -> np.ndarray:
    r = np.full(WIDTH, np.nan)
    r[0], r[1] = op, t
    return r


def _imu(t: float, gyro, acc) -> np.ndarray:
    r = _row(OP_IMU, t)
    r[GYRO], r[ACC] = gyro, acc
    return r


def _vision(t_arrival: float, t: float, p_V, q_V=None, n_features: int = 120, session: int = 1) -> np.ndarray:
    r = _row(OP_VISION, t_arrival)
    r[MEAS] = [t, *p_V, *(q_V if q_V is not None else [np.nan] * 4), n_features, session]
    return r


def _range(t: float, d: float) -> np.ndarray:
    r = _row(OP_RANGE, t)
    r[DIST] = d
    return r


def _with_init(rows: list[np.ndarray], hint=None, scale: float = 1.0) -> list[np.ndarray]:
    """Insert an initialisation at the first IMU sample at or after T_INIT, with the newest VO
    measurement that has arrived by then; ``hint(t)`` gives (q_WB, z, ż) at that time (default:
    level at 1 m at rest, as ``vio_bench`` does)."""
    out, last_vo, done = [], None, False
    for r in rows:
        if not done and r[0] == OP_IMU and r[1] >= T_INIT and last_vo is not None:
            out.append(r)
            init = _row(OP_INIT, r[1])
            init[MEAS] = last_vo[MEAS]
            q, z, z_dot = hint(r[1]) if hint is not None else ([1.0, 0.0, 0.0, 0.0], 1.0, 0.0)
            init[INIT_Q] = q
            init[INIT_Z], init[INIT_ZDOT], init[INIT_SCALE] = z, z_dot, scale
            out.append(init)
            done = True
            continue
        if r[0] == OP_VISION:
            last_vo = r
        out.append(r)
    return out


def _sorted(rows: list[np.ndarray]) -> list[np.ndarray]:
    """Arrival order; at equal times IMU, then VO, then range (as ``vio_bench``)."""
    order = {OP_IMU: 0, OP_VISION: 1, OP_RANGE: 2, OP_RESTORE: 3}
    return sorted(rows, key=lambda r: (r[1], order[int(r[0])]))


def _hover(duration: float, rng: np.random.Generator, rotation: bool) -> tuple[list, list, list]:
    """The stream of ``vio_bench._stream``: hover at 1 m, level, noisy IMU, VO at the origin."""
    n = int(duration * IMU_RATE)
    gyro = rng.normal(0.0, 8.7e-5 * math.sqrt(IMU_RATE), (n, 3))
    acc = np.array([0.0, 0.0, G]) + rng.normal(0.0, 3.9e-3 * math.sqrt(IMU_RATE), (n, 3))
    imu = [_imu((k + 1) / IMU_RATE, gyro[k], acc[k]) for k in range(n)]
    q = [1.0, 0.0, 0.0, 0.0] if rotation else None
    vo = []
    for k in range(int(duration * VO_RATE)):
        t = (k + 1) / VO_RATE
        vo.append(_vision(t + LATENCY, t, rng.normal(0.0, 0.005, 3), q))
    rng_rows = []
    for k in range(int(duration * RANGE_RATE)):
        t = (k + 1) / RANGE_RATE + 0.003
        rng_rows.append(_range(t, 1.0 + rng.normal(0.0, 0.02)))
    return imu, vo, rng_rows


def pose_hover() -> tuple[dict, list[np.ndarray]]:
    imu, vo, ranges = _hover(2.2, np.random.default_rng(0), rotation=True)
    by_t = {round(r[2] * VO_RATE): r for r in vo}
    # 200 ms late (older than the covariance time, inside the buffer)
    late = by_t[75]
    late[1] = late[2] + 0.2
    # two frames swapped in arrival order
    by_t[85][1], by_t[86][1] = by_t[86][1], by_t[85][1] - 1e-4
    by_t[95][MEAS][1:4] += 0.5  # an outlier: gated out
    by_t[100][MEAS][8] = 5  # too few features
    for r in ranges:
        if 1.30 <= r[1] < 1.36:
            r[DIST] = 1.5  # a range step: gated out
    extra = [
        _vision(1.7305, 1.65, [np.nan, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]),  # non-finite
        _vision(1.8105, 1.0, [0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]),  # older than the buffer
        _imu(1.5011, [np.nan, 0.0, 0.0], [0.0, 0.0, G]),  # non-finite IMU sample
        _imu(1.602, [0.0, 0.0, 0.0], [0.0, 0.0, G]),  # not after the previous one (1.602)
        _range(1.2035, math.nan),  # no reading
        _range(1.4035, 0.1),  # below range_min
        _row(OP_RESTORE, 1.9001),
    ]
    rows = _with_init(_sorted(imu + vo + ranges + extra))
    return dataclasses.asdict(load_vio_params()), rows


def position_only_realign() -> tuple[dict, list[np.ndarray]]:
    imu, vo, ranges = _hover(2.2, np.random.default_rng(1), rotation=False)
    offset = np.array([0.3, -0.2, 0.05])  # the new session's V origin in the old V
    for r in vo:
        if r[2] >= 1.7:  # a new VO session: another V frame
            r[MEAS][1:4] -= offset
            r[MEAS][9] = 2
    rows = _with_init(_sorted(imu + vo + ranges))
    return dataclasses.asdict(load_vio_params()), rows


def moving_lever_arm() -> tuple[dict, list[np.ndarray]]:
    """A flight that sways in position and attitude: the IMU is consistent with the motion
    (ω_B = α̇ n for q = Exp(α(t) n), ã = R_WBᵀ (a_W + g)), VO sees a camera on a lever arm."""
    rng = np.random.default_rng(2)
    prm = dataclasses.replace(
        load_vio_params(),
        sensor_position_B=(0.05, 0.01, -0.02),
        sensor_rotation_BS=tuple(geo.q_from_axis_angle(np.array([0.2, 1.0, 0.1]), 0.4).tolist()),
    )
    p_BS, q_BS = np.array(prm.sensor_position_B), np.array(prm.sensor_rotation_BS)
    lam, q_WV, p_WV = (
        1.08,
        geo.q_from_axis_angle(np.array([0.1, -0.05, 1.0]), 0.3),
        np.array([0.1, -0.2, 0.05]),
    )
    axis = np.array([1.0, 0.5, 2.0]) / math.sqrt(5.25)
    w = np.array([1.3, 0.9, 2.0])
    amp = np.array([0.3, 0.2, 0.1])

    def truth(t):
        p = np.array([0.0, 0.0, 1.0]) + amp * np.sin(w * t)
        a = -amp * w * w * np.sin(w * t)
        alpha, alpha_dot = 0.2 * math.sin(1.7 * t), 0.2 * 1.7 * math.cos(1.7 * t)
        return p, a, geo.q_from_axis_angle(axis, alpha), alpha_dot * axis

    def hint(t):
        p, _, q, _ = truth(t)
        return q, p[2], amp[2] * w[2] * math.cos(w[2] * t)

    duration = 2.2
    rows = []
    for k in range(int(duration * IMU_RATE)):
        t = (k + 1) / IMU_RATE
        _, a, q, omega = truth(t)
        acc = geo.q_rotate_inv(q, a + np.array([0.0, 0.0, G]))
        rows.append(_imu(t, omega + rng.normal(0.0, 2e-3, 3), acc + rng.normal(0.0, 0.09, 3)))
    for k in range(int(duration * VO_RATE)):
        t = (k + 1) / VO_RATE
        p, _, q, _ = truth(t)
        p_V = lam * geo.q_rotate_inv(q_WV, p + geo.q_rotate(q, p_BS) - p_WV) + rng.normal(0.0, 0.005, 3)
        q_V = geo.q_mul(geo.q_mul(geo.q_conj(q_WV), geo.q_mul(q, q_BS)), geo.q_exp(rng.normal(0.0, 0.003, 3)))
        rows.append(_vision(t + LATENCY, t, p_V, q_V))
    for k in range(int(duration * RANGE_RATE)):
        t = (k + 1) / RANGE_RATE + 0.003
        p, _, q, _ = truth(t)
        cos_tilt = 1.0 - 2.0 * (q[1] ** 2 + q[2] ** 2)
        rows.append(_range(t, p[2] / cos_tilt + rng.normal(0.0, 0.02)))
    return dataclasses.asdict(prm), _with_init(_sorted(rows), hint)


def rejected_in_row() -> tuple[dict, list[np.ndarray]]:
    imu, vo, ranges = _hover(2.2, np.random.default_rng(3), rotation=True)
    for r in vo:
        if 1.6 <= r[2] < 2.0:
            r[MEAS][1] += 1.0  # a 1 m jump: every frame gated out
        elif r[2] >= 2.0:
            r[MEAS][9] = 2  # a new session: re-aligns
    rows = _with_init(_sorted(imu + vo + ranges))
    return dataclasses.asdict(load_vio_params()), rows


def vision_timeout() -> tuple[dict, list[np.ndarray]]:
    imu, vo, ranges = _hover(2.1, np.random.default_rng(4), rotation=False)
    vo = [r for r in vo if r[2] < 1.3]
    ranges = [r for r in ranges if r[1] < 1.4]  # the last ones fused without VO
    rows = _with_init(_sorted(imu + vo + ranges))
    return dataclasses.asdict(load_vio_params()), rows


SCENARIOS = (pose_hover, position_only_realign, moving_lever_arm, rejected_in_row, vision_timeout)


# --- replay --------------------------------------------------------------------------------


def params_from(d: dict) -> VioParams:
    d = dict(d)
    d["sensor_position_B"] = tuple(d["sensor_position_B"])
    d["sensor_rotation_BS"] = tuple(d["sensor_rotation_BS"])
    return VioParams(**d)


def _meas(r: np.ndarray) -> VisualMeasurement:
    m = r[MEAS]
    q = None if math.isnan(m[4]) else m[4:8].copy()
    return VisualMeasurement(float(m[0]), m[1:4].copy(), q, int(m[8]), 0.9, int(m[9]))


def _record(ekf: VisualInertialEkf, returned: float, t_m: float | None) -> tuple[np.ndarray, np.ndarray]:
    counters = [getattr(ekf.counters, name) for name in COUNTER_NAMES]
    at = ekf.state_at(t_m) if t_m is not None else None
    at = np.concatenate(at) if at is not None else np.full(10, np.nan)
    reason = ekf.divergence_reason
    out = np.concatenate(
        [
            [returned, ekf.t, ekf.t_imu],
            ekf.p_W,
            ekf.v_W,
            ekf.q_WB,
            ekf.omega_B,
            ekf.b_g,
            ekf.b_a,
            [ekf.scale],
            ekf.q_WV,
            ekf.p_WV,
            [ekf.covariance_time],
            at,
            counters,
            [ekf.initialized, ekf.converged, ekf.ready, ekf.diverged],
            [math.nan if reason is None else REASONS.index(reason)],
            [len(ekf.events)],
        ]
    ).astype(float)
    assert out.shape == (STATE_SIZE,)
    return out, ekf.covariance


def replay(params: VioParams, rows: np.ndarray) -> dict[str, np.ndarray]:
    """Feed ``rows`` to a new filter; the records (``index``: the row after which each was
    taken, ``state``; the upper triangle of the covariance of every COVARIANCE_EVERY-th record
    and of the last, ``covariance_index`` says which) and the final events as JSON."""
    ekf = VisualInertialEkf(params)
    index, states, cov_index, covs = [], [], [], []
    n_imu = 0
    for i, r in enumerate(rows):
        op, t = int(r[0]), float(r[1])
        returned, t_m, keep = math.nan, None, True
        if op == OP_IMU:
            ekf.update_imu(ImuSample(t, r[GYRO].copy(), r[ACC].copy()))
            n_imu += 1
            keep = n_imu % RECORD_EVERY_IMU == 0
        elif op == OP_VISION:
            meas = _meas(r)
            returned, t_m = float(ekf.update_vision(meas)), meas.t
        elif op == OP_RANGE:
            ekf.update_range(RangeSample(t, float(r[DIST])))
            keep = False
        elif op == OP_INIT:
            q_WV = None if math.isnan(r[INIT_QWV][0]) else r[INIT_QWV].copy()
            returned = float(
                ekf.initialize(
                    t, r[INIT_Q].copy(), r[INIT_Z], r[INIT_ZDOT], _meas(r), r[INIT_SCALE], q_WV=q_WV
                )
            )
        elif op == OP_RESTORE:
            other = VisualInertialEkf(params)
            other.set_state(ekf.get_state())
            ekf = other
        else:
            raise ValueError(f"unknown op {op} in row {i}")
        if keep or i == len(rows) - 1:
            s, P = _record(ekf, returned, t_m)
            if len(index) % COVARIANCE_EVERY == 0 or i == len(rows) - 1:
                cov_index.append(len(index))
                covs.append(P[np.triu_indices(P.shape[0])])
            index.append(i)
            states.append(s)
    events = [[e.t, e.kind, e.detail] for e in ekf.events]
    return {
        "index": np.array(index),
        "state": np.array(states),
        "covariance_index": np.array(cov_index),
        "covariance": np.array(covs),
        "events": json.dumps(events),
    }


def main() -> None:
    out: dict[str, np.ndarray] = {}
    names = []
    for make in SCENARIOS:
        name = make.__name__
        params, rows = make()
        rows = np.array(rows)
        rec = replay(params_from(params), rows)
        names.append(name)
        out[f"{name}/params"] = np.array(json.dumps(params))
        out[f"{name}/inputs"] = rows
        for k, v in rec.items():
            out[f"{name}/{k}"] = np.array(v)
        last = rec["state"][-1]
        print(
            f"{name}: {len(rows)} inputs, {len(rec['state'])} records, flags {last[field('flags')]}, "
            f"reason {last[field('reason')]}, counters {last[field('counters')].astype(int).tolist()}"
        )
    out["scenarios"] = np.array(names)
    out["state_fields"] = np.array(json.dumps(STATE))
    np.savez_compressed(FIXTURE, **out)
    print(f"{FIXTURE}: {FIXTURE.stat().st_size / 1e3:.0f} kB")


if __name__ == "__main__":
    main()
