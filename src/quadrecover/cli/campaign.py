"""``quadrecover campaign``: fly N throws of an envelope, store one row each, then report."""

from __future__ import annotations

import argparse

from ..analysis.stats import proportion
from ..campaign.runner import run_campaign
from ..campaign.spec import CONTROLLERS, ENVELOPES, VOS, CampaignSpec
from ..config import BINNINGS


def add_parser(subparsers) -> argparse.ArgumentParser:
    from .main import add_verb, count_int, seed_int

    p = add_verb(
        subparsers,
        "campaign",
        help="Monte Carlo throw campaign (resumable; local processes or Dask)",
        description="Draw throws 0..N-1 of an envelope from one master seed, fly each with the full stack, "
        "append one row per finished throw to DIR/throws.sqlite, then write DIR/report.html. With --resume, "
        "an option not given is the stored campaign's (the defaults below are a new campaign's); Ctrl-C "
        "prints the command that continues it.",
        examples=[
            "quadrecover campaign --throws 100 --vo none --workers 2 --out runs/c",
            "quadrecover campaign --throws 200 --out runs/c --resume",
            "quadrecover campaign --throws 50 --seed 10 --faults camera_blackout",
        ],
    )
    p.add_argument("--envelope", choices=ENVELOPES, default=None, help="throw envelope (default: outdoor)")
    p.add_argument(
        "--throws",
        type=count_int,
        default=None,
        help="number of throws N, >= 1 (required for a new campaign; default with --resume: the stored N)",
    )
    add_envelope_scale_argument(p)
    p.add_argument(
        "--workers",
        type=count_int,
        default=None,
        help="local worker processes (default: all CPUs; 1 = in this process)",
    )
    p.add_argument(
        "--seed",
        type=seed_int,
        default=None,
        help="master seed (default 0): throw i is always the same throw",
    )
    p.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        help="campaign directory (default: campaigns/<envelope>-<controller>-<vo>-s<seed>)",
    )
    p.add_argument(
        "--resume", action="store_true", help="continue the campaign in --out (no throw lost or run twice)"
    )
    p.add_argument(
        "--retry-errors", action="store_true", help="with --resume: fly again the throws whose flight raised"
    )
    p.add_argument(
        "--allow-code-change",
        action="store_true",
        help="with --resume: continue although the code (package, git commit, libraries) differs "
        "from the campaign's; recorded in campaign.json",
    )
    p.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="Dask scheduler address, e.g. tcp://host:8786 (default: local processes, --workers)",
    )
    p.add_argument(
        "--vo",
        choices=VOS,
        default=None,
        help="visual odometry front-end; none = stages 1-3 only (default: own)",
    )
    p.add_argument(
        "--controller",
        choices=CONTROLLERS,
        default=None,
        help="paper stack or ArduPilot Throw-mode baseline (default: paper)",
    )
    p.add_argument(
        "--faults",
        nargs="*",
        default=None,
        metavar="FAULT",
        help="world faults to enable on every throw (`quadrecover faults` lists them; default: none)",
    )
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        help="simulated seconds per throw (default 10, longer if the faults need it to judge the throw)",
    )
    p.add_argument(
        "--full-duration",
        action="store_true",
        default=None,
        help="fly every throw for the whole --duration; by default a throw stops once its outcome "
        "is fixed (a ground contact after the last scheduled fault: same outcome and failure class, "
        "its metrics over the part flown, column flown_duration); recorded in campaign.json, a "
        "--resume with the other setting is refused",
    )
    add_set_argument(p)
    add_preset_argument(p)
    add_world_arguments(p)
    add_binning_argument(p)
    p.add_argument(
        "--link",
        choices=("inprocess", "mavlink"),  # campaign.spec.LINKS
        default=None,
        help="mavlink: every throw's stack runs as a companion process (quadrecover onboard) talking to "
        "the simulated vehicle over MAVLink on 127.0.0.1, flying rates and thrust (--set "
        "stack.output=rates_thrust is added: the same campaign in process is that --set); commands from a ground "
        "station (flip, textureless_patch) go over the wire (default inprocess)",
    )
    p.add_argument(
        "--realtime",
        action="store_true",
        help="with --link mavlink: the world runs at the wall clock's pace, one throw at a time per "
        "worker (default: lock-step)",
    )
    p.add_argument("--no-report", action="store_true", help="do not write the report at the end")
    p.add_argument(
        "--mcap-failed",
        action="store_true",
        help="at the end, re-fly every failed throw with `throw --campaign DIR --index i` into "
        "DIR/failed/throw_<i>/ (log.mcap, log.csv, figures); folders already there are kept (default: off)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


DEFAULTS = {
    "envelope": "outdoor",
    "seed": 0,
    "vo": "own",
    "controller": "paper",
    "faults": (),
    "duration": 10.0,
    "stop_when_decided": True,
}


def _spec_from_args(args, stored: CampaignSpec | None) -> CampaignSpec:
    """Options given on the command line; the rest from the campaign being resumed, or defaults."""
    base = stored.to_json() if stored is not None else {**DEFAULTS, "throws": None}
    given = {
        k: getattr(args, k)
        for k in (
            "envelope",
            "throws",
            "seed",
            "vo",
            "controller",
            "faults",
            "duration",
            "vehicle_spread",
            "envelope_scale",
            "binning",
        )
    }
    if getattr(args, "full_duration", None):
        given["stop_when_decided"] = False
    merged = {**base, **{k: v for k, v in given.items() if v is not None}}
    merged["faults"] = tuple(merged["faults"])
    if stored is None:  # a new campaign: its duration must fit the judgement after its faults
        merged["duration"] = fitting_duration(
            merged["faults"], merged["vo"] != "none" and merged["controller"] == "paper", args.duration, 10.0
        )
    world_overrides = world_overrides_of(args)
    if world_overrides is not None:
        merged["world_overrides"] = world_overrides
    if args.overrides is not None or getattr(args, "preset", None) is not None:
        merged["config_overrides"] = {
            **preset_of(args),
            **(parse_overrides(args.overrides) if args.overrides is not None else {}),
        }
        if merged["controller"] == "paper":  # a bad key fails here, not in every worker
            from ..onboard.stack import OnboardConfig

            OnboardConfig.load(overrides=merged["config_overrides"])
    if getattr(args, "link", None) is not None:
        merged["link"] = args.link
        merged["link_realtime"] = bool(args.realtime)
    elif getattr(args, "realtime", False):
        merged["link_realtime"] = True  # refused below without --link mavlink
    if merged.get("link") == "mavlink":  # what the link carries, so that the spec flies in process too
        merged["config_overrides"] = {**merged.get("config_overrides", {}), "stack.output": "rates_thrust"}
    return CampaignSpec(**merged)  # a ConfigError is the CLI's one-line error (main.py)


def fitting_duration(faults, vision: bool, given: float | None, default: float) -> float:
    """The run's duration (s after release): ``given``, refused (UserError) if too short to
    judge the throw after its last fault (``world.faults.min_duration``); without it, the
    default, lengthened to fit."""
    from ..config import ConfigError
    from ..sim import load_criteria
    from ..world.faults import min_duration
    from .main import UserError

    c = load_criteria()
    try:
        need = min_duration(faults, vision, c.hold_window if vision else c.settle_time)
    except ConfigError as exc:
        raise UserError(f"--faults: {exc}") from None
    if given is None:
        return max(default, need)
    if given < need:
        raise UserError(
            f"--duration {given:g} s is too short to judge the throw after its faults: they end, the "
            f"stack recovers and holds by {need:g} s after release (world/faults.py min_duration)"
        )
    return given


def preset_of(args) -> dict:
    """The overrides of ``--preset NAME`` (none without it); an unknown name is a UserError."""
    from ..config import ConfigError
    from ..onboard.stack import preset_overrides
    from .main import UserError

    name = getattr(args, "preset", None)
    if name is None:
        return {}
    try:
        return preset_overrides(name)
    except ConfigError as exc:
        raise UserError(f"--preset: {exc}") from None


def add_set_argument(p) -> None:
    """--set KEY=VALUE ...: the stack's own configuration (args.overrides; None when not given)."""
    p.add_argument(
        "--set",
        nargs="*",
        default=None,
        metavar="KEY=VALUE",
        dest="overrides",
        help="on-board configuration overrides, e.g. control.thrust.stage1_thrust=paper or "
        "stack.output=rates_thrust (dotted keys of estimation.yaml, control.yaml, mission.yaml; "
        "values in YAML syntax; `quadrecover config --list` lists them; default: none)",
    )


def parse_overrides(items, flag: str = "--set") -> dict:
    """{"a.b.c": value} from ["a.b.c=value", ...]; values are read as YAML scalars."""
    import yaml

    from .main import UserError

    out = {}
    for item in items:
        key, sep, text = str(item).partition("=")
        if not sep or not key.strip():
            raise UserError(f"{flag} {item!r}: expected KEY=VALUE")
        try:
            out[key.strip()] = yaml.safe_load(text)
        except yaml.YAMLError:
            raise UserError(f"{flag} {item!r}: value is not valid YAML") from None
    return out


def add_envelope_scale_argument(p) -> None:
    """--envelope-scale S (None when not given: 1, or the stored campaign's)."""
    p.add_argument(
        "--envelope-scale",
        type=float,
        default=None,
        metavar="S",
        help="stress test: the envelope's push acceleration, body rate and speed times S > 0 (default 1)",
    )


def add_preset_argument(p) -> None:
    """--preset NAME: a named set of on-board overrides (``preset_of``)."""
    p.add_argument(
        "--preset",
        default=None,
        metavar="NAME",
        help="a named set of on-board overrides from params/presets.yaml, before any --set: "
        "'paper' is the paper exactly as written (default: none)",
    )


def add_world_arguments(p, spread: bool = True) -> None:
    """--world-set and (``spread``) --vehicle-spread: the world's truth, apart from the stack's belief."""
    p.add_argument(
        "--world-set",
        nargs="*",
        default=None,
        metavar="KEY=VALUE",
        dest="world_overrides",
        help="the world's truth, apart from what the stack believes, e.g. vehicle.mass=0.516 "
        "imu.gyro_bias=[0.05,0,0] wind.mean_W=[3,0,0] link.latency=0.008 (dotted keys of the sections "
        "vehicle, imu, rangefinder, ground, wind, hand, link, camera, autopilot; values in YAML syntax; "
        "`quadrecover config --list` lists them; default: none, the nominal world)",
    )
    if not spread:
        return
    p.add_argument(
        "--vehicle-spread",
        choices=("none", "realistic"),
        default=None,
        help="realistic: per throw, a true vehicle, sensors, link and (outdoor) wind drawn from "
        "params/spread.yaml, deterministic from the throw's seed (default none)",
    )


def add_binning_argument(p) -> None:
    """--binning: the camera's on-sensor binning, on the world's camera and the stack's calibration."""
    p.add_argument(
        "--binning",
        type=int,
        choices=BINNINGS,
        default=None,
        help="the camera's on-sensor binning, set on both the simulated camera and the stack's "
        "calibration: 2 delivers 376x240 frames with halved intrinsics, 1 the sensor's 752x480 (default: params/camera.yaml's "
        "and params/vision.yaml's binning, 2)",
    )


def world_overrides_of(args) -> dict | None:
    """The --world-set overrides, checked (a UserError naming the key)."""
    from ..config import ConfigError
    from ..world.spec import check_world_overrides
    from .main import UserError

    if args.world_overrides is None:
        return None
    overrides = parse_overrides(args.world_overrides, "--world-set")
    try:
        check_world_overrides(overrides)
    except ConfigError as exc:
        raise UserError(f"--world-set: {exc}") from None
    return overrides


def run(args) -> int:
    from pathlib import Path

    from ..campaign.spec import SPEC_FILE, read_spec
    from .main import UserError

    stored = None
    if args.resume:
        if not args.out:
            raise UserError("--resume needs --out DIR (the campaign to continue)")
        if (Path(args.out) / SPEC_FILE).is_file():
            stored = read_spec(args.out)
    if stored is None and args.throws is None:
        raise UserError("--throws is required for a new campaign")
    spec = _spec_from_args(args, stored)
    out = args.out or f"campaigns/{spec.envelope}-{spec.controller}-{spec.vo}-s{spec.seed}"
    args.resume_out = out  # a Ctrl-C from here on prints the command that continues (cli.main)
    result = run_campaign(
        spec,
        out,
        workers=args.workers,
        scheduler=args.scheduler,
        resume=args.resume,
        progress=not args.quiet,
        retry_errors=args.retry_errors,
        allow_code_change=args.allow_code_change,
    )
    decided = result.stored - result.undecided  # a run too short to judge is not a failure
    p = proportion(result.successes, decided)
    undecided = (
        f", {result.undecided} undecided (run ended before its hold window)" if result.undecided else ""
    )
    print(
        f"campaign {out}: {result.stored} throws stored ({result.flown} flown now, {result.executor} x{result.workers}, "
        f"{result.throws_per_minute:.1f} throws/min); success {result.successes}/{decided} = "
        f"{100 * p.rate if p.n else float('nan'):.1f} % [95 % CI {100 * p.lo:.1f}, {100 * p.hi:.1f}]{undecided}"
    )
    if args.mcap_failed:
        write_failed_throws(out)
    if not args.no_report:
        from ..analysis.report import write_report

        print(f"report: {write_report(out)}")
    return 0


def write_failed_throws(out) -> list:
    """Each failed (decided) throw of campaign ``out`` re-flown by ``throw --campaign`` into
    ``out/failed/throw_<i>/``, for Foxglove (log.mcap) and the figures; a folder that already
    has its log.mcap is kept, so a resumed campaign only adds the new failures."""
    from pathlib import Path

    from ..campaign.store import load_results
    from ..sim import Outcome
    from .main import UserError, main

    df = load_results(out)
    failed = df[(df.success == 0) & (df.outcome != Outcome.UNDECIDED.value)]
    written = []
    for n, i in enumerate(sorted(int(x) for x in failed.idx), 1):
        dest = Path(out) / "failed" / f"throw_{i:05d}"
        if not (dest / "log.mcap").is_file():
            print(f"failed throw {i} ({n}/{len(failed)}): re-flying into {dest}")
            if main(["throw", "--campaign", str(out), "--index", str(i), "--out", str(dest)]) != 0:
                raise UserError(f"--mcap-failed: re-flying throw {i} of {out} failed")
        written.append(dest)
    return written
