"""``quadrecover report DIR``: HTML page, PNG figures and report.json of a campaign."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "report",
        help="HTML report of a campaign (success with CI, timing, grids, failures, envelope, baseline, bound)",
        description="Write DIR/report.html, DIR/report.json and PNG figures from DIR/throws.sqlite. Sibling campaigns "
        "with the same envelope and seed (e.g. the ArduPilot baseline) are shown on the same figures.",
    )
    p.add_argument("dir", help="campaign directory")
    p.add_argument(
        "--compare", nargs="*", default=[], metavar="DIR", help="further campaign directories to include"
    )
    p.add_argument(
        "--no-companions", action="store_true", help="do not pick up sibling campaigns automatically"
    )
    return p


def run(args) -> int:
    from ..analysis.report import write_report
    from .main import UserError

    d = Path(args.dir)
    if not (d / "throws.sqlite").is_file():
        raise UserError(f"{d} is not a campaign directory (no throws.sqlite)")
    path = write_report(d, extra=args.compare, companions=not args.no_companions)
    import json

    numbers = json.loads((d / "report.json").read_text())
    for name, g in numbers["groups"].items():
        lo, hi = g["wilson95"]
        rate = g["success_rate"]
        med = g["release_to_final_s"]["median"]
        print(
            f"{name}: {g['successes']}/{g['n']} recovered = {100 * rate if rate is not None else float('nan'):.1f} % "
            f"[95 % CI {100 * lo:.1f}, {100 * hi:.1f}], median release->stage {g['final_stage']} "
            f"{med if med is not None else float('nan'):.2f} s"
        )
    print(f"report: {path}")
    return 0
