"""Replay of the shared real logs, as acceptance: launch detection and tilt accuracy.

The logs live in the sibling ``shared/`` folder of the repository root
(``<repo>/../shared/data/real``); CI keeps a copy of ``shared/`` beside the clone.
"""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from quadrecover.analysis.replay import (
    fit_lever_arm_from_log,
    load_log,
    paper_attitude_params,
    replay,
    run_launch,
)
from quadrecover.onboard.estimation.params import load_estimation_params
from quadrecover.vehicle import load_vehicle

DATA = (Path(__file__).resolve().parents[2] / "../shared/data/real").resolve()
MAX_LATENCY_MS = 80.0  # ms, largest accepted delay from release to launch detection


def data(name: str) -> Path:
    path = DATA / name
    assert path.is_file(), f"shared real log missing: {path}"
    return path


@pytest.fixture(scope="module")
def est():
    return load_estimation_params()


@pytest.fixture(scope="module")
def hand_throw(est):
    log = load_log(data("LOG00231.csv"))
    return replay(log, est.attitude, est.launch, est.height, c_idle=0.0, references=("madgwick", "vqf"))


@pytest.fixture(scope="module")
def motors_first(est):
    log = load_log(data("LOG00257.csv"))
    return replay(log, est.attitude, est.launch, est.height, c_idle=0.0, references=("vqf",))


@pytest.mark.parametrize("detector", ["eq29", "robust"])
def test_hand_throw_detected_after_release_within_80ms_no_trigger_while_handled(hand_throw, detector):
    m = hand_throw.metrics["launch"][detector]
    ev = hand_throw.log.events
    assert m["n_false_triggers"] == 0 and m["false_triggers_before_release_s"] == []
    assert m["triggers_during_handling"] == []  # pick-up at 5.48 s to the push at 7.02 s
    assert m["first_trigger_s"] == m["detected_after_release_s"]
    assert 0.0 < m["latency_after_release_ms"] <= MAX_LATENCY_MS
    assert m["detected_after_release_s"] > ev["t_release_s"]
    assert hand_throw.metrics["c_idle_mps2"] == 0.0


def test_motors_first_robust_detector_within_80ms_no_trigger_in_powered_climb(motors_first):
    m = motors_first.metrics["launch"]["robust"]
    assert m["n_false_triggers"] == 0
    assert m["triggers_during_powered_climb"] == []  # motors launch 0.756 s to motor cut 1.188 s
    assert 0.0 < m["latency_after_release_ms"] <= MAX_LATENCY_MS


def test_motors_first_eq29_as_written_never_fires_and_is_reported(motors_first):
    """The README's finding: the IMU 2 cm off the centre reads 3.9 m/s² in the 13 rad/s tumble."""
    m = motors_first.metrics["launch"]["eq29"]
    assert m["n_triggers"] == 0 and m["detected_after_release_s"] is None
    assert m["latency_after_release_ms"] is None and m["threshold_mps2"] == 2.0


def test_motors_first_with_lever_arm_fitted_on_the_hand_throw_within_80ms(est):
    """Cross-validation: r identified on one log of the vehicle, used on the other."""
    fit = fit_lever_arm_from_log(load_log(data("LOG00231.csv")))
    log = load_log(data("LOG00257.csv"))
    res = replay(log, est.attitude, est.launch, None, c_idle=0.0, lever_arm=fit.r_B, references=())
    m = res.metrics["launch"]["robust"]
    assert m["n_false_triggers"] == 0 and m["triggers_during_powered_climb"] == []
    assert 0.0 < m["latency_after_release_ms"] <= MAX_LATENCY_MS


def test_lever_arm_fits_of_both_logs_agree_with_the_parameter(hand_throw, motors_first, est):
    r = np.array(est.launch.lever_arm)
    for res in (hand_throw, motors_first):
        f = res.metrics["lever_arm_fit_this_log"]
        assert np.linalg.norm(np.array(f["r_m"]) - r) < 0.01  # within 1 cm of (-0.01, 0.01, -0.015)
        assert f["rms_after_mps2"] < 0.5 * f["rms_before_mps2"]


def test_hand_throw_tilt_rmse_beside_references(hand_throw):
    att = hand_throw.metrics["attitude"]
    ours = att["ours"]["tilt"]["all"]["rmse_deg"]
    for ref in ("madgwick", "vqf"):
        assert np.isfinite(att[ref]["tilt"]["all"]["rmse_deg"])
    # ~1 deg of it is the uncalibrated accelerometer offset (README: rest tilt disagreement 0.98 deg)
    assert ours < 2.0
    assert att["ours"]["initialized_at_s"] == 0.0


def test_heading_excluded_and_height_not_run_without_range_column(hand_throw):
    assert "heading" in hand_throw.metrics and "excluded" in hand_throw.metrics["heading"]
    assert hand_throw.metrics["height"] is None and "range" in hand_throw.metrics["height_note"]


@pytest.mark.parametrize(
    "trial", ["broad_07_undisturbed_fast_rotation_B.csv.gz", "broad_15_undisturbed_fast_translation_A.csv.gz"]
)
def test_broad_tilt_rmse_beside_references(est, trial):
    """BROAD trial 07: 118 s of fast rotation (up to 25 rad/s) without breaks; trial 15:
    fast translations (up to 53 m/s²) with small rotations.

    The on-board estimator corrects only when |w| < 0.5 rad/s and ||a| - g| < 1 m/s²; in
    between it integrates the gyro. Its error is the gyro-integration drift between those
    still moments (README: 0.47 deg mean after 1 s) plus the accelerations that pass the
    gate (a horizontal 4.5 m/s² still does: 25 deg off vertical), which the small k_corr
    and the outlier gate keep out. We get about 0.8-0.9 deg on both, against VQF's 0.8 and
    0.5 (it corrects on every sample, with rest detection and bias estimation); 2 deg is
    the bound asserted. The paper's filter as written (no accelerometer low-pass, no rest
    gyro bias, no outlier gate) drifts with the 4 mrad/s gyro bias: 7-10 deg.
    """
    log = load_log(data(trial))
    paper = paper_attitude_params(est.attitude)
    res = replay(log, est.attitude, est.launch, None, references=("vqf",), extra_attitude={"paper": paper})
    att = res.metrics["attitude"]
    ours = att["ours"]["tilt"]["movement"]
    vqf = att["vqf"]["tilt"]["movement"]
    assert ours["n"] == vqf["n"] > 30000  # same rows for every filter
    assert ours["rmse_deg"] < 2.0
    assert vqf["rmse_deg"] < ours["rmse_deg"]  # the references correct continuously
    assert att["paper"]["tilt"]["movement"]["rmse_deg"] > ours["rmse_deg"]
    assert 0.2 < att["ours"]["corrected_fraction"] < 0.6


@pytest.mark.parametrize(
    "trial", ["broad_02_undisturbed_slow_rotation_B.csv.gz", "broad_07_undisturbed_fast_rotation_B.csv.gz"]
)
def test_onboard_detector_with_its_fast_window_never_fires_on_hand_held_rotations(est, trial):
    """Trial 07's fast hand flicks dip |a| to 1.0 m/s² for 20-30 ms: a 25 ms window with
    (29)'s threshold of 2.0 fires there, the on-board fast threshold of 1.25 does not.
    (Trial 15, shaken at up to 53 m/s², fires (29) itself: no accelerometer test can tell
    that from a throw; README.) The tumbling test's widened threshold would fire on the
    flicks too; the hand's torques keep its torque-free gate shut."""
    log = load_log(data(trial))
    onboard = replace(est.launch, c_idle=0.0)
    J = load_vehicle().inertia
    assert (
        onboard.fast_window > 0.0 and onboard.lever_arm_compensation and onboard.lever_arm_uncertainty > 0.0
    )
    assert run_launch(log, onboard, "robust", J).triggers == []
    assert run_launch(log, replace(onboard, lever_arm_compensation=False), "eq29").triggers == []
    if "07" in trial:
        assert run_launch(log, replace(onboard, fast_t_launch=2.0), "fast at (29)'s threshold", J).triggers
        # the tumbling test's widening alone would fire on the flicks: its torque-free gate keeps it off
        assert run_launch(
            log, replace(onboard, tumble_torque_free_max=1e9), "no torque-free gate", J
        ).triggers
