"""``quadrecover replay FILE``: run the on-board estimator and launch detection on a real log."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from .campaign import add_preset_argument, preset_of
from .main import UserError


def add_parser(subparsers) -> argparse.ArgumentParser:
    from .main import add_verb

    p = add_verb(
        subparsers,
        "replay",
        examples=[
            "quadrecover replay ../shared/data/real/LOG00231.csv --out runs/replay-231",
            "quadrecover replay flight.ulg --references vqf --json",
        ],
        help="replay a real IMU log (data/real CSV format or PX4 .ulg) through the on-board estimators",
        description=(
            "Replay a real IMU log (CSV format of data/real/README.md, .csv or .csv.gz, or a PX4 ULog "
            ".ulg: sensor_combined, vehicle_attitude as the reference, downward distance_sensor) through the "
            "on-board attitude estimator (22)-(26), launch detection (29) as written and lever-arm "
            "compensated, the height filter (27)-(28) if range readings exist, and reference "
            "filters; write plots and metrics."
        ),
    )
    p.add_argument(
        "file",
        type=Path,
        help="log file (.csv, .csv.gz or .ulg); sidecars <name>.events.json / .meta.json are read if present",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="output directory (default: replay-<log name> in the current directory)",
    )
    p.add_argument("--json", action="store_true", help="print the metrics as JSON instead of the table")
    p.add_argument(
        "--c-idle",
        type=float,
        default=0.0,
        help="mass-normalised idle thrust |c_idle| of (29) in m/s^2 (default 0: the shared logs' motors are off at release)",
    )
    p.add_argument(
        "--lever-arm",
        default="params",
        help="IMU lever arm r for the robust detector: 'params' (params/estimation.yaml, default), 'x,y,z' in m "
        "body FLU (write --lever-arm=-0.01,0.01,-0.015 when it starts with a minus), "
        "'fit' (least squares on this log's annotated ballistic phase: in-sample), or the path of another log "
        "of the same vehicle to fit it on",
    )
    p.add_argument(
        "--references",
        default="madgwick,vqf",
        help="comma-separated reference filters among madgwick, mahony, vqf ('none' for none; mahony is slow)",
    )
    p.add_argument(
        "--params",
        type=Path,
        default=None,
        help="estimation parameter YAML (default: params/estimation.yaml)",
    )
    add_preset_argument(p)
    p.add_argument(
        "--allow-nan",
        action="store_true",
        help="keep rows with empty IMU cells: the on-board code skips and counts them",
    )
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    return p


def _lever_arm(spec: str, log, default: tuple[float, float, float], allow_nan: bool):
    from ..analysis.replay import LogFormatError, fit_lever_arm_from_log, load_log

    if spec == "params":
        return default, "params/estimation.yaml"
    if spec == "fit":
        try:
            fit = fit_lever_arm_from_log(log)
        except LogFormatError as exc:
            raise UserError(str(exc)) from None
        return fit.r_B, f"least-squares fit on {log.name}'s ballistic phase (in-sample)"
    parts = spec.split(",")
    if len(parts) == 3:
        try:
            return tuple(float(v) for v in parts), "--lever-arm"
        except ValueError:
            pass
    path = Path(spec)
    if not path.is_file():
        raise UserError(f"--lever-arm must be 'params', 'fit', 'x,y,z' or an existing log file, got {spec!r}")
    try:
        other = load_log(path, allow_nan=allow_nan)
        fit = fit_lever_arm_from_log(other)
    except LogFormatError as exc:
        raise UserError(str(exc)) from None
    return fit.r_B, f"least-squares fit on {other.name}'s ballistic phase"


def run(args: argparse.Namespace) -> int:
    from ..analysis.reference_filters import REFERENCE_FILTERS
    from ..analysis.replay import (
        LogFormatError,
        format_table,
        load_log,
        paper_attitude_params,
        replay,
        write_outputs,
    )
    from ..onboard.estimation.params import load_estimation_params

    try:
        log = load_log(args.file, allow_nan=args.allow_nan)
    except LogFormatError as exc:
        raise UserError(str(exc)) from None
    est = load_estimation_params(args.params, preset_of(args))
    refs = tuple(r.strip() for r in args.references.split(",") if r.strip() and r.strip() != "none")
    unknown = [r for r in refs if r not in REFERENCE_FILTERS]
    if unknown:
        raise UserError(
            f"unknown reference filter(s) {', '.join(unknown)}; known: {', '.join(REFERENCE_FILTERS)}"
        )
    r, source = _lever_arm(args.lever_arm, log, est.launch.lever_arm, args.allow_nan)
    # the paper's (22)-(26) exactly as written, beside our defaults
    paper = paper_attitude_params(est.attitude)
    result = replay(
        log,
        est.attitude,
        est.launch,
        est.height,
        c_idle=args.c_idle,
        lever_arm=r,
        lever_arm_source=source,
        references=refs,
        extra_attitude={"paper": paper},
    )
    out = args.out if args.out is not None else Path(f"replay-{log.name}")
    paths = write_outputs(result, out, plots=not args.no_plots)
    if args.json:
        print(json.dumps(result.metrics, indent=1))
    else:
        print(format_table(result.metrics))
        print("wrote " + ", ".join(str(p) for p in paths.values()))
    return 0
