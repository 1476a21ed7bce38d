"""``quadrecover report DIR``: HTML page, PNG figures and report.json of a campaign."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_parser(subparsers) -> argparse.ArgumentParser:
    from .main import add_verb

    p = add_verb(
        subparsers,
        "report",
        help="HTML report of a campaign (success as flown with CI, timing, release-state scatter, failures with "
        "best-flight verdicts, every throw, provenance)",
        description="Write DIR/report.html (one self-contained file, figures embedded), DIR/report.json and PNG "
        "figures from DIR/throws.sqlite. Sibling campaigns with the same envelope and seed (e.g. the ArduPilot "
        "baseline, or --vo none beside --vo own) are shown beside it, labelled by what differs between them. "
        "Failed throws get best-flight's verdicts from DIR/best_flight.json when present (quadrecover best-flight "
        "--campaign DIR --json DIR/best_flight.json).",
        examples=["quadrecover report runs/spread-own --compare runs/spread-none"],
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
    for g in numbers["groups"].values():
        lo, hi = g["wilson95"]
        rate = g["success_rate"]
        med = g["release_to_final_s"]["median"]
        what = g["success_definition"].split(":")[0]  # "position lock" or "height hold (...)"
        print(
            f"{g['label']}: {g['successes']}/{g['n']} recovered = {100 * rate if rate is not None else float('nan'):.1f} % "
            f"[95 % CI {100 * lo:.1f}, {100 * hi:.1f}], median release->stage {g['final_stage']} "
            f"{med if med is not None else float('nan'):.2f} s; success = {what}"
        )
    print(f"report: {path}")
    return 0
