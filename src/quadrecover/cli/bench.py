"""``quadrecover bench``: every room's benchmarks in one run, so ratios are comparable.

Benchmarks are not tests: the machines are shared and noisy, so numbers are printed, not
asserted. Each room exposes ``run_benchmarks() -> list[BenchResult]`` in its bench module.
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import time
from pathlib import Path

from ..benchtools import BenchResult

ROOMS = [
    "quadrecover.world.bench",
    "quadrecover.world.camera",
    "quadrecover.onboard.estimation.bench",
    "quadrecover.onboard.estimation.vio_bench",
    "quadrecover.onboard.bench",
    "quadrecover.onboard.vision.bench",
    "quadrecover.campaign.bench",
]


def add_parser(sub):
    from .main import add_verb

    p = add_verb(
        sub,
        "bench",
        help="time the physics step, the on-board tick, rendering, VO and whole throws",
        description="Every room's benchmarks in one run, so that ratios are comparable (printed, never "
        "asserted: the machines are shared and noisy).",
        examples=["quadrecover bench", "quadrecover bench --only onboard,throw --json bench.json"],
    )
    p.add_argument(
        "--only",
        default="",
        metavar="TEXT,...",
        help="comma-separated substrings of room modules to run, 'throw' for the whole throws (default: all)",
    )
    p.add_argument("--no-throws", action="store_true", help="skip the whole-throw real-time factors")
    p.add_argument(
        "--json",
        type=Path,
        default=None,
        metavar="FILE",
        help="also write the results to this JSON file (default: none)",
    )
    return p


# a world that once kept the throw in Python: wind, a gust while it flies, a sloped ground
GUSTY_SLOPE = {
    "wind.mean_W": [1.0, 0.5, 0.0],
    "wind.gust_W": [0.0, 2.0, 0.0],
    "wind.gust_start": 3.0,
    "wind.gust_duration": 1.0,
    "ground.slope_deg": 4.0,
}


def throw_real_time_factor(
    vo: str,
    duration: float = 10.0,
    repeats: int = 1,
    world_set: dict | None = None,
    what: str = "",
    binning: int | None = None,
) -> BenchResult:
    """Simulated seconds per wall second of one whole throw (hand phase included): the median
    of ``repeats`` runs; the p90 column is the slowest run's factor. ``world_set``: the world's
    overrides (``--world-set``), named by ``what``; ``binning``: the camera's (run_throw's)."""
    import statistics

    from ..sim import run_throw
    from ..world.scenario import throw_for_index
    from ..world.spec import world_spec

    world = world_spec(world_set) if world_set else None

    scenario = throw_for_index("indoor", 0, 0)
    # warm-up: numba's cache load and, with a camera, the ground atlas (about 1.2 s, built once
    # per process and cached) are one-time costs, not per-throw ones. With vision it flies to
    # the lock (indoor throw 0 locks 1.2 s after release): the EKF's kernels load at its first
    # fusion (about 0.2 s, once per process), which a shorter warm-up left in the measured run
    run_throw(scenario, seed=0, vo=vo, duration=0.5 if vo == "none" else 3.0, world=world, binning=binning)
    factors = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = run_throw(scenario, seed=0, vo=vo, duration=duration, world=world, binning=binning)
        factors.append((duration + result.t_release) / (time.perf_counter() - t0))
    simulated = duration + result.t_release
    if vo != "none" and binning is None:
        from ..world.camera import load_camera_config

        binning = load_camera_config()[0].binning
    aim = "aim >= 100x" if vo == "none" else ("aim >= 12x" if binning == 1 else "aim >= 20x")
    size = "" if vo == "none" else (", 752x480" if binning == 1 else f", binned {binning}x{binning}")
    return BenchResult(
        f"whole throw, vo={vo}{size}{what} ({simulated:.1f} s simulated)",
        statistics.median(factors),
        min(factors),
        "x real time",
        repeats,
        aim,
    )


def format_results(results: list[BenchResult], width: int = 80) -> list[str]:
    """The results as text lines of at most ``width`` characters: each benchmark's name on its
    own lines, its numbers indented below (a table's six columns wrap into unreadable cells in
    an 80-column terminal)."""
    import textwrap

    width = max(width, 40)
    lines = ["quadrecover bench (one run, same machine)"]
    for r in results:
        lines.append("")
        lines += textwrap.wrap(r.name, width)
        numbers = f"median {r.median:.2f} {r.unit}, p90 {r.p90:.2f} {r.unit}, n {r.n}"
        lines += textwrap.wrap(
            numbers + (f"; {r.note}" if r.note else ""),
            width,
            initial_indent="    ",
            subsequent_indent="    ",
        )
    return lines


def run(args) -> int:
    from rich.console import Console

    if args.json is not None and (args.json.is_dir() or not args.json.parent.is_dir()):
        from .main import UserError

        raise UserError(f"--json {args.json}: not a file in an existing folder")
    only = [s for s in args.only.split(",") if s]
    results: list[BenchResult] = []
    console = Console()
    for room in ROOMS:
        if only and not any(s in room for s in only):
            continue
        try:
            module = importlib.import_module(room)
        except ModuleNotFoundError as exc:
            if exc.name == room:
                console.print(f"[yellow]{room}: not present[/]")
                continue
            raise
        console.print(f"running {room} ...")
        results.extend(module.run_benchmarks())
    if not args.no_throws and (not only or any(s in "throw" for s in only)):
        console.print("running whole throws ...")
        for vo, binning in (("none", None), ("own", 1), ("own", 2), ("svo", 1), ("svo", 2)):
            try:  # a throw without vision takes about 0.1 s: the median of 9 is stable; with vision, of 3
                results.append(throw_real_time_factor(vo, repeats=9 if vo == "none" else 3, binning=binning))
            except (ImportError, ValueError) as exc:
                console.print(f"[yellow]whole throw vo={vo}: unavailable ({exc})[/]")
        results.append(
            throw_real_time_factor("none", repeats=9, world_set=GUSTY_SLOPE, what=", gust, 4 deg slope")
        )
    print("\n".join(format_results(results, console.width)))
    if args.json:
        args.json.write_text(json.dumps([dataclasses.asdict(r) for r in results], indent=1))
    return 0
