"""``quadrecover sweep``: the same throws in worlds that differ in one true parameter."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ..analysis.sweep import (
    SWEEP_FILE,
    folder_name,
    parse_values,
    plotted,
    scaled,
    sweep_table,
    write_sweep_outputs,
)
from ..campaign.spec import CONTROLLERS, ENVELOPES, VOS
from .campaign import add_envelope_scale_argument, add_world_arguments, parse_overrides, world_overrides_of


def add_parser(subparsers) -> argparse.ArgumentParser:
    from .main import add_verb, count_int, seed_int

    p = add_verb(
        subparsers,
        "sweep",
        help="one-parameter sweep of the world's truth: success against the value (table and plot)",
        description="Fly throws 0..N-1 of an envelope once per value of one world parameter (the stack "
        "keeps its belief), one campaign per value in DIR/<param>=<value>/, then write DIR/sweep.csv "
        "and DIR/sweep.png. `quadrecover config --list` lists the parameters (the --world-set keys).",
        examples=[
            "quadrecover sweep --param vehicle.mass --factors 0.8,1,1.2 --throws 100",
            'quadrecover sweep --param wind.mean_W --values "[0,0,0]" "[2,0,0]" --throws 50',
        ],
    )
    p.add_argument("--param", required=True, help="dotted key of the world's parameters, e.g. vehicle.mass")
    values = p.add_mutually_exclusive_group(required=True)
    values.add_argument(
        "--values",
        nargs="+",
        metavar="V",
        help="the world's values (YAML: 0.52 or [0.05,0,0]; or one list 0.4,0.5)",
    )
    values.add_argument(
        "--factors",
        nargs="+",
        metavar="F",
        help="factors of the nominal value (element-wise for vectors), e.g. 0.8,1,1.2",
    )
    p.add_argument(
        "--throws", type=count_int, required=True, help="throws per value, >= 1 (the same throws for each)"
    )
    p.add_argument("--envelope", choices=ENVELOPES, default="outdoor", help="throw envelope")
    add_envelope_scale_argument(p)
    p.add_argument("--seed", type=seed_int, default=0, help="master seed")
    p.add_argument("--vo", choices=VOS, default="none", help="visual odometry (none: stages 1-3)")
    p.add_argument("--controller", choices=CONTROLLERS, default="paper", help="on-board logic to fly")
    p.add_argument("--duration", type=float, default=10.0, help="simulated seconds per throw")
    p.add_argument(
        "--set",
        nargs="*",
        default=None,
        metavar="KEY=VALUE",
        dest="overrides",
        help="on-board overrides, as on campaign (default: none)",
    )
    add_world_arguments(p, spread=False)
    p.add_argument(
        "--workers", type=count_int, default=None, help="local worker processes (default: all CPUs)"
    )
    p.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        help="sweep directory (default: sweeps/<param>-<envelope>-<vo>-s<seed>)",
    )
    p.add_argument("--resume", action="store_true", help="continue the sweep in --out")
    p.add_argument(
        "--compare",
        nargs="*",
        default=(),
        metavar="DIR[=LABEL]",
        help="other sweeps of the same parameter to draw beside this one in sweep.png",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    return p


def _nominal(param: str):
    from ..world.spec import nominal_data
    from .main import UserError

    node = nominal_data()
    for part in param.split("."):
        if not isinstance(node, dict) or part not in node:
            raise UserError(f"--param {param}: not a key of the world's parameters")
        node = node[part]
    return node


def run(args) -> int:
    from ..campaign.runner import run_campaign
    from ..campaign.spec import CampaignSpec, read_spec
    from ..config import ConfigError
    from ..world.spec import check_world_overrides
    from .main import UserError

    nominal = _nominal(args.param)
    scale = 1.0 if args.envelope_scale is None else args.envelope_scale
    if args.factors is not None:
        factors = parse_values(args.factors)
        world_values = [scaled(nominal, f) for f in factors]
        xs = [float(f) for f in factors]
        nominal_x = 1.0
    else:
        factors = None
        world_values = parse_values(args.values)
        xs = [plotted(v) for v in world_values]
        nominal_x = plotted(nominal) if isinstance(nominal, int | float | list) else None
    base_world = world_overrides_of(args) or {}
    if args.param in base_world:
        raise UserError(f"--world-set {args.param}: that is the swept parameter")
    for v in world_values:
        try:
            check_world_overrides({**base_world, args.param: v})
        except ConfigError as exc:
            raise UserError(f"--param {args.param}: {exc}") from None
    config_overrides = parse_overrides(args.overrides) if args.overrides is not None else {}
    if config_overrides and args.controller == "paper":
        from ..onboard.stack import OnboardConfig

        OnboardConfig.load(overrides=config_overrides)

    out = Path(args.out or f"sweeps/{args.param}-{args.envelope}-{args.vo}-s{args.seed}")
    meta = {
        "param": args.param,
        "values": world_values,
        "factors": factors,
        "nominal": nominal,
        "nominal_x": nominal_x,
        "envelope": args.envelope,
        "envelope_scale": scale,
        "vo": args.vo,
        "controller": args.controller,
        "seed": args.seed,
        "throws": args.throws,
        "duration": args.duration,
        "config_overrides": config_overrides,
        "world_overrides": base_world,
    }
    meta_file = out / SWEEP_FILE
    if meta_file.is_file():
        if not args.resume:
            raise UserError(f"{out} already holds a sweep; use --resume to continue it or pick another --out")
        stored = json.loads(meta_file.read_text())
        differing = [k for k in meta if k != "throws" and stored.get(k) != json.loads(json.dumps(meta[k]))]
        if differing:
            raise UserError(f"--resume: {', '.join(differing)} differ from {meta_file}")
    out.mkdir(parents=True, exist_ok=True)
    meta_file.write_text(json.dumps(meta, indent=1))
    args.resume_out = out  # a Ctrl-C from here on prints the command that continues (cli.main)

    points = []
    for v, x in zip(world_values, xs, strict=True):
        folder = folder_name(args.param, v)
        resume = (out / folder / "campaign.json").is_file()
        spec = CampaignSpec(
            envelope=args.envelope,
            envelope_scale=scale,
            throws=args.throws,
            seed=args.seed,
            vo=args.vo,
            controller=args.controller,
            duration=args.duration,
            config_overrides=config_overrides,
            world_overrides={**base_world, args.param: v},
            # as the folder's campaign flew (one from before this setting flew the whole duration)
            stop_when_decided=read_spec(out / folder).stop_when_decided if resume else True,
        )
        r = run_campaign(
            spec,
            out / folder,
            workers=args.workers,
            resume=resume,
            progress=not args.quiet,
        )
        points.append({"value": v, "x": x, "folder": folder})
        row = sweep_table(out, points[-1:]).iloc[0]
        print(
            f"{args.param} = {json.dumps(v)}: {row.recovered}/{row.judged} recovered = {100 * row.rate:.1f} % "
            f"[95 % CI {100 * row.lo:.1f}, {100 * row.hi:.1f}], {row.errors} errors "
            f"({r.throws_per_minute:.0f} throws/min)"
        )
    compare = [
        (c.partition("=")[2] or Path(c.partition("=")[0]).name, Path(c.partition("=")[0]))
        for c in args.compare
    ]
    table, png = write_sweep_outputs(out, meta, points, compare)
    print(f"sweep: {out / 'sweep.csv'}, {png}")
    return 0
