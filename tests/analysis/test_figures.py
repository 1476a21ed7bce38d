"""Figures of a throw (issue 19): the recovery window, the title stamp, legends without empty
entries, unwrapped roll, ground-contact markers, the figure format; and the replay launch
plot's layout. Checked on matplotlib objects, not pixels."""

import json
import math

import matplotlib.colors as mcolors
import numpy as np
import pandas as pd
import pytest

from quadrecover.analysis import plots
from quadrecover.cli.main import main
from quadrecover.geometry import roll_pitch_yaw
from quadrecover.sim import stage_entries

T_RELEASE = 1.0
STAGES = [(1.02, 1), (1.2, 2), (1.5, 3)]
STAMP = plots.Stamp(
    "outdoor", 7, 12345, "crashed", master_seed=3, failure_class="ground_contact_stage3", vo="none"
)
BUILDERS = {
    "fig6_height": plots.height_figure,
    "fig8_roll_pitch": plots.attitude_figure,
    "fig7_velocity": plots.velocity_figure,
    "position": plots.position_figure,
    "overview": plots.overview_figure,
}


def synthetic_log(vision: bool = False) -> pd.DataFrame:
    """5 s at 500 Hz, released at 1 s: a roll of 400° between 1.0 and 2.0 s (a flip: the
    wrapped angle jumps from +180 to -180), a ground contact from 3.0 to 3.2 s; the stack's
    telemetry as with --vo none (no vision estimate: NaN), or with vision from 2.5 s (stages 4-5)."""
    t = np.arange(1, 2501) * 0.002
    n = len(t)
    roll = np.radians(400.0) * np.clip(t - T_RELEASE, 0.0, 1.0)
    q = np.stack([np.cos(roll / 2), np.sin(roll / 2), np.zeros(n), np.zeros(n)], axis=1)
    z = 1.0 + 0.3 * np.cos(t)
    stage = np.zeros(n)
    for ts, k in STAGES + ([(2.5, 4), (2.8, 5)] if vision else []):
        stage[t >= ts] = k
    nan = np.full(n, np.nan)
    d = {
        "t": t,
        "phase": np.where(t < T_RELEASE, 0, 2),
        "x": 0.1 * t,
        "y": -0.2 * t,
        "z": z,
        "vx": np.full(n, 0.1),
        "vy": np.full(n, -0.2),
        "vz": -0.3 * np.sin(t),
        "qw": q[:, 0],
        "qx": q[:, 1],
        "qy": q[:, 2],
        "qz": q[:, 3],
        "p": np.gradient(roll, t),
        "q": np.zeros(n),
        "r": np.zeros(n),
        "contact": ((t >= 3.0) & (t < 3.2)).astype(float),
        "est_stage": stage,
        "est_z_hat": z + 0.01,
        "est_zdot_hat": -0.3 * np.sin(t),
        "est_z_ref": np.where(stage >= 3, 1.0, np.nan),
    }
    for i in range(4):
        d[f"f{i + 1}"] = np.full(n, 1.0 + 0.1 * i)
    for a, col in zip("wxyz", q.T):
        d[f"est_q_imu_{a}"] = col
        d[f"est_q_{a}"] = col
    for a in "xyz":
        d[f"est_vis_p_{a}"] = np.where(stage >= 4, d[a], np.nan) if vision else nan
        d[f"est_vis_v_{a}"] = np.where(stage >= 4, d[f"v{a}"], np.nan) if vision else nan
    return pd.DataFrame(d)


def stages_of(log: pd.DataFrame):
    k = log["est_stage"].to_numpy()
    i = np.flatnonzero(np.diff(k, prepend=0) != 0)
    return [(float(log["t"].iloc[j]), int(k[j])) for j in i]


def columns(fig):
    """(whole-run axes, recovery-window axes) of a figure: its first two grid columns."""
    grid = [a for a in fig.axes if a.get_subplotspec() is not None]
    whole = [a for a in grid if a.get_subplotspec().colspan.start == 0]
    window = [a for a in grid if a.get_subplotspec().colspan.start == 1]
    return whole, window


def finite_lines(fig) -> dict[str, bool]:
    """label -> whether some line with that label in the figure has finite y data."""
    out: dict[str, bool] = {}
    for ax in fig.axes:
        for line in ax.get_lines():
            label = line.get_label()
            finite = bool(np.isfinite(np.asarray(line.get_ydata(), dtype=float)).any())
            out[label] = out.get(label, False) or finite
    return out


def legend_labels(fig) -> list[str]:
    labels = []
    for leg in [*fig.legends, *(a.get_legend() for a in fig.axes)]:
        if leg is not None:
            labels += [t.get_text() for t in leg.get_texts()]
    return labels


def assert_no_empty_legend_entry(fig, stages, contacts: bool):
    """Every legend entry is a line with finite data, or a marker the figure draws: release,
    a stage the stack entered, ground contact only with a contact."""
    data = finite_lines(fig)
    entered = {f"stage {k}" for _, k in stages} | {f"stage {k} entry" for _, k in stages}
    for label in legend_labels(fig):
        if label in ("release", "textureless patch") or label in entered:
            continue
        if label == "ground contact":
            assert contacts, "a ground-contact entry without a contact"
            continue
        assert data.get(label), f"legend entry {label!r} has no line with finite data"


@pytest.mark.parametrize("name", BUILDERS)
def test_recovery_window_limits_bands_and_stamp(name):
    log = synthetic_log()
    fig = BUILDERS[name](log, STAGES, T_RELEASE, STAMP)
    whole, window = columns(fig)
    assert len(window) == len(whole) >= 2
    for ax in window:
        assert ax.get_xlim() == pytest.approx((-0.2, 4.0))
    for ax in whole:  # the whole run beside it, hand phase included
        lo, hi = ax.get_xlim()
        assert lo <= log["t"].iloc[0] - T_RELEASE and hi >= log["t"].iloc[-1] - T_RELEASE
    # one band per stage, from its entry to the next (the last to the end of the log)
    ends = [ts for ts, _ in STAGES[1:]] + [log["t"].iloc[-1]]
    want = {k: (ts - T_RELEASE, te - T_RELEASE) for (ts, k), te in zip(STAGES, ends)}
    for ax in window:
        bands = {
            k: (p.get_x(), p.get_x() + p.get_width())
            for p in ax.patches
            for k, c in plots.STAGE_COLOURS.items()
            if mcolors.same_color(p.get_facecolor()[:3], mcolors.to_rgb(c))
        }
        assert bands.keys() == want.keys()
        for k, (a, b) in want.items():
            assert bands[k] == pytest.approx((a, b), abs=1e-9)
    title = fig._suptitle.get_text()
    for part in (
        "outdoor throw #7",
        "master seed 3",
        "seed 12345",
        "vo none",
        "crashed (ground_contact_stage3)",
    ):
        assert part in title
    assert_no_empty_legend_entry(fig, STAGES, contacts=True)


def test_release_stage_and_contact_markers_have_distinct_colours():
    marker_colours = [plots.RELEASE_COLOUR, plots.CONTACT_COLOUR, *plots.STAGE_COLOURS.values()]
    rgb = {mcolors.to_hex(c) for c in marker_colours}
    assert len(rgb) == len(marker_colours)
    data = [plots.TRUTH["color"], plots.RANGE_IMU["color"], plots.EKF["color"], *plots.ROTOR_COLOURS]
    assert not rgb & {mcolors.to_hex(c) for c in data}


def test_ground_contact_marked_from_the_column_and_a_touchdown_between_rows():
    log = synthetic_log()
    # 2.5 s: a bounce shorter than a log row (not in the contact column); 3.001: the logged one
    fig = plots.height_figure(log, STAGES, T_RELEASE, STAMP, touchdowns=[2.5, 3.001])
    for ax in fig.axes:
        xs = sorted(
            line.get_xdata()[0]
            for line in ax.get_lines()
            if mcolors.same_color(line.get_color(), plots.CONTACT_COLOUR)
        )
        assert xs == pytest.approx([1.5, 2.0])
    assert "ground contact" in legend_labels(fig)
    plots.plt.close(fig)
    no_contact = synthetic_log().assign(contact=0.0)
    fig = plots.height_figure(no_contact, STAGES, T_RELEASE, STAMP)
    assert "ground contact" not in legend_labels(fig)


def test_roll_is_unwrapped_through_a_flip():
    log = synthetic_log()
    wrapped = np.degrees(plots.euler_zyx(log[["qw", "qx", "qy", "qz"]].to_numpy())[:, 0])
    assert np.abs(np.diff(wrapped)).max() > 300  # what a plot of the Euler angle alone draws
    fig = plots.attitude_figure(log, STAGES, T_RELEASE, STAMP)
    whole, window = columns(fig)
    for ax in (whole[0], window[0]):  # roll row
        for line in ax.get_lines():
            y = np.asarray(line.get_ydata(), dtype=float)
            if line.get_label() in ("ground truth", "IMU attitude estimator (22)–(26)"):
                y = y[np.isfinite(y)]
                assert np.abs(np.diff(y)).max() < 180.0
    truth = next(ln for ln in whole[0].get_lines() if ln.get_label() == "ground truth")
    assert np.asarray(truth.get_ydata())[-1] == pytest.approx(400.0, abs=0.5)  # not 40°: a whole turn kept
    tilt = next(ln for ln in whole[2].get_lines() if ln.get_label() == "ground truth")
    assert np.nanmax(tilt.get_ydata()) == pytest.approx(180.0, abs=0.5)  # upside down mid-flip


def test_euler_angles_equal_the_geometry_row_by_row():
    rng = np.random.default_rng(4)
    q = rng.normal(size=(200, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[5] = np.nan  # an estimator not initialised yet
    q[6] = 0.0
    got = plots.euler_zyx(q)
    assert np.isnan(got[5]).all() and np.isnan(got[6]).all()
    for i in range(7, 200):
        want = np.array(roll_pitch_yaw(q[i]))
        assert np.angle(np.exp(1j * (got[i] - want))) == pytest.approx(np.zeros(3), abs=1e-9)


def test_vision_lines_appear_with_vision_data():
    """The legend check above can fail: with vision the EKF entry is there and its line has data."""
    log = plots.align_vision_to_truth(synthetic_log(vision=True))
    stages = stages_of(log)
    for name, build in BUILDERS.items():
        fig = build(log, stages, T_RELEASE, STAMP)
        labels = legend_labels(fig)
        if name != "overview":
            assert any(lb.startswith("vision + IMU (EKF)") for lb in labels), name
        assert {"stage 4", "stage 5"} <= set(labels)
        assert_no_empty_legend_entry(fig, stages, contacts=True)
        plots.plt.close(fig)


@pytest.fixture(scope="module")
def vo_none_throw(tmp_path_factory):
    """A short real --vo none throw with --format pdf."""
    out = tmp_path_factory.mktemp("throw")
    (out / "fig6_height.png").write_bytes(b"an earlier png throw")
    assert main(["throw", "--vo", "none", "--duration", "1.0", "--format", "pdf", "--out", str(out)]) == 0
    return out


def test_format_pdf_writes_pdfs_and_no_png(vo_none_throw):
    for name in ("fig6_height", "fig8_roll_pitch", "overview"):
        assert (vo_none_throw / f"{name}.pdf").read_bytes()[:5] == b"%PDF-"
        assert not (vo_none_throw / f"{name}.png").exists()
    assert not (vo_none_throw / "fig7_velocity.pdf").exists()  # --vo none: no vision figures


def test_a_vo_none_log_has_no_legend_entry_without_data(vo_none_throw):
    log = plots.align_vision_to_truth(pd.read_csv(vo_none_throw / "log.csv"))
    summary = json.loads((vo_none_throw / "summary.json").read_text())
    stages = stage_entries([tuple(e) for e in summary["events"]])
    assert not np.isfinite(log["est_vis_p_z"]).any()  # the EKF columns are there, all NaN
    contacts = len(plots.contact_onsets(log)) > 0
    for build in BUILDERS.values():
        fig = build(log, stages, summary["t_release_s"], STAMP)
        labels = legend_labels(fig)
        assert not any("EKF" in lb for lb in labels)
        assert not any(lb in labels for lb in ("stage 4", "stage 5"))
        assert_no_empty_legend_entry(fig, stages, contacts)
        plots.plt.close(fig)


def test_png_at_200_dpi_and_svg(tmp_path):
    from PIL import Image

    log = synthetic_log()
    png = plots.fig_height(log, STAGES, T_RELEASE, tmp_path / "fig6_height.png", STAMP)
    assert png.name == "fig6_height.png"
    assert Image.open(png).info["dpi"] == pytest.approx((200, 200), abs=0.5)
    svg = plots.fig_height(log, STAGES, T_RELEASE, tmp_path / "fig6_height.png", STAMP, fmt="svg")
    assert svg.name == "fig6_height.svg" and "<svg" in svg.read_text()[:1000]
    with pytest.raises(ValueError, match="png, pdf, svg"):
        plots.fig_height(log, STAGES, T_RELEASE, tmp_path / "x", STAMP, fmt="jpg")


def test_replay_launch_plot_layout_and_one_line_per_detection(tmp_path, monkeypatch):
    """Launch plot of a synthetic free fall (the detectors, re-armed, fire again and again):
    no blank margin from an event label outside the zoom, the title inside the figure, a full
    line only at each detector's first trigger."""
    g, dt, n_rest, n_fall = 9.81, 0.002, 800, 200
    rows = ["t,gyro_x,gyro_y,gyro_z,acc_x,acc_y,acc_z"]
    for k in range(n_rest + n_fall):
        rows.append(f"{k * dt:.6f},0.001,-0.001,0.0,0.0,0.0,{0.0 if k >= n_rest else g}")
    path = tmp_path / "fall.csv"
    path.write_text("\n".join(rows) + "\n")
    t_rel = n_rest * dt
    events = {"t_release_s": t_rel, "t_handling_start_s": 0.1}  # 0.1 s: before the zoom's start
    (tmp_path / "fall.events.json").write_text(json.dumps({"events": events}))
    figs = []
    save = plots.save

    def keep(fig, p, fmt="png"):
        fig.canvas.draw()  # lay out, and keep the renderer: closing the figure drops its canvas
        figs.append((fig, fig.canvas.get_renderer()))
        return save(fig, p, fmt)

    monkeypatch.setattr(plots, "save", keep)
    assert main(["replay", str(path), "--out", str(tmp_path / "out"), "--references", "none"]) == 0
    launch, renderer = next((f, r) for f, r in figs if "launch detection" in f._suptitle.get_text())
    for ax in launch.axes:
        assert ax.get_position().x0 < 0.12  # was 0.45: a label outside the zoom widened the figure
        for text in [ax.title, *ax.texts]:  # event labels: only those inside the axes' x range
            box = text.get_window_extent(renderer)
            assert ax.bbox.x0 - 1 <= box.x0 and box.x1 <= ax.bbox.x1 + 1, text.get_text()
    title = launch._suptitle.get_window_extent(renderer)
    assert launch.bbox.x0 <= title.x0 and title.x1 <= launch.bbox.x1  # was cut at the right edge
    metrics = json.loads((tmp_path / "out" / "fall_metrics.json").read_text())
    for det, colour in (("eq29", "tab:red"), ("robust", "tab:blue")):
        assert metrics["launch"][det]["n_triggers"] > 3  # re-armed in free fall
        for ax in launch.axes:
            full = [
                ln
                for ln in ax.get_lines()
                if mcolors.same_color(ln.get_color(), colour) and list(ln.get_ydata()) == [0, 1]
            ]
            assert len(full) == 1
            assert full[0].get_xdata()[0] == pytest.approx(metrics["launch"][det]["first_trigger_s"])
    labels = [t.get_text() for t in launch.legends[0].get_texts()]
    assert any("re-armed trigger" in lb for lb in labels)
    assert math.isfinite(metrics["launch"]["robust"]["latency_after_release_ms"])
