"""The compiled EKF core (onboard/estimation/vio_kernels.py) against the pure-Python filter.

``data/vio_reference.npz`` holds recorded input streams and the outputs the pure-Python
filter gave on them (``data/make_vio_reference.py`` says what the streams exercise); the
filter of today replays the inputs and must give every recorded output again: counters, flags,
events and return values exactly, every state and covariance entry within 1e-9.
"""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import numpy as np
import pytest

from quadrecover import geometry as geo
from quadrecover.messages import ImuSample
from quadrecover.onboard.estimation.vio import VisualInertialEkf, load_vio_params
from quadrecover.onboard.estimation.vio_kernels import EST, ROW
from quadrecover.onboard.vision.frontend import VisualMeasurement
from quadrecover.statevec import shapes, views
from quadrecover.vehicle import G

DATA = Path(__file__).resolve().parent / "data"
TOL = 1e-9  # relative to max(1, |x|) for the state; to sqrt(P_ii P_jj) for the covariance


def _reference_module():
    spec = importlib.util.spec_from_file_location("make_vio_reference", DATA / "make_vio_reference.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


REF = _reference_module()
FIXTURE = np.load(REF.FIXTURE)
SCENARIOS = [str(s) for s in FIXTURE["scenarios"]]
EXACT = ("returned", "counters", "flags", "reason", "n_events")  # bookkeeping: no rounding


def _full(triu: np.ndarray, n: int = 22) -> np.ndarray:
    P = np.zeros((n, n))
    P[np.triu_indices(n)] = triu
    return P + np.triu(P, 1).T


def state_deviation(flown: np.ndarray, stored: np.ndarray) -> dict[str, float]:
    """Largest |flown − stored| / max(1, |stored|) of each state field; NaN where only one is NaN."""
    out = {}
    for name, _ in REF.STATE:
        a, b = flown[:, REF.field(name)], stored[:, REF.field(name)]
        nan_a, nan_b = np.isnan(a), np.isnan(b)
        if not np.array_equal(nan_a, nan_b):
            out[name] = math.nan
            continue
        d = np.abs(np.where(nan_b, 0.0, a - b)) / np.maximum(1.0, np.abs(np.where(nan_b, 0.0, b)))
        out[name] = float(d.max()) if d.size else 0.0
    return out


def covariance_deviation(flown: np.ndarray, stored: np.ndarray) -> float:
    """Largest |ΔP_ij| / sqrt(P_ii P_jj) (a change of correlation) over the records, P the stored one."""
    worst = 0.0
    for a, b in zip(flown, stored):
        Pa, Pb = _full(a), _full(b)
        d = np.sqrt(np.abs(np.outer(np.diag(Pb), np.diag(Pb))))
        diff = np.abs(Pa - Pb)
        if not np.all(np.isfinite(Pa) == np.isfinite(Pb)):
            return math.nan
        with np.errstate(invalid="ignore", divide="ignore"):
            rel = np.where(diff == 0.0, 0.0, diff / np.where(d > 0.0, d, 1e-300))
        worst = max(worst, float(np.nanmax(rel)))
    return worst


@pytest.fixture(scope="module", params=SCENARIOS)
def replayed(request):
    name = request.param
    params = REF.params_from(json.loads(str(FIXTURE[f"{name}/params"])))
    return name, REF.replay(params, FIXTURE[f"{name}/inputs"])


def test_replay_gives_the_recorded_bookkeeping_exactly(replayed):
    name, flown = replayed
    np.testing.assert_array_equal(flown["index"], FIXTURE[f"{name}/index"])
    np.testing.assert_array_equal(flown["covariance_index"], FIXTURE[f"{name}/covariance_index"])
    stored = FIXTURE[f"{name}/state"]
    for field in EXACT:
        np.testing.assert_array_equal(
            flown["state"][:, REF.field(field)], stored[:, REF.field(field)], err_msg=field
        )
    events, stored_events = json.loads(flown["events"]), json.loads(str(FIXTURE[f"{name}/events"]))
    assert [e[:2] for e in events] == [e[:2] for e in stored_events]
    assert [e[2] for e in events] == [e[2] for e in stored_events]


def test_replay_gives_the_recorded_state_and_covariance_within_1e_9(replayed):
    name, flown = replayed
    dev = state_deviation(flown["state"], FIXTURE[f"{name}/state"])
    assert all(d <= TOL for d in dev.values()), {k: d for k, d in dev.items() if not d <= TOL}
    cov = covariance_deviation(flown["covariance"], FIXTURE[f"{name}/covariance"])
    assert cov <= TOL, f"covariance deviates by {cov:.3g} of sqrt(P_ii P_jj)"


def test_the_reference_exercises_what_it_says():
    """The streams reach the paths they are there for (so that a wrong kernel shows)."""
    ev = {name: [e[1] for e in json.loads(str(FIXTURE[f"{name}/events"]))] for name in SCENARIOS}
    last = {name: FIXTURE[f"{name}/state"][-1] for name in SCENARIOS}
    c = {name: dict(zip(REF.COUNTER_NAMES, last[name][REF.field("counters")])) for name in SCENARIOS}
    assert c["pose_hover"]["vision_late"] >= 1 and c["pose_hover"]["vision_rejected"] >= 1
    assert c["pose_hover"]["range_rejected"] >= 1 and c["pose_hover"]["imu_dropped"] == 2
    assert "realigned" in ev["position_only_realign"] and "realigned" in ev["rejected_in_row"]
    assert "diverged" in ev["rejected_in_row"] and "diverged" in ev["vision_timeout"]
    assert last["vision_timeout"][REF.field("reason")][0] == 4  # VISION_TIMEOUT
    for name in SCENARIOS:
        assert c[name]["vision_accepted"] > 30 and c[name]["range_accepted"] > 10, name


def test_the_ring_buffer_and_the_estimate_vector_have_named_columns():
    """Rows of the buffer are ``ROW`` (20 named columns), the other nominal quantities ``EST``;
    what the filter reports is read from those columns."""
    assert shapes(ROW) == {"t": 1, "p_W": 3, "v_W": 3, "q_WB": 4, "gyro": 3, "acc": 3, "a_W": 3}
    assert ROW.size == 20
    assert shapes(EST) == {"b_g": 3, "b_a": 3, "scale": 1, "q_WV": 4, "p_WV": 3}
    params = load_vio_params()
    ekf = VisualInertialEkf(params)
    for k in range(1, 51):
        ekf.update_imu(ImuSample(k / 500.0, np.zeros(3), np.array([0.0, 0.0, G])))
    q0 = geo.q_from_axis_angle(np.array([1.0, 2.0, 0.5]), 0.2)
    meas = VisualMeasurement(0.09, np.array([0.1, 0.2, 0.0]), None, 100, 1.0)
    assert ekf.initialize(0.1, q0, 1.0, 0.0, meas, 1.1, b_g=(0.01, 0.0, -0.01), b_a=(0.05, -0.02, 0.03))
    gyro, acc = np.array([0.1, -0.2, 0.3]), np.array([0.5, -0.4, 9.7])
    ekf.update_imu(ImuSample(0.102, gyro, acc))
    assert ekf._rows.shape == (params.buffer_length, ROW.size)
    row = views(ROW, ekf._rows[ekf._seq % params.buffer_length])
    assert row["t"][0] == ekf.t == 0.102
    np.testing.assert_array_equal(row["p_W"], ekf.p_W)
    np.testing.assert_array_equal(row["v_W"], ekf.v_W)
    np.testing.assert_array_equal(row["q_WB"], ekf.q_WB)
    np.testing.assert_array_equal(row["gyro"], gyro)
    np.testing.assert_array_equal(row["acc"], acc)
    # a_W = R_WB (ã − b_a) + g, (1)
    a_W = geo.q_rotate(ekf.q_WB, acc - ekf.b_a) - np.array([0.0, 0.0, G])
    np.testing.assert_allclose(row["a_W"], a_W, atol=1e-12)
    est = views(EST, ekf._x)
    np.testing.assert_array_equal(est["b_g"], [0.01, 0.0, -0.01])
    np.testing.assert_array_equal(est["b_a"], ekf.b_a)
    assert est["scale"][0] == ekf.scale == 1.1
    np.testing.assert_array_equal(est["q_WV"], ekf.q_WV)
    np.testing.assert_array_equal(est["p_WV"], ekf.p_WV)
