"""PX4 ULog (``.ulg``) files read into the same in-memory log as the CSV replay (``RealLog``).

Read with ``pyulog``. Topics used (first instance of each unless said otherwise):
- ``sensor_combined`` (required): ``timestamp`` µs (the gyro sample's time; it is the row time),
  ``gyro_rad[3]`` rad/s, ``accelerometer_m_s2[3]`` m/s², ``accelerometer_timestamp_relative``
  (PX4 writes INT32_MAX when no accelerometer sample came with the gyro sample: those
  accelerometer cells are NaN, handled like empty CSV cells).
- ``vehicle_attitude`` (optional): ``q[4]`` (w, x, y, z) NED-from-FRD, the reference attitude,
  placed on the IMU row nearest its ``timestamp_sample`` (``timestamp`` in older logs) if within
  half an IMU period. It is PX4's own estimate (EKF2), not motion capture.
- ``distance_sensor`` (optional): ``current_distance`` m of the first instance facing down
  (``orientation`` 25), readings with ``signal_quality`` 0 (PX4: invalid) dropped; each reading
  goes to the first IMU row at or after its time stamp (it is available from then on).
- ``vehicle_angular_velocity`` is not used: it is low-passed and EKF-bias-corrected, which would
  hide what the on-board estimator has to cope with, and it runs on its own time stamps.

Frames: PX4 body FRD and world NED become the project's body FLU and world NWU (z up):
a rotation by π about x on both sides, so a vector (x, y, z) becomes (x, −y, −z) and
q_NED_FRD = (w, x, y, z) becomes q_WB = (w, x, −y, −z). A level vehicle at rest reads
accelerometer (0, 0, −9.81) in FRD and (0, 0, +9.81) here; heading ψ (clockwise from north)
becomes yaw −ψ about up.

Time: t = (timestamp − first timestamp) / 10⁶ s. As for the CSV, time must increase strictly
(otherwise an error names the sample); gaps are passed on and the estimators count them.
"""

from __future__ import annotations

import contextlib
import io
import struct
from pathlib import Path
from typing import Any

import numpy as np

from .replay import LogFormatError, RealLog, read_sidecars

IMU_TOPIC = "sensor_combined"
ATTITUDE_TOPIC = "vehicle_attitude"
RANGE_TOPIC = "distance_sensor"
TOPICS = (IMU_TOPIC, ATTITUDE_TOPIC, RANGE_TOPIC)
RELATIVE_TIMESTAMP_INVALID = 0x7FFFFFFF  # PX4 sensor_combined: no accelerometer sample
ROTATION_DOWNWARD_FACING = 25  # PX4 distance_sensor orientation
FLU_FROM_FRD = np.array([1.0, -1.0, -1.0])  # also NWU from NED


def _field(path: Path, ds, name: str) -> np.ndarray:
    if name not in ds.data:
        raise LogFormatError(f"{path.name}: topic '{ds.name}' has no field '{name}'")
    return ds.data[name]


def _vec3(path: Path, ds, name: str) -> np.ndarray:
    return np.column_stack([_field(path, ds, f"{name}[{i}]").astype(float) for i in range(3)])


def _first(datasets: list, name: str):
    found = [d for d in datasets if d.name == name]
    return min(found, key=lambda d: d.multi_id) if found else None


def _read(path: Path):
    from pyulog import ULog
    from pyulog.exceptions import ULogException

    # pyulog prints its warnings (corrupt messages) to stdout, which would mix with --json
    with contextlib.redirect_stdout(io.StringIO()):
        try:
            return ULog(str(path), message_name_filter_list=list(TOPICS))
        except (ULogException, struct.error, ValueError, KeyError, IndexError, UnicodeDecodeError) as exc:
            raise LogFormatError(f"{path.name}: cannot be read as ULog: {str(exc).strip()}") from None
        except OSError as exc:
            raise LogFormatError(f"{path.name}: cannot be read: {exc.strerror or exc}") from None


def load_ulog(path: str | Path, allow_nan: bool = False) -> RealLog:
    """Read a PX4 ULog into a ``RealLog`` (body FLU, world NWU, t in s from the first IMU sample);
    raise ``LogFormatError`` naming the file, topic and field or sample."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no such file: {path}")
    ulog = _read(path)
    imu = _first(ulog.data_list, IMU_TOPIC)
    if imu is None:
        raise LogFormatError(
            f"{path.name}: no '{IMU_TOPIC}' topic (it carries the gyro and accelerometer; "
            f"the replay needs it)"
        )
    ts = _field(path, imu, "timestamp")
    if len(ts) < 2:
        raise LogFormatError(f"{path.name}: topic '{IMU_TOPIC}' needs at least 2 samples, has {len(ts)}")
    dts = np.diff(ts.astype(float))  # not in uint64: a step back would wrap around
    if (dts <= 0).any():
        i = int(np.flatnonzero(dts <= 0)[0]) + 1
        raise LogFormatError(
            f"{path.name}: topic '{IMU_TOPIC}' sample {i} (from 0): timestamp {ts[i]} us is not after "
            f"the previous sample's {ts[i - 1]} us (time must be strictly increasing)"
        )
    t = (ts - ts[0]) / 1e6  # exact integer µs, then one rounding (as a CSV parser's)
    t0_us = float(ts[0])
    gyro = _vec3(path, imu, "gyro_rad") * FLU_FROM_FRD
    acc = _vec3(path, imu, "accelerometer_m_s2") * FLU_FROM_FRD
    rel = _field(path, imu, "accelerometer_timestamp_relative")
    acc[rel == RELATIVE_TIMESTAMP_INVALID] = np.nan
    bad = ~np.isfinite(np.column_stack([gyro, acc]))
    n_bad_rows = int(bad.any(axis=1).sum())
    if n_bad_rows and not allow_nan:
        i, j = (int(v) for v in np.argwhere(bad)[0])
        field = ("gyro_rad", "accelerometer_m_s2")[j // 3] + f"[{j % 3}]"
        raise LogFormatError(
            f"{path.name}: topic '{IMU_TOPIC}' sample {i} (from 0), field '{field}' is NaN or has no accelerometer "
            f"sample ({n_bad_rows} sample(s) with missing IMU values; --allow-nan feeds them to the on-board "
            f"code, which skips them)"
        )

    n = len(t)
    info: dict[str, Any] = {
        "imu": f"{IMU_TOPIC} instance {imu.multi_id}",
        "first_timestamp_us": int(ts[0]),
        "dropouts": len(ulog.dropouts),
        "file_corruption": bool(ulog.file_corruption),
    }
    gt_valid = np.zeros(n, dtype=bool)
    gt_q = np.full((n, 4), np.nan)
    att = _first(ulog.data_list, ATTITUDE_TOPIC)
    if att is not None:
        t_att_us = _field(path, att, "timestamp_sample" if "timestamp_sample" in att.data else "timestamp")
        q = np.column_stack([_field(path, att, f"q[{i}]").astype(float) for i in range(4)])
        q[:, 1:] *= FLU_FROM_FRD
        norm = np.linalg.norm(q, axis=1)
        ok = np.isfinite(norm) & (np.abs(norm - 1.0) < 1e-3)  # PX4 logs NaN before the EKF aligns
        t_att = (t_att_us.astype(float) - t0_us) / 1e6
        row = np.clip(np.searchsorted(t, t_att), 1, n - 1)
        row = np.where(np.abs(t[row - 1] - t_att) <= np.abs(t[row] - t_att), row - 1, row)
        dist = np.abs(t[row] - t_att)
        ok &= dist <= 0.5 * np.median(np.diff(t))
        # several on one row: the nearest one
        idx = np.flatnonzero(ok)
        idx = idx[np.lexsort((dist[idx], row[idx]))]
        idx = idx[np.unique(row[idx], return_index=True)[1]]
        gt_q[row[idx]] = q[idx] / norm[idx, None]
        gt_valid[row[idx]] = True
        info["reference_attitude"] = (
            f"{ATTITUDE_TOPIC} instance {att.multi_id} (PX4's own estimate, not motion capture): "
            f"{int(gt_valid.sum())} of {len(q)} samples on IMU rows"
        )
    range_m = None
    rng = [d for d in ulog.data_list if d.name == RANGE_TOPIC]
    down = [d for d in sorted(rng, key=lambda d: d.multi_id) if "orientation" in d.data]
    down = [d for d in down if (d.data["orientation"] == ROTATION_DOWNWARD_FACING).any()]
    if down:
        ds = down[0]
        keep = ds.data["orientation"] == ROTATION_DOWNWARD_FACING
        if "signal_quality" in ds.data:
            keep &= ds.data["signal_quality"] != 0
        t_r = (_field(path, ds, "timestamp")[keep].astype(float) - t0_us) / 1e6
        d = _field(path, ds, "current_distance")[keep].astype(float)
        row = np.searchsorted(t, t_r, side="left")
        idx = np.flatnonzero(row < n)[::-1]
        idx = idx[np.unique(row[idx], return_index=True)[1]]  # several on one row: the latest one
        range_m = np.full(n, np.nan)
        range_m[row[idx]] = d[idx]
        info["range"] = (
            f"{RANGE_TOPIC} instance {ds.multi_id} (downward): {int(np.isfinite(range_m).sum())} readings"
        )

    stem = path.name[: -len(".ulg")] if path.name.endswith(".ulg") else path.stem
    events, meta = read_sidecars(path, stem)
    meta = {**(meta if isinstance(meta, dict) else {}), "ulog": info}
    return RealLog(
        name=stem,
        path=path,
        t=t,
        gyro_B=gyro,
        acc_B=acc,
        gt_valid=gt_valid,
        gt_q_WB=gt_q,
        motors=None,
        range_m=range_m,
        events=events,
        meta=meta,
        n_nonfinite_imu_rows=n_bad_rows,
    )
