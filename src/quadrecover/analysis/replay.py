"""Replay of real recorded IMU logs through the on-board estimator and launch detection.

Input: the CSV format of ``data/real/README.md`` (one row per IMU sample, columns ``t``,
``gyro_*`` rad/s, ``acc_*`` m/s² in body FLU, optional ``gt_valid``/``gt_q*`` ground truth
``q_WB``, optional ``motor_*``; ``.csv`` or ``.csv.gz``), with the optional sidecars
``<name>.events.json`` (annotated launch events) and ``<name>.meta.json`` (movement phases).
An optional column ``range`` (m along body −z, empty = no reading) feeds the height filter;
none of the shared logs has one. A PX4 ULog (``.ulg``) is read into the same ``RealLog`` by
``analysis/ulog.py`` (FRD/NED converted to FLU/z up; ``vehicle_attitude`` as the reference).

What runs, at the log's own rate and on its own time stamps, sample by sample:
- the on-board attitude estimator (22)–(26) (``AttitudeEstimator``);
- launch detection (29) as written (no compensation, no fast window) and the on-board
  detector (lever-arm compensated, with the fast window if configured), both with the given
  c_idle; a detector that fires is re-armed
  (reset) so that every instant it would have fired is listed;
- the height filter (27)–(28) where a ``range`` column exists;
- reference filters (``reference_filters``) on the same samples.

Tilt, not attitude: heading is unobservable without a magnetometer, so the error is the
angle between the estimated and the true gravity direction in body coordinates,
∠(R̂ᵀ e_z, Rᵀ e_z); it is blind to any heading offset and to the (arbitrary) yaw origin.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..messages import RangeSample
from ..onboard.estimation.attitude import AttitudeEstimator, AttitudeParams
from ..onboard.estimation.height import HeightFilter, HeightParams
from ..onboard.recovery.launch import LaunchDetector, LaunchParams, LeverArmFit, estimate_lever_arm
from ..vehicle import load_vehicle

IMU_COLUMNS = ("t", "gyro_x", "gyro_y", "gyro_z", "acc_x", "acc_y", "acc_z")
GT_Q_COLUMNS = ("gt_qw", "gt_qx", "gt_qy", "gt_qz")
MOTOR_COLUMNS = ("motor_0", "motor_1", "motor_2", "motor_3")
RANGE_COLUMN = "range"

# Segment of a log used to fit the lever arm: from this long after the annotated release to
# this long before the motors start again (the unpowered, tumbling ballistic phase).
FIT_MARGIN_AFTER_RELEASE_S = 0.01  # s: the push has ended
FIT_MARGIN_BEFORE_MOTORS_S = 0.005  # s: one sample period of slack before thrust returns


class LogFormatError(ValueError):
    """The file is not a log in the documented format; the message names the row or column."""


@dataclass
class RealLog:
    name: str
    path: Path
    t: np.ndarray  # s, (N,)
    gyro_B: np.ndarray  # rad/s, (N, 3)
    acc_B: np.ndarray  # m/s², (N, 3)
    gt_valid: np.ndarray  # bool, (N,)
    gt_q_WB: np.ndarray  # (N, 4), NaN where not valid
    motors: np.ndarray | None  # 0..1, (N, 4)
    range_m: np.ndarray | None  # m, (N,), NaN = no reading
    events: dict[str, Any] | None
    meta: dict[str, Any] | None
    n_nonfinite_imu_rows: int = 0  # rows with NaN IMU cells (only with allow_nan)

    @property
    def rate_hz(self) -> float:
        return float((len(self.t) - 1) / (self.t[-1] - self.t[0]))

    @property
    def duration_s(self) -> float:
        return float(self.t[-1] - self.t[0])


def _stem(path: Path) -> str:
    name = path.name
    for suffix in (".csv.gz", ".csv"):
        if name.endswith(suffix):
            return name[: -len(suffix)]
    return path.stem


def read_sidecars(path: Path, stem: str) -> tuple[Any, Any]:
    """(annotated events or None, movement phases) of ``<stem>.events.json`` and ``<stem>.meta.json``
    beside the log ``path``."""
    events_doc = _read_sidecar(path.with_name(stem + ".events.json"))
    meta = _read_sidecar(path.with_name(stem + ".meta.json"))
    return (events_doc.get("events") if isinstance(events_doc, dict) else None), meta


def _read_sidecar(path: Path) -> dict[str, Any] | None:
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise LogFormatError(f"{path}: not valid JSON ({exc})") from None


def _numeric_column(df, col: str, path: Path) -> np.ndarray:
    import pandas as pd

    raw = df[col]
    num = pd.to_numeric(raw, errors="coerce")
    bad = num.isna() & raw.notna()
    if bad.any():
        i = int(np.flatnonzero(bad.to_numpy())[0])
        raise LogFormatError(
            f"{path.name}: data row {i + 1} (file line {i + 2}), column '{col}': "
            f"{raw.iloc[i]!r} is not a number"
        )
    return num.to_numpy(dtype=float)


def load_log(path: str | Path, allow_nan: bool = False) -> RealLog:
    """Read and validate a log; raise ``LogFormatError`` naming the first bad row or column.

    Checked: the file exists and parses as CSV with a header, the IMU columns exist and are
    numbers, no IMU cell is empty/NaN (unless ``allow_nan``: then the rows are kept and the
    on-board code must skip them), time is finite and strictly increasing, ``gt_valid`` rows
    carry a finite unit quaternion. A ``.ulg`` file is read as a PX4 ULog (``analysis/ulog.py``).
    """
    import pandas as pd

    path = Path(path)
    if path.name.endswith(".ulg"):
        from .ulog import load_ulog

        return load_ulog(path, allow_nan=allow_nan)
    if not path.is_file():
        raise FileNotFoundError(f"no such file: {path}")
    try:
        df = pd.read_csv(path, dtype=str, keep_default_na=True)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError, OSError, EOFError) as exc:
        raise LogFormatError(f"{path.name}: cannot be read as CSV: {str(exc).strip()}") from None
    df.columns = [str(c).strip() for c in df.columns]
    missing = [c for c in IMU_COLUMNS if c not in df.columns]
    if missing:
        raise LogFormatError(
            f"{path.name}: missing column(s) {', '.join(repr(c) for c in missing)} "
            f"(need {', '.join(IMU_COLUMNS)})"
        )
    if len(df) < 2:
        raise LogFormatError(f"{path.name}: needs at least 2 data rows, has {len(df)}")
    cols = {c: _numeric_column(df, c, path) for c in IMU_COLUMNS}
    t = cols["t"]
    bad_t = ~np.isfinite(t)
    if bad_t.any():
        i = int(np.flatnonzero(bad_t)[0])
        raise LogFormatError(
            f"{path.name}: data row {i + 1} (file line {i + 2}), column 't' is empty or not finite"
        )
    dt = np.diff(t)
    if (dt <= 0).any():
        i = int(np.flatnonzero(dt <= 0)[0]) + 1
        raise LogFormatError(
            f"{path.name}: data row {i + 1} (file line {i + 2}), column 't': time {t[i]!r} is not after "
            f"the previous row's {t[i - 1]!r} (time must be strictly increasing)"
        )
    gyro = np.column_stack([cols["gyro_x"], cols["gyro_y"], cols["gyro_z"]])
    acc = np.column_stack([cols["acc_x"], cols["acc_y"], cols["acc_z"]])
    imu = np.column_stack([gyro, acc])
    bad = ~np.isfinite(imu)
    n_bad_rows = int(bad.any(axis=1).sum())
    if n_bad_rows and not allow_nan:
        i, j = (int(v) for v in np.argwhere(bad)[0])
        raise LogFormatError(
            f"{path.name}: data row {i + 1} (file line {i + 2}), column '{IMU_COLUMNS[1 + j]}' is empty or NaN "
            f"({n_bad_rows} row(s) with missing IMU values; --allow-nan feeds them to the on-board code, which skips them)"
        )

    n = len(t)
    gt_valid = np.zeros(n, dtype=bool)
    gt_q = np.full((n, 4), np.nan)
    if "gt_valid" in df.columns:
        gv = _numeric_column(df, "gt_valid", path)
        bad_gv = ~np.isin(gv, (0.0, 1.0))
        if bad_gv.any():
            i = int(np.flatnonzero(bad_gv)[0])
            raise LogFormatError(
                f"{path.name}: data row {i + 1} (file line {i + 2}), column 'gt_valid' must be 0 or 1"
            )
        gt_valid = gv == 1.0
        if gt_valid.any():
            missing_q = [c for c in GT_Q_COLUMNS if c not in df.columns]
            if missing_q:
                raise LogFormatError(
                    f"{path.name}: gt_valid is 1 on some rows but column(s) "
                    f"{', '.join(repr(c) for c in missing_q)} are missing"
                )
            q = np.column_stack([_numeric_column(df, c, path) for c in GT_Q_COLUMNS])
            qv = q[gt_valid]
            norm = np.linalg.norm(qv, axis=1)
            bad_q = ~np.isfinite(norm) | (np.abs(norm - 1.0) > 1e-3)
            if bad_q.any():
                i = int(np.flatnonzero(gt_valid)[np.flatnonzero(bad_q)[0]])
                raise LogFormatError(
                    f"{path.name}: data row {i + 1} (file line {i + 2}): gt_valid is 1 but gt_qw..gt_qz "
                    f"is not a finite unit quaternion"
                )
            gt_q[gt_valid] = qv / norm[:, None]
    motors = None
    if all(c in df.columns for c in MOTOR_COLUMNS):
        motors = np.column_stack([_numeric_column(df, c, path) for c in MOTOR_COLUMNS])
    range_m = _numeric_column(df, RANGE_COLUMN, path) if RANGE_COLUMN in df.columns else None

    stem = _stem(path)
    events, meta = read_sidecars(path, stem)
    return RealLog(
        name=stem,
        path=path,
        t=t,
        gyro_B=gyro,
        acc_B=acc,
        gt_valid=gt_valid,
        gt_q_WB=gt_q,
        motors=motors,
        range_m=range_m,
        events=events,
        meta=meta,
        n_nonfinite_imu_rows=n_bad_rows,
    )


# ---------------------------------------------------------------------------- on-board runs
def paper_attitude_params(p: AttitudeParams) -> AttitudeParams:
    """The same gains with (22)–(26) exactly as the paper writes them: no accelerometer
    low-pass, no gyro-bias estimate (at rest or in motion), no outlier gate."""
    return replace(p, acc_lowpass_hz=0.0, bias_gain=0.0, bias_gain_motion=0.0, outlier_angle=math.pi)


@dataclass
class AttitudeTrace:
    name: str
    q_WB: np.ndarray  # (N, 4)
    initialized: np.ndarray  # bool (N,)
    corrected: np.ndarray  # bool (N,): (23)–(26) applied on this sample
    stats: dict[str, int] = field(default_factory=dict)

    @property
    def t_init_index(self) -> int | None:
        idx = np.flatnonzero(self.initialized)
        return int(idx[0]) if len(idx) else None


def run_attitude(log: RealLog, params: AttitudeParams, name: str = "ours") -> AttitudeTrace:
    est = AttitudeEstimator(params)
    n = len(log.t)
    q = np.empty((n, 4))
    init = np.zeros(n, dtype=bool)
    corr = np.zeros(n, dtype=bool)
    rows = np.column_stack([log.t, log.gyro_B, log.acc_B]).tolist()
    update = est.update
    for i, (t, gx, gy, gz, ax, ay, az) in enumerate(rows):
        update(t, gx, gy, gz, ax, ay, az)
        q[i] = est.q_tuple()
        init[i] = est.initialized
        corr[i] = est.last_corrected
    s = est.get_state()
    stats = {
        "samples": s.n_samples,
        "corrections": s.n_corrections,
        "skipped_nonfinite_gyro": s.n_skipped_nonfinite_gyro,
        "skipped_nonfinite_acc": s.n_skipped_nonfinite_acc,
        "skipped_time": s.n_skipped_time,
        "gaps": s.n_gaps,
        "outliers_rejected": s.n_outliers,
        "relevelled": s.n_relevelled,
    }
    return AttitudeTrace(name, q, init, corr, stats)


@dataclass
class LaunchTrace:
    name: str
    triggers: list[float]  # s, every instant the (re-armed) detector fired
    norm: np.ndarray  # m/s², per-sample (compensated) norm the detector used, NaN if skipped
    mean: np.ndarray  # m/s², window mean, NaN while the window is not covered
    fast_mean: np.ndarray  # m/s², fast-window mean, NaN while it is off or not covered
    fast_threshold: float  # m/s², NaN while the fast window is off
    threshold: float  # m/s²
    skipped_nonfinite: int


def run_launch(log: RealLog, params: LaunchParams, name: str, inertia=None) -> LaunchTrace:
    det = LaunchDetector(params, inertia)
    n = len(log.t)
    norm = np.full(n, np.nan)
    mean = np.full(n, np.nan)
    fast_mean = np.full(n, np.nan)
    triggers: list[float] = []
    skipped = 0
    rows = np.column_stack([log.t, log.gyro_B, log.acc_B]).tolist()
    for i, (t, gx, gy, gz, ax, ay, az) in enumerate(rows):
        before = det.n_samples
        fired = det.update(t, gx, gy, gz, ax, ay, az)
        if det.n_samples == before:
            continue
        norm[i] = det.last_norm
        mean[i] = det.last_mean
        fast_mean[i] = det.last_fast_mean
        if fired:
            triggers.append(t)
            skipped += det.n_skipped_nonfinite
            det.reset()  # re-arm: list every instant it would fire
    skipped += det.n_skipped_nonfinite
    fast_thr = params.fast_threshold if params.fast_window > 0.0 else math.nan
    return LaunchTrace(name, triggers, norm, mean, fast_mean, fast_thr, params.threshold, skipped)


def run_height(
    log: RealLog, params: HeightParams, q_WB: np.ndarray, initialized: np.ndarray, g: float
) -> dict[str, Any]:
    """(27)–(28) on the ``range`` column with the on-board attitude; initialised on the first
    usable reading once the attitude estimator has found gravity."""
    hf = HeightFilter(params)
    n = len(log.t)
    z = np.full(n, np.nan)
    z_dot = np.full(n, np.nan)
    t_prev = math.nan
    for i in range(n):
        t = float(log.t[i])
        q = q_WB[i]
        if hf.initialized:
            acc_z = HeightFilter.vertical_acceleration(log.acc_B[i], q, g)
            hf.predict(acc_z, t - t_prev)
        d = float(log.range_m[i])
        if d == d:
            sample = RangeSample(t, d)
            if hf.initialized:
                hf.update_range(sample, q)
            elif initialized[i]:
                hf.initialize_from_range(sample, q)
        t_prev = t
        z[i] = hf.z
        z_dot[i] = hf.z_dot
    s = hf.get_state()
    out: dict[str, Any] = {
        "initialized_at_s": None if not math.isfinite(s.t_init) else s.t_init,
        "readings_accepted": s.n_accepted,
        "rejected_missing": s.n_rejected_missing,
        "rejected_out_of_range": s.n_rejected_range,
        "rejected_tilt": s.n_rejected_tilt,
        "rejected_outlier": s.n_rejected_outlier,
        "reinitialized": s.n_reinitialized,
        "gain_K": list(params.K),
        "_z": z,
        "_z_dot": z_dot,
    }
    return out


# ---------------------------------------------------------------------------- metrics
def gravity_in_body(q_WB: np.ndarray) -> np.ndarray:
    """R_WBᵀ e_z for each row: the world 'up' direction in body coordinates (third row of R)."""
    w, x, y, z = np.asarray(q_WB, dtype=float).T
    return np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=1)


def tilt_error_rad(q_est: np.ndarray, q_gt: np.ndarray) -> np.ndarray:
    """Angle between estimated and true gravity direction in body coordinates (heading-free)."""
    a = gravity_in_body(q_est)
    b = gravity_in_body(q_gt)
    c = np.cross(a, b)
    return np.arctan2(np.linalg.norm(c, axis=1), np.sum(a * b, axis=1))


def roll_pitch(q_WB: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Z-Y-X roll and pitch in rad (yaw-independent: both are functions of R_WBᵀ e_z). Plots only."""
    gb = gravity_in_body(q_WB)
    roll = np.arctan2(gb[:, 1], gb[:, 2])
    pitch = np.arcsin(np.clip(-gb[:, 0], -1.0, 1.0))
    return roll, pitch


def error_stats(err_rad: np.ndarray, mask: np.ndarray) -> dict[str, Any]:
    e = np.degrees(err_rad[mask])
    e = e[np.isfinite(e)]
    if len(e) == 0:
        return {"n": 0, "rmse_deg": None, "max_deg": None, "mean_deg": None, "p90_deg": None}
    return {
        "n": int(len(e)),
        "rmse_deg": float(np.sqrt(np.mean(e * e))),
        "max_deg": float(np.max(e)),
        "mean_deg": float(np.mean(e)),
        "p90_deg": float(np.percentile(e, 90)),
    }


def evaluation_windows(log: RealLog) -> dict[str, tuple[float, float] | list[tuple[float, float]]]:
    """Named time windows for tilt metrics: the whole log, plus what the sidecars define."""
    win: dict[str, Any] = {"all": [(float(log.t[0]), float(log.t[-1]))]}
    if log.meta:
        phases = (log.meta.get("conversion") or {}).get("movement_phases_s")
        if phases:
            win["movement"] = [(float(a), float(b)) for a, b in phases]
    ev = log.events or {}
    t_rel = ev.get("t_release_s")
    if t_rel is not None:
        win["after_release"] = [(float(t_rel), float(log.t[-1]))]
        t_rec = ev.get("t_recovered_s")
        if t_rec is not None:
            win["release_to_recovered"] = [(float(t_rel), float(t_rec))]
    return win


def _in_windows(t: np.ndarray, windows: list[tuple[float, float]]) -> np.ndarray:
    m = np.zeros(len(t), dtype=bool)
    for a, b in windows:
        m |= (t >= a) & (t <= b)
    return m


def launch_metrics(trace: LaunchTrace, events: dict[str, Any] | None) -> dict[str, Any]:
    trig = trace.triggers
    out: dict[str, Any] = {
        "threshold_mps2": trace.threshold,
        "first_trigger_s": trig[0] if trig else None,
        "n_triggers": len(trig),
        "skipped_nonfinite_samples": trace.skipped_nonfinite,
    }
    ev = events or {}
    t_rel = ev.get("t_release_s")
    if t_rel is None:
        out["triggers_s"] = trig[:20]
        return out
    before = [t for t in trig if t < t_rel]
    after = [t for t in trig if t >= t_rel]
    out["release_s"] = t_rel
    out["false_triggers_before_release_s"] = before
    out["n_false_triggers"] = len(before)
    out["detected_after_release_s"] = after[0] if after else None
    out["latency_after_release_ms"] = (after[0] - t_rel) * 1e3 if after else None
    for key, a, b in (
        ("triggers_during_handling", "t_handling_start_s", "t_push_start_s"),
        ("triggers_during_powered_climb", "t_motors_launch_s", "t_motor_cut_s"),
    ):
        ta, tb = ev.get(a), ev.get(b)
        if ta is not None and tb is not None:
            out[key] = [t for t in trig if ta <= t <= tb]
    return out


def fit_lever_arm_from_log(log: RealLog) -> LeverArmFit:
    """Least-squares r on the annotated ballistic phase (release → motors start) of ``log``."""
    ev = log.events or {}
    t_rel = ev.get("t_release_s")
    t_mot = ev.get("t_motors_start_after_release_s")
    if t_rel is None or t_mot is None:
        raise LogFormatError(
            f"{log.name}: fitting the lever arm needs t_release_s and t_motors_start_after_release_s "
            f"in {log.name}.events.json (the unpowered free-fall segment)"
        )
    sel = (log.t > t_rel + FIT_MARGIN_AFTER_RELEASE_S) & (log.t < t_mot - FIT_MARGIN_BEFORE_MOTORS_S)
    return estimate_lever_arm(log.t[sel], log.gyro_B[sel], log.acc_B[sel])


# ---------------------------------------------------------------------------- the replay
@dataclass
class ReplayResult:
    log: RealLog
    metrics: dict[str, Any]
    attitude: dict[str, np.ndarray]  # filter name -> q_WB (N, 4)
    ours: AttitudeTrace
    launch: dict[str, LaunchTrace]
    height: dict[str, Any] | None


def replay(
    log: RealLog,
    attitude_params: AttitudeParams,
    launch_params: LaunchParams,
    height_params: HeightParams | None = None,
    c_idle: float = 0.0,
    lever_arm: tuple[float, float, float] | None = None,
    lever_arm_source: str = "params/estimation.yaml",
    references: tuple[str, ...] = ("madgwick", "vqf"),
    extra_attitude: dict[str, AttitudeParams] | None = None,
) -> ReplayResult:
    """Run everything on one log and collect the metrics (JSON-safe dict)."""
    from . import reference_filters

    r = tuple(lever_arm) if lever_arm is not None else launch_params.lever_arm
    p29 = replace(launch_params, c_idle=c_idle, lever_arm_compensation=False, fast_window=0.0)  # as written
    probust = replace(launch_params, c_idle=c_idle, lever_arm_compensation=True, lever_arm=r)
    # the tumbling test's inertia: the project's believed vehicle (the logged one's is unknown)
    inertia = load_vehicle().inertia
    launch = {"eq29": run_launch(log, p29, "eq29"), "robust": run_launch(log, probust, "robust", inertia)}

    ours = run_attitude(log, attitude_params, "ours")
    attitude = {"ours": ours.q_WB}
    traces = {"ours": ours}
    for name, prm in (extra_attitude or {}).items():
        tr = run_attitude(log, prm, name)
        traces[name] = tr
        attitude[name] = tr.q_WB
    finite = np.isfinite(log.gyro_B).all(axis=1) & np.isfinite(log.acc_B).all(axis=1)
    for name in references:
        if name not in reference_filters.RUNNERS:
            raise ValueError(
                f"unknown reference filter {name!r} (known: {', '.join(reference_filters.RUNNERS)})"
            )
        q = np.full((len(log.t), 4), np.nan)
        q[finite] = reference_filters.RUNNERS[name](log.t[finite], log.gyro_B[finite], log.acc_B[finite])
        attitude[name] = q

    metrics: dict[str, Any] = {
        "file": str(log.path),
        "log": log.name,
        "samples": int(len(log.t)),
        "duration_s": log.duration_s,
        "imu_rate_hz": log.rate_hz,
        "nonfinite_imu_rows": log.n_nonfinite_imu_rows,
        "c_idle_mps2": c_idle,
        "t_launch_mps2": launch_params.t_launch,
        "window_s": launch_params.window,
        "fast_window_s": launch_params.fast_window,
        "fast_t_launch_mps2": launch_params.fast_t_launch,
        "lever_arm_m": list(r),
        "lever_arm_source": lever_arm_source,
        "heading": "excluded: tilt error = angle between estimated and true gravity direction in body "
        "coordinates (heading is unobservable without a magnetometer)",
        "launch": {k: launch_metrics(v, log.events) for k, v in launch.items()},
    }
    if log.meta and "ulog" in log.meta:
        metrics["ulog"] = log.meta["ulog"]  # topics used, reference attitude source
    if (
        log.events
        and log.events.get("t_release_s") is not None
        and log.events.get("t_motors_start_after_release_s")
    ):
        fit = fit_lever_arm_from_log(log)
        metrics["lever_arm_fit_this_log"] = {
            "r_m": list(fit.r_B),
            "n": fit.n,
            "rms_before_mps2": fit.rms_before,
            "rms_after_mps2": fit.rms_after,
            "singular_values": list(fit.singular_values),
        }

    att: dict[str, Any] = {}
    has_gt = bool(log.gt_valid.any())
    i0 = ours.t_init_index
    windows = evaluation_windows(log)
    for name, q in attitude.items():
        entry: dict[str, Any] = {}
        if name in traces:
            tr = traces[name]
            j = tr.t_init_index
            entry["initialized_at_s"] = float(log.t[j]) if j is not None else None
            entry["corrected_fraction"] = float(tr.corrected.mean())
            entry.update(tr.stats)
        if has_gt and i0 is not None:
            err = tilt_error_rad(q, log.gt_q_WB)
            base = log.gt_valid & (np.arange(len(log.t)) >= i0)
            entry["tilt"] = {
                w: error_stats(err, base & _in_windows(log.t, spans)) for w, spans in windows.items()
            }
        att[name] = entry
    metrics["attitude"] = att
    metrics["attitude_note"] = (
        "tilt metrics on ground-truth rows from the on-board estimator's initialisation on, the same rows "
        "for every filter; 'ours' corrects only when |w| < omega_max and ||a|-g| < acc_tolerance "
        "(corrected_fraction = share of samples where it did), otherwise it integrates the gyro"
    )
    height = None
    if log.range_m is not None and height_params is not None:
        height = run_height(log, height_params, ours.q_WB, ours.initialized, attitude_params.g)
        metrics["height"] = {k: v for k, v in height.items() if not k.startswith("_")}
    else:
        metrics["height"] = None
        metrics["height_note"] = (
            "no 'range' column (CSV) or downward distance_sensor (ULog) in this log: "
            "the height filter (27)-(28) was not run"
        )
    return ReplayResult(log, metrics, attitude, ours, launch, height)


# ---------------------------------------------------------------------------- output
EVENT_KEYS = (
    ("t_handling_start_s", "pick-up"),
    ("t_motors_launch_s", "motors launch"),
    ("t_push_start_s", "push"),
    ("t_motor_cut_s", "motor cut"),
    ("t_release_s", "release"),
    ("t_motors_start_after_release_s", "motors on"),
)


def _fmt(v: Any, spec: str = ".1f") -> str:
    if v is None:
        return "-"
    return format(v, spec)


def format_table(m: dict[str, Any]) -> str:
    lines = [
        f"replay {m['log']}: {m['samples']} samples, {m['duration_s']:.1f} s at {m['imu_rate_hz']:.1f} Hz",
        f"launch detection: window {m['window_s'] * 1e3:.0f} ms, t_launch {m['t_launch_mps2']} m/s^2, "
        f"fast window {m['fast_window_s'] * 1e3:.0f} ms (on-board detector only), {m['fast_t_launch_mps2']} m/s^2, "
        f"c_idle = {m['c_idle_mps2']} m/s^2 (used), lever arm r = "
        f"({', '.join(f'{v:+.4f}' for v in m['lever_arm_m'])}) m from {m['lever_arm_source']}",
        f"  {'detector':<28}{'first trigger':>14}{'after release':>15}{'latency':>10}{'false':>7}",
    ]
    names = {"eq29": "(29) as written", "robust": "on-board (compensated)"}
    for k, v in m["launch"].items():
        lines.append(
            f"  {names.get(k, k):<28}{_fmt(v['first_trigger_s'], '.3f') + ' s':>14}"
            f"{_fmt(v.get('detected_after_release_s'), '.3f') + ' s':>15}"
            f"{_fmt(v.get('latency_after_release_ms'), '.1f') + ' ms':>10}"
            f"{_fmt(v.get('n_false_triggers'), 'd') if 'n_false_triggers' in v else '-':>7}"
        )
        if v.get("false_triggers_before_release_s"):
            lines.append(
                "      false triggers at "
                + ", ".join(f"{t:.3f}" for t in v["false_triggers_before_release_s"][:10])
                + " s"
            )
        elif "release_s" not in v and v["n_triggers"]:
            lines.append(
                f"      {v['n_triggers']} trigger(s) (no annotated release): "
                + ", ".join(f"{t:.3f}" for t in v["triggers_s"][:8])
                + " s"
            )
    if "lever_arm_fit_this_log" in m:
        f = m["lever_arm_fit_this_log"]
        lines.append(
            f"  lever arm fitted on this log's ballistic phase: ({', '.join(f'{v:+.4f}' for v in f['r_m'])}) m, "
            f"rms {f['rms_before_mps2']:.2f} -> {f['rms_after_mps2']:.2f} m/s^2 over {f['n']} samples"
        )
    att = m["attitude"]
    wins: list[str] = []
    for entry in att.values():
        for w in entry.get("tilt", {}):
            if w not in wins:
                wins.append(w)
    if wins:
        lines.append("tilt error (deg; heading excluded), RMSE / max:")
        lines.append("  " + f"{'filter':<12}" + "".join(f"{w:>24}" for w in wins))
        for name, entry in att.items():
            cells = []
            for w in wins:
                s = entry.get("tilt", {}).get(w)
                cells.append(
                    f"{_fmt(s and s['rmse_deg'], '.2f')} / {_fmt(s and s['max_deg'], '.2f')}" if s else "-"
                )
            lines.append("  " + f"{name:<12}" + "".join(f"{c:>24}" for c in cells))
        o = att.get("ours", {})
        lines.append(
            f"  ours: initialised at {_fmt(o.get('initialized_at_s'), '.3f')} s, corrected on "
            f"{100 * o.get('corrected_fraction', 0):.1f} % of samples"
        )
        if "ulog" in m:
            lines.append("  reference: " + m["ulog"].get("reference_attitude", "-"))
    else:
        lines.append("tilt error: no ground truth in this log")
    lines.append("height filter: " + (m.get("height_note") or json.dumps(m["height"])))
    return "\n".join(lines)


def write_plots(result: ReplayResult, out_dir: Path, fmt: str = "png") -> list[Path]:
    """``<name>_attitude`` and ``<name>_launch`` figures (``fmt``: png at 200 dpi, pdf or svg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .plots import save, unwrap

    log = result.log
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    t = log.t
    ev = log.events or {}

    # attitude: roll, pitch vs ground truth, tilt error
    fig, ax = plt.subplots(3, 1, figsize=(11, 8), sharex=True, layout="constrained")
    gtm = log.gt_valid
    i0 = result.ours.t_init_index or 0
    roll_gt = np.full(len(t), np.nan)  # the truth's rows only, for the estimates to unwrap near
    if gtm.any():
        roll_gt[gtm], pitch_gt = roll_pitch(log.gt_q_WB[gtm])
        roll_gt = unwrap(roll_gt)
    for name, q in result.attitude.items():
        roll, pitch = roll_pitch(q)
        roll[:i0] = np.nan
        roll = unwrap(roll, near=roll_gt if gtm.any() else None)  # a tumble climbs past 180°, no stroke
        lw = 1.2 if name == "ours" else 0.7
        ax[0].plot(t[i0:], np.degrees(roll[i0:]), lw=lw, label=name)
        ax[1].plot(t[i0:], np.degrees(pitch[i0:]), lw=lw, label=name)
        if gtm.any():
            err = tilt_error_rad(q, log.gt_q_WB)
            sel = gtm & (np.arange(len(t)) >= i0)
            ax[2].plot(t[sel], np.degrees(err[sel]), lw=lw, label=name)
    if gtm.any():
        ax[0].plot(t[gtm], np.degrees(roll_gt[gtm]), "k.", ms=1.5, label="ground truth")
        ax[1].plot(t[gtm], np.degrees(pitch_gt), "k.", ms=1.5, label="ground truth")
    ax[0].set_ylabel("roll (deg; Z-Y-X of q_WB, unwrapped)")
    ax[1].set_ylabel("pitch (deg; Z-Y-X of q_WB)")
    ax[2].set_ylabel("tilt error ∠(ĝ_B, g_B) (deg)")
    ax[2].set_xlabel("t (s)")
    for a in ax:
        _mark_events(a, ev)
        a.grid(alpha=0.3)
    fig.legend(
        *ax[0].get_legend_handles_labels(), loc="outside lower center", ncol=8, fontsize=8, frameon=False
    )
    fig.suptitle(
        f"{log.name}: attitude estimates vs ground truth (world z up; heading excluded)", fontsize=10
    )
    paths.append(save(fig, out_dir / f"{log.name}_attitude", fmt))

    # launch: accelerometer norm, window means, thresholds, the first trigger of each detector
    t_rel = ev.get("t_release_s")
    spans = [("whole log", t[0], t[-1])]
    if t_rel is not None:
        spans.append(("release −1 s to +0.6 s", max(t[0], t_rel - 1.0), min(t[-1], t_rel + 0.6)))
    fig, axs = plt.subplots(len(spans), 1, figsize=(11, 1.5 + 3.5 * len(spans)), layout="constrained")
    axs = np.atleast_1d(axs)
    raw = np.linalg.norm(log.acc_B, axis=1)
    styles = {"eq29": ("tab:red", "-"), "robust": ("tab:blue", "--")}
    names = {"eq29": "(29) as written", "robust": "on-board"}
    rb = result.launch["robust"]
    for n, (a, (what, ta, tb)) in enumerate(zip(axs, spans)):
        sel = (t >= ta) & (t <= tb)
        a.plot(t[sel], raw[sel], color="0.6", lw=0.5, label="|a| raw")
        a.plot(t[sel], rb.norm[sel], color="tab:cyan", lw=0.5, alpha=0.7, label="|a| lever-arm compensated")
        for k, tr in result.launch.items():
            c, ls = styles.get(k, ("k", "-"))
            name = names.get(k, k)
            a.plot(t[sel], tr.mean[sel], color=c, lw=1.2, ls=ls, label=f"{name}: window mean")
            if np.isfinite(tr.fast_threshold):
                a.plot(t[sel], tr.fast_mean[sel], color=c, lw=0.9, ls=":", label=f"{name}: fast-window mean")
            # the detector is re-armed after each trigger (run_launch), so in free fall it fires
            # every window: full lines only for the first trigger and the first after release,
            # every other one a tick at the bottom
            marks = _first_triggers(tr.triggers, t_rel)
            for tt, kind in marks:
                if ta <= tt <= tb:
                    a.axvline(tt, color=c, ls=ls, lw=1.5, label=f"{name}: {kind} {tt:.3f} s")
            rest = [tt for tt in tr.triggers if ta <= tt <= tb and tt not in {m for m, _ in marks}]
            if rest:
                a.plot(
                    rest,
                    np.full(len(rest), 0.02),
                    ls="none",
                    marker="|",
                    ms=9,
                    mew=1.0,
                    color=c,
                    transform=a.get_xaxis_transform(),
                    label=f"{name}: re-armed trigger",
                )
        a.axhline(result.launch["eq29"].threshold, color="k", lw=0.8, ls=":", label="|c_idle| + t_launch")
        if np.isfinite(rb.fast_threshold):
            a.axhline(rb.fast_threshold, color="tab:blue", lw=0.8, ls=":", label="|c_idle| + fast_t_launch")
        a.set_xlim(ta, tb)
        a.set_ylim(0, min(60.0, np.nanmax(raw[sel]) * 1.05 + 1))
        _mark_events(a, ev, labels=n == len(spans) - 1)  # labels once: in the whole log they overlap
        a.set_ylabel("specific force norm, body (m/s²)")
        a.set_title(what, fontsize=9)
        a.grid(alpha=0.3)
    handles, labels = [], []
    for a in axs:  # the legend of every span's entries, each once
        for h, label in zip(*a.get_legend_handles_labels()):
            if label not in labels:
                handles.append(h)
                labels.append(label)
    fig.legend(handles, labels, loc="outside lower center", ncol=4, fontsize=7, frameon=False)
    fig.suptitle(
        f"{log.name}: launch detection (29), c_idle = {result.metrics['c_idle_mps2']} m/s²", fontsize=10
    )
    axs[-1].set_xlabel("t (s)")
    paths.append(save(fig, out_dir / f"{log.name}_launch", fmt))
    return paths


def _first_triggers(triggers: list[float], t_release: float | None) -> list[tuple[float, str]]:
    """The triggers drawn as lines: the first, and with an annotated release the first at or
    after it when the first was a false trigger before it."""
    if not triggers:
        return []
    out = [(triggers[0], "first trigger")]
    if t_release is not None and triggers[0] < t_release:
        after = [tt for tt in triggers if tt >= t_release]
        if after:
            out.append((after[0], "first after release"))
    return out


def _mark_events(ax, ev: dict[str, Any], labels: bool = False) -> None:
    """The annotated events inside the axes' x range (a label outside it widened the figure
    by a blank margin): release solid in the release colour, the others dash-dotted green."""
    from .plots import RELEASE_COLOUR

    lo, hi = ax.get_xlim()
    for key, label in EVENT_KEYS:
        v = ev.get(key)
        if v is None or not lo <= v <= hi:
            continue
        colour = RELEASE_COLOUR if key == "t_release_s" else "tab:green"
        ax.axvline(
            v, color=colour, lw=1.0 if key == "t_release_s" else 0.8, ls="-" if key == "t_release_s" else "-."
        )
        if labels:
            ax.text(
                v,
                0.97,
                label,
                transform=ax.get_xaxis_transform(),
                rotation=90,
                va="top",
                ha="right",
                fontsize=7,
                color=colour,
                clip_on=True,
            )


def write_outputs(result: ReplayResult, out_dir: Path, plots: bool = True) -> dict[str, Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    paths: dict[str, Path] = {}
    mpath = out_dir / f"{result.log.name}_metrics.json"
    mpath.write_text(json.dumps(result.metrics, indent=1))
    paths["metrics"] = mpath
    if plots:
        for p in write_plots(result, out_dir):
            paths[p.stem.rsplit("_", 1)[-1]] = p
    return paths
