"""``quadrecover throw``: simulate one throw on built-in defaults and write its plots and logs."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ..config import ConfigError
from .campaign import (
    add_envelope_scale_argument,
    add_preset_argument,
    add_world_arguments,
    fitting_duration,
    preset_of,
    world_overrides_of,
)
from .main import UserError, index_int, seed_int


def add_parser(sub):
    p = sub.add_parser(
        "throw", help="simulate one throw: stage timeline, Fig. 6-8 plots, CSV log, JSON summary"
    )
    p.add_argument("--seed", type=index_int, default=0, help="throw index / random seed (default 0)")
    p.add_argument(
        "--envelope", choices=["indoor", "outdoor"], default="indoor", help="throw envelope to draw from"
    )
    add_envelope_scale_argument(p)
    add_preset_argument(p)
    p.add_argument("--out", type=Path, default=Path("runs/throw"), help="output folder (default runs/throw)")
    p.add_argument(
        "--vo",
        choices=["own", "svo", "none"],
        default=None,
        help="visual odometry back-end; 'none' flies stages 1-3 only (default: the project's default back-end)",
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
        help="stage-1 thrust: the paper's fixed c = g, shaped by tilt, or tilt-shaped braking (default, control.yaml)",
    )
    p.add_argument(
        "--controller", choices=["paper", "ardupilot"], default="paper", help="on-board logic to fly"
    )
    add_world_arguments(p)
    p.add_argument("--campaign", type=Path, default=None, help="re-fly throw --index of this campaign folder")
    p.add_argument("--index", type=index_int, default=None, help="with --campaign: which throw")
    p.add_argument(
        "--master-seed", type=seed_int, default=0, help="master seed the throw is drawn with (default 0)"
    )
    p.add_argument(
        "--save-frames", type=int, default=0, help="save this many camera frames as PNG (vision runs)"
    )
    p.add_argument(
        "--faults",
        nargs="*",
        default=(),
        metavar="FAULT",
        help="faults and commanded flights, e.g. camera_blackout, flip, textureless_patch, "
        "range_sunlight (name[:arg:...], see world/faults.py)",
    )
    return p


def run(args) -> int:
    from rich.console import Console
    from rich.table import Table

    from ..analysis import plots
    from ..sim import run_throw, stage_entries, throw_seed
    from ..world.scenario import throw_for_index

    console = Console()
    if args.duration is not None and (not args.duration > 0 or not math.isfinite(args.duration)):
        raise UserError(f"--duration must be a positive number of seconds, got {args.duration}")
    overrides: dict = preset_of(args)
    if args.stage1_thrust:
        overrides["control.thrust.stage1_thrust"] = args.stage1_thrust
    out: Path = args.out
    if args.campaign is not None:
        if args.index is None:
            raise UserError("--campaign needs --index")
        from ..campaign.store import load_scenario

        try:
            scenario, settings = load_scenario(args.campaign, args.index)
        except (ValueError, FileNotFoundError) as exc:
            raise UserError(str(exc)) from None
        if overrides:
            settings["config_overrides"] = {**(settings["config_overrides"] or {}), **overrides}
        label = f"campaign {args.campaign} throw #{args.index}"
        envelope, master_seed, index = scenario.envelope, None, args.index
        if (
            args.world_overrides is not None
            or args.vehicle_spread is not None
            or args.envelope_scale is not None
        ):
            raise UserError(
                "--campaign re-flies the campaign's own world: no --world-set, --vehicle-spread or --envelope-scale"
            )
    else:
        vo = args.vo or default_vo()
        envelope, master_seed, index = args.envelope, args.master_seed, args.seed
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
        }
        label = f"{envelope} #{index} (master seed {master_seed})"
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
    result = run_throw(
        scenario,
        record=True,
        save_frames=(out / "frames", args.save_frames) if args.save_frames > 0 else None,
        **settings,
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
    plots.fig_height(log, stages, tr, out / "fig6_height.png")
    plots.fig_attitude(log, stages, tr, out / "fig8_roll_pitch.png")
    plots.fig_throw_overview(log, stages, tr, out / "overview.png")
    if vo != "none":
        plots.fig_velocity(log, stages, tr, out / "fig7_velocity.png")
        plots.fig_position(log, stages, tr, out / "position.png", result.patches)
    result.log.to_csv(out / "log.csv", index=False)  # as the stack saw it (its own frame)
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
    shown = {k: v for k, v in settings.items() if k != "world"}
    summary["settings"] = {
        "envelope": envelope,
        "envelope_scale": args.envelope_scale or 1.0,
        "master_seed": master_seed,
        "index": index,
        **shown,
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=1, default=_json_default))
    console.print(
        f"wrote {out}/: fig6_height.png fig8_roll_pitch.png overview.png"
        + (" fig7_velocity.png position.png" if vo != "none" else "")
        + " log.csv summary.json truth.tum"
        + (" estimate.tum" if (out / "estimate.tum").exists() else "")
    )
    return 0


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
    "summary.json",
    "truth.tum",
    "estimate.tum",
)


def _remove_old_outputs(out: Path) -> None:
    for name in THROW_OUTPUTS:
        (out / name).unlink(missing_ok=True)
    for frame in (out / "frames").glob("frame_*.png"):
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
