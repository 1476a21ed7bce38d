"""``quadrecover best-flight``: could any controller have saved these throws?

For each throw, searches for a rotor-command sequence that recovers it through the
simulator's own dynamics (``analysis/best_flight.py``), starting from the stack's commands.
Found = recoverable (shown); not found = unknown (the search is local). With
``--campaign`` each throw is flown as that campaign flew it: in its true world (a spread's
vehicle, ground and wind), and the search flies that true vehicle, not the stack's belief.
"""

from __future__ import annotations

import functools
import json
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from .main import UserError, add_renamed, add_verb, index_int, seed_int


def add_parser(sub):
    p = add_verb(
        sub,
        "best-flight",
        help="search a recovering rotor-command sequence for given throws",
        description="For each throw (--index of the envelope drawn from --seed, or every failed throw of "
        "--campaign), search rotor commands that recover it through the simulator's dynamics, starting from "
        "the stack's commands: found = recoverable, not found = unknown (the search is local).",
        examples=[
            "quadrecover best-flight --campaign runs/c --workers 2 --json runs/c/best.json",
            "quadrecover best-flight --seed 0 --index 58 265",
        ],
    )
    p.add_argument(
        "--envelope",
        choices=["indoor", "outdoor"],
        default=None,
        help="throw envelope (default outdoor; with --campaign its own)",
    )
    p.add_argument(
        "--seed",
        type=seed_int,
        default=None,
        help="master seed of the throws (default 0; with --campaign its own)",
    )
    add_renamed(p, "--master-seed", "the master seed is --seed S")
    p.add_argument("--index", type=index_int, nargs="*", default=[], help="throw indices")
    p.add_argument(
        "--campaign",
        type=Path,
        default=None,
        metavar="DIR",
        help="take envelope, seed, true worlds and the failed throws of this campaign (default: none)",
    )
    p.add_argument(
        "--physics-only",
        action="store_true",
        help="rotors may act from release (default: idle for the stack's launch latency first, as (29) needs)",
    )
    p.add_argument("--workers", type=int, default=1, help="processes searching in parallel")
    p.add_argument(
        "--json",
        type=Path,
        default=None,
        metavar="FILE",
        help="also write the rows to this JSON file (default: none)",
    )
    return p


def run(args) -> int:
    from rich.console import Console
    from rich.progress import track
    from rich.table import Table

    from ..analysis.best_flight import best_flight_of_throw

    envelope, seed, indices = args.envelope or "outdoor", args.seed or 0, list(args.index)
    campaign = None
    if args.campaign is not None:
        if args.envelope is not None or args.seed is not None:
            raise UserError("--campaign flies the campaign's own envelope and seed: no --envelope or --seed")
        from ..campaign.spec import read_spec
        from ..campaign.store import load_results

        if not (args.campaign / "campaign.json").is_file():
            raise UserError(f"{args.campaign} is not a campaign folder (no campaign.json)")
        campaign = read_spec(args.campaign)
        envelope, seed = campaign.envelope, campaign.seed
        df = load_results(args.campaign)
        indices += [int(i) for i in df.loc[df.success == 0, "idx"]]
    if not indices:
        raise UserError("give --index N ... or --campaign DIR")
    if args.workers < 1:
        raise UserError("--workers must be at least 1")
    todo = sorted(set(indices))
    search = functools.partial(
        best_flight_of_throw, envelope, seed, detection=not args.physics_only, campaign=campaign
    )
    if args.workers == 1:
        rows = [search(i) for i in track(todo, description="searching")]
    else:
        with ProcessPoolExecutor(args.workers) as pool:
            rows = list(track(pool.map(search, todo), total=len(todo), description="searching"))
    where = "each throw's true world" if campaign is not None else "the nominal world"
    table = Table(
        title=f"best flight found, {envelope} seed {seed}, in {where}"
        + (" (physics only)" if args.physics_only else "")
    )
    for col in (
        "throw",
        "thrust/weight",
        "stack, stages 1-3",
        "rotors idle",
        "best flight recovers",
        "its lowest",
        "its end: z, vz, tilt",
    ):
        table.add_column(col)
    for r in rows:
        table.add_row(
            str(r["index"]),
            f"{r['thrust_to_weight']:.2f}",
            r["stack_outcome"],
            f"{1000 * r['idle_time_s']:.0f} ms",
            "yes" if r["best_flight_recovers"] else "not found",
            f"{r['lowest_height_m']:.3f} m",
            f"{r['final_height_m']:.2f} m, {r['final_vz_mps']:+.2f} m/s, {r['final_tilt_deg']:.0f} deg",
        )
    Console().print(table)
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0
