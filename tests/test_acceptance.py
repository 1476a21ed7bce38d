"""Closed-loop acceptance: seeded campaigns of whole throws, 100 per envelope or 30-50 per fault.

Each test flies a real campaign (world, sensors, on-board stack, and with vision the camera,
VO and EKF) with two worker processes, then checks the stored rows. The bounds are the
numbers measured on this code (README, "Results"); where they fall short of a target the
test holds the measured level and a comment beside it says so.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from quadrecover.campaign.runner import run_campaign
from quadrecover.campaign.spec import CampaignSpec
from quadrecover.campaign.store import load_results

pytestmark = pytest.mark.slow  # each test flies a campaign of 30-100 real throws: minutes, not seconds


def fly(path, **spec):
    run_campaign(CampaignSpec(**spec), path, workers=2, progress=False)
    return load_results(path)


def _failures(df) -> str:
    cols = ["idx", "outcome", "failure_class", "sc_release_height", "m_height_lost"]
    return df.loc[df.success == 0, [c for c in cols if c in df]].to_string()


@pytest.fixture(scope="module")
def outdoor_stage3(tmp_path_factory):
    """Without vision: 100 outdoor-envelope throws (upside down and 800 deg/s included), stages 1-3 only."""
    return fly(
        tmp_path_factory.mktemp("outdoor"), envelope="outdoor", throws=100, seed=0, vo="none", duration=6.0
    )


def test_outdoor_throws_without_vision_reach_stage3_and_hold_height(outdoor_stage3):
    df = outdoor_stage3
    assert len(df) == 100
    # measured: 98/100 with the defaults (stage-1 "brake" thrust, the stage-1/2 attitude
    # prediction, the 25 ms fast launch window, the rate loop's damping term); 99 before the
    # damping term, which saves 11 of seed 10's realistic spread (README, "A vehicle the stack
    # does not know exactly") and costs throw 77 here (0.09 m to spare before, a ground contact
    # in stage 2 now). (29) alone: 98; (29) alone without the prediction: 96; the paper's c = g
    # in stage 1: 95 (all before the damping term). The other failure (58) is a low inverted
    # throw that touches the ground in stage 2; it recovers when launch is detected ~17 ms
    # after release (a 20 ms window, which fires on a real hand-held log: estimation.yaml)
    assert df.success.sum() >= 98, _failures(df)
    assert set(df.loc[df.success == 0, "outcome"]) <= {"crashed"}, _failures(df)
    held = df[df.success == 1]
    assert (held.m_hold_height_err_max <= 0.1).all()


def test_outdoor_envelope_reaches_the_papers_extremes(outdoor_stage3):
    df = outdoor_stage3
    assert (df.m_peak_rate_truth > np.radians(700)).any()
    assert (df.m_peak_acc_truth > 35.0).any()
    upside_down = df.sc_release_q_WB_1**2 + df.sc_release_q_WB_2**2 > 0.5  # tilt > 90 deg
    assert upside_down.sum() >= 30
    assert df.loc[upside_down, "success"].mean() > 0.85


def test_launch_detected_within_100ms_of_every_release(outdoor_stage3):
    latency = outdoor_stage3.m_launch_latency
    assert latency.notna().all()
    assert (latency > 0).all() and (latency <= 0.1).all(), latency.describe()


@pytest.fixture(scope="module")
def indoor_lock(tmp_path_factory):
    """With vision: 100 indoor-envelope throws with the full stack (own VO + EKF) to position lock."""
    return fly(
        tmp_path_factory.mktemp("indoor"), envelope="indoor", throws=100, seed=0, vo="own", duration=8.0
    )


def test_indoor_throws_with_vision_lock_and_hold(indoor_lock):
    df = indoor_lock
    assert len(df) == 100
    assert df.success.sum() >= 95, _failures(df)
    # the paper: decelerates and stabilises within about 2-3 s of the throw
    assert df.loc[df.success == 1, "dt_lock"].median() < 3.0


def _after(row, t_from):
    """(t after release, event name, detail) of a stored row's events after ``t_from``."""
    return [
        (t - row.t_release, name, detail)
        for t, name, detail in json.loads(row.events)
        if t - row.t_release > t_from
    ]


def _from(row, trigger: str):
    """The row's events from its first ``trigger`` event 5 s after release on, or None."""
    ev = _after(row, 4.99)
    names = [name for _, name, _ in ev]
    return ev[names.index(trigger) :] if trigger in names else None


def _relocked(events) -> bool:
    """Fell back from lock, vision re-initialised (stage 4 again), locked again, ends locked."""
    stages = [(name, detail) for _, name, detail in events if name.startswith("stage ")]
    fell = next((i for i, (name, _) in enumerate(stages) if name in ("stage 1", "stage 2", "stage 3")), None)
    if fell is None:
        return False
    later = [name for name, _ in stages[fell:]]
    return "stage 4" in later and "stage 5" in later and later[-1] == "stage 5"


@pytest.mark.parametrize("fault", ["flip", "pitch_flip"])
def test_commanded_flip_loses_vision_and_relocks(tmp_path, fault):
    """A commanded aggressive flip (a 690 deg/s roll, or pitch) 5 s after release: vision is
    lost, stage 1 recovers the attitude, vision re-initialises in flight and locks again."""
    df = fly(tmp_path / fault, envelope="indoor", throws=30, seed=0, vo="own", duration=10.0, faults=(fault,))
    flown = relocked = 0
    for _, row in df.iterrows():
        after_flip = _from(row, "flip_start")
        if after_flip is None or not any(name == "flip_done" for _, name, _ in after_flip):
            continue
        flown += 1
        relocked += int(_relocked(after_flip) and row.outcome != "crashed")
        if row.success:  # issue 17: a success is judged after the flip, so it re-locked after it
            assert _relocked(after_flip), f"throw {row.idx} counted as recovered without a re-lock"
    summary = df[["idx", "outcome", "failure_class", "m_n_locks"]].to_string()
    # measured: 30 flown; re-locked 29 (roll) and 28 (pitch): the others had not re-initialised by 10 s
    assert flown >= 29, summary
    assert relocked >= 27, summary


def test_textureless_patch_loses_vision_and_relocks_beyond_it(tmp_path):
    """Commanded across a textureless patch 5 s after release: tracking is lost over it, the
    vehicle holds height (stage 3), re-initialises vision beyond it and locks again."""
    df = fly(
        tmp_path / "patch",
        envelope="indoor",
        throws=30,
        seed=0,
        vo="own",
        duration=14.0,
        faults=("textureless_patch",),
    )
    moved = lost = relocked = 0
    for _, row in df.iterrows():
        after_move = _from(row, "move")
        if after_move is None:
            continue
        moved += 1
        lost += any(name == "stage 3" and "vision" in detail for _, name, detail in after_move)
        relocked += int(_relocked(after_move) and row.outcome != "crashed")
    summary = df[["idx", "outcome", "failure_class", "m_n_locks"]].to_string()
    # measured: 30 moved, 30 lost vision over the patch, 29 re-locked beyond it
    assert moved >= 29, summary
    assert lost >= 28, summary
    assert relocked >= 27, summary


def test_blackout_after_lock_reinitialises_and_relocks(tmp_path):
    """A 0.5 s camera blackout 4 s after release (after lock): vision is re-initialised in
    flight and the vehicle locks again, without touching the ground."""
    df = fly(
        tmp_path / "blackout",
        envelope="indoor",
        throws=50,
        seed=0,
        vo="own",
        duration=10.0,
        faults=("camera_blackout",),
    )
    t_blackout = 4.0
    relocked = locked_before = 0
    for _, row in df.iterrows():
        events = json.loads(row.events)
        stage_events = [(t - row.t_release, name) for t, name, _ in events if name.startswith("stage ")]
        locked_before += any(name == "stage 5" and t < t_blackout for t, name in stage_events)
        fell_back = any(
            t > t_blackout and name in ("stage 1", "stage 2", "stage 3") for t, name in stage_events
        )
        late_lock = any(name == "stage 5" and t > t_blackout for t, name in stage_events)
        ends_locked = bool(stage_events) and stage_events[-1][1] == "stage 5"
        relocked += int(fell_back and late_lock and ends_locked and row.outcome != "crashed")
    summary = df[["idx", "outcome", "failure_class", "m_n_locks"]].to_string()
    assert locked_before >= 45, summary
    assert relocked >= 45, summary


def _seed10_without_vision(path, **world):
    """Issue 16's acceptance campaign: outdoor seed 10 (its tuning seeds were 0-2), 100 throws
    of 6 s without vision, in the world ``world`` describes (CampaignSpec keywords)."""
    return fly(path, envelope="outdoor", throws=100, seed=10, vo="none", duration=6.0, **world)


def _nominal(section_key: str):
    from quadrecover.world.spec import nominal_data

    section, key = section_key.split(".")
    return nominal_data()[section][key]


@pytest.mark.parametrize(
    "what, world_set, at_least",
    [
        # issue 16: thrust/weight falls from 2.2 to 1.8; the stack still believes the nominal mass
        ("mass x1.2", lambda: {"vehicle.mass": 1.2 * _nominal("vehicle.mass")}, 96),
        # issue 16: the launch detector's lever arm is 10 mm off the IMU's true one
        (
            "lever arm +10 mm",
            lambda: {
                "imu.lever_arm_B": [_nominal("imu.lever_arm_B")[0] + 0.01, *_nominal("imu.lever_arm_B")[1:]]
            },
            98,
        ),
    ],
)
def test_a_vehicle_the_stack_does_not_know_exactly(tmp_path, what, world_set, at_least):
    """Acceptance seed 10 (issue 16's tuning seeds were 0-2): 100 outdoor throws without vision
    in a world that differs from the stack's belief."""
    df = _seed10_without_vision(tmp_path / "c", world_overrides=world_set())
    assert df.success.sum() >= at_least, f"{what}:\n{_failures(df)}"
    assert df.m_launch_latency.median() <= 0.06, df.m_launch_latency.describe()


def _tilt_at_release_deg(result) -> float:
    from scipy.spatial.transform import Rotation

    log = result.log
    row = log[(log.t >= result.t_release) & log.est_q_imu_w.notna()].iloc[0]
    up = [0.0, 0.0, 1.0]
    true = Rotation.from_quat([row.qx, row.qy, row.qz, row.qw]).inv().apply(up)
    est = (
        Rotation.from_quat([row.est_q_imu_x, row.est_q_imu_y, row.est_q_imu_z, row.est_q_imu_w])
        .inv()
        .apply(up)
    )
    return float(np.degrees(np.arccos(np.clip(true @ est, -1.0, 1.0))))


def test_a_large_switch_on_gyro_bias_is_learned_on_the_ground_before_the_throw():
    """Issue 16: world gyro bias 0.05 rad/s per axis (|b| = 0.087 rad/s, above the raw rest
    gate of 0.02), the vehicle switched on on the ground 2 s before the pickup
    (``hand.ground_rest``); outdoor throws 0-19 of seed 10 (no tuning was done on seed 10).
    The steady rest gate learns the bias there: the tilt error at release stays below 2 deg.
    With the raw gate throws 0-2 leave the ground with more than 2 deg (asserted, so the test
    shows what the gate changes)."""
    from quadrecover.sim import run_throw, throw_seed
    from quadrecover.world.scenario import throw_for_index
    from quadrecover.world.spec import world_spec

    world = world_spec({"imu.gyro_bias": [0.05, 0.05, 0.05], "hand.ground_rest": 2.0})
    errors = {}
    for gate in ("steady", "raw"):
        errors[gate] = []
        for i in range(20 if gate == "steady" else 3):
            r = run_throw(
                throw_for_index("outdoor", 10, i),
                seed=throw_seed(10, i),
                vo="none",
                duration=0.2,
                world=world,
                record=True,
                config_overrides={"attitude.rest_gate": gate},
            )
            errors[gate].append(_tilt_at_release_deg(r))
    assert max(errors["steady"]) <= 2.0, errors["steady"]
    assert min(errors["raw"]) > 2.0, errors["raw"]


def test_a_real_log_with_a_large_gyro_bias_keeps_its_tilt_accuracy_after_release():
    """Issue 16: LOG00231 (rests on the floor 5.5 s, hand throw) with 0.05 rad/s added to each
    gyro column: the tilt RMSE after release is within 1.5x of the unmodified log's (measured:
    1.204 deg both; the raw rest gate gives 7.6 deg, VQF 5.0)."""
    from dataclasses import replace
    from pathlib import Path

    from quadrecover.analysis.replay import load_log, replay
    from quadrecover.onboard.estimation.params import load_estimation_params

    est = load_estimation_params()
    log = load_log((Path(__file__).resolve().parents[1] / "../shared/data/real/LOG00231.csv").resolve())
    rmse = {}
    for bias in (0.0, 0.05):
        res = replay(
            replace(log, gyro_B=log.gyro_B + bias), est.attitude, est.launch, None, c_idle=0.0, references=()
        )
        rmse[bias] = res.metrics["attitude"]["ours"]["tilt"]["after_release"]["rmse_deg"]
    assert rmse[0.05] <= 1.5 * rmse[0.0], rmse


def test_a_realistic_spread_of_vehicles_without_vision(tmp_path):
    """Issue 16's bar: outdoor seed 10 (not tuned on), 100 throws, ``--vehicle-spread
    realistic``, ``--vo none``, at least 95. Measured 97 with the launch detector's tumbling
    test (91 before it, 80 before the rate loop's damping term and the vertical integral, 69
    before the steady rest gate and the stage-2 thrust adaptation). The 3 losses: a launch
    never detected (a 0.35 kg vehicle at 170 deg/s, 80), ground contacts in stages 1-2 after
    launches detected in time (74, 89; README, "A vehicle the stack does not know exactly")."""
    df = _seed10_without_vision(tmp_path / "c", vehicle_spread="realistic")
    assert df.success.sum() >= 95, _failures(df)
