"""`quadrecover replay FILE.ulg`: PX4 ULogs written here with pyulog's own writer
(``ULog.write_ulog``), read back through the replay.

pyulog has no public constructor for a new log, so ``write_ulog`` below fills a ``ULog`` object
(its message formats and one ``Data`` set per topic instance) and lets pyulog write the file.
The physics of the synthetic logs is done in PX4's frames (body FRD, world NED), independently of
the conversion under test; the checks are then made in the project's frames (body FLU, z up).
"""

import json
import shutil
import struct
from pathlib import Path

import numpy as np
import pytest
from pyulog import ULog
from scipy.spatial.transform import Rotation

from quadrecover.analysis.replay import LogFormatError, load_log, replay
from quadrecover.cli.main import main
from quadrecover.onboard.estimation.params import load_estimation_params

G = 9.81
DT_US = 2000  # µs, 500 Hz IMU
T0_US = 12_345_678  # µs, boot time of the first sample: the replay starts t at 0
REAL = (Path(__file__).resolve().parents[2] / "../shared/data/real").resolve()

SENSOR_COMBINED = [
    ("uint64_t", "timestamp"),
    ("float[3]", "gyro_rad"),
    ("uint32_t", "gyro_integral_dt"),
    ("int32_t", "accelerometer_timestamp_relative"),
    ("float[3]", "accelerometer_m_s2"),
    ("uint32_t", "accelerometer_integral_dt"),
]
VEHICLE_ATTITUDE = [
    ("uint64_t", "timestamp"),
    ("uint64_t", "timestamp_sample"),
    ("float[4]", "q"),
]
DISTANCE_SENSOR = [
    ("uint64_t", "timestamp"),
    ("float", "min_distance"),
    ("float", "max_distance"),
    ("float", "current_distance"),
    ("int8_t", "signal_quality"),
    ("uint8_t", "orientation"),
]


def write_ulog(path, topics):
    """``topics``: list of (name, instance, format [(type, field)], columns {field: (N,) or (N, k)})."""
    ulog = ULog(None)
    ulog._file_version = 1
    for msg_id, (name, multi_id, fmt, cols) in enumerate(topics):
        fmt_msg = (name + ":" + "".join(f"{ty} {fn};" for ty, fn in fmt)).encode()
        ulog._message_formats[name] = ULog.MessageFormat(fmt_msg, None)
        add = ULog._MessageAddLogged(
            struct.pack("<BH", multi_id, msg_id) + name.encode(), None, ulog._message_formats
        )
        rec = np.zeros(len(cols["timestamp"]), dtype=add.dtype)
        for key, v in cols.items():
            v = np.asarray(v)
            if v.ndim == 1:
                rec[key] = v
            else:
                for i in range(v.shape[1]):
                    rec[f"{key}[{i}]"] = v[:, i]
        add.buffer = bytearray(rec.tobytes())
        ulog._data_list.append(ULog.Data(add))
    ulog.write_ulog(str(path))
    return path


def imu_topic(ts_us, gyro_FRD, acc_FRD, fmt=SENSOR_COMBINED):
    cols = {"timestamp": ts_us, "gyro_rad": gyro_FRD, "accelerometer_m_s2": acc_FRD}
    return ("sensor_combined", 0, fmt, cols)


def attitude_topic(ts_us, q_NED_FRD, delay_us=1500):
    cols = {"timestamp": np.asarray(ts_us) + delay_us, "timestamp_sample": ts_us, "q": q_NED_FRD}
    return ("vehicle_attitude", 0, VEHICLE_ATTITUDE, cols)


def range_topic(ts_us, d, orientation, instance, quality=100):
    n = len(ts_us)
    cols = {
        "timestamp": ts_us,
        "min_distance": np.full(n, 0.1),
        "max_distance": np.full(n, 8.0),
        "current_distance": d,
        "signal_quality": np.full(n, quality),
        "orientation": np.full(n, orientation),
    }
    return ("distance_sensor", instance, DISTANCE_SENSOR, cols)


def wxyz(rot: Rotation) -> np.ndarray:
    return np.roll(rot.as_quat(), 1, axis=-1)


def rot_WB(q_wxyz: np.ndarray) -> Rotation:
    return Rotation.from_quat(np.roll(q_wxyz, -1, axis=-1))


def run_cli(capsys, *args):
    code = main(["replay", *map(str, args)])
    out = capsys.readouterr()
    return code, out.out, out.err


def rest_log(tmp_path, n=200, name="rest.ulg", **topics_kw):
    ts = T0_US + DT_US * np.arange(n)
    gyro = np.tile([0.01, 0.02, 0.03], (n, 1))
    acc = np.tile([0.0, 0.0, -G], (n, 1))  # FRD: specific force points up = −z
    return write_ulog(tmp_path / name, [imu_topic(ts, gyro, acc)] + topics_kw.get("extra", [])), ts


def test_level_rest_reads_plus_g_and_px4_attitude_maps_to_flu_z_up(tmp_path):
    """Heading east (ψ = 90° clockwise from north), nose up 30°: in the world NWU (x north,
    y west, z up) the nose points east and up, the left side north, the top up and west."""
    n = 200
    ts = T0_US + DT_US * np.arange(n)
    q_NED = wxyz(Rotation.from_euler("ZYX", [90.0, 30.0, 0.0], degrees=True))
    ts_att = ts[::10] + 300  # µs off the IMU rows, within half a period
    q_att = np.tile(q_NED, (len(ts_att), 1))
    q_att[0] = np.nan  # PX4 logs NaN before its estimator aligns: not a reference sample
    path, _ = rest_log(tmp_path, n, extra=[attitude_topic(ts_att, q_att)])
    log = load_log(path)
    assert log.name == "rest" and log.t[0] == 0.0 and log.t[1] == pytest.approx(0.002, abs=1e-12)
    np.testing.assert_allclose(log.acc_B.mean(axis=0), [0.0, 0.0, G], atol=1e-6)
    np.testing.assert_allclose(log.gyro_B[0], [0.01, -0.02, -0.03], atol=1e-7)
    assert log.gt_valid.sum() == 19 and not log.gt_valid[0] and log.gt_valid[10]
    c, s = np.cos(np.radians(30.0)), np.sin(np.radians(30.0))
    R = rot_WB(log.gt_q_WB[10]).as_matrix()
    np.testing.assert_allclose(R[:, 0], [0.0, -c, s], atol=1e-6)  # nose: east, up
    np.testing.assert_allclose(R[:, 1], [1.0, 0.0, 0.0], atol=1e-6)  # left: north
    np.testing.assert_allclose(R[:, 2], [0.0, s, c], atol=1e-6)  # top: up, leaning west
    assert log.range_m is None and log.meta["ulog"]["first_timestamp_us"] == T0_US


def tumble_log(tmp_path):
    """Level rest 1 s, a 1-s rotation at (0.3, −0.2, 1.5) rad/s FRD held in place, rest 1 s
    (tilted); the physics in NED/FRD: acc = Rᵀ (0, 0, −g). A downward range finder sees a flat
    floor 1.5 m below (slant distance), a forward one sees a wall 7 m away (must be ignored)."""
    n_rest, n_rot = 500, 500
    n = 2 * n_rest + n_rot
    w_FRD = np.array([0.3, -0.2, 1.5])
    gyro = np.zeros((n, 3))
    gyro[n_rest : n_rest + n_rot] = w_FRD
    rots = [Rotation.identity()]
    for k in range(1, n):  # the gyro sample is the rate at its time: mean over the step
        rots.append(rots[-1] * Rotation.from_rotvec(0.5 * (gyro[k - 1] + gyro[k]) * DT_US * 1e-6))
    R_NED_FRD = Rotation.concatenate(rots)
    acc = R_NED_FRD.inv().apply([0.0, 0.0, -G])
    ts = T0_US + DT_US * np.arange(n)
    down_FRD_in_NED = R_NED_FRD.apply([0.0, 0.0, 1.0])
    slant = 1.5 / down_FRD_in_NED[:, 2]
    rng = slice(0, n, 5)  # 100 Hz
    topics = [
        imu_topic(ts, gyro, acc),
        attitude_topic(ts, wxyz(R_NED_FRD)),
        range_topic(ts[rng], np.full(len(ts[rng]), 7.0), orientation=0, instance=0),
        range_topic(ts[rng] + 100, slant[rng], orientation=25, instance=1),
    ]
    return write_ulog(tmp_path / "tumble.ulg", topics)


def test_synthetic_tumble_is_consistent_in_flu_and_replays_with_zero_tilt_error(tmp_path):
    log = load_log(tumble_log(tmp_path))
    assert log.gt_valid.all()
    R_WB = rot_WB(log.gt_q_WB)
    # specific force at rest in place is R_WBᵀ (0, 0, +g) in the project's frames
    np.testing.assert_allclose(log.acc_B, R_WB.inv().apply([0.0, 0.0, G]), atol=1e-4)
    # body-frame rates: R_WB(k+1) = R_WB(k) exp(mean ω dt)
    step = (R_WB[:-1].inv() * R_WB[1:]).as_rotvec()
    np.testing.assert_allclose(step, 0.5 * (log.gyro_B[:-1] + log.gyro_B[1:]) * 0.002, atol=1e-6)
    assert np.allclose(log.gyro_B[700], [0.3, 0.2, -1.5])

    est = load_estimation_params()
    res = replay(log, est.attitude, est.launch, est.height, references=("madgwick",))
    tilt = res.metrics["attitude"]["ours"]["tilt"]["all"]
    # the rotation runs above omega_max: the estimator integrates the gyro, so wrong axes would
    # give tens of degrees here
    assert tilt["n"] > 1400 and tilt["max_deg"] < 0.05
    h = res.metrics["height"]
    assert h["readings_accepted"] > 250 and h["rejected_outlier"] == 0
    np.testing.assert_allclose(res.height["_z"][-1], 1.5, atol=0.01)
    assert "instance 1 (downward): 300 readings" in res.metrics["ulog"]["range"]


def test_ulog_replay_equals_csv_replay_of_the_same_hand_throw(tmp_path, capsys):
    """LOG00231 (hand throw, 10.7k samples) as a PX4 ULog (µs time stamps, float32, FRD/NED,
    attitude 0.2 ms off the IMU rows) and as the CSV of exactly those numbers: the same metrics."""
    src = load_log(REAL / "LOG00231.csv")
    ts = 5_000_000 + np.round(src.t * 1e6).astype(np.int64)
    gyro32, acc32 = src.gyro_B.astype(np.float32), src.acc_B.astype(np.float32)
    gt = np.flatnonzero(src.gt_valid)
    q32 = src.gt_q_WB[gt].astype(np.float32)
    flip = np.array([1, -1, -1], dtype=np.float32)
    q_NED = np.column_stack([q32[:, :1], q32[:, 1:] * flip])
    (tmp_path / "u").mkdir()
    write_ulog(
        tmp_path / "u" / "LOG00231.ulg",
        [imu_topic(ts, gyro32 * flip, acc32 * flip), attitude_topic(ts[gt] + 200, q_NED)],
    )
    rows = ["t,gyro_x,gyro_y,gyro_z,acc_x,acc_y,acc_z,gt_valid,gt_qw,gt_qx,gt_qy,gt_qz"]
    q_rows = dict(zip(gt.tolist(), q32.astype(float).tolist()))
    rel_us, g64, a64 = (ts - ts[0]).tolist(), gyro32.astype(float).tolist(), acc32.astype(float).tolist()
    for i, (us, g, a) in enumerate(zip(rel_us, g64, a64)):
        q = q_rows.get(i)
        gtc = "1," + ",".join(repr(v) for v in q) if q else "0,,,,"
        rows.append(f"{us / 1e6!r}," + ",".join(repr(v) for v in (*g, *a)) + "," + gtc)
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / "LOG00231.csv").write_text("\n".join(rows) + "\n")
    for d in ("u", "c"):
        shutil.copy(REAL / "LOG00231.events.json", tmp_path / d)

    metrics = {}
    for d, f, plots in (("u", "LOG00231.ulg", ()), ("c", "LOG00231.csv", ("--no-plots",))):
        code, out, err = run_cli(
            capsys,
            tmp_path / d / f,
            "--json",
            "--references",
            "madgwick",
            "--out",
            tmp_path / d / "o",
            *plots,
        )
        assert code == 0, err
        metrics[d] = json.loads(out)
    u, c = metrics["u"], metrics["c"]
    assert u.pop("file").endswith(".ulg") and c.pop("file").endswith(".csv")
    assert u.pop("ulog")["reference_attitude"].startswith("vehicle_attitude instance 0 (PX4's own estimate")
    assert u == c
    assert u["launch"]["eq29"]["latency_after_release_ms"] is not None
    assert u["attitude"]["ours"]["tilt"]["all"]["n"] == len(gt)
    assert (tmp_path / "u" / "o" / "LOG00231_attitude.png").is_file()


def test_bad_ulogs_are_one_line_errors_naming_file_and_topic(tmp_path, capsys):
    def err_of(path, *extra):
        code, _, err = run_cli(
            capsys, path, "--no-plots", "--references", "none", "--out", tmp_path / "o", *extra
        )
        assert code == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
        return err

    (tmp_path / "text.ulg").write_text("t,gyro_x\n0,1\n")
    assert "text.ulg: cannot be read as ULog" in err_of(tmp_path / "text.ulg")
    (tmp_path / "short.ulg").write_bytes(b"ULog\x01\x12")
    assert "short.ulg: cannot be read as ULog: Invalid file format (Header too short)" in err_of(
        tmp_path / "short.ulg"
    )
    assert "no such file" in err_of(tmp_path / "absent.ulg")

    ts = T0_US + DT_US * np.arange(50)
    only_att = write_ulog(tmp_path / "att.ulg", [attitude_topic(ts, np.tile([1.0, 0, 0, 0], (50, 1)))])
    assert "att.ulg: no 'sensor_combined' topic" in err_of(only_att)

    gyro_only = [f for f in SENSOR_COMBINED if "accelerometer_m_s2" not in f[1]]
    p = tmp_path / "noacc.ulg"
    write_ulog(p, [("sensor_combined", 0, gyro_only, {"timestamp": ts, "gyro_rad": np.zeros((50, 3))})])
    assert "noacc.ulg: topic 'sensor_combined' has no field 'accelerometer_m_s2[0]'" in err_of(p)

    back = ts.copy()
    back[17] = back[16]
    p = write_ulog(tmp_path / "time.ulg", [imu_topic(back, np.zeros((50, 3)), np.tile([0, 0, -G], (50, 1)))])
    assert (
        f"time.ulg: topic 'sensor_combined' sample 17 (from 0): timestamp {back[17]} us is not after"
        in err_of(p)
    )


def test_missing_accelerometer_sample_is_named_and_skipped_with_allow_nan(tmp_path, capsys):
    n = 300
    ts = T0_US + DT_US * np.arange(n)
    name, instance, fmt, cols = imu_topic(ts, np.zeros((n, 3)), np.tile([0.0, 0.0, -G], (n, 1)))
    rel = np.zeros(n, dtype=np.int64)
    rel[123] = 0x7FFFFFFF  # PX4: no accelerometer sample with this gyro sample
    cols["accelerometer_timestamp_relative"] = rel
    p = write_ulog(tmp_path / "gap.ulg", [(name, instance, fmt, cols)])
    with pytest.raises(
        LogFormatError, match="'sensor_combined' sample 123 \\(from 0\\), field 'accelerometer_m_s2"
    ):
        load_log(p)
    code, out, _ = run_cli(
        capsys, p, "--allow-nan", "--json", "--no-plots", "--references", "none", "--out", tmp_path / "o"
    )
    assert code == 0
    m = json.loads(out)
    assert m["nonfinite_imu_rows"] == 1 and m["attitude"]["ours"]["skipped_nonfinite_acc"] == 1


def test_a_time_stamp_jump_reaches_the_estimator_as_a_counted_gap(tmp_path, capsys):
    """A logger dropout (100 ms without IMU samples) is passed on, as in the CSV path."""
    n = 400
    ts = T0_US + DT_US * np.arange(n)
    ts[200:] += 100_000
    p = write_ulog(tmp_path / "drop.ulg", [imu_topic(ts, np.zeros((n, 3)), np.tile([0.0, 0.0, -G], (n, 1)))])
    log = load_log(p)
    assert log.t[200] - log.t[199] == pytest.approx(0.102)
    code, out, _ = run_cli(capsys, p, "--json", "--no-plots", "--references", "none", "--out", tmp_path / "o")
    assert code == 0
    ours = json.loads(out)["attitude"]["ours"]
    assert ours["gaps"] == 1 and ours["skipped_time"] == 0
