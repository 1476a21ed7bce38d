"""`quadrecover replay` on small synthetic files: malformed input gets one clear line, exit 1;
a well-formed file (with a range column) gets plots, metrics and the height filter."""

import json
import math

import numpy as np
import pytest

from quadrecover.analysis.replay import LogFormatError, load_log
from quadrecover.cli.main import main

G = 9.81
HEADER = "t,gyro_x,gyro_y,gyro_z,acc_x,acc_y,acc_z,gt_valid,gt_qw,gt_qx,gt_qy,gt_qz"


def synthetic_rows(n_rest=500, n_fall=150, dt=0.002, with_range=False):
    """Level at rest, then a short free fall from 2 m (range along body -z, level)."""
    rows = []
    for k in range(n_rest + n_fall):
        t = k * dt
        fall = k >= n_rest
        acc = (0.0, 0.0, 0.0 if fall else G)
        tf = max(0.0, t - n_rest * dt)
        z = 2.0 - 0.5 * G * tf * tf
        gt = "1,1,0,0,0" if k % 10 == 0 else "0,,,,"
        row = f"{t:.6f},0.001,-0.001,0.0,{acc[0]},{acc[1]},{acc[2]},{gt}"
        if with_range:
            row += f",{z:.4f}" if k % 3 == 0 else ","
        rows.append(row)
    return rows


def write(tmp_path, lines, name="log.csv"):
    p = tmp_path / name
    p.write_text("\n".join(lines) + "\n")
    return p


def run_cli(capsys, *args):
    code = main(["replay", *map(str, args)])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_missing_column_names_the_column(tmp_path, capsys):
    lines = [HEADER.replace("acc_z,", "")] + [
        ",".join(r.split(",")[:6] + r.split(",")[7:]) for r in synthetic_rows()
    ]
    code, _, err = run_cli(capsys, write(tmp_path, lines))
    assert code == 2
    assert "missing column(s) 'acc_z'" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


def test_nan_imu_row_names_row_and_column(tmp_path, capsys):
    rows = synthetic_rows()
    parts = rows[41].split(",")
    parts[2] = "nan"
    rows[41] = ",".join(parts)
    parts = rows[77].split(",")
    parts[5] = ""
    rows[77] = ",".join(parts)
    path = write(tmp_path, [HEADER] + rows)
    code, _, err = run_cli(capsys, path)
    assert code == 2
    assert "data row 42 (file line 43), column 'gyro_y' is empty or NaN" in err
    assert "2 row(s)" in err
    # with --allow-nan the rows reach the on-board code, which skips and counts them
    code, out, _ = run_cli(
        capsys, path, "--allow-nan", "--json", "--no-plots", "--references", "none", "--out", tmp_path / "o"
    )
    assert code == 0
    m = json.loads(out)
    assert m["nonfinite_imu_rows"] == 2
    assert m["attitude"]["ours"]["skipped_nonfinite_gyro"] == 1
    assert m["attitude"]["ours"]["skipped_nonfinite_acc"] == 1
    assert m["launch"]["robust"]["skipped_nonfinite_samples"] == 2


def test_non_monotonic_time_names_the_row(tmp_path, capsys):
    rows = synthetic_rows()
    parts = rows[100].split(",")
    parts[0] = rows[98].split(",")[0]
    rows[100] = ",".join(parts)
    code, _, err = run_cli(capsys, write(tmp_path, [HEADER] + rows))
    assert code == 2
    assert "data row 101 (file line 102), column 't'" in err and "strictly increasing" in err


def test_non_numeric_cell_and_bad_ground_truth_are_named(tmp_path):
    rows = synthetic_rows()
    parts = rows[5].split(",")
    parts[4] = "abc"
    bad = rows[:5] + [",".join(parts)] + rows[6:]
    with pytest.raises(
        LogFormatError, match=r"data row 6 \(file line 7\), column 'acc_x': 'abc' is not a number"
    ):
        load_log(write(tmp_path, [HEADER] + bad))
    rows[20] = rows[20].replace(",1,1,0,0,0", ",1,2,0,0,0")
    with pytest.raises(LogFormatError, match="data row 21 .*not a finite unit quaternion"):
        load_log(write(tmp_path, [HEADER] + rows, "gt.csv"))


def test_empty_and_missing_files(tmp_path, capsys):
    code, _, err = run_cli(capsys, write(tmp_path, [""], "empty.csv"))
    assert code == 2 and "cannot be read as CSV" in err
    code, _, err = run_cli(capsys, write(tmp_path, [HEADER, synthetic_rows()[0]], "short.csv"))
    assert code == 2 and "at least 2 data rows" in err
    code, _, err = run_cli(capsys, tmp_path / "nope.csv")
    assert code == 2 and "no such file" in err


def test_replay_writes_plots_metrics_and_runs_height_filter_on_range_column(tmp_path, capsys):
    rows = synthetic_rows(with_range=True)
    path = write(tmp_path, [HEADER + ",range"] + rows, "throw.csv")
    (tmp_path / "throw.events.json").write_text(json.dumps({"events": {"t_release_s": 1.0}}))
    out = tmp_path / "out"
    code, stdout, _ = run_cli(capsys, path, "--out", out, "--references", "vqf", "--c-idle", "0.0")
    assert code == 0
    assert "c_idle = 0.0 m/s^2 (used)" in stdout and "heading excluded" in stdout
    assert (out / "throw_attitude.png").stat().st_size > 10000
    assert (out / "throw_launch.png").stat().st_size > 10000
    m = json.loads((out / "throw_metrics.json").read_text())
    # (29) as written after ~40 ms; the on-board detector's 25 ms fast window after ~22 ms
    for det, (lo, hi) in {"eq29": (30.0, 50.0), "robust": (18.0, 25.0)}.items():
        lm = m["launch"][det]
        assert lm["n_false_triggers"] == 0 and lo < lm["latency_after_release_ms"] <= hi
    assert m["attitude"]["ours"]["tilt"]["all"]["max_deg"] < 0.5
    h = m["height"]
    assert h["initialized_at_s"] == 0.0 and h["readings_accepted"] > 150
    assert h["rejected_outlier"] == 0
    assert math.isfinite(m["attitude"]["vqf"]["tilt"]["all"]["rmse_deg"])


def test_unknown_reference_and_bad_lever_arm_are_user_errors(tmp_path, capsys):
    path = write(tmp_path, [HEADER] + synthetic_rows(), "x.csv")
    code, _, err = run_cli(capsys, path, "--references", "kalman", "--no-plots")
    assert code == 2 and "unknown reference filter" in err
    code, _, err = run_cli(capsys, path, "--lever-arm", "fit", "--no-plots", "--references", "none")
    assert code == 2 and "t_release_s" in err
    code, _, err = run_cli(capsys, path, "--lever-arm", "1,2", "--no-plots", "--references", "none")
    assert code == 2 and "--lever-arm" in err


def test_gzip_log_reads_like_plain(tmp_path):
    import gzip

    lines = "\n".join([HEADER] + synthetic_rows()) + "\n"
    p = tmp_path / "z.csv.gz"
    with gzip.open(p, "wt") as f:
        f.write(lines)
    log = load_log(p)
    assert log.name == "z" and len(log.t) == 650 and log.gt_valid.sum() == 65
    np.testing.assert_allclose(log.rate_hz, 500.0)


def test_replay_with_the_paper_preset_runs_the_estimators_as_written(tmp_path, capsys):
    """``replay --preset paper``: the estimators and the launch detector with the preset's
    settings (no fast window, no lever-arm compensation, no bias estimate, no low-pass); an
    unknown preset is one line naming it."""
    from quadrecover.onboard.estimation.params import load_estimation_params
    from quadrecover.onboard.stack import preset_overrides

    paper = load_estimation_params(overrides=preset_overrides("paper"))
    assert paper.launch.fast_window == 0.0 and not paper.launch.lever_arm_compensation
    assert paper.attitude.bias_gain == 0.0 and paper.attitude.acc_lowpass_hz == 0.0
    f = write(tmp_path, [HEADER] + synthetic_rows())
    code, out, _ = run_cli(capsys, f, "--preset", "paper", "--json", "--no-plots", "--out", tmp_path / "r")
    assert code == 0 and json.loads(out)["attitude"]["ours"]
    code, _, err = run_cli(capsys, f, "--preset", "gentle", "--no-plots")
    assert code == 2 and "unknown preset 'gentle'" in err and len(err.strip().splitlines()) == 1
