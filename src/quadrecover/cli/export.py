"""``quadrecover export euroc RUN_DIR OUT``: a throw's folder as a EuRoC MAV dataset (analysis/euroc.py)."""

from __future__ import annotations

from pathlib import Path

from .main import UserError


def add_parser(sub):
    from .main import add_verb

    example = "quadrecover export euroc runs/t runs/t_euroc"
    p = add_verb(
        sub,
        "export",
        help="write a throw's folder in another tool's format (euroc)",
        examples=["quadrecover throw --save-frames all --out runs/t", example],
    )
    fmt = p.add_subparsers(dest="format", required=True, metavar="FORMAT")
    e = add_verb(
        fmt,
        "euroc",
        help="EuRoC MAV layout (cam0, imu0, state_groundtruth_estimate0, range0) for OpenVINS, VINS-Mono, ORB-SLAM3",
        description="Write OUT/mav0 from a folder of `quadrecover throw --save-frames all`.",
        examples=["quadrecover throw --save-frames all --out runs/t", example],
    )
    e.add_argument("run_dir", type=Path, metavar="RUN_DIR", help="folder written by quadrecover throw")
    e.add_argument("out", type=Path, metavar="OUT", help="folder to write mav0/ into (mav0 must not exist)")
    return p


def run(args) -> int:
    from ..analysis.euroc import ExportError, export_euroc

    try:
        counts = export_euroc(args.run_dir, args.out)
    except ExportError as exc:
        raise UserError(str(exc)) from None
    rows = ", ".join(f"{k} {v}" for k, v in counts.items())
    print(f"wrote {args.out / 'mav0'}/: {rows} rows")
    return 0
