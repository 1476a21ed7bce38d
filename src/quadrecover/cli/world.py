"""``quadrecover world --mavlink URL``: the simulated world as a MAVLink vehicle (bridge/vehicle.py)
for a companion started by hand (``quadrecover onboard``, or your own). It flies one throw, the
same selection as ``throw``, and writes the same outputs: it is ``throw --link mavlink --mavlink
URL`` under its own name (``throw.run``), not a second implementation."""

from __future__ import annotations

import argparse
from pathlib import Path

from .throw import add_output_arguments, add_selection_arguments, add_vehicle_arguments


def add_parser(sub):
    from .main import add_verb

    p = add_verb(
        sub,
        "world",
        help="the simulated world as a MAVLink vehicle: one throw against a companion started by "
        "hand (quadrecover onboard), with the outputs of `quadrecover throw`",
        description="Fly throw --index of the envelope drawn from --seed (as `quadrecover throw`) as a "
        "PX4-like flight controller on --mavlink: IMU at 500 Hz (HIGHRES_IMU or SCALED_IMU) and range "
        "at 200 Hz with time stamps, heartbeats; it accepts SET_ATTITUDE_TARGET, arming and mode "
        "commands, and flies them through the autopilot model; it forwards the throw's ground-station "
        "commands (--faults flip, textureless_patch) to the companion. Lock-step unless --realtime; camera "
        "frames on --frames when it flies vision. Writes what `throw --link mavlink` writes into "
        "--out, and mavlink.tlog of the wire.",
        examples=[
            "quadrecover world --mavlink udpin:127.0.0.1:14540 --vo none",
            "quadrecover world --mavlink udpin:127.0.0.1:14540 --imu-message SCALED_IMU",
        ],
    )
    add_selection_arguments(p)
    for a in p._actions:  # throw's words, without its --campaign and --faults
        if a.dest == "index":
            a.help = "which throw of the seed (default 0)"
        elif a.dest == "duration":
            a.help = "simulated seconds after release (default 10)"
    add_output_arguments(p, Path("runs/world"))
    add_vehicle_arguments(p)
    p.add_argument(
        "--wait",
        type=_seconds,
        default=180.0,
        metavar="S",
        help="seconds of wall time to wait for the companion's first heartbeat (default 180)",
    )
    return p


def _seconds(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number of seconds: {text!r}") from None
    if not v > 0.0 or v == float("inf"):
        raise argparse.ArgumentTypeError(f"must be > 0 s, got {text}")
    return v


def run(args) -> int:
    from . import throw

    # the throw verb's own options this verb fixes: a throw of --seed, the paper's stack, over MAVLink
    args.link, args.controller, args.campaign, args.faults = "mavlink", "paper", None, ()
    return throw.run(args)
