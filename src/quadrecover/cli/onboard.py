"""``quadrecover onboard --mavlink URL``: the stack as a companion process (bridge/companion.py)."""

from __future__ import annotations

from pathlib import Path

from ..config import BINNINGS
from .campaign import add_preset_argument, add_set_argument, parse_overrides, preset_of


def add_parser(sub):
    from .main import add_verb

    p = add_verb(
        sub,
        "onboard",
        help="the stack as a companion computer: MAVLink to a PX4/ArduPilot flight controller (or the "
        "simulated vehicle of `quadrecover world` and `quadrecover throw --link mavlink`)",
        examples=[
            "quadrecover onboard --mavlink udpin:127.0.0.1:14540 --log runs/onboard.tlog",
            "quadrecover onboard --mavlink serial:/dev/ttyACM0:921600 --arm",
            "quadrecover onboard --mavlink udpout:127.0.0.1:14540 --imu-message SCALED_IMU",
        ],
    )
    p.add_argument(
        "--mavlink",
        required=True,
        metavar="URL",
        help="udpin:127.0.0.1:14540, udpout:127.0.0.1:14540, serial:/dev/ttyACM0:921600, ...",
    )
    p.add_argument("--arm", action="store_true", help="switch to offboard and arm by itself (default: never)")
    p.add_argument(
        "--telemetry-every",
        type=int,
        default=5,
        metavar="N",
        help="send the telemetry the simulation judges (DEBUG_FLOAT_ARRAY) every N IMU samples (default 5)",
    )
    p.add_argument(
        "--log",
        type=Path,
        default=None,
        metavar="FILE",
        help="write every message received and sent here (.tlog; default: none)",
    )
    p.add_argument(
        "--idle-exit",
        type=float,
        default=None,
        metavar="S",
        help="exit after S s of wall time without an IMU sample, once one arrived (default: run until stopped)",
    )
    p.add_argument(
        "--silence-timeout",
        type=float,
        default=0.2,
        metavar="S",
        help="no IMU sample for S s of wall time: link lost, nothing commanded until samples return (default 0.2)",
    )
    p.add_argument(
        "--frames",
        default=None,
        metavar="URL",
        help="camera frames from tcp://127.0.0.1:PORT (bridge/frames.py; loopback only), fed to the vision "
        "front-end; default: none (stages 1-3)",
    )
    p.add_argument(
        "--vo",
        choices=["own", "svo", "none"],
        default=None,
        help="visual odometry back-end for the frames (default: params/vision.yaml's with --frames, else none)",
    )
    p.add_argument(
        "--binning",
        type=int,
        choices=BINNINGS,
        default=None,
        help="the camera's on-sensor binning the frames come with (default: params/vision.yaml's calibration.binning, 2)",
    )
    p.add_argument(
        "--imu-message",
        choices=["HIGHRES_IMU", "SCALED_IMU"],  # bridge.mavlink.IMU_MESSAGES
        default="HIGHRES_IMU",
        help="the IMU message to request and read: HIGHRES_IMU (PX4) or SCALED_IMU (ArduPilot; "
        "RAW_IMU is not read, its raw counts have no known scale)",
    )
    timeouts = p.add_mutually_exclusive_group()
    timeouts.add_argument(
        "--stage-timeouts",
        default=None,
        metavar="STAGE=S,...",
        help="a recovery stage lasting longer than S s of IMU time: log stage_timeout, force a disarm "
        "and stop commanding (default: 1=2.0,2=5.0)",
    )
    timeouts.add_argument(
        "--no-stage-timeouts", action="store_true", help="no stage timeouts (the other fail-safes stay)"
    )
    add_set_argument(p)
    add_preset_argument(p)
    return p


def run(args) -> int:
    from ..bridge.companion import Companion
    from ..bridge.mavlink import connect, mav
    from ..onboard.stack import OnboardConfig, OnboardStack
    from ..vehicle import load_vehicle
    from .main import UserError

    overrides = {**preset_of(args), **(parse_overrides(args.overrides) if args.overrides else {})}
    overrides["stack.output"] = "rates_thrust"  # an autopilot owns the rate loop and the mixer
    if args.telemetry_every < 1:
        raise UserError(f"--telemetry-every must be >= 1, got {args.telemetry_every}")
    if not args.silence_timeout > 0.0:
        raise UserError(f"--silence-timeout must be > 0, got {args.silence_timeout}")
    from ..bridge.companion import STAGE_TIMEOUTS, parse_stage_timeouts

    stage_timeouts = STAGE_TIMEOUTS
    if args.no_stage_timeouts:
        stage_timeouts = {}
    elif args.stage_timeouts is not None:
        try:
            stage_timeouts = parse_stage_timeouts(args.stage_timeouts)
        except ValueError as exc:
            raise UserError(f"--stage-timeouts: {exc}") from None
    receiver = None
    if args.frames is not None:
        from ..bridge.frames import FrameReceiver

        try:
            receiver = FrameReceiver(args.frames)
        except ValueError as exc:
            raise UserError(f"--frames: {exc}") from None
    vo = args.vo
    if vo is None:
        from ..onboard.vision_pipeline import default_vo

        vo = default_vo() if receiver is not None else "none"
    if vo != "none" and receiver is None:
        raise UserError(f"--vo {vo} needs camera frames: --frames tcp://127.0.0.1:PORT")
    vehicle = load_vehicle()
    vision = None
    if vo != "none":
        from ..onboard.vision_pipeline import make_vision

        vision = make_vision(vo, args.binning)
    elif args.binning is not None:
        raise UserError("--binning is the camera's: it needs --frames and a --vo other than none")
    stack = OnboardStack(vehicle, OnboardConfig.load(overrides=overrides), vision=vision)
    if vision is not None:
        vision.bind(stack.attitude, stack.height)  # as sim.make_stack does in process
    Companion.warm_up(stack, vo, args.binning)
    try:
        conn = connect(args.mavlink, mav.MAV_COMP_ID_ONBOARD_COMPUTER)
    except (OSError, ValueError) as exc:
        raise UserError(f"--mavlink {args.mavlink}: {exc}") from None
    comp = Companion(
        conn,
        stack,
        arm=args.arm,
        telemetry_every=args.telemetry_every,
        log_path=args.log,
        silence_timeout=args.silence_timeout,
        frames=receiver,
        imu_message=args.imu_message,
        stage_timeouts=stage_timeouts,
    )
    import signal

    def stop(signum, frame):  # a terminated companion still closes its log (run's finally)
        raise SystemExit(0)

    signal.signal(signal.SIGTERM, stop)
    return comp.run(idle_exit=args.idle_exit)
