"""Tilt accuracy under synthetic rotor vibration and taps (issue 16), beside VQF and the paper's filter.

The shared real logs are perturbed by ``analysis/perturb.py`` (ground truth untouched) and
replayed. Windows: BROAD's movement phase, LOG00231 after release. Perturbations, seed 0:
vibration 3 m/s² and 0.05 rad/s RMS at 120 Hz, or 8 m/s² and 0.15 rad/s (LOG00231's own
hover vibration above 30 Hz: 10.8 m/s² RMS peaked at ~196 Hz, 0.04 rad/s), over the whole log or
(8 m/s²) only from the motors' start (BROAD: the movement phase's start, after the rest;
LOG00231: motors on after release); taps, 20 per minute, 50 m/s² half-sines of 8 ms, 0.5 rad/s
jolts.

Measured tilt RMSE (deg), ours / paper / VQF, seed 0, with the bias learned from the
corrections (``attitude.bias_gain_motion`` 1e-4; before it, ours in brackets):

    case                  BROAD 02                     BROAD 07                      LOG00231
    unmodified            0.61 (0.95) / 3.28 / 0.36    0.91 (0.83) / 6.82 / 0.80     1.23 (1.20) / 11.11 / 1.42
    vibration 3           0.99 (3.57) / 5.44 / 0.46    1.14 (7.17) / 10.63 / 0.87    1.20 (1.19) / 8.66 / 1.44
    vibration 8           1.17 (5.23) / 12.49 / 0.76   5.31 (10.52) / 25.61 / 1.10   1.14 (1.07) / 7.36 / 1.60
    taps                  0.62 (0.98) / 3.29 / 0.47    0.91 (0.84) / 6.81 / 0.85     1.23 (1.20) / 11.11 / 1.46
    vibration 8 from on   0.93 (1.55) / 10.52 / 0.69   3.11 (2.42) / 13.80 / 1.04    1.15 (1.13) / 5.49 / 1.63

Vibration over the whole log shuts our steady rest gate (each raw gyro sample within 0.02
rad/s of its low-pass), so without the corrections' integral the gyro bias (~4 mrad/s on
BROAD) was never learned and the tilt drifted as in the paper's filter, 7-10x VQF. The integral
learns it in motion, as VQF does: ours under vibration 3 is now 1.0-2.8x its unmodified value
(seeds 0-4). At 8 m/s² the norm gate shuts on more samples and fast rotation (07) drifts
between them (1.6-9.8° over seeds 0-4). Taps barely matter to ours: the low-pass and the gates
keep them out. The bounds below are the largest ratio over seeds 0-4 times 1.25, rounded up.
Not asserted: LOG00231's whole-log window shows a start-up error under vibration, as the
estimator levels on its first (not yet low-passed) sample: seed 1 at 8 m/s² gave 7.4° RMSE
over the log, 24° over its first 2 s (1.2° unmodified).
"""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy import signal

from quadrecover.analysis.perturb import add_taps, add_vibration
from quadrecover.analysis.replay import RealLog, load_log, paper_attitude_params, replay
from quadrecover.onboard.estimation.params import load_estimation_params

DATA = (Path(__file__).resolve().parents[2] / "../shared/data/real").resolve()
SEED = 0
LOGS = {  # name: (file, tilt window)
    "BROAD 02": ("broad_02_undisturbed_slow_rotation_B.csv.gz", "movement"),
    "BROAD 07": ("broad_07_undisturbed_fast_rotation_B.csv.gz", "movement"),
    "LOG00231": ("LOG00231.csv", "after_release"),
}


def _motors_on_s(log: RealLog) -> float:
    """s, when the motors (and their vibration) start: after release (LOG00231), else the movement phase."""
    if log.events and log.events.get("t_motors_start_after_release_s") is not None:
        return float(log.events["t_motors_start_after_release_s"])
    return float(log.meta["conversion"]["movement_phases_s"][0][0])


CASES = {
    "vibration 3": lambda log: add_vibration(log, 3.0, 0.05, 120.0, SEED),
    "vibration 8": lambda log: add_vibration(log, 8.0, 0.15, 120.0, SEED),
    "taps": lambda log: add_taps(log, 20.0, 50.0, 0.008, SEED, gyro_peak=0.5),
    "vibration 8 from on": lambda log: add_vibration(
        log, 8.0, 0.15, 120.0, SEED, t_start_s=_motors_on_s(log)
    ),
}
# (log, case): (X, Y): ours perturbed <= X * ours unmodified and <= Y * VQF perturbed; the
# largest ratios over seeds 0-4 were 0.8 of these. BROAD 02 (slow rotations) flies two of the
# cases (its vibration 8 and taps, measured: 5.44, 4.60 and 1.02, 1.31; the suite's time)
BOUNDS = {
    ("BROAD 02", "vibration 3"): (3.5, 4.7),
    ("BROAD 02", "vibration 8 from on"): (4.7, 4.2),
    ("BROAD 07", "vibration 3"): (3.3, 3.55),
    ("BROAD 07", "vibration 8"): (13.4, 11.85),
    ("BROAD 07", "taps"): (1.35, 1.4),
    ("BROAD 07", "vibration 8 from on"): (4.65, 3.85),
    ("LOG00231", "vibration 3"): (1.6, 1.5),
    ("LOG00231", "vibration 8"): (1.85, 1.45),
    ("LOG00231", "taps"): (1.3, 1.2),
    ("LOG00231", "vibration 8 from on"): (1.45, 1.15),
}
PAPER_OVER_OURS = 1.25  # the paper's filter is worse than ours by at least this (min over seeds 0-4: 1.59)


@pytest.fixture(scope="module")
def tilt_rmse():
    """{log: {case: {filter: tilt RMSE in deg over the log's window}}}, every replay once."""
    est = load_estimation_params()
    paper = paper_attitude_params(est.attitude)
    out = {}
    for name, (file, window) in LOGS.items():
        path = DATA / file
        assert path.is_file(), f"shared real log missing: {path}"
        log = load_log(path)
        out[name] = {}
        cases = {case for log_name, case in BOUNDS if log_name == name}
        for case, perturb in {"unmodified": lambda log: log, **CASES}.items():
            if case != "unmodified" and case not in cases:
                continue
            res = replay(
                perturb(log),
                est.attitude,
                est.launch,
                None,
                references=("vqf",),
                extra_attitude={"paper": paper},
            )
            att = res.metrics["attitude"]
            out[name][case] = {f: att[f]["tilt"][window]["rmse_deg"] for f in ("ours", "paper", "vqf")}
    return out


@pytest.mark.parametrize(("log_name", "case"), list(BOUNDS))
def test_tilt_rmse_under_perturbation_within_measured_bounds(tilt_rmse, log_name, case):
    x, y = BOUNDS[(log_name, case)]
    base = tilt_rmse[log_name]["unmodified"]
    got = tilt_rmse[log_name][case]
    assert got["ours"] <= x * base["ours"], (got, base)
    assert got["ours"] <= y * got["vqf"], got
    assert got["paper"] >= PAPER_OVER_OURS * got["ours"], got


def test_without_the_corrections_integral_whole_log_vibration_costs_the_bias():
    """The same BROAD 07 vibration 3 with ``bias_gain_motion`` 0: the steady gate never opens,
    the bias is not learned and the tilt drifts (seed 0: 7.17° against 1.14°)."""
    est = load_estimation_params()
    log = CASES["vibration 3"](load_log(DATA / LOGS["BROAD 07"][0]))
    tilt = {}
    for ki in (0.0, est.attitude.bias_gain_motion):
        res = replay(log, replace(est.attitude, bias_gain_motion=ki), est.launch, None, references=())
        tilt[ki] = res.metrics["attitude"]["ours"]["tilt"]["movement"]["rmse_deg"]
    assert est.attitude.bias_gain_motion > 0.0
    assert tilt[0.0] > 3.0 * tilt[est.attitude.bias_gain_motion], tilt


# ---------------------------------------------------------------------------- perturb itself
def _flat_log(duration_s: float = 20.0, rate_hz: float = 500.0) -> RealLog:
    """A level IMU at rest with ground truth on every other row."""
    t = np.arange(0.0, duration_s, 1.0 / rate_hz)
    n = len(t)
    gt_valid = np.arange(n) % 2 == 0
    gt_q = np.full((n, 4), np.nan)
    gt_q[gt_valid] = [1.0, 0.0, 0.0, 0.0]
    acc = np.tile([0.0, 0.0, 9.81], (n, 1))
    return RealLog("flat", Path("flat.csv"), t, np.zeros((n, 3)), acc, gt_valid, gt_q, None, None, None, None)


def _rms_norm(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(x * x, axis=1))))


def _peak_hz(x: np.ndarray, rate_hz: float) -> float:
    f, p = signal.welch(x, fs=rate_hz, nperseg=2048, axis=0)
    return float(f[np.argmax(p.sum(axis=1))])


def test_vibration_is_seeded_has_the_requested_amplitude_and_frequency_and_keeps_ground_truth():
    log = _flat_log()
    before = (log.acc_B.copy(), log.gyro_B.copy(), log.gt_q_WB.copy())
    a = add_vibration(log, 3.0, 0.05, 120.0, 7)
    b = add_vibration(log, 3.0, 0.05, 120.0, np.random.default_rng(7))
    c = add_vibration(log, 3.0, 0.05, 120.0, 8)
    assert np.array_equal(a.acc_B, b.acc_B) and np.array_equal(a.gyro_B, b.gyro_B)
    assert not np.array_equal(a.acc_B, c.acc_B)
    d_acc, d_gyro = a.acc_B - log.acc_B, a.gyro_B - log.gyro_B
    assert _rms_norm(d_acc) == pytest.approx(3.0, rel=0.05)
    assert _rms_norm(d_gyro) == pytest.approx(0.05, rel=0.05)
    assert abs(_peak_hz(d_acc, 500.0) - 120.0) < 6.0  # the frequency wanders by 2 % (std)
    assert np.sum(d_acc[:, :2] ** 2) > np.sum(d_acc[:, 2] ** 2)  # mostly in the rotor plane
    # ground truth and time copied, not changed; the input not mutated
    assert np.array_equal(a.t, log.t) and np.array_equal(a.gt_valid, log.gt_valid)
    assert np.array_equal(a.gt_q_WB, log.gt_q_WB, equal_nan=True) and a.gt_q_WB is not log.gt_q_WB
    assert all(
        np.array_equal(u, v, equal_nan=True) for u, v in zip(before, (log.acc_B, log.gyro_B, log.gt_q_WB))
    )
    assert a.meta["perturbations"][0]["kind"] == "vibration" and log.meta is None


def test_vibration_aliases_above_nyquist_and_can_start_late():
    log = _flat_log()
    v = add_vibration(log, 3.0, 0.0, 400.0, 1, frequency_wander=0.0, broadband_fraction=0.0)
    assert abs(_peak_hz(v.acc_B - log.acc_B, 500.0) - 100.0) < 1.0  # 400 Hz sampled at 500 Hz
    late = add_vibration(log, 3.0, 0.05, 120.0, 1, t_start_s=5.0)
    whole = add_vibration(log, 3.0, 0.05, 120.0, 1)
    before = log.t < 5.0
    assert np.array_equal(late.acc_B[before], log.acc_B[before])
    assert np.array_equal(late.acc_B[~before], whole.acc_B[~before])  # the same draws
    assert np.array_equal(late.gyro_B[before], log.gyro_B[before])


def test_taps_are_seeded_count_peak_no_net_rotation_ground_truth_kept():
    log = _flat_log()
    a = add_taps(log, 20.0, 50.0, 0.008, 3, gyro_peak=0.5)
    assert np.array_equal(a.acc_B, add_taps(log, 20.0, 50.0, 0.008, 3, gyro_peak=0.5).acc_B)
    rec = a.meta["perturbations"][0]
    assert rec["n_taps"] == round(20.0 * log.duration_s / 60.0) == len(rec["tap_start_times_s"])
    d_acc, d_gyro = a.acc_B - log.acc_B, a.gyro_B - log.gyro_B
    inside = np.zeros(len(log.t), dtype=bool)
    worst_sampled = np.cos(np.pi / (2 * 0.008 * 500.0))  # samples straddling the crest
    for t0 in rec["tap_start_times_s"]:
        sel = (log.t >= t0) & (log.t < t0 + 0.008)
        inside |= sel
        peak = np.linalg.norm(d_acc[sel], axis=1).max()
        assert worst_sampled * 50.0 - 1e-9 <= peak <= 50.0 + 1e-9
        assert np.abs(d_gyro[sel].sum(axis=0)).max() < 1e-12  # no net rotation
        assert 0.0 < np.abs(d_gyro[sel]).max() <= 2 * 0.5
    assert not d_acc[~inside].any() and not d_gyro[~inside].any()
    assert np.array_equal(a.gt_q_WB, log.gt_q_WB, equal_nan=True) and np.array_equal(a.t, log.t)


@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda log: add_vibration(log, -1.0, 0.05, 120.0, 0), "acc_amplitude"),
        (lambda log: add_vibration(log, 3.0, float("nan"), 120.0, 0), "gyro_amplitude"),
        (lambda log: add_vibration(log, 3.0, 0.05, 0.0, 0), "frequency_hz"),
        (lambda log: add_vibration(log, 3.0, 0.05, -120.0, 0), "frequency_hz"),
        (lambda log: add_vibration(log, 3.0, 0.05, 120.0, 0, broadband_fraction=1.5), "broadband_fraction"),
        (lambda log: add_vibration(log, 3.0, 0.05, 120.0, 0, wander_tau_s=0.0), "wander_tau_s"),
        (lambda log: add_vibration(log, 3.0, 0.05, 120.0, 0, t_start_s=float("inf")), "t_start_s"),
        (lambda log: add_vibration(log, 3.0, 0.05, 120.0, -1), "seed"),
        (lambda log: add_vibration(log, 3.0, 0.05, 120.0, "0"), "seed"),
        (lambda log: add_taps(log, -1.0, 50.0, 0.008, 0), "n_per_minute"),
        (lambda log: add_taps(log, 20.0, -50.0, 0.008, 0), "peak_acc"),
        (lambda log: add_taps(log, 20.0, 50.0, 0.0, 0), "duration_s"),
        (lambda log: add_taps(log, 20.0, 50.0, 100.0, 0), "duration_s"),
        (lambda log: add_taps(log, 20.0, 50.0, 0.008, 0, gyro_peak=-0.5), "gyro_peak"),
    ],
)
def test_bad_arguments_raise_naming_the_argument(call, name):
    with pytest.raises(ValueError, match=name):
        call(_flat_log(duration_s=2.0))
