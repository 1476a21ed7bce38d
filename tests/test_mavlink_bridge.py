"""The stack on a MAVLink link (bridge/): a throw flown between a companion process and the
simulated vehicle over loopback UDP, the messages on the wire, the companion's fail-safes.
Only 127.0.0.1; every wait is bounded."""

from __future__ import annotations

import contextlib
import socket
import threading
import time

import numpy as np
import pytest

from quadrecover.bridge.companion import Companion
from quadrecover.bridge.mavlink import FLU_FRD, connect, mav, mavutil
from quadrecover.onboard.stack import OnboardConfig, OnboardStack
from quadrecover.vehicle import load_vehicle


def _port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_a_throw_over_mavlink_recovers_as_in_process_and_the_wire_carries_what_it_should(tmp_path):
    """Lock-step, outdoor seed 3, --vo none: the same outcome and stage sequence as the
    in-process rates_thrust throw; the companion's .tlog decodes with pymavlink into the
    expected types at the expected rates and units."""
    from quadrecover.cli.main import main
    from quadrecover.sim import Outcome, run_throw, throw_seed
    from quadrecover.world.scenario import throw_for_index

    out = tmp_path / "mv"
    argv = ["throw", "--link", "mavlink", "--vo", "none", "--envelope", "outdoor", "--index", "3"]
    assert main([*argv, "--duration", "3", "--out", str(out)]) == 0
    import json

    summary = json.loads((out / "summary.json").read_text())
    assert summary["outcome"] == "recovered"
    local = run_throw(
        throw_for_index("outdoor", 0, 3),
        seed=throw_seed(0, 3),
        duration=3.0,
        config_overrides={"stack.output": "rates_thrust"},
    )
    assert local.outcome is Outcome.RECOVERED
    assert summary["t_stage_s"].keys() == local.summary()["t_stage_s"].keys()
    # the wire, both directions, as the companion logged it
    log = mavutil.mavlink_connection(str(out / "mavlink.tlog"), dialect="common")
    seen: dict[str, list] = {}
    while (m := log.recv_match()) is not None:
        seen.setdefault(m.get_type(), []).append(m)
    imu, sp, rng = seen["HIGHRES_IMU"], seen["SET_ATTITUDE_TARGET"], seen["DISTANCE_SENSOR"]
    span = (imu[-1].time_usec - imu[0].time_usec) * 1e-6
    assert len(imu) / span == pytest.approx(500.0, rel=0.01)
    assert len(rng) / span == pytest.approx(200.0, rel=0.02)
    assert len(sp) == len(imu)  # one setpoint answers each sample (lock-step)
    assert {m.time_boot_ms for m in sp} == {round(m.time_usec / 1000) for m in imu}
    # units and frames: held in the hand, the specific force is g (m/s²) and, in FRD, points
    # along the body's true "up" turned to FRD: the log's attitude says which way
    acc = np.array([[m.xacc, m.yacc, m.zacc] for m in imu[:200]])
    assert np.linalg.norm(acc, axis=1).mean() == pytest.approx(9.81, abs=0.3)
    import pandas as pd

    truth = pd.read_csv(out / "log.csv").iloc[:200]
    from scipy.spatial.transform import Rotation

    R = Rotation.from_quat(truth[["qx", "qy", "qz", "qw"]].to_numpy())
    up_flu = R.inv().apply([0.0, 0.0, 9.81])  # what a held accelerometer reads, body FLU
    np.testing.assert_allclose(acc.mean(axis=0), (up_flu * FLU_FRD).mean(axis=0), atol=0.5)
    # ATTITUDE at 50 Hz, the vehicle's own estimate (the paper's estimator on the samples it
    # sends): held in the hand, the down direction its roll and pitch give (FRD body, NED) is
    # the companion's own IMU estimate's within 0.2 deg (the same law on the same samples), and
    # the true one within 8 deg (the estimator's error in the moving hand; a wrong axis
    # convention would be tens of degrees). Directions, not Euler angles: the hand holds it
    # near 90 deg of pitch, where those are ill-conditioned.
    att = seen["ATTITUDE"]
    assert len(att) / span == pytest.approx(50.0, rel=0.02)
    from quadrecover.bridge.mavlink import frd_ned_rotation

    held = [m for m in att if m.time_boot_ms <= 1000 * truth["t"].iloc[-1]]
    assert len(held) >= 15
    t_log = truth["t"].to_numpy()

    def angle(a, b):
        return np.degrees(np.arccos(np.clip(a @ b, -1.0, 1.0)))

    def down(q_WB):
        return frd_ned_rotation(q_WB).inv().apply([0.0, 0.0, 1.0])

    for m in held:
        row = truth.iloc[int(np.argmin(np.abs(t_log - m.time_boot_ms * 1e-3)))]
        sent = Rotation.from_euler("ZYX", [m.yaw, m.pitch, m.roll]).inv().apply([0.0, 0.0, 1.0])
        assert angle(sent, down(row[["est_q_imu_w", "est_q_imu_x", "est_q_imu_y", "est_q_imu_z"]])) < 0.2
        assert angle(sent, down(row[["qw", "qx", "qy", "qz"]])) < 8.0
    assert all(m.type_mask == mav.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE for m in sp)
    assert all(0.0 <= m.thrust <= 1.0 for m in sp) and max(m.thrust for m in sp) > 0.2
    assert sp[0].thrust == 0.0  # armed idle before launch
    assert all(m.orientation == mav.MAV_SENSOR_ROTATION_PITCH_270 for m in rng)
    assert 50 < np.median([m.current_distance for m in rng]) < 500  # cm
    kinds = {m.command for m in seen.get("COMMAND_LONG", [])}
    assert {
        mav.MAV_CMD_SET_MESSAGE_INTERVAL,
        mav.MAV_CMD_DO_SET_MODE,
        mav.MAV_CMD_COMPONENT_ARM_DISARM,
    } <= kinds
    assert any(m.type == mav.MAV_TYPE_ONBOARD_CONTROLLER for m in seen["HEARTBEAT"])


@pytest.mark.slow
def test_a_warmed_up_companion_loads_no_kernel_of_the_stack_in_flight():
    """In a fresh process (numba loads each kernel on its first call): after
    ``Companion.warm_up`` with vision, an indoor throw to the position lock calls no kernel of
    the on-board stack for the first time (before, the first fusion loaded a dozen, 0.2 s in
    which a real-time companion's IMU samples waited)."""
    import subprocess
    import sys

    code = """
import numba.core.dispatcher as D
from quadrecover.bridge.companion import Companion
from quadrecover.sim import make_stack, run_throw, throw_seed
from quadrecover.vehicle import load_vehicle
from quadrecover.world.scenario import throw_for_index
over = {"stack.output": "rates_thrust"}
stack = make_stack(load_vehicle(), vo="own", controller="paper", config_overrides=over)
Companion.warm_up(stack, "own")
first = []
load = D.Dispatcher._compile_for_args
def counted(self, *a, **k):
    if self.py_func.__module__.startswith("quadrecover.onboard"):
        first.append(self.py_func.__module__ + "." + self.py_func.__qualname__)
    return load(self, *a, **k)
D.Dispatcher._compile_for_args = counted
r = run_throw(throw_for_index("indoor", 0, 0), seed=throw_seed(0, 0), vo="own", duration=2.0,
              stack=stack, config_overrides=over)
print("locked" if r.summary()["t_lock_s"] is not None else "not locked", sorted(set(first)))
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().splitlines()[-1] == "locked []"


def test_in_real_time_a_setpoint_slower_than_the_sample_period_still_counts_its_latency():
    """A companion answering each sample 3 ms later (the IMU period is 2 ms): the real-time
    vehicle counts every answer's latency, each at least 3 ms, not only the answers that beat
    its next sample."""
    from quadrecover.bridge.vehicle import RemoteStack
    from quadrecover.messages import ImuSample
    from quadrecover.onboard.estimation.attitude import AttitudeEstimator
    from quadrecover.onboard.estimation.params import load_estimation_params

    # the vehicle's own estimator (its ATTITUDE stream) compiles on its first sample: before
    # the clock starts, or the stream falls seconds behind and goes out in one burst
    AttitudeEstimator(load_estimation_params().attitude).update_imu(
        ImuSample(0.002, np.zeros(3), np.array([0.0, 0.0, 9.81]))
    )
    port = _port()
    vehicle = RemoteStack(
        connect(f"udpin:127.0.0.1:{port}", mav.MAV_COMP_ID_AUTOPILOT1),
        OnboardConfig.load(overrides={"stack.output": "rates_thrust"}),
        lockstep=False,
    )
    comp = connect(f"udpout:127.0.0.1:{port}", mav.MAV_COMP_ID_ONBOARD_COMPUTER)
    stop = threading.Event()

    def answer_late():  # each sample's answer 3 ms after it arrived, however many are pending
        pending: list[tuple[float, int]] = []
        beat = 0.0
        while not stop.is_set():
            if time.monotonic() - beat > 0.5:
                comp.mav.heartbeat_send(mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                beat = time.monotonic()
            m = comp.recv_match(type="HIGHRES_IMU", blocking=True, timeout=0.0005)
            if m is not None:
                pending.append((time.monotonic() + 0.003, round(m.time_usec / 1000)))
            while pending and pending[0][0] <= time.monotonic():
                comp.mav.set_attitude_target_send(pending.pop(0)[1], 1, 1, 0, [1.0, 0, 0, 0], 0, 0, 0, 0.5)

    th = threading.Thread(target=answer_late, daemon=True)
    th.start()
    try:
        vehicle.wait_for_companion(5.0)
        for k in range(1, 201):
            vehicle.update_imu(ImuSample(0.002 * k, np.zeros(3), np.array([0.0, 0.0, 9.81])))
        time.sleep(0.05)
    finally:
        stop.set()
        th.join(timeout=5)
        vehicle.conn.close()
        comp.close()
    assert vehicle.n_samples == 200
    assert len(vehicle.latencies) >= 190  # the last few may still be on their way
    assert min(vehicle.latencies) >= 0.003


class _FakeVehicle:
    """A vehicle end in the test: heartbeats and IMU samples at 500 Hz of wall time."""

    def __init__(self, port: int):
        self.conn = connect(f"udpin:127.0.0.1:{port}", mav.MAV_COMP_ID_AUTOPILOT1)
        self.setpoints: list[tuple[float, object]] = []  # (wall time, message)
        self.commands: list = []
        self.acks: list = []

    def pump(self, seconds: float, imu: bool, t0: float = 0.0) -> float:
        """Send for ``seconds`` (IMU samples if ``imu``), collecting what comes back; returns sim t."""
        end = time.monotonic() + seconds
        t, k = t0, 0
        while time.monotonic() < end:
            if k % 250 == 0:
                self.conn.mav.heartbeat_send(
                    mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, mav.MAV_MODE_FLAG_SAFETY_ARMED, 0, 0
                )
            if imu:
                t += 0.002
                g = np.array([0.0, 0.0, 0.0]) * FLU_FRD
                a = np.array([0.0, 0.0, 9.81]) * FLU_FRD
                self.conn.mav.highres_imu_send(round(t * 1e6), *a, *g, 0, 0, 0, 0, 0, 0, 0, 63, 0)
            k += 1
            while (m := self.conn.recv_match(blocking=False)) is not None:
                if m.get_type() == "SET_ATTITUDE_TARGET":
                    self.setpoints.append((time.monotonic(), m))
                elif m.get_type() == "COMMAND_LONG":
                    self.commands.append(m)
                elif m.get_type() == "COMMAND_ACK":
                    self.acks.append(m)
            time.sleep(0.002)
        return t


def _companion(port: int):
    cfg = OnboardConfig.load(overrides={"stack.output": "rates_thrust"})
    stack = OnboardStack(load_vehicle(), cfg)
    Companion.warm_up(stack)
    return Companion(connect(f"udpout:127.0.0.1:{port}", mav.MAV_COMP_ID_ONBOARD_COMPUTER), stack)


@contextlib.contextmanager
def _linked(on_setpoint=None):
    """A fake vehicle and a companion stepping in a thread, connected (the companion's first
    heartbeat tells the udpin end where it is); ``on_setpoint(comp)`` on each setpoint sent."""
    port = _port()
    vehicle = _FakeVehicle(port)
    comp = _companion(port)
    if on_setpoint is not None:
        send = comp.conn.mav.set_attitude_target_send
        comp.conn.mav.set_attitude_target_send = lambda *a: on_setpoint(comp) or send(*a)
    stop = threading.Event()

    def run():
        while not stop.is_set():  # after a kill too: it keeps its heartbeat and log (run())
            comp.step(0.01)

    th = threading.Thread(target=run, daemon=True)
    th.start()
    try:
        deadline = time.monotonic() + 10.0
        while vehicle.conn.recv_match(blocking=True, timeout=0.1) is None and time.monotonic() < deadline:
            pass
        yield vehicle, comp
    finally:
        stop.set()
        th.join(timeout=5)


def test_the_companion_stops_commanding_within_a_quarter_second_of_the_vehicle_falling_silent():
    """Judged on the companion's own clock (a loaded machine delays both ends alike): it says
    the link is lost within 0.25 s of its last IMU sample and sends no setpoint from then until
    samples return."""
    sent: list[float] = []  # companion clock of each setpoint it sent
    with _linked(lambda comp: sent.append(comp.clock())) as (vehicle, comp):
        t = vehicle.pump(0.5, imu=True)
        assert len(sent) > 50  # it answers the samples
        vehicle.pump(0.6, imu=False)  # heartbeats only: the IMU stream has stopped
        lost = [e for e in comp.events if e[1] == "link_lost"]
        assert len(lost) == 1
        gap = float(lost[0][2].split("for ")[1].split(" s")[0])  # its last sample to the verdict
        assert 0.2 <= gap < 0.25
        vehicle.pump(0.3, imu=True, t0=t)  # samples again: it commands again and says so
        back = [e for e in comp.events if e[1] == "link_back"]
        assert len(back) == 1
        assert not [c for c in sent if lost[0][0] <= c < back[0][0]]
        assert any(c > back[0][0] for c in sent)


def test_a_kill_command_disarms_and_stops_every_setpoint():
    with _linked() as (vehicle, comp):
        t = vehicle.pump(0.3, imu=True)
        vehicle.conn.mav.command_long_send(
            1, mav.MAV_COMP_ID_ONBOARD_COMPUTER, mav.MAV_CMD_DO_FLIGHTTERMINATION, 0, 1, 0, 0, 0, 0, 0, 0
        )
        killed_at = time.monotonic()
        vehicle.pump(0.4, imu=True, t0=t)
        assert comp.killed and any(e[1] == "killed" for e in comp.events)
        disarm = [c for c in vehicle.commands if c.command == mav.MAV_CMD_COMPONENT_ARM_DISARM]
        assert disarm and disarm[-1].param1 == 0.0 and disarm[-1].param2 == 21196.0
        assert not [w for w, _ in vehicle.setpoints if w > killed_at + 0.1]
        # a flip asked of a killed companion: denied at once, and said so
        from quadrecover.bridge.mavlink import FLIP_COMMAND, send_command
        from quadrecover.messages import FlipCommand

        send_command(vehicle.conn, (1, mav.MAV_COMP_ID_ONBOARD_COMPUTER), FlipCommand(t, "roll", 1))
        vehicle.pump(0.2, imu=False)
        assert [m.result for m in vehicle.acks if m.command == FLIP_COMMAND] == [mav.MAV_RESULT_DENIED]
        assert any(e[1] == "command_rejected" and "killed" in e[2] for e in comp.events)


@pytest.mark.slow
def test_a_campaign_over_the_link_flies_the_in_process_campaigns_throws(tmp_path):
    """``campaign --link mavlink`` (lock-step, a companion per throw): outdoor throws 0-1 of seed
    3, --vo none, the same outcomes, failure classes and stage times as the same campaign in
    process with ``--set stack.output=rates_thrust`` (the spec it stores), with the setpoint
    latency stored per throw and no setpoint lost."""
    import pandas as pd

    from quadrecover.campaign.spec import read_spec
    from quadrecover.campaign.store import ResultStore
    from quadrecover.cli.main import main

    common = ["campaign", "--envelope", "outdoor", "--throws", "2", "--seed", "3", "--vo", "none"]
    common += ["--workers", "1", "--quiet", "--no-report"]
    assert main([*common, "--link", "mavlink", "--out", str(tmp_path / "link")]) == 0
    spec = read_spec(tmp_path / "link")
    assert (spec.link, spec.link_realtime, spec.config_overrides) == (
        "mavlink",
        False,
        {"stack.output": "rates_thrust"},
    )
    assert main([*common, "--set", "stack.output=rates_thrust", "--out", str(tmp_path / "here")]) == 0

    def rows(d):
        with ResultStore(d / "throws.sqlite") as store:
            return store.frame().set_index("idx").sort_index()

    link, here = rows(tmp_path / "link"), rows(tmp_path / "here")
    assert list(link["link"]) == ["mavlink"] * 2 and list(here["link"]) == ["inprocess"] * 2
    for col in ("outcome", "failure_class"):
        assert list(link[col]) == list(here[col])
    pd.testing.assert_frame_equal(
        link[[f"dt_stage{k}" for k in (1, 2, 3)]], here[[f"dt_stage{k}" for k in (1, 2, 3)]], atol=0.01
    )
    assert (link["link_timeouts"] == 0).all()
    assert ((link["link_latency_ms_median"] > 0) & (link["link_latency_ms_median"] < 100)).all()


def test_a_link_campaign_is_refused_what_the_link_cannot_carry():
    """Only what the link cannot carry: ground-station commands it carries (a flip below)."""
    from quadrecover.campaign.spec import CampaignSpec
    from quadrecover.config import ConfigError

    rates = {"stack.output": "rates_thrust"}
    with pytest.raises(ConfigError, match="stack.output: rates_thrust"):
        CampaignSpec("outdoor", 2, 0, vo="none", link="mavlink")
    with pytest.raises(ConfigError, match="link_realtime needs link mavlink"):
        CampaignSpec("outdoor", 2, 0, link_realtime=True)
    with pytest.raises(ConfigError, match="controller paper"):
        CampaignSpec("outdoor", 2, 0, controller="ardupilot", config_overrides=rates, link="mavlink")
    ok = CampaignSpec("outdoor", 2, 0, config_overrides=rates, link="mavlink", link_realtime=True)
    assert CampaignSpec.from_json(ok.to_json()) == ok
    flips = CampaignSpec("outdoor", 2, 0, faults=("flip",), config_overrides=rates, link="mavlink")
    assert CampaignSpec.from_json(flips.to_json()) == flips


def test_ground_station_commands_cross_the_wire_as_sent_and_bad_ones_are_refused_by_field():
    """send_command -> command_of: a flip's axis and direction and a move's forward and left
    (FRD's y is right) arrive as sent, at the receiver's time; a bad axis, direction, frame or
    height is refused naming the field."""
    import dataclasses

    from pymavlink.dialects.v20 import common

    from quadrecover.bridge.mavlink import command_of, send_command
    from quadrecover.messages import FlipCommand, MoveCommand

    class Wire:  # a connection whose bytes are kept: .mav packs, .sent holds each frame
        def __init__(self):
            self.sent = []
            self.mav = common.MAVLink(self, srcSystem=1, srcComponent=1)

        def write(self, buf):
            self.sent.append(bytes(buf))

    w, reader = Wire(), common.MAVLink(None)
    for cmd in (FlipCommand(1.0, "pitch", -1), FlipCommand(1.0, "roll", 1), MoveCommand(1.0, 1.5, -0.25)):
        send_command(w, (1, 191), cmd)
        msg = reader.parse_char(w.sent[-1])
        assert (msg.target_system, msg.target_component) == (1, 191)
        assert command_of(msg, 2.5) == (dataclasses.replace(cmd, t=2.5), "")  # at the receiver's time
    flip = common.MAVLink_command_long_message(1, 191, 31010, 0, 2.0, 1.0, 0, 0, 0, 0, 0)
    assert "param1 (axis)" in command_of(flip, 0.0)[1]
    flip.param1, flip.param2 = 0.0, 0.5
    assert "param2 (direction)" in command_of(flip, 0.0)[1]
    move = reader.parse_char(w.sent[-1])
    move.coordinate_frame = common.MAV_FRAME_LOCAL_NED
    assert "coordinate_frame" in command_of(move, 0.0)[1]
    move.coordinate_frame, move.z = common.MAV_FRAME_BODY_OFFSET_NED, -1.0
    assert "z 0" in command_of(move, 0.0)[1]
    with pytest.raises(TypeError):
        send_command(w, (1, 191), "flip")


def test_a_companion_gives_a_command_to_its_stack_at_the_next_sample_and_answers_a_flip():
    """A flip and a move from the vehicle's side reach the companion's stack on the next IMU
    sample's clock; on the ground (stage 0) the stack refuses both, the flip is answered
    DENIED, and both refusals come back as the stack's events."""
    from quadrecover.bridge.mavlink import FLIP_COMMAND, send_command
    from quadrecover.messages import FlipCommand, MoveCommand

    with _linked() as (vehicle, comp):
        t = vehicle.pump(0.2, imu=True)
        send_command(vehicle.conn, (1, mav.MAV_COMP_ID_ONBOARD_COMPUTER), FlipCommand(t, "roll", 1))
        send_command(vehicle.conn, (1, mav.MAV_COMP_ID_ONBOARD_COMPUTER), MoveCommand(t, 1.0))
        vehicle.pump(0.2, imu=True, t0=t)
        rejected = [e for e in comp.stack.events if e[1] == "command_rejected"]
        assert [e[2].split(":")[0] for e in rejected] == ["flip", "move"]
        assert all(t < e[0] <= t + 0.2 for e in rejected)  # a sample's time, after it was sent
        acks = [m for m in vehicle.acks if m.command == FLIP_COMMAND]
        assert [m.result for m in acks] == [mav.MAV_RESULT_DENIED]
