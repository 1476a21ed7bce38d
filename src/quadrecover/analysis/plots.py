"""Plots of one throw, in the layout of the paper's Fig. 6–8.

Each figure draws the on-board estimates from the time they are used for feedback, the
simulated ground truth, and vertical dashed lines at the start of each recovery stage
with its number (as the paper does). Inputs are the ``ThrowResult.log`` frame written by
``sim.run_throw(record=True)``: truth columns ``x y z vx vy vz roll pitch yaw`` and the
stack's telemetry as ``est_*`` columns. Times are shown relative to release.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from ..geometry import q_from_axis_angle, q_mul, roll_pitch_yaw  # noqa: E402

STAGE_COLOURS = {1: "tab:red", 2: "tab:orange", 3: "tab:olive", 4: "tab:green", 5: "tab:blue"}


def align_vision_to_truth(log: pd.DataFrame) -> pd.DataFrame:
    """The fused estimate expressed in the truth's frame, aligned by a single data point.

    The EKF's world frame has an arbitrary heading and horizontal origin (pinned to the VO
    frame at initialisation); the paper aligns its on-board estimates to OptiTrack "by a
    single data point each" (Sec. IV-B). Here, per vision session (a run of rows with a
    vision estimate; a re-initialisation starts a new frame and a new session): at its first
    sample in stage 4 or 5 a yaw rotation and a horizontal shift map the estimate onto the
    truth, and are applied to the whole session (position, velocity, and the attitude used in
    stages 4–5). Height is not shifted: both frames put the ground at z = 0. Returns a copy.
    """
    out = log.copy()
    need = ["est_stage", "est_vis_p_x", "est_vis_v_x", "est_q_w"]
    if not all(c in log for c in need):
        return out
    stage = log["est_stage"].to_numpy()
    has = np.isfinite(log["est_vis_p_x"].to_numpy())
    q_est = log[["est_q_w", "est_q_x", "est_q_y", "est_q_z"]].to_numpy(dtype=float)
    q_true = log[["qw", "qx", "qy", "qz"]].to_numpy(dtype=float)
    p_cols = [f"est_vis_p_{a}" for a in "xyz"]
    v_cols = [f"est_vis_v_{a}" for a in "xyz"]
    p_est = log[p_cols].to_numpy(dtype=float)
    v_est = log[v_cols].to_numpy(dtype=float)
    p_al, v_al, q_al = p_est.copy(), v_est.copy(), q_est.copy()
    p_true = log[["x", "y"]].to_numpy(dtype=float)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], has.astype(np.int8), [0]])))
    for a, b in zip(edges[::2], edges[1::2]):  # sessions: rows a..b-1
        rows = np.arange(a, b)
        locked = rows[stage[rows] >= 4]
        if locked.size == 0:
            continue
        i = locked[0]
        dpsi = roll_pitch_yaw(q_true[i])[2] - roll_pitch_yaw(q_est[i] / np.linalg.norm(q_est[i]))[2]
        c, s_ = np.cos(dpsi), np.sin(dpsi)
        R = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
        p_al[rows] = p_est[rows] @ R.T
        v_al[rows] = v_est[rows] @ R.T
        p_al[rows, :2] += p_true[i] - p_al[i, :2]
        q_yaw = q_from_axis_angle([0.0, 0.0, 1.0], dpsi)
        for j in locked:
            q_al[j] = q_mul(q_yaw, q_est[j])
    out[p_cols] = p_al
    out[v_cols] = v_al
    out[["est_q_w", "est_q_x", "est_q_y", "est_q_z"]] = q_al
    return out


def _stage_lines(ax, stages, t0: float) -> None:
    """Dashed lines at stage starts: ``stages`` lists every entry (t, stage) (``sim.stage_entries``),
    so that a fall-back and re-initialisation shows too."""
    for ts, k in stages:
        if 1 <= k <= 5:
            ax.axvline(ts - t0, color="0.3", ls="--", lw=0.8)
            ax.text(
                ts - t0, 1.0, f" {k}", transform=ax.get_xaxis_transform(), va="top", ha="left", fontsize=8
            )


def _masked(log: pd.DataFrame, col: str, min_stage: int = 1) -> np.ndarray:
    """An estimate column, NaN where it is not used for feedback yet (stage below min_stage)."""
    v = log[col].to_numpy(dtype=float).copy()
    if "est_stage" in log:
        v[log["est_stage"].to_numpy() < min_stage] = np.nan
    return v


def fig_height(log: pd.DataFrame, stages, t_release: float, path: Path) -> Path:
    """Fig. 6 (height) with the vertical velocity of Fig. 7: range/IMU estimate and fused estimate vs truth."""
    t = log["t"].to_numpy() - t_release
    fig, (a1, a2) = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
    a1.plot(t, log["z"], "k", lw=1.2, label="ground truth")
    if "est_z_hat" in log:
        a1.plot(t, _masked(log, "est_z_hat", 2), "tab:red", lw=1, label="range / IMU")
    if "est_vis_p_z" in log:
        a1.plot(t, _masked(log, "est_vis_p_z", 4), "tab:blue", lw=1, label="vision + IMU (EKF)")
    if "est_z_ref" in log:
        a1.plot(t, _masked(log, "est_z_ref", 3), color="0.5", ls=":", lw=1, label="reference")
    a1.set_ylabel("height z [m]")
    a1.legend(loc="best", fontsize=8)
    a2.plot(t, log["vz"], "k", lw=1.2, label="ground truth")
    if "est_zdot_hat" in log:
        a2.plot(t, _masked(log, "est_zdot_hat", 2), "tab:red", lw=1, label="range / IMU")
    if "est_vis_v_z" in log:
        a2.plot(t, _masked(log, "est_vis_v_z", 4), "tab:blue", lw=1, label="vision + IMU (EKF)")
    a2.set_ylabel("vertical velocity ż [m/s]")
    a2.set_xlabel("time since release [s]")
    a2.legend(loc="best", fontsize=8)
    for a in (a1, a2):
        _stage_lines(a, stages, t_release)
        a.grid(alpha=0.3)
    fig.suptitle("Height and vertical velocity (cf. paper Fig. 6)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _est_rpy(log: pd.DataFrame, prefix: str) -> np.ndarray:
    cols = [f"{prefix}_w", f"{prefix}_x", f"{prefix}_y", f"{prefix}_z"]
    q = log[cols].to_numpy(dtype=float)
    out = np.full((len(q), 3), np.nan)
    for i, qi in enumerate(q):
        if np.all(np.isfinite(qi)) and np.linalg.norm(qi) > 0.5:
            out[i] = roll_pitch_yaw(qi / np.linalg.norm(qi))
    return out


def fig_attitude(log: pd.DataFrame, stages, t_release: float, path: Path) -> Path:
    """Fig. 8: roll and pitch from the IMU attitude estimator (and the EKF) vs truth."""
    t = log["t"].to_numpy() - t_release
    rpy_imu = _est_rpy(log, "est_q_imu")
    stage = log["est_stage"].to_numpy() if "est_stage" in log else np.ones(len(t))
    rpy_imu[stage < 1] = np.nan
    rpy_vio = None
    if (stage >= 4).any():  # in stages 4-5 the controllers' attitude is the fused estimate
        rpy_vio = _est_rpy(log, "est_q")
        rpy_vio[stage < 4] = np.nan
    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
    for i, (ax, name, col) in enumerate(zip(axes, ("roll", "pitch"), ("roll", "pitch"))):
        ax.plot(t, np.degrees(log[col]), "k", lw=1.2, label="ground truth")
        ax.plot(t, np.degrees(rpy_imu[:, i]), "tab:red", lw=1, label="IMU attitude estimator")
        if rpy_vio is not None:
            ax.plot(t, np.degrees(rpy_vio[:, i]), "tab:blue", lw=1, label="vision + IMU (EKF)")
        ax.set_ylabel(f"{name} [deg]")
        _stage_lines(ax, stages, t_release)
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("time since release [s]")
    fig.suptitle("Roll and pitch (cf. paper Fig. 8)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def fig_velocity(log: pd.DataFrame, stages, t_release: float, path: Path) -> Path:
    """Fig. 7: velocity estimates from the vision pipeline (and range/IMU in z) vs truth."""
    t = log["t"].to_numpy() - t_release
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(8, 7))
    for ax, axis in zip(axes, "xyz"):
        ax.plot(t, log[f"v{axis}"], "k", lw=1.2, label="ground truth")
        if f"est_vis_v_{axis}" in log:
            ax.plot(t, _masked(log, f"est_vis_v_{axis}", 4), "tab:blue", lw=1, label="vision + IMU (EKF)")
        if axis == "z" and "est_zdot_hat" in log:
            ax.plot(t, _masked(log, "est_zdot_hat", 2), "tab:red", lw=1, label="range / IMU")
        ax.set_ylabel(f"v_{axis} [m/s]")
        _stage_lines(ax, stages, t_release)
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("time since release [s]")
    fig.suptitle("Velocity (cf. paper Fig. 7)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def fig_position(log: pd.DataFrame, stages, t_release: float, path: Path, patches=()) -> Path:
    """Position estimate (EKF, in the world frame it is aligned to) vs truth, and the top view
    of the path; ``patches``: textureless ground polygons (world x, y corners) to draw there."""
    t = log["t"].to_numpy() - t_release
    free = t >= 0
    fig = plt.figure(figsize=(11, 6))
    gs = fig.add_gridspec(3, 2, width_ratios=[1.6, 1])
    for i, axis in enumerate("xyz"):
        ax = fig.add_subplot(gs[i, 0])
        ax.plot(t, log[axis], "k", lw=1.2, label="ground truth")
        if f"est_vis_p_{axis}" in log:
            ax.plot(t, _masked(log, f"est_vis_p_{axis}", 4), "tab:blue", lw=1, label="vision + IMU (EKF)")
        ax.set_ylabel(f"{axis} [m]")
        _stage_lines(ax, stages, t_release)
        ax.grid(alpha=0.3)
        if i == 0:
            ax.legend(loc="best", fontsize=8)
        if i == 2:
            ax.set_xlabel("time since release [s]")
    top = fig.add_subplot(gs[:, 1])
    for i, poly in enumerate(patches):
        xy = np.asarray(poly, float)
        top.fill(xy[:, 0], xy[:, 1], color="0.8", ec="0.5", label="textureless patch" if i == 0 else None)
    top.plot(log["x"][free], log["y"][free], "k", lw=1.2, label="true path after release")
    top.plot(log["x"][free].iloc[:1], log["y"][free].iloc[:1], "go", label="release")
    if "est_stage" in log:
        stage = log["est_stage"].to_numpy()
        for k in (3, 4, 5):
            idx = np.flatnonzero(stage >= k)
            if idx.size:
                j = idx[0]
                top.plot(
                    log["x"].iloc[j], log["y"].iloc[j], "o", color=STAGE_COLOURS[k], label=f"stage {k} starts"
                )
    top.set_aspect("equal", adjustable="datalim")
    top.set_xlabel("x [m]")
    top.set_ylabel("y [m]")
    top.set_title("top view")
    top.grid(alpha=0.3)
    top.legend(loc="best", fontsize=8)
    fig.suptitle("Position")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def fig_throw_overview(log: pd.DataFrame, stages, t_release: float, path: Path) -> Path:
    """Tilt, body rate and rotor thrusts over the whole run, hand phase included."""
    t = log["t"].to_numpy() - t_release
    tilt = np.degrees(np.arccos(np.clip(1 - 2 * (log["qx"] ** 2 + log["qy"] ** 2), -1, 1)))
    rate = np.sqrt(log["p"] ** 2 + log["q"] ** 2 + log["r"] ** 2)
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(8, 7))
    axes[0].plot(t, tilt, "k")
    axes[0].set_ylabel("true tilt [deg]")
    axes[1].plot(t, np.degrees(rate), "k")
    axes[1].set_ylabel("|ω| [deg/s]")
    for i in range(4):
        axes[2].plot(t, log[f"f{i + 1}"], lw=0.8, label=f"f{i + 1}")
    axes[2].set_ylabel("rotor thrust [N]")
    axes[2].legend(loc="best", fontsize=8, ncol=4)
    axes[2].set_xlabel("time since release [s] (negative: in the hand)")
    for a in axes:
        _stage_lines(a, stages, t_release)
        a.axvline(0.0, color="g", lw=0.8)
        a.grid(alpha=0.3)
    fig.suptitle("Throw overview")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_tum(path: Path, t: np.ndarray, p: np.ndarray, q_wxyz: np.ndarray) -> Path:
    """TUM trajectory file (``t tx ty tz qx qy qz qw``), readable by evo. Rows with NaN are left out."""
    ok = np.all(np.isfinite(p), axis=1) & np.all(np.isfinite(q_wxyz), axis=1)
    with open(path, "w") as f:
        f.write("# timestamp tx ty tz qx qy qz qw\n")
        for ti, pi, qi in zip(t[ok], p[ok], q_wxyz[ok]):
            f.write(
                f"{ti:.6f} {pi[0]:.6f} {pi[1]:.6f} {pi[2]:.6f} {qi[1]:.9f} {qi[2]:.9f} {qi[3]:.9f} {qi[0]:.9f}\n"
            )
    return path
