"""Plots of one throw, in the layout of the paper's Fig. 6–8.

Each figure has two columns: the whole run (hand phase included) and the recovery window,
−0.2 to 4 s after release, with the recovery stages shaded as bands. Both draw the on-board
estimates from the time they are used for feedback, the simulated ground truth, a solid line
at release, a dashed line at each stage entry (re-entries after a fall-back too) and a line
at each ground contact. The title names the throw (``Stamp``). Inputs are the
``ThrowResult.log`` frame written by ``sim.run_throw(record=True)``: truth columns
``x y z vx vy vz qw qx qy qz p q r f1..f4 contact`` and the stack's telemetry as ``est_*``
columns. Frames as in docs/OUTPUTS.md: world W z up, body B (x forward, z along the thrust).
Times are shown relative to release.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

from ..geometry import q_from_axis_angle, q_mul, roll_pitch_yaw  # noqa: E402

FORMATS = ("png", "pdf", "svg")
DPI = 200
# s after release: stages 1-3 take well under 1 s, the paper locks its position 2-3 s after
# release; the 0.2 s before show the end of the push
WINDOW = (-0.2, 4.0)
# markers in colours no data line uses (truth black, range/IMU red, EKF blue, reference grey)
RELEASE_COLOUR = "tab:purple"
CONTACT_COLOUR = "tab:brown"
STAGE_COLOURS = {1: "tab:orange", 2: "goldenrod", 3: "tab:olive", 4: "tab:green", 5: "tab:cyan"}
TRUTH = {"color": "k", "lw": 1.2, "label": "ground truth"}
RANGE_IMU = {"color": "tab:red", "lw": 1.0, "label": "range / IMU (27)–(28)"}
IMU_ATT = {"color": "tab:red", "lw": 1.0, "label": "IMU attitude estimator (22)–(26)"}
EKF = {"color": "tab:blue", "lw": 1.0, "label": "vision + IMU (EKF), aligned to world"}
# not the default colour cycle: its orange and green are stage colours
ROTOR_COLOURS = ("k", "tab:blue", "tab:red", "tab:gray")
REFERENCE = {"color": "0.5", "ls": ":", "lw": 1.0, "label": "reference"}


@dataclass(frozen=True)
class Stamp:
    """What the title of every figure of a throw names: which throw it is and how it ended."""

    envelope: str
    index: int
    seed: int  # the throw's world seed (run_throw's ``seed``: from master seed and index)
    outcome: str
    master_seed: int | None = None  # None: re-flown from a campaign (``source``)
    failure_class: str = ""
    vo: str = ""
    source: str = ""

    def text(self) -> str:
        parts = [f"{self.envelope} throw #{self.index}"]
        if self.source:
            parts.append(self.source)
        if self.master_seed is not None:
            parts.append(f"master seed {self.master_seed}")
        parts.append(f"seed {self.seed}")
        if self.vo:
            parts.append(f"vo {self.vo}")
        outcome = self.outcome + (f" ({self.failure_class})" if self.failure_class else "")
        return " · ".join(parts) + f" — {outcome}"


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


# ---------------------------------------------------------------------------- angles
def _rotations(q_wxyz: np.ndarray) -> tuple[Rotation | None, np.ndarray]:
    """scipy rotations of the usable rows of (N, 4) Hamilton [w, x, y, z] quaternions (finite,
    norm > 0.5: an estimator not yet initialised logs NaN or zeros), and that row mask."""
    q = np.asarray(q_wxyz, dtype=float)
    n = np.linalg.norm(q, axis=1)
    ok = np.isfinite(n) & (n > 0.5)
    if not ok.any():
        return None, ok
    return Rotation.from_quat(q[ok][:, [1, 2, 3, 0]]), ok  # scipy is scalar-last


def euler_zyx(q_wxyz: np.ndarray) -> np.ndarray:
    """(N, 3) roll, pitch, yaw in rad, the Z-Y-X Euler angles of q_WB (``geometry.roll_pitch_yaw``
    vectorised); NaN rows where the quaternion is unusable."""
    out = np.full((len(q_wxyz), 3), np.nan)
    rot, ok = _rotations(q_wxyz)
    if rot is not None:
        with warnings.catch_warnings():  # at pitch ±90° scipy warns and sets roll 0: still a valid triple
            warnings.simplefilter("ignore", UserWarning)
            out[ok] = rot.as_euler("ZYX")[:, ::-1]
    return out


def tilt(q_wxyz: np.ndarray) -> np.ndarray:
    """Angle between body z (the thrust axis) and world z, rad: no wrap, no gimbal lock."""
    out = np.full(len(q_wxyz), np.nan)
    rot, ok = _rotations(q_wxyz)
    if rot is not None:
        out[ok] = np.arccos(np.clip(rot.as_matrix()[:, 2, 2], -1.0, 1.0))
    return out


def unwrap(a: np.ndarray, near: np.ndarray | None = None) -> np.ndarray:
    """``np.unwrap`` over the finite samples (NaN gaps kept; np.unwrap alone would carry a NaN
    to every later sample); with ``near``, shifted by whole turns to start next to ``near``
    there, so that an estimate unwrapped on its own stays on the truth's branch."""
    out = np.asarray(a, dtype=float).copy()
    ok = np.isfinite(out)
    if not ok.any():
        return out
    out[ok] = np.unwrap(out[ok])
    if near is not None:
        both = np.flatnonzero(ok & np.isfinite(near))
        if both.size:
            i = both[0]
            out += 2 * np.pi * np.round((near[i] - out[i]) / (2 * np.pi))
    return out


# ---------------------------------------------------------------------------- layout
def _masked(log: pd.DataFrame, col: str, min_stage: int = 1) -> np.ndarray:
    """An estimate column, NaN where it is not used for feedback yet (stage below min_stage)."""
    v = log[col].to_numpy(dtype=float).copy()
    if "est_stage" in log:
        v[log["est_stage"].to_numpy() < min_stage] = np.nan
    return v


def contact_onsets(log: pd.DataFrame, touchdowns=()) -> np.ndarray:
    """Times (s, log clock) at which a ground contact starts: rising edges of the ``contact``
    column, and ``touchdowns`` (e.g. the judgement's first touch, ``t_ground_contact``): a
    touch-down that lifts off within one physics step falls between two 500 Hz rows and is
    not in the column. A touch-down within 10 ms of a logged edge is the same contact."""
    t = log["t"].to_numpy()
    logged = np.array([])
    if "contact" in log:
        c = log["contact"].to_numpy() > 0.5
        logged = t[np.flatnonzero(np.diff(c.astype(np.int8), prepend=0) == 1)]
    extra = [float(tc) for tc in touchdowns if np.isfinite(tc) and not (np.abs(logged - tc) < 0.01).any()]
    return np.sort(np.concatenate([logged, extra]))


class _Panels:
    """One figure of ``rows`` quantities, each drawn twice: whole run (left column) and the
    recovery window (right column), with the same markers on both."""

    def __init__(
        self, log, stages, t_release, rows: int, title: str, stamp, touchdowns=(), extra_cols: int = 0
    ):
        self.t = log["t"].to_numpy() - t_release
        self.stages = [(ts - t_release, k) for ts, k in stages]
        self.contacts = contact_onsets(log, touchdowns) - t_release
        self.in_win = (self.t >= WINDOW[0] - 0.05) & (self.t <= WINDOW[1] + 0.05)
        widths = [1.0, 1.0] + [0.9] * extra_cols
        self.fig = plt.figure(figsize=(6.2 * (2 + 0.9 * extra_cols), 1.5 + 2.3 * rows), layout="constrained")
        self.gs = self.fig.add_gridspec(rows, 2 + extra_cols, width_ratios=widths)
        self.axes = np.empty((rows, 2), dtype=object)
        for i in range(rows):
            for j in range(2):
                share = self.axes[0, j] if i else None
                self.axes[i, j] = self.fig.add_subplot(self.gs[i, j], sharex=share)
        self.axes[0, 0].set_title("whole run (negative times: in the hand)", fontsize=10)
        self.axes[0, 1].set_title(
            f"recovery window ({WINDOW[0]:g} to {WINDOW[1]:g} s after release)", fontsize=10
        )
        self.fig.suptitle(title + ("\n" + stamp.text() if stamp is not None else ""), fontsize=11)

    def line(self, i: int, y, style: dict) -> None:
        """Draw ``y`` in row ``i`` of both columns, only where it has finite data: a legend entry
        is then never a line without data (``--vo none`` has no EKF estimate)."""
        y = np.asarray(y, dtype=float)
        for j, sel in ((0, slice(None)), (1, self.in_win)):
            if np.isfinite(y[sel]).any():
                self.axes[i, j].plot(self.t[sel], y[sel], **style)

    def finish(self, ylabels: list[str]) -> plt.Figure:
        for i, label in enumerate(ylabels):
            for j in range(2):
                ax = self.axes[i, j]
                _mark(ax, self.stages, self.contacts, self.t[-1] if j == 1 else None)
                ax.grid(alpha=0.3)
                if j == 0:
                    ax.set_ylabel(label)
            if i < len(ylabels) - 1:
                for ax in self.axes[i]:
                    ax.tick_params(labelbottom=False)
        self.axes[0, 1].set_xlim(*WINDOW)
        for ax in self.axes[-1]:
            ax.set_xlabel("time since release [s]")
        _legend(self.fig, self.axes.ravel(), self.stages, self.contacts)
        return self.fig


def _mark(ax, stages, contacts, t_end: float | None) -> None:
    """Release (solid), stage entries (dashed, numbered; with ``t_end``, each shaded until the
    next entry or ``t_end``) and ground contacts, in the marker colours. Times relative to release."""
    ax.axvline(0.0, color=RELEASE_COLOUR, lw=1.3)
    ends = [ts for ts, _ in stages[1:]] + [t_end]
    for (ts, k), te in zip(stages, ends):
        if not 1 <= k <= 5:
            continue
        colour = STAGE_COLOURS[k]
        ax.axvline(ts, color=colour, ls="--", lw=0.9)
        ax.text(
            ts,
            1.0,
            f" {k}",
            transform=ax.get_xaxis_transform(),
            va="top",
            ha="left",
            fontsize=7,
            color=colour,
            clip_on=True,
        )
        if t_end is not None:
            ax.axvspan(ts, te, color=colour, alpha=0.12, lw=0)
    for tc in contacts:
        ax.axvline(tc, color=CONTACT_COLOUR, lw=1.6, ls="-.")


def _legend(fig, axes, stages, contacts) -> None:
    """One legend below the figure: each data line once (``_Panels.line`` draws only lines with
    finite data), then the markers that appear (no entry for a stage the stack never entered,
    nor for ground contact in a run without one). One legend, not one per axes: placing a
    legend "best" over 5000-sample lines took most of the drawing time."""
    handles, seen = [], set()
    for ax in axes:
        for h, label in zip(*ax.get_legend_handles_labels()):
            if label not in seen:
                seen.add(label)
                handles.append(h)
    handles.append(Line2D([], [], color=RELEASE_COLOUR, lw=1.3, label="release"))
    for k in sorted({k for _, k in stages if 1 <= k <= 5}):
        handles.append(
            Patch(
                facecolor=STAGE_COLOURS[k],
                alpha=0.35,
                edgecolor=STAGE_COLOURS[k],
                ls="--",
                label=f"stage {k}",
            )
        )
    if len(contacts):
        handles.append(Line2D([], [], color=CONTACT_COLOUR, lw=1.6, ls="-.", label="ground contact"))
    fig.legend(handles=handles, loc="outside lower center", ncol=len(handles), fontsize=8, frameon=False)


def save(fig: plt.Figure, path: Path, fmt: str = "png") -> Path:
    """Write ``fig`` to ``path`` with the suffix of ``fmt`` (png at 200 dpi; pdf and svg are
    vector, dpi only for any raster part) and close it. Returns the path written."""
    if fmt not in FORMATS:
        raise ValueError(f"figure format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    path = Path(path).with_suffix(f".{fmt}")
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


# ---------------------------------------------------------------------------- figures
# Every figure: ``log``, ``stages`` (every entry (t, stage), ``sim.stage_entries``), the release
# time, the ``Stamp`` for the title and ``touchdowns`` (``contact_onsets``); times on the log's clock.
def height_figure(
    log: pd.DataFrame, stages, t_release: float, stamp: Stamp | None = None, touchdowns=()
) -> plt.Figure:
    """Fig. 6 (height) with the vertical velocity of Fig. 7: range/IMU estimate and fused estimate vs truth."""
    title = "Height and vertical velocity, world frame (cf. paper Fig. 6)"
    p = _Panels(log, stages, t_release, 2, title, stamp, touchdowns)
    p.line(0, log["z"], TRUTH)
    if "est_z_hat" in log:
        p.line(0, _masked(log, "est_z_hat", 2), RANGE_IMU)
    if "est_vis_p_z" in log:
        p.line(0, _masked(log, "est_vis_p_z", 4), EKF)
    if "est_z_ref" in log:
        p.line(0, _masked(log, "est_z_ref", 3), REFERENCE)
    p.line(1, log["vz"], TRUTH)
    if "est_zdot_hat" in log:
        p.line(1, _masked(log, "est_zdot_hat", 2), RANGE_IMU)
    if "est_vis_v_z" in log:
        p.line(1, _masked(log, "est_vis_v_z", 4), EKF)
    return p.finish(["height z, world (z up) [m]", "vertical velocity ż, world [m/s]"])


def attitude_figure(
    log: pd.DataFrame, stages, t_release: float, stamp: Stamp | None = None, touchdowns=()
) -> plt.Figure:
    """Fig. 8: roll and pitch (Z-Y-X Euler angles of q_WB, unwrapped: a flip shows as a climb
    past 180°, not a full-height stroke) and the tilt of the thrust axis from world z, from the
    IMU attitude estimator (and the EKF's attitude in stages 4–5) vs truth."""
    stage = log["est_stage"].to_numpy() if "est_stage" in log else np.ones(len(log))
    series = [(TRUTH, log[["qw", "qx", "qy", "qz"]].to_numpy(dtype=float), np.zeros(len(log), bool))]
    if "est_q_imu_w" in log:
        series.append((IMU_ATT, log[[f"est_q_imu_{a}" for a in "wxyz"]].to_numpy(dtype=float), stage < 1))
    if (
        "est_q_w" in log and (stage >= 4).any()
    ):  # in stages 4-5 the controllers' attitude is the fused estimate
        ekf = dict(EKF, label="vision + IMU (EKF), yaw aligned")
        series.append((ekf, log[[f"est_q_{a}" for a in "wxyz"]].to_numpy(dtype=float), stage < 4))
    p = _Panels(
        log, stages, t_release, 3, "Roll, pitch and tilt of q_WB (cf. paper Fig. 8)", stamp, touchdowns
    )
    truth_rp = None
    for style, q, unused in series:
        q = q.copy()
        q[unused] = np.nan
        rpy = euler_zyx(q)
        if truth_rp is None:
            truth_rp = [unwrap(rpy[:, 0]), unwrap(rpy[:, 1])]
        for i in range(2):
            p.line(i, np.degrees(unwrap(rpy[:, i], near=truth_rp[i])), style)
        p.line(2, np.degrees(tilt(q)), style)
    return p.finish(
        [
            "roll φ [deg] (Z-Y-X, unwrapped)",
            "pitch θ [deg] (Z-Y-X, unwrapped)",
            "tilt ∠(body z, world z) [deg]",
        ]
    )


def velocity_figure(
    log: pd.DataFrame, stages, t_release: float, stamp: Stamp | None = None, touchdowns=()
) -> plt.Figure:
    """Fig. 7: velocity estimates from the vision pipeline (and range/IMU in z) vs truth."""
    p = _Panels(log, stages, t_release, 3, "Velocity, world frame (cf. paper Fig. 7)", stamp, touchdowns)
    for i, axis in enumerate("xyz"):
        p.line(i, log[f"v{axis}"], TRUTH)
        if f"est_vis_v_{axis}" in log:
            p.line(i, _masked(log, f"est_vis_v_{axis}", 4), EKF)
        if axis == "z" and "est_zdot_hat" in log:
            p.line(i, _masked(log, "est_zdot_hat", 2), RANGE_IMU)
    return p.finish([f"v_{a}, world [m/s]" for a in "xyz"])


def position_figure(
    log: pd.DataFrame, stages, t_release: float, stamp: Stamp | None = None, touchdowns=(), patches=()
) -> plt.Figure:
    """Position estimate (EKF, aligned to the world by one point, Sec. IV-B) vs truth, and the top
    view of the path after release with the estimate; ``patches``: textureless ground polygons
    (world x, y corners) to draw there."""
    p = _Panels(log, stages, t_release, 3, "Position, world frame", stamp, touchdowns, extra_cols=1)
    for i, axis in enumerate("xyz"):
        p.line(i, log[axis], TRUTH)
        if f"est_vis_p_{axis}" in log:
            p.line(i, _masked(log, f"est_vis_p_{axis}", 4), EKF)
    top = p.fig.add_subplot(p.gs[:, 2])
    for i, poly in enumerate(patches):
        xy = np.asarray(poly, float)
        top.fill(xy[:, 0], xy[:, 1], color="0.8", ec="0.5", label="textureless patch" if i == 0 else None)
    x, y = log["x"].to_numpy(), log["y"].to_numpy()
    free = p.t >= 0
    top.plot(x[free], y[free], "k", lw=1.2, label="true path after release")
    if "est_vis_p_x" in log:
        ex, ey = _masked(log, "est_vis_p_x", 4), _masked(log, "est_vis_p_y", 4)
        if np.isfinite(ex).any():
            top.plot(ex, ey, color=EKF["color"], lw=1.0, label=EKF["label"])

    def at(tr: float) -> int:  # the row at time tr after release
        return min(int(np.searchsorted(p.t, tr)), len(p.t) - 1)

    if free.any():
        top.plot(x[at(0.0)], y[at(0.0)], "o", color=RELEASE_COLOUR, label="release")
    entered: set[int] = set()
    for ts, k in p.stages:
        if 1 <= k <= 5:
            label = f"stage {k} entry" if k not in entered else None
            entered.add(k)
            top.plot(x[at(ts)], y[at(ts)], "o", color=STAGE_COLOURS[k], mec="k", mew=0.5, label=label)
    for n, tc in enumerate(p.contacts):
        label = "ground contact" if n == 0 else None
        top.plot(x[at(tc)], y[at(tc)], "X", color=CONTACT_COLOUR, ms=8, label=label)
    top.set_aspect("equal", adjustable="datalim")
    top.set_xlabel("x, world [m]")
    top.set_ylabel("y, world [m]")
    top.set_title("top view (world, seen from +z)", fontsize=10)
    top.grid(alpha=0.3)
    top.legend(loc="best", fontsize=7)
    return p.finish([f"{a}, world [m]" for a in "xyz"])


def overview_figure(
    log: pd.DataFrame, stages, t_release: float, stamp: Stamp | None = None, touchdowns=()
) -> plt.Figure:
    """Tilt, body rate and rotor thrusts (truth), hand phase included."""
    q = log[["qw", "qx", "qy", "qz"]].to_numpy(dtype=float)
    rate = np.sqrt(log["p"] ** 2 + log["q"] ** 2 + log["r"] ** 2)
    p = _Panels(log, stages, t_release, 3, "Throw overview (truth)", stamp, touchdowns)
    p.line(0, np.degrees(tilt(q)), dict(TRUTH, label=None))
    p.line(1, np.degrees(rate), dict(TRUTH, label=None))
    for i, colour in enumerate(ROTOR_COLOURS):
        p.line(2, log[f"f{i + 1}"], {"color": colour, "lw": 0.8, "label": f"f{i + 1}"})
    return p.finish(["tilt ∠(body z, world z) [deg]", "body rate |ω_B| [deg/s]", "rotor thrust, body z [N]"])


def fig_height(log, stages, t_release, path: Path, stamp=None, fmt="png", touchdowns=()) -> Path:
    return save(height_figure(log, stages, t_release, stamp, touchdowns), path, fmt)


def fig_attitude(log, stages, t_release, path: Path, stamp=None, fmt="png", touchdowns=()) -> Path:
    return save(attitude_figure(log, stages, t_release, stamp, touchdowns), path, fmt)


def fig_velocity(log, stages, t_release, path: Path, stamp=None, fmt="png", touchdowns=()) -> Path:
    return save(velocity_figure(log, stages, t_release, stamp, touchdowns), path, fmt)


def fig_position(
    log, stages, t_release, path: Path, patches=(), stamp=None, fmt="png", touchdowns=()
) -> Path:
    return save(position_figure(log, stages, t_release, stamp, touchdowns, patches), path, fmt)


def fig_throw_overview(log, stages, t_release, path: Path, stamp=None, fmt="png", touchdowns=()) -> Path:
    return save(overview_figure(log, stages, t_release, stamp, touchdowns), path, fmt)


# the figures of ``quadrecover throw``, by file name (README and tests name them); the last two
# only with vision (stages 4-5)
THROW_FIGURES = ("fig6_height", "fig8_roll_pitch", "overview", "fig7_velocity", "position")


def write_throw_figures(
    out: Path,
    log: pd.DataFrame,
    stages,
    t_release: float,
    stamp=None,
    fmt: str = "png",
    vision: bool = True,
    patches=(),
    touchdowns=(),
) -> list[Path]:
    """The figures of one throw into ``out`` as ``<name>.<fmt>``; first removes every format's
    copy of each name, so that no figure of an earlier throw (or format) stays beside them."""
    for name in THROW_FIGURES:
        for ext in FORMATS:
            (out / f"{name}.{ext}").unlink(missing_ok=True)
    args = (log, stages, t_release)
    kw = {"stamp": stamp, "fmt": fmt, "touchdowns": touchdowns}
    paths = [
        fig_height(*args, out / "fig6_height", **kw),
        fig_attitude(*args, out / "fig8_roll_pitch", **kw),
        fig_throw_overview(*args, out / "overview", **kw),
    ]
    if vision:
        paths.append(fig_velocity(*args, out / "fig7_velocity", **kw))
        paths.append(fig_position(*args, out / "position", patches, **kw))
    return paths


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
