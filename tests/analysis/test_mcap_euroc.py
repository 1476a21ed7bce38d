"""log.mcap and the EuRoC export of a short default throw (issue 19): every stream present with
its rate and decodable; the export equals the run's frames, raw IMU samples and truth.tum."""

import json
import shutil

import cv2
import numpy as np
import pandas as pd
import pytest
import yaml
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from quadrecover.analysis.mcap_log import TOPICS, read_topic
from quadrecover.cli.main import main
from quadrecover.cli.throw import frames_arg
from quadrecover.sim import Recording, run_throw, throw_seed
from quadrecover.world.scenario import throw_for_index

EVERY = 3  # --mcap-frames of the fixture's throw
FOXGLOVE = {  # topic -> Foxglove's well-known schema it must carry
    "/tf": "foxglove.FrameTransforms",
    "/tf_static": "foxglove.FrameTransforms",
    "/truth/pose": "foxglove.PoseInFrame",
    "/truth/odometry": "foxglove.Odometry",
    "/estimate/imu_attitude": "foxglove.PoseInFrame",
    "/estimate/vision_pose": "foxglove.PoseInFrame",
    "/camera/image/compressed": "foxglove.CompressedImage",
    "/camera/calibration": "foxglove.CameraCalibration",
    "/events": "foxglove.Log",
}


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A default throw (outdoor #0, the default VO), 1.5 s after release: long enough for stage 4."""
    out = tmp_path_factory.mktemp("throw")
    argv = [
        "throw",
        "--duration",
        "1.5",
        "--save-frames",
        "all",
        "--mcap-frames",
        str(EVERY),
        "--out",
        str(out),
    ]
    assert main(argv) == 0
    return out


def _summary(run):
    with open(run / "log.mcap", "rb") as f:
        s = make_reader(f).get_summary()
    topic = {c.id: c.topic for c in s.channels.values()}
    counts = {topic[k]: n for k, n in s.statistics.channel_message_counts.items()}
    schema = {c.topic: s.schemas[c.schema_id] for c in s.channels.values()}
    return counts, schema


def test_log_mcap_has_every_stream_at_its_rate(run):
    counts, schema = _summary(run)
    assert set(TOPICS) <= set(counts) and all(counts[t] > 0 for t in TOPICS), counts
    for topic, name in FOXGLOVE.items():
        assert schema[topic].name == name and schema[topic].encoding == "protobuf"
    for topic in ("/imu", "/range", "/truth/imu_bias", "/stack/telemetry"):
        assert schema[topic].encoding == "jsonschema"

    log = pd.read_csv(run / "log.csv")
    span = log["t"].iloc[-1] - log["t"].iloc[0]
    assert counts["/imu"] == len(log) == round(span * 500.0) + 1  # IMU 500/s, no sample lost
    for topic in ("/tf", "/truth/pose", "/truth/odometry", "/truth/imu_bias", "/stack/telemetry", "/command"):
        assert counts[topic] == len(log), topic
    r = np.array([tn for tn, _ in read_topic(run / "log.mcap", "/range")])
    assert abs(len(r) - span * 200.0) <= 2 and np.all(np.diff(r) == 5_000_000)  # 200/s
    summary = json.loads((run / "summary.json").read_text())
    n_frames = summary["sensors"]["camera"]["frames_received"]
    assert n_frames == len(list((run / "frames").glob("*.png"))) > 50
    assert counts["/camera/image/compressed"] == counts["/camera/calibration"] == -(-n_frames // EVERY)
    assert counts["/events"] == len(summary["events"]) + 2  # with release and outcome


def test_log_mcap_decodes_and_matches_the_run(run):
    with open(run / "log.mcap", "rb") as f:  # every Foxglove message decodes, stamped at its log time
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        n = 0
        for _, channel, message, decoded in reader.iter_decoded_messages(topics=list(FOXGLOVE)):
            stamp = decoded.transforms[0].timestamp if channel.topic.startswith("/tf") else decoded.timestamp
            assert stamp.ToNanoseconds() == message.log_time, channel.topic
            n += 1
        assert n > 5 * 500
    frames = sorted((run / "frames").glob("*.png"), key=lambda p: int(p.stem))
    images = read_topic(run / "log.mcap", "/camera/image/compressed")
    assert [tn for tn, _ in images] == [int(p.stem) for p in frames[::EVERY]]
    jpeg = cv2.imdecode(np.frombuffer(images[-1][1].data, np.uint8), cv2.IMREAD_GRAYSCALE)
    png = cv2.imread(str(frames[::EVERY][-1]), cv2.IMREAD_GRAYSCALE)
    from quadrecover.world.camera import load_camera_config

    image = load_camera_config()[0].image()  # the delivered (binned) frame
    _, cal = read_topic(run / "log.mcap", "/camera/calibration")[-1]
    assert jpeg.shape == png.shape == (cal.height, cal.width) == (image.height, image.width)
    assert list(cal.K) == [image.fx, 0.0, image.cx, 0.0, image.fy, image.cy, 0.0, 0.0, 1.0]
    # the same frame, JPEG-compressed (a 376x240 binned frame has more detail per pixel: 4.4 DN)
    assert np.abs(jpeg.astype(float) - png).mean() < 6.0

    log = pd.read_csv(run / "log.csv")
    truth = read_topic(run / "log.mcap", "/truth/pose")
    p = np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z] for _, m in truth])
    assert np.allclose(p, log[["x", "y", "z"]].to_numpy(), atol=1e-12, rtol=0)
    texts = [m.message for _, m in read_topic(run / "log.mcap", "/events")]
    assert (
        texts[0] == "release"
        and any(t.startswith("stage 4") for t in texts)
        and texts[-1].startswith("outcome")
    )
    vis = read_topic(run / "log.mcap", "/estimate/vision_pose")
    assert all(m.frame_id == "vision" for _, m in vis)
    imu = read_topic(run / "log.mcap", "/imu")
    assert all(np.isfinite(m["linear_acceleration"]["z"]) for _, m in imu)


def test_euroc_export_round_trip(run, tmp_path):
    assert main(["export", "euroc", str(run), str(tmp_path)]) == 0
    mav = tmp_path / "mav0"
    frames = sorted((run / "frames").glob("*.png"), key=lambda p: int(p.stem))
    cam = pd.read_csv(mav / "cam0" / "data.csv")
    assert cam.iloc[:, 0].tolist() == [int(p.stem) for p in frames]
    assert cam["filename"].tolist() == [f"{p.stem}.png" for p in frames]
    assert all((mav / "cam0" / "data" / f"{p.stem}.png").read_bytes() == p.read_bytes() for p in frames)

    imu = pd.read_csv(mav / "imu0" / "data.csv").to_numpy()
    raw = read_topic(run / "log.mcap", "/imu")
    assert imu[:, 0].astype(np.int64).tolist() == [tn for tn, _ in raw]
    want = np.array(
        [
            [m["angular_velocity"][k] for k in "xyz"] + [m["linear_acceleration"][k] for k in "xyz"]
            for _, m in raw
        ]
    )
    assert np.allclose(imu[:, 1:], want, atol=1e-9, rtol=0)

    gt = pd.read_csv(mav / "state_groundtruth_estimate0" / "data.csv").to_numpy()
    tum = np.loadtxt(run / "truth.tum")  # t x y z qx qy qz qw
    assert gt.shape == (len(tum), 17)
    assert np.allclose(gt[:, 0] * 1e-9, tum[:, 0], atol=1e-6, rtol=0)
    assert np.allclose(gt[:, 1:4], tum[:, 1:4], atol=2e-6, rtol=0)
    assert np.allclose(gt[:, 4:8], tum[:, [7, 4, 5, 6]], atol=2e-9, rtol=0)
    bias = read_topic(run / "log.mcap", "/truth/imu_bias")
    assert np.allclose(gt[0, 11:14], [bias[0][1]["gyro"][k] for k in "xyz"], atol=1e-9)

    cal = yaml.safe_load((mav / "cam0" / "sensor.yaml").read_text())
    vision = yaml.safe_load(open(_params("vision.yaml")))["calibration"]
    from quadrecover.geometry import binned_intrinsics

    w, h, fx, fy, cx, cy = binned_intrinsics(  # the delivered frames' own intrinsics
        *(vision[k] for k in ("width", "height", "fx", "fy", "cx", "cy")), vision["binning"]
    )
    assert cal["intrinsics"] == [fx, fy, cx, cy] and cal["resolution"] == [w, h]
    T = np.array(cal["T_BS"]["data"]).reshape(4, 4)
    assert np.allclose(T[:3, 3], vision["t_BC"]) and np.allclose(
        T[:3, :3] @ [0, 0, 1], [0, 0, -1]
    )  # looks down
    noise = yaml.safe_load((mav / "imu0" / "sensor.yaml").read_text())
    sensors = yaml.safe_load(open(_params("sensors.yaml")))["imu"]
    assert noise["gyroscope_noise_density"] == pytest.approx(sensors["gyro_noise_density"])
    assert noise["accelerometer_random_walk"] == pytest.approx(sensors["acc_bias_random_walk"])
    rng = pd.read_csv(mav / "range0" / "data.csv")
    assert len(rng) == len(read_topic(run / "log.mcap", "/range"))


def test_evo_reads_the_euroc_ground_truth(run, tmp_path):
    from evo.tools import file_interface

    assert main(["export", "euroc", str(run), str(tmp_path)]) == 0
    traj = file_interface.read_euroc_csv_trajectory(
        str(tmp_path / "mav0/state_groundtruth_estimate0/data.csv")
    )
    ref = file_interface.read_tum_trajectory_file(str(run / "truth.tum"))
    assert traj.num_poses == ref.num_poses
    assert np.allclose(traj.positions_xyz, ref.positions_xyz, atol=2e-6)
    assert np.allclose(traj.orientations_quat_wxyz, ref.orientations_quat_wxyz, atol=2e-9)


def test_export_errors_are_one_line_naming_the_thing(run, tmp_path, capsys):
    def error(argv):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1
        return err[0]

    assert str(tmp_path / "nowhere") in error(
        ["export", "euroc", str(tmp_path / "nowhere"), str(tmp_path / "o")]
    )
    no_frames = tmp_path / "no_frames"
    shutil.copytree(run, no_frames, ignore=shutil.ignore_patterns("frames"))
    assert "frames" in error(["export", "euroc", str(no_frames), str(tmp_path / "o")])
    (tmp_path / "o" / "mav0").mkdir(parents=True)
    assert "mav0 exists" in error(["export", "euroc", str(run), str(tmp_path / "o")])
    no_mcap = tmp_path / "no_mcap"
    shutil.copytree(run, no_mcap)
    (no_mcap / "log.mcap").unlink()
    assert "log.mcap" in error(["export", "euroc", str(no_mcap), str(tmp_path / "p")])


def test_save_frames_takes_a_count_or_all():
    assert frames_arg("all") == "all" and frames_arg("7") == 7
    for bad in ("-1", "some"):
        with pytest.raises(Exception, match="'all'"):
            frames_arg(bad)


def test_recording_leaves_the_flight_unchanged():
    """The tap is read-only: the same throw with and without a Recording logs the same rows
    (with it, the raw sensor columns beside them)."""
    scenario = throw_for_index("indoor", 0, 1)
    logs = []
    for recording in (None, Recording()):
        r = run_throw(scenario, seed=throw_seed(0, 1), duration=0.6, record=True, recording=recording)
        logs.append(r.log)
    assert {"imu_gx", "range_d"} <= set(logs[1].columns) - set(logs[0].columns)
    pd.testing.assert_frame_equal(logs[0], logs[1][logs[0].columns])
    assert len(recording.imu) == len(logs[1]) and len(recording.range) > 0


def _params(name):
    from quadrecover.config import PARAMS_DIR

    return PARAMS_DIR / name


def test_a_baseline_throw_without_some_telemetry_still_writes_its_mcap(tmp_path):
    # the ArduPilot baseline has no position reference: its /reference messages carry NaN (null)
    out = tmp_path / "ardupilot"
    assert (
        main(["throw", "--controller", "ardupilot", "--vo", "none", "--duration", "1", "--out", str(out)])
        == 0
    )
    refs = read_topic(out / "log.mcap", "/reference")
    assert refs and all(m["p_ref"]["x"] is None for _, m in refs)


def test_a_campaign_writes_the_mcap_of_each_failed_throw_with_its_flag(tmp_path, capsys):
    from quadrecover.campaign.store import load_results
    from quadrecover.cli.campaign import write_failed_throws

    out = tmp_path / "c"
    args = ["campaign", "--throws", "2", "--vo", "none", "--duration", "2", "--workers", "1", "--quiet"]
    # thrust/weight 1.07: the vehicle cannot brake a throw
    args += ["--world-set", "vehicle.mass=0.9", "--no-report", "--mcap-failed", "--out", str(out)]
    assert main(args) == 0
    df = load_results(out)
    failed = sorted(int(i) for i in df.idx[df.success == 0])
    assert failed, df[["idx", "outcome"]]
    for i in range(2):
        mcap = out / "failed" / f"throw_{i:05d}" / "log.mcap"
        assert mcap.is_file() == (i in failed)
    first = out / "failed" / f"throw_{failed[0]:05d}" / "log.mcap"
    assert read_topic(first, "/imu")  # Foxglove's file of the throw as the campaign flew it
    stamp = first.stat().st_mtime_ns
    capsys.readouterr()
    write_failed_throws(out)  # again, e.g. after a resume: kept, not flown again
    assert first.stat().st_mtime_ns == stamp and "re-flying" not in capsys.readouterr().out
