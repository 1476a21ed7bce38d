"""``quadrecover throw``: simulate one throw on built-in defaults and write its plots and logs."""

from __future__ import annotations

import argparse
import contextlib
import json
import math
from pathlib import Path

import numpy as np

from ..config import ConfigError
from .campaign import (
    add_binning_argument,
    add_envelope_scale_argument,
    add_preset_argument,
    add_set_argument,
    add_world_arguments,
    fitting_duration,
    parse_overrides,
    preset_of,
    world_overrides_of,
)
from .main import UserError, add_renamed, add_verb, index_int, seed_int


def add_parser(sub):
    p = add_verb(
        sub,
        "throw",
        help="simulate one throw: stage timeline, Fig. 6-8 plots, logs (CSV, Parquet, MCAP), JSON summary",
        description="Fly throw --index of the envelope drawn from the master seed --seed (the same throw "
        "as in `quadrecover campaign --seed`), or throw --index of a campaign folder (--campaign), and write "
        "its figures, log.csv, log.parquet, log.mcap, summary.json, truth.tum and estimate.tum into --out "
        "(docs/OUTPUTS.md: every file, column and unit).",
        examples=[
            "quadrecover throw --out runs/throw",
            "quadrecover throw --seed 0 --index 7 --vo none --faults imu_spike",
            "quadrecover throw --campaign runs/c --index 12 --out runs/c12",
        ],
    )
    add_selection_arguments(p)
    add_output_arguments(p, Path("runs/throw"))
    p.add_argument(
        "--controller",
        choices=["paper", "ardupilot"],
        default="paper",
        help="on-board logic to fly: the paper's stack or the ArduPilot Throw-mode baseline",
    )
    p.add_argument(
        "--campaign",
        type=Path,
        default=None,
        metavar="DIR",
        help="re-fly throw --index of this campaign folder, in its own world (default: none, a throw of --seed)",
    )
    p.add_argument(
        "--faults",
        nargs="*",
        default=(),
        metavar="FAULT",
        help="faults and commanded flights, e.g. camera_blackout, flip, textureless_patch, "
        "range_sunlight (name[:arg:...]; `quadrecover faults` lists them with their arguments)",
    )
    add_link_arguments(p)
    return p


def add_selection_arguments(p) -> None:
    """Which throw, in which world, flown by which stack (``throw`` and ``world``): --seed,
    --index, --envelope, --envelope-scale, --preset, --set, --vo, --duration, --stage1-thrust,
    --world-set, --vehicle-spread."""
    p.add_argument(
        "--seed", type=seed_int, default=None, help="master seed the throws are drawn from (default 0)"
    )
    p.add_argument(
        "--index", type=index_int, default=None, help="which throw of the seed, or of --campaign (default 0)"
    )
    add_renamed(p, "--master-seed", "the master seed is --seed S and the throw is --index I")
    p.add_argument(
        "--envelope",
        choices=["indoor", "outdoor"],
        default=None,
        help="throw envelope to draw from (default outdoor, as on every verb)",
    )
    add_envelope_scale_argument(p)
    add_preset_argument(p)
    add_set_argument(p)
    p.add_argument(
        "--vo",
        choices=["own", "svo", "none"],
        default=None,
        help="visual odometry back-end; 'none' flies stages 1-3 only (default: params/vision.yaml's "
        "frontend.backend, own)",
    )
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        help="simulated seconds after release (default 10, longer if the faults need it to judge the throw)",
    )
    p.add_argument(
        "--stage1-thrust",
        choices=["paper", "tilt_shaped", "brake"],
        default=None,
        help="stage-1 thrust: the paper's fixed c = g, shaped by tilt, or tilt-shaped braking (default: "
        "control.yaml's control.thrust.stage1_thrust, brake)",
    )
    add_world_arguments(p)
    add_binning_argument(p)


def add_output_arguments(p, out: Path) -> None:
    """What a throw writes, and where (``throw`` and ``world``): --out, --save-frames,
    --mcap-frames, --format."""
    p.add_argument("--out", type=Path, default=out, help="output folder")
    p.add_argument(
        "--save-frames",
        type=frames_arg,
        default=0,
        metavar="N|all",
        help="save the first N camera frames after release, or every frame of the run ('all', for "
        "`quadrecover export euroc`), as frames/<mid-exposure ns>.png (vision runs; default 0)",
    )
    p.add_argument(
        "--mcap-frames",
        type=index_int,
        default=5,
        metavar="N",
        help="log.mcap holds every N-th camera frame as JPEG (1: every frame, about 45 MB per 10 s; "
        "0: none; default 5, i.e. 10 Hz of the 50 Hz camera)",
    )
    p.add_argument(
        "--format",
        choices=["png", "pdf", "svg"],
        default="png",
        help="file format of the figures (png at 200 dpi; pdf and svg are vector; default png)",
    )


def add_link_arguments(p) -> None:
    """--link inprocess|mavlink, and the vehicle's (``add_vehicle_arguments``) for it (bridge/)."""
    p.add_argument(
        "--link",
        choices=["inprocess", "mavlink"],
        default="inprocess",
        help="mavlink: the stack runs as a companion process (quadrecover onboard) and talks to the "
        "simulated vehicle over MAVLink on 127.0.0.1, flying rates and thrust through the autopilot "
        "model (default inprocess)",
    )
    add_vehicle_arguments(p, "with --link mavlink: ")


def add_vehicle_arguments(p, prefix: str = "") -> None:
    """The simulated MAVLink vehicle's options (``throw --link mavlink`` and ``world``, whose
    help has no ``prefix``, and where --mavlink is required): --mavlink URL, --realtime,
    --frames URL, --imu-message."""
    if prefix:
        p.add_argument(
            "--mavlink",
            default=None,
            metavar="URL",
            help=f"{prefix}the vehicle listens here (e.g. udpin:127.0.0.1:14540) for a companion "
            "started by hand; default: a free loopback port and a companion started for the run",
        )
    else:
        p.add_argument(
            "--mavlink",
            required=True,
            metavar="URL",
            help="the vehicle listens here for a companion (e.g. udpin:127.0.0.1:14540 for "
            "`quadrecover onboard --mavlink udpout:127.0.0.1:14540`)",
        )
    p.add_argument(
        "--realtime",
        action="store_true",
        help=f"{prefix}the world runs at the wall clock's pace (default: lock-step, one IMU period per "
        "setpoint)",
    )
    p.add_argument(
        "--frames",
        default=None,
        metavar="URL",
        help=f"{prefix}with vision, the vehicle serves camera frames here (tcp://127.0.0.1:PORT, "
        "bridge/frames.py) for a companion started by hand; default: a free loopback port",
    )
    p.add_argument(
        "--imu-message",
        choices=["HIGHRES_IMU", "SCALED_IMU"],  # bridge.mavlink.IMU_MESSAGES (not imported for --help)
        default="HIGHRES_IMU",
        help=f"{prefix}the IMU message the vehicle streams: HIGHRES_IMU (PX4: float m/s², rad/s, µs) or "
        "SCALED_IMU (ArduPilot: integer mG, mrad/s, ms); the companion must read the same",
    )


def run(args) -> int:
    from rich.console import Console
    from rich.table import Table

    from ..analysis import plots
    from ..sim import Recording, nominal_world, run_throw, stage_entries, throw_seed, with_binning
    from ..world.scenario import throw_for_index

    console = Console()
    if args.link != "mavlink" and (args.mavlink or args.realtime or args.frames or _scaled(args)):
        raise UserError("--mavlink, --realtime, --frames and --imu-message need --link mavlink")
    if args.duration is not None and (not args.duration > 0 or not math.isfinite(args.duration)):
        raise UserError(f"--duration must be a positive number of seconds, got {args.duration}")
    overrides: dict = {**preset_of(args), **(parse_overrides(args.overrides) if args.overrides else {})}
    if args.stage1_thrust:
        overrides["control.thrust.stage1_thrust"] = args.stage1_thrust
    out: Path = args.out
    if args.campaign is not None:
        if args.index is None:
            raise UserError("--campaign needs --index")
        from ..campaign.spec import read_spec
        from ..campaign.store import load_scenario

        try:
            scenario, settings = load_scenario(args.campaign, args.index)
        except (ValueError, FileNotFoundError) as exc:
            raise UserError(str(exc)) from None
        if overrides:
            settings["config_overrides"] = {**(settings["config_overrides"] or {}), **overrides}
        label = f"campaign {args.campaign} throw #{args.index}"
        envelope, master_seed, index = scenario.envelope, None, args.index
        summary_seed = read_spec(args.campaign).seed
        if (
            args.world_overrides is not None
            or args.vehicle_spread is not None
            or args.envelope_scale is not None
            or args.seed is not None
            or args.envelope is not None
            or args.binning is not None
        ):
            raise UserError(
                "--campaign re-flies the campaign's own throw and world: no --seed, --envelope, --world-set, "
                "--vehicle-spread, --envelope-scale or --binning"
            )
    else:
        vo = args.vo or default_vo()
        envelope = args.envelope or "outdoor"
        master_seed = 0 if args.seed is None else args.seed
        index = 0 if args.index is None else args.index
        scale = 1.0 if args.envelope_scale is None else args.envelope_scale
        try:
            scenario = throw_for_index(envelope, master_seed, index, scale)
        except ConfigError as exc:
            raise UserError(f"--envelope-scale: {exc}") from None
        if args.faults:
            from ..world.faults import with_faults

            try:
                scenario = with_faults(scenario, args.faults)
            except ConfigError as exc:
                raise UserError(f"--faults: {exc}") from None
        from ..world.faults import world_overrides_for
        from ..world.spec import spread_seed, world_spec

        seed = throw_seed(master_seed, index)
        spread = args.vehicle_spread or "none"
        vision = vo != "none" and args.controller == "paper"
        settings = {
            "seed": seed,
            "vo": vo,
            "controller": args.controller,
            "duration": fitting_duration(args.faults or (), vision, args.duration, 10.0),
            "config_overrides": overrides or None,
            "world": world_spec(
                {**world_overrides_for(scenario), **(world_overrides_of(args) or {})} or None,
                spread,
                spread_seed(seed),
                envelope,
            ),
            "binning": args.binning,
        }
        label = f"{envelope} #{index} (master seed {master_seed})"
        summary_seed = master_seed
    vo = settings["vo"]
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out} is a file, not a folder")
    out.mkdir(parents=True, exist_ok=True)
    _remove_old_outputs(out)
    console.print(f"[bold]throw[/] {label}, vo={vo}, controller={settings['controller']}")
    root = Path(__file__).resolve().parents[1]
    cached = [any((root / room / "__pycache__").glob("*.nbi")) for room in ("world", "onboard")]
    if not all(cached):  # numba's on-disk cache of the world's and the on-board tick's kernels
        console.print(
            "[dim]first run here: compiling the world's and the on-board kernels (numba, about 30 s, cached after)[/]"
        )
    recording = Recording(frame_every=args.mcap_frames)
    frames = None if args.save_frames == "all" else args.save_frames
    with linked_stack(args, settings, scenario, console) as remote:
        result = run_throw(
            scenario,
            record=True,
            save_frames=(out / "frames", frames) if args.save_frames else None,
            recording=recording,
            stack=remote,
            **settings,
        )
    if remote is not None and remote.latencies:
        lat = np.array(remote.latencies) * 1e3
        console.print(
            f"mavlink: setpoints answering {len(lat)} of {remote.n_samples} IMU samples, latency median {np.median(lat):.2f} ms, p99 "
            f"{np.percentile(lat, 99):.2f} ms ({'real time' if args.realtime else 'lock-step'}); "
            f"{remote.n_timeouts} timeouts"
        )
    if remote is not None and remote.frames is not None:
        f = remote.frames
        console.print(
            f"frames: {f.n_sent} sent over {f.url}, {f.n_unsent} not sent, {f.n_ack_timeouts} ack timeouts"
        )
    log = plots.align_vision_to_truth(result.log)  # for plots and the estimate's TUM file only
    tr = result.t_release

    table = Table(title="stage timeline (s after release)")
    table.add_column("event")
    table.add_column("t", justify="right")
    table.add_row("release", "0.000")
    for t, name, detail in result.events:
        table.add_row(f"{name}" + (f" ({detail})" if detail else ""), f"{t - tr:+.3f}")
    console.print(table)
    console.print(f"outcome: [bold]{result.outcome.value}[/] {result.failure_class}")

    stages = stage_entries(result.events)  # every entry: fall-backs show as well
    stamp = plots.Stamp(
        envelope,
        index,
        settings["seed"],
        result.outcome.value,
        master_seed=master_seed,
        failure_class=result.failure_class,
        vo=vo,
        source=f"campaign {args.campaign}" if args.campaign is not None else "",
    )
    # the judgement's first touch: a bounce within one physics step is not in log.csv's contact
    touchdowns = [tr + result.metrics.get("t_ground_contact", math.nan)]
    figures = plots.write_throw_figures(
        out, log, stages, tr, stamp, args.format, vo != "none", result.patches, touchdowns
    )
    # as the stack saw it (its own frame); the same table typed (int8 codes) and compressed
    result.log.to_csv(out / "log.csv", index=False)
    result.log.to_parquet(out / "log.parquet", engine="pyarrow", index=False)
    _write_tum(log, out)
    summary = result.summary()
    if "world" in settings:  # the world's truth this throw flew in (the stack's belief is params/)
        w = settings["world"]
        summary["world"] = {
            "world_set": args.world_overrides or [],
            "vehicle_spread": args.vehicle_spread or "none",
            "drawn": w.drawn,
            "vehicle_mass_kg": w.vehicle.mass,
            "link_latency_s": w.link_latency,
        }
    summary["scenario"] = scenario_dict(scenario)
    shown = {k: v for k, v in settings.items() if k not in ("world", "seed")}
    summary["settings"] = {  # the CLI's words: --seed is the master seed, run_seed the world's noise
        "envelope": envelope,
        "envelope_scale": args.envelope_scale or 1.0,
        "seed": summary_seed,
        "index": index,
        "run_seed": settings["seed"],
        **shown,
    }
    spec = with_binning(settings.get("world") or nominal_world(scenario), settings.get("binning"))
    summary["sensors"] = sensors_dict(spec, recording, settings.get("binning"))
    (out / "summary.json").write_text(json.dumps(summary, indent=1, default=_json_default))
    from ..analysis.mcap_log import write_mcap

    write_mcap(out / "log.mcap", result, recording, spec, {"label": label, "outcome": result.outcome.value})
    console.print(
        f"wrote {out}/: {' '.join(f.name for f in figures)}"
        + " log.csv log.parquet log.mcap summary.json truth.tum"
        + (" estimate.tum" if (out / "estimate.tum").exists() else "")
        + (" mavlink.tlog" if (out / "mavlink.tlog").exists() else "")
    )
    return 0


@contextlib.contextmanager
def linked_stack(args, settings: dict, scenario, console):
    """With --link mavlink (and ``quadrecover world``): the ``RemoteStack`` the run flies (its
    companion started on a free loopback port, or waited for on --mavlink URL, ``args.wait``
    s), streaming --imu-message, closed after; else None."""
    if args.link != "mavlink":  # run() has refused the link's options without it
        yield None
        return
    if settings["controller"] != "paper":
        raise UserError("--link mavlink flies the paper's stack (--controller paper)")
    vo = settings["vo"]
    if args.frames is not None:
        from ..bridge.frames import parse_url

        if vo == "none":
            raise UserError("--frames carries camera frames: not with --vo none")
        try:
            parse_url(args.frames)
        except ValueError as exc:
            raise UserError(f"--frames: {exc}") from None
    from ..bridge.vehicle import remote_stack
    from ..sim import nominal_world

    overrides = dict(settings["config_overrides"] or {})
    overrides["stack.output"] = "rates_thrust"
    settings["config_overrides"] = overrides
    log = args.out / "mavlink.tlog"
    exposure = (settings.get("world") or nominal_world(scenario)).camera.exposure
    with remote_stack(
        overrides,
        url=args.mavlink,
        lockstep=not args.realtime,
        log_path=log,
        vo=vo,
        frames_url=args.frames,
        exposure=exposure,
        imu_message=args.imu_message,
        connect_timeout=getattr(args, "wait", 180.0),
        binning=settings.get("binning"),
    ) as remote:
        how = "real time" if args.realtime else "lock-step"
        extra = f"; camera frames on {remote.frames.url}" if remote.frames is not None else ""
        console.print(f"mavlink: companion connected ({how}{extra})")
        yield remote


def _scaled(args) -> bool:
    return args.imu_message != "HIGHRES_IMU"


def frames_arg(text: str) -> int | str:
    """--save-frames: a number of frames (>= 0) or "all"."""
    if text == "all":
        return text
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number of frames or 'all', got {text!r}") from None
    if n < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0 or 'all', got {n}")
    return n


def sensors_dict(spec, recording, binning: int | None = None) -> dict:
    """summary.json's "sensors": the calibration the stack used (camera: params/vision.yaml with
    the run's ``binning``, as the delivered frames' size and intrinsics; IMU
    lever arm: estimation.yaml; the world's true mounts may differ by the spread), the world's
    IMU noise and range sensor, with units in the keys; ``quadrecover export euroc`` writes its
    sensor.yaml files from it."""
    from ..config import PARAMS_DIR, load_yaml
    from ..onboard.vision.frontend import R_BC, load_vision_config

    cal = load_vision_config().binned(binning).calibration
    image = cal.image()  # the frames' own size and intrinsics
    lever_arm = load_yaml(PARAMS_DIR / "estimation.yaml")["launch"]["lever_arm"]
    imu = spec.imu
    return {
        "camera": {
            "rate_hz": spec.camera.frame_rate_hz,
            "width_px": image.width,
            "height_px": image.height,
            "intrinsics_px": [image.fx, image.fy, image.cx, image.cy],
            "binning": cal.binning,
            "distortion_k1_k2": [cal.k1, cal.k2],
            "t_BC_m": list(cal.t_BC),
            "R_BC": R_BC.tolist(),
            "frames_received": recording.n_frames,
        },
        "imu": {
            "rate_hz": imu.rate_hz,
            "gyro_noise_density_rad_s_sqrtHz": imu.gyro_noise_density,
            "gyro_random_walk_rad_s2_sqrtHz": imu.gyro_bias_random_walk,
            "acc_noise_density_m_s2_sqrtHz": imu.acc_noise_density,
            "acc_random_walk_m_s3_sqrtHz": imu.acc_bias_random_walk,
            "lever_arm_B_m": [float(v) for v in lever_arm],
        },
        "rangefinder": {
            "rate_hz": spec.rangefinder.rate_hz,
            "noise_std_m": spec.rangefinder.noise_std,
            "min_range_m": spec.rangefinder.min_range,
            "max_range_m": spec.rangefinder.max_range,
            "offset_B_m": list(spec.rangefinder.offset_B),
        },
    }


def default_vo() -> str:
    """The project's default VO back-end (chosen by measurement; see README)."""
    from ..onboard.vision_pipeline import default_vo as configured

    return configured()


def scenario_dict(scenario) -> dict:
    import dataclasses

    return {f.name: getattr(scenario, f.name) for f in dataclasses.fields(scenario)}


# what a throw writes into its folder: a second throw into the same folder removes these first,
# so that no stale plot (e.g. position.png of an earlier vision throw) stays beside new ones
THROW_OUTPUTS = (
    "fig6_height.png",
    "fig7_velocity.png",
    "fig8_roll_pitch.png",
    "position.png",
    "overview.png",
    "log.csv",
    "log.parquet",
    "log.mcap",
    "mavlink.tlog",
    "summary.json",
    "truth.tum",
    "estimate.tum",
)


def _remove_old_outputs(out: Path) -> None:
    for name in THROW_OUTPUTS:
        (out / name).unlink(missing_ok=True)
    for frame in (out / "frames").glob("*.png"):
        frame.unlink()


def _write_tum(log, out: Path) -> None:
    from ..analysis.plots import write_tum

    t = log["t"].to_numpy()
    write_tum(out / "truth.tum", t, log[["x", "y", "z"]].to_numpy(), log[["qw", "qx", "qy", "qz"]].to_numpy())
    # the fused (vision + IMU) estimate, from the stages where it is used (4-5)
    cols = ["est_vis_p_x", "est_vis_p_y", "est_vis_p_z", "est_q_w", "est_q_x", "est_q_y", "est_q_z"]
    if all(c in log for c in cols) and (log["est_stage"] >= 4).any():
        sel = log["est_stage"].to_numpy() >= 4
        write_tum(out / "estimate.tum", t[sel], log[cols[:3]].to_numpy()[sel], log[cols[3:]].to_numpy()[sel])


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, tuple):
        return list(o)
    return str(o)
