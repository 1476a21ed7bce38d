"""A throw's folder as a EuRoC MAV dataset (ASL folder layout), for other VIO on a simulated throw.

``export_euroc(run_dir, out)`` reads what ``quadrecover throw --save-frames all`` wrote and
writes ``out/mav0/``:

* ``cam0/data/<t ns>.png``, ``cam0/data.csv``, ``cam0/sensor.yaml``: every saved frame at its
  mid-exposure time; intrinsics, distortion and T_BS from the calibration the stack used
  (summary.json "sensors", from params/vision.yaml);
* ``imu0/data.csv``, ``imu0/sensor.yaml``: the raw IMU samples as the stack received them
  (log.mcap ``/imu``), noise densities and random walks of the world's IMU;
* ``state_groundtruth_estimate0/data.csv``: the true pose, velocity (log.csv, as truth.tum) and
  the IMU's true biases (log.mcap ``/truth/imu_bias``) in EuRoC's column order;
* ``range0/data.csv``, ``range0/sensor.yaml``: the range sensor (not in EuRoC; an extra folder).

Frames: EuRoC's B is our body frame (centre of mass, x forward, y left, z up), R the world
frame (z up), and the ground truth is the pose of B (the same rows as truth.tum; the IMU sits
``T_BS`` of imu0 away). Times are the simulated clock in ns. docs/OUTPUTS.md lists the columns.
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np


class ExportError(ValueError):
    """A run folder that cannot be exported: the message names the file or folder."""


def _frames(run_dir: Path) -> list[tuple[int, Path]]:
    """(t ns, path) of the saved frames, in time order."""
    folder = run_dir / "frames"
    frames = []
    for f in folder.glob("*.png") if folder.is_dir() else ():
        if not f.stem.isdigit():
            raise ExportError(f"{f}: not a frame of this version (names are <mid-exposure ns>.png)")
        frames.append((int(f.stem), f))
    if not frames:
        raise ExportError(
            f"{folder}: no saved camera frames (fly the throw with --vo own|svo and --save-frames all)"
        )
    return sorted(frames)


def _matrix_yaml(T: np.ndarray) -> str:
    rows = ",\n         ".join(", ".join(f"{v:.9f}" for v in row) for row in T)
    return f"T_BS:\n  cols: 4\n  rows: 4\n  data: [{rows}]\n"


def _T(R, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = np.asarray(R, dtype=float)
    T[:3, 3] = np.asarray(t, dtype=float)
    return T


def _write_csv(path: Path, header: str, t_ns: np.ndarray, values: np.ndarray) -> None:
    """Rows ``t_ns,v1,...`` with 9 decimals; NaN written as an empty field."""
    with open(path, "w") as f:
        f.write(header + "\n")
        for tn, row in zip(t_ns.tolist(), values.tolist()):
            f.write(str(tn) + "".join("," + (f"{v:.9f}" if v == v else "") for v in row) + "\n")


def export_euroc(run_dir: Path, out: Path) -> dict[str, int]:
    """Write ``out/mav0`` from the throw folder ``run_dir`` (module doc). Returns the row count
    per sensor folder. Raises ``ExportError`` naming the missing or bad file."""
    import pandas as pd

    from .mcap_log import read_topic

    run_dir, out = Path(run_dir), Path(out)
    if not run_dir.is_dir():
        raise ExportError(f"run folder {run_dir} not found")
    need = {name: run_dir / name for name in ("summary.json", "log.csv", "log.mcap")}
    for path in need.values():
        if not path.is_file():
            raise ExportError(f"{path} not found (a folder written by `quadrecover throw`)")
    summary = json.loads(need["summary.json"].read_text())
    sensors = summary.get("sensors")
    if not isinstance(sensors, dict) or not {"camera", "imu", "rangefinder"} <= set(sensors):
        raise ExportError(f"{need['summary.json']}: no 'sensors' section (written by an older throw)")
    frames = _frames(run_dir)
    mav = out / "mav0"
    if mav.exists():
        raise ExportError(f"{mav} exists already: choose another OUT or remove it")

    cam, imu, rng = sensors["camera"], sensors["imu"], sensors["rangefinder"]
    # --- cam0
    data = mav / "cam0" / "data"
    data.mkdir(parents=True)
    with open(mav / "cam0" / "data.csv", "w") as f:
        f.write("#timestamp [ns],filename\n")
        for tn, src in frames:
            shutil.copyfile(src, data / f"{tn}.png")
            f.write(f"{tn},{tn}.png\n")
    fx, fy, cx, cy = cam["intrinsics_px"]
    k1, k2 = cam["distortion_k1_k2"]
    (mav / "cam0" / "sensor.yaml").write_text(
        "# General sensor definitions.\n"
        "sensor_type: camera\n"
        "comment: simulated down-looking camera (quadrecover), the calibration the on-board stack used\n\n"
        "# Sensor extrinsics wrt. the body-frame.\n"
        + _matrix_yaml(_T(cam["R_BC"], cam["t_BC_m"]))
        + "\n# Camera specific definitions.\n"
        f"rate_hz: {cam['rate_hz']:g}\n"
        f"resolution: [{cam['width_px']}, {cam['height_px']}]\n"
        "camera_model: pinhole\n"
        f"intrinsics: [{fx:g}, {fy:g}, {cx:g}, {cy:g}] #fu, fv, cu, cv\n"
        "distortion_model: radial-tangential\n"
        f"distortion_coefficients: [{k1:g}, {k2:g}, 0.0, 0.0]\n"
    )

    # --- imu0: the raw samples of log.mcap
    rows = read_topic(need["log.mcap"], "/imu")
    if not rows:
        raise ExportError(f"{need['log.mcap']}: no /imu messages")
    imu_ns = np.array([tn for tn, _ in rows], dtype=np.int64)
    imu_v = np.array(
        [
            [m["angular_velocity"][k] for k in "xyz"] + [m["linear_acceleration"][k] for k in "xyz"]
            for _, m in rows
        ],
        dtype=float,
    )
    (mav / "imu0").mkdir()
    _write_csv(
        mav / "imu0" / "data.csv",
        "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],"
        "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]",
        imu_ns,
        imu_v,
    )
    (mav / "imu0" / "sensor.yaml").write_text(
        "# General sensor definitions.\n"
        "sensor_type: imu\n"
        "comment: simulated MPU-6000 model (quadrecover); noise of the world's IMU, lever arm the stack used\n\n"
        "# Sensor extrinsics wrt. the body-frame.\n"
        + _matrix_yaml(_T(np.eye(3), imu["lever_arm_B_m"]))
        + f"rate_hz: {imu['rate_hz']:g}\n\n"
        "# inertial sensor noise model parameters (static)\n"
        f"gyroscope_noise_density: {imu['gyro_noise_density_rad_s_sqrtHz']:.6e}     # [ rad / s / sqrt(Hz) ]\n"
        f"gyroscope_random_walk: {imu['gyro_random_walk_rad_s2_sqrtHz']:.6e}       # [ rad / s^2 / sqrt(Hz) ]\n"
        f"accelerometer_noise_density: {imu['acc_noise_density_m_s2_sqrtHz']:.6e}  # [ m / s^2 / sqrt(Hz) ]\n"
        f"accelerometer_random_walk: {imu['acc_random_walk_m_s3_sqrtHz']:.6e}    # [ m / s^3 / sqrt(Hz) ]\n"
    )

    # --- ground truth: the body's pose and velocity (log.csv) and the IMU's true biases
    log = pd.read_csv(need["log.csv"])
    cols = ["x", "y", "z", "qw", "qx", "qy", "qz", "vx", "vy", "vz"]
    missing = [c for c in ["t", *cols] if c not in log]
    if missing:
        raise ExportError(f"{need['log.csv']}: no column(s) {', '.join(missing)}")
    log = log[np.all(np.isfinite(log[cols[:7]].to_numpy()), axis=1)]  # as truth.tum
    gt_ns = np.array([round(t * 1e9) for t in log["t"].tolist()], dtype=np.int64)
    bias = read_topic(need["log.mcap"], "/truth/imu_bias")
    b_ns = np.array([tn for tn, _ in bias], dtype=np.int64)
    b_v = np.array(
        [[m["gyro"][k] for k in "xyz"] + [m["acc"][k] for k in "xyz"] for _, m in bias], dtype=float
    )
    # the bias of the last IMU sample at or before each row (a slow random walk)
    j = np.clip(np.searchsorted(b_ns, gt_ns, side="right") - 1, 0, len(b_ns) - 1)
    gt = np.column_stack([log[cols].to_numpy(dtype=float), b_v[j]])
    (mav / "state_groundtruth_estimate0").mkdir()
    _write_csv(
        mav / "state_groundtruth_estimate0" / "data.csv",
        "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], "
        "v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], "
        "b_w_RS_S_x [rad s^-1], b_w_RS_S_y [rad s^-1], b_w_RS_S_z [rad s^-1], "
        "b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], b_a_RS_S_z [m s^-2]",
        gt_ns,
        gt,
    )
    (mav / "state_groundtruth_estimate0" / "sensor.yaml").write_text(
        "# General sensor definitions.\n"
        "sensor_type: visual-inertial\n"
        "comment: the simulation's truth; S is the body frame B (centre of mass), R the world frame (z up)\n\n"
        "# Sensor extrinsics wrt. the body-frame.\n" + _matrix_yaml(np.eye(4))
    )

    # --- range0: not part of EuRoC; distance along body -z, empty where no reading
    ranges = read_topic(need["log.mcap"], "/range")
    r_ns = np.array([tn for tn, _ in ranges], dtype=np.int64)
    r_v = np.array([[math.nan if m["distance"] is None else m["distance"]] for _, m in ranges], dtype=float)
    (mav / "range0").mkdir()
    _write_csv(mav / "range0" / "data.csv", "#timestamp [ns],distance [m]", r_ns, r_v.reshape(-1, 1))
    (mav / "range0" / "sensor.yaml").write_text(
        "# General sensor definitions.\n"
        "sensor_type: range\n"
        "comment: simulated TeraRanger One (quadrecover), distance along the sensor's -z (body -z)\n\n"
        "# Sensor extrinsics wrt. the body-frame.\n"
        + _matrix_yaml(_T(np.eye(3), rng["offset_B_m"]))
        + f"rate_hz: {rng['rate_hz']:g}\n"
        f"noise_std: {rng['noise_std_m']:g}  # [ m ]\n"
        f"min_range: {rng['min_range_m']:g}  # [ m ]\n"
        f"max_range: {rng['max_range_m']:g}  # [ m ]\n"
    )
    return {
        "cam0": len(frames),
        "imu0": len(imu_ns),
        "state_groundtruth_estimate0": len(gt_ns),
        "range0": len(r_ns),
    }
