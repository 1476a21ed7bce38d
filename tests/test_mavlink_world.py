"""The simulated vehicle as its own verb (``quadrecover world``) against a companion started
by hand, the ArduPilot IMU message (``SCALED_IMU``) both ways, and the companion's stage
timeouts. Only 127.0.0.1; every wait is bounded (subprocess timeouts, ``--wait``,
``--idle-exit``, thread joins)."""

from __future__ import annotations

import contextlib
import json
import os
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from quadrecover.bridge.companion import STAGE_TIMEOUTS, Companion, parse_stage_timeouts
from quadrecover.bridge.mavlink import G0, connect, imu_of, mav, send_imu
from quadrecover.bridge.vehicle import RemoteStack
from quadrecover.onboard.stack import OnboardConfig, OnboardStack
from quadrecover.vehicle import load_vehicle

RATES = {"stack.output": "rates_thrust"}


def _port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _in_process(index: int, duration: float):
    from quadrecover.sim import run_throw, throw_seed
    from quadrecover.world.scenario import throw_for_index

    return run_throw(
        throw_for_index("outdoor", 0, index),
        seed=throw_seed(0, index),
        duration=duration,
        config_overrides=RATES,
    )


def test_world_and_onboard_as_two_processes_fly_the_in_process_throw(tmp_path):
    """``quadrecover world`` (lock-step) and ``quadrecover onboard --arm`` started by hand on a
    loopback port: the throw's outcome and stage entries are the in-process rates_thrust
    throw's, the vehicle wrote throw's outputs and its own mavlink.tlog, and no stage timeout
    (defaults on) fired on this recovered throw."""
    port, out = _port(), tmp_path / "world"
    qr = [sys.executable, "-m", "quadrecover.cli.main"]
    env = {**os.environ, "COLUMNS": "200"}
    world = subprocess.Popen(
        [*qr, "world", "--mavlink", f"udpin:127.0.0.1:{port}", "--vo", "none", "--index", "3"]
        + ["--duration", "3", "--wait", "120", "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
    )
    onboard = subprocess.Popen(
        # idle exit: a safety net only (stopped below); the world pauses while it compiles
        [*qr, "onboard", "--mavlink", f"udpout:127.0.0.1:{port}", "--arm", "--idle-exit", "300"]
        + ["--telemetry-every", "1", "--log", str(tmp_path / "onboard.tlog")],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        text, _ = world.communicate(timeout=300)
        assert world.returncode == 0, text
        onboard.terminate()  # as a pilot's Ctrl-C: it closes its log and exits 0
        onboard_text, _ = onboard.communicate(timeout=30)
        assert onboard.returncode == 0, onboard_text
    finally:
        for p in (world, onboard):
            if p.poll() is None:
                p.kill()
                p.wait(timeout=10)
    assert "companion connected (lock-step)" in text
    summary = json.loads((out / "summary.json").read_text())
    local = _in_process(3, 3.0)
    assert summary["outcome"] == local.outcome.value == "recovered", text
    here, there = local.summary()["t_stage_s"], summary["t_stage_s"]
    assert here.keys() == there.keys()
    for k in here:  # the wire's float32 samples against float64 in process: the same samples
        assert there[k] == pytest.approx(here[k], abs=0.01), k
    for name in ("log.csv", "log.parquet", "log.mcap", "fig6_height.png", "truth.tum", "mavlink.tlog"):
        assert (out / name).stat().st_size > 0, name
    from quadrecover.bridge.mavlink import mavutil

    kinds: dict[str, int] = {}
    texts = []
    log = mavutil.mavlink_connection(str(out / "mavlink.tlog"), dialect="common")
    while (m := log.recv_match()) is not None:
        kinds[m.get_type()] = kinds.get(m.get_type(), 0) + 1
        if m.get_type() == "STATUSTEXT":
            texts.append(m.text)
    assert kinds["HIGHRES_IMU"] == kinds["SET_ATTITUDE_TARGET"] > 1000  # lock-step: one answers each
    assert any(" stage 3: " in t for t in texts)  # the stack's events came over the wire
    assert not any("stage_timeout" in t for t in texts)


@contextlib.contextmanager
def _link(imu_message: str = "HIGHRES_IMU", stage_timeouts=STAGE_TIMEOUTS):
    """A lock-step ``RemoteStack`` and a ``Companion`` stepping in a thread of this process,
    connected over loopback UDP (as ``world`` and ``onboard --arm``): (remote, companion)."""
    port = _port()
    config = OnboardConfig.load(overrides=RATES)
    stack = OnboardStack(load_vehicle(), config)
    Companion.warm_up(stack)
    comp = Companion(
        connect(f"udpout:127.0.0.1:{port}", mav.MAV_COMP_ID_ONBOARD_COMPUTER),
        stack,
        arm=True,
        telemetry_every=1,
        silence_timeout=60.0,
        imu_message=imu_message,
        stage_timeouts=stage_timeouts,
    )
    stop = threading.Event()

    def run():
        while not stop.is_set():
            comp.step(0.01)

    th = threading.Thread(target=run, daemon=True)
    vconn = connect(f"udpin:127.0.0.1:{port}", mav.MAV_COMP_ID_AUTOPILOT1)
    # a kernel compiling in the companion thread (a cold numba cache) is no missed setpoint
    remote = RemoteStack(vconn, config, timeout=60.0, alive=th.is_alive, imu_message=imu_message)
    th.start()
    try:
        remote.wait_for_companion(timeout=30.0)
        yield remote, comp
    finally:
        stop.set()
        th.join(timeout=10)
        comp.close()
        vconn.close()
        comp.conn.close()


def _recorded(obj, log: list):
    """Wrap ``obj.update_imu`` so that each sample it gets goes into ``log`` as (t, gyro, acc)."""
    inner = obj.update_imu

    def update_imu(sample):
        log.append((sample.t, np.array(sample.gyro_B, float), np.array(sample.acc_B, float)))
        return inner(sample)

    obj.update_imu = update_imu


def test_scaled_imu_both_ways_recovers_a_throw_with_the_samples_within_their_quantisation():
    """The vehicle streams SCALED_IMU (integer mG, mrad/s, ms), the companion requests and reads
    it: outdoor throw 3 (--vo none) still recovers as in process, each sample the stack got is
    the world's within half a unit, and no stage timeout (the defaults) fires."""
    from quadrecover.sim import run_throw, throw_seed
    from quadrecover.world.scenario import throw_for_index

    sent, got, commands = [], [], []
    with _link("SCALED_IMU") as (remote, comp):
        _recorded(remote, sent)
        _recorded(comp.stack, got)
        handle = remote._command
        remote._command = lambda msg: commands.append((msg.command, msg.param1)) or handle(msg)
        r = run_throw(throw_for_index("outdoor", 0, 3), seed=throw_seed(0, 3), duration=2.5, stack=remote)
    assert r.outcome.value == "recovered", r.failure_class
    assert not [e for e in comp.events if e[1] in ("stage_timeout", "imu_message_ignored")]
    assert (mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_SCALED_IMU) in commands
    assert (mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_HIGHRES_IMU) not in commands
    assert len(got) == len(sent) > 1000 and comp.n_setpoints == len(sent)
    t_w, g_w, a_w = (np.array(x) for x in zip(*sent))
    t_c, g_c, a_c = (np.array(x) for x in zip(*got))
    eps = 1e-9
    assert np.abs(t_c - t_w).max() <= 0.5e-3 + eps
    assert np.abs(g_c - g_w).max() <= 0.5e-3 + eps  # rad/s: half an mrad/s
    assert np.abs(a_c - a_w).max() <= 0.5e-3 * G0 + eps  # m/s²: half an mG
    assert np.abs(a_c - a_w).max() > 1e-4  # the wire's rounding is there: this was SCALED_IMU
    assert np.abs(t_c * 1e3 - np.round(t_c * 1e3)).max() < 1e-9  # whole ms


def test_scaled_imu_is_integer_mg_and_mrad_per_second_clipped_to_int16():
    """The encoding on its own: a vehicle's send_imu through a real connection, decoded."""
    port = _port()
    rx = connect(f"udpin:127.0.0.1:{port}", mav.MAV_COMP_ID_ONBOARD_COMPUTER)
    tx = connect(f"udpout:127.0.0.1:{port}", mav.MAV_COMP_ID_AUTOPILOT1)
    try:
        gyro, acc = np.array([0.0123456, -1.5, 40.0]), np.array([0.1, -9.80665, 400.0])
        assert send_imu(tx, "SCALED_IMU", 1.2345678, gyro, acc) == 1235000
        deadline, msg = time.monotonic() + 5.0, None
        while msg is None and time.monotonic() < deadline:
            msg = rx.recv_match(type="SCALED_IMU", blocking=True, timeout=0.1)
        assert msg is not None
        assert (msg.time_boot_ms, msg.xgyro, msg.ygyro, msg.zgyro) == (1235, 12, -1500, 32767)
        assert (msg.xacc, msg.yacc, msg.zacc) == (10, -1000, 32767)
        t_us, g, a = imu_of(msg)
        assert t_us == 1235000
        np.testing.assert_allclose(g, [0.012, -1.5, 32.767])
        np.testing.assert_allclose(a, [0.0980665, -9.80665, 32.767 * G0])
        with pytest.raises(ValueError, match="IMU message"):
            send_imu(tx, "RAW_IMU", 0.0, gyro, acc)
    finally:
        rx.close()
        tx.close()


def test_a_companion_reading_highres_imu_ignores_scaled_imu_and_says_so_once():
    port = _port()
    vehicle = connect(f"udpin:127.0.0.1:{port}", mav.MAV_COMP_ID_AUTOPILOT1)
    stack = OnboardStack(load_vehicle(), OnboardConfig.load(overrides=RATES))
    comp = Companion(connect(f"udpout:127.0.0.1:{port}", mav.MAV_COMP_ID_ONBOARD_COMPUTER), stack)
    try:
        comp.step(0.01)  # its heartbeat: the udpin end learns where it is
        deadline = time.monotonic() + 5.0
        while vehicle.recv_match(blocking=True, timeout=0.1) is None and time.monotonic() < deadline:
            pass
        for k in range(20):
            send_imu(vehicle, "SCALED_IMU", 0.002 * (k + 1), np.zeros(3), np.array([0.0, 0.0, -9.81]))
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            comp.step(0.01)
        assert comp.n_imu == 0 and comp.n_setpoints == 0
        assert [e[1] for e in comp.events] == ["imu_message_ignored"]
        assert "SCALED_IMU arrives; reading HIGHRES_IMU" in comp.events[0][2]
    finally:
        comp.close()
        comp.conn.close()
        vehicle.close()


def test_a_stage_timeout_logs_disarms_and_stops_every_setpoint():
    """A short timeout (stage 1 for more than 0.05 s: every throw's stage 1 lasts longer) on the
    same throw: ``stage_timeout`` on the companion and in the throw's events, a forced disarm
    sent (the vehicle disarms, the world stops waiting), not one setpoint after it."""
    from quadrecover.sim import run_throw, throw_seed
    from quadrecover.world.scenario import throw_for_index

    with _link(stage_timeouts={1: 0.05}) as (remote, comp):
        n_at_timeout = []
        kill = comp.kill
        comp.kill = lambda *a, **k: n_at_timeout.append(comp.n_setpoints) or kill(*a, **k)
        r = run_throw(throw_for_index("outdoor", 0, 3), seed=throw_seed(0, 3), duration=1.5, stack=remote)
        n_imu = comp.n_imu
    timeouts = [e for e in comp.events if e[1] == "stage_timeout"]
    assert len(timeouts) == 1 and "stage 1 for 0.05" in timeouts[0][2] and "> 0.05 s" in timeouts[0][2]
    assert comp.killed and remote.disarmed and not remote.armed
    assert comp.n_setpoints == n_at_timeout[0] < n_imu  # samples kept coming, no setpoint answered them
    assert remote.n_timeouts == 0  # lock-step did not wait for setpoints that never come
    (t_ev,) = [t for t, name, _ in r.events if name == "stage_timeout"]
    (t_stage1,) = [t for t, name, _ in r.events if name == "stage 1"]
    assert 0.05 < t_ev - t_stage1 <= 0.05 + 0.0025  # on the IMU clock: the first sample past it
    assert r.outcome.value != "recovered"


def test_stage_timeouts_parse_and_the_cli_refuses_bad_ones(capsys):
    from quadrecover.cli.main import main

    assert parse_stage_timeouts("1=2.0,2=5") == {1: 2.0, 2: 5.0} == STAGE_TIMEOUTS
    assert parse_stage_timeouts("3=0.5") == {3: 0.5}
    for bad in ("1=0", "1=-2", "6=1", "1=2,1=3", "1", "x=1", "1=nan", "1=inf"):
        with pytest.raises(ValueError):
            parse_stage_timeouts(bad)
    argv = ["onboard", "--mavlink", "udpout:127.0.0.1:9", "--stage-timeouts", "1=abc"]
    assert main(argv) == 2
    assert "--stage-timeouts: expected STAGE=SECONDS" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["onboard", "--mavlink", "udpout:127.0.0.1:9", "--stage-timeouts", "1=1", "--no-stage-timeouts"])


def test_world_without_a_companion_gives_up_after_wait_and_imu_message_needs_the_link(tmp_path, capsys):
    from quadrecover.cli.main import main

    url = f"udpin:127.0.0.1:{_port()}"
    argv = ["world", "--mavlink", url, "--vo", "none", "--wait", "0.5", "--out", str(tmp_path)]
    assert main(argv) == 2
    assert "no companion heartbeat within 0.5 s" in capsys.readouterr().err
    assert main(["throw", "--vo", "none", "--imu-message", "SCALED_IMU", "--out", str(tmp_path)]) == 2
    assert "--imu-message need --link mavlink" in capsys.readouterr().err


@pytest.mark.slow
def test_a_flip_commanded_over_the_link_flies_as_in_process(tmp_path):
    """``throw --link mavlink --faults flip:2.0`` (lock-step, outdoor throw 3, --vo none): the
    ground station's flip crosses the wire (COMMAND_LONG, acknowledged), and the stack flips,
    falls back to stage 1 and recovers at the in-process run's event times (within 10 ms: the
    wire's µs stamps and float32 setpoints)."""
    from quadrecover.bridge.mavlink import FLIP_COMMAND, mavutil
    from quadrecover.cli.main import main
    from quadrecover.sim import throw_seed
    from quadrecover.world.faults import with_faults
    from quadrecover.world.scenario import throw_for_index

    out = tmp_path / "flip"
    argv = ["throw", "--link", "mavlink", "--vo", "none", "--envelope", "outdoor", "--index", "3"]
    assert main([*argv, "--faults", "flip:2.0", "--duration", "5", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    from quadrecover.sim import run_throw

    scenario = with_faults(throw_for_index("outdoor", 0, 3), ["flip:2.0"])
    here = run_throw(scenario, seed=throw_seed(0, 3), duration=5.0, config_overrides=RATES)

    def flow(events):
        return [(name, t) for t, name, _ in events if name.startswith(("stage", "flip"))]

    link, local = flow(summary["events"]), flow(here.summary()["events"])
    assert [n for n, _ in link] == [n for n, _ in local]
    assert "flip_done" in [n for n, _ in link] and link[-1][0] == "stage 3"
    np.testing.assert_allclose([t for _, t in link], [t for _, t in local], atol=0.01)
    assert summary["outcome"] == here.outcome.value == "recovered"
    log = mavutil.mavlink_connection(str(out / "mavlink.tlog"), dialect="common")
    flips, acks = [], []
    while (m := log.recv_match(type=["COMMAND_LONG", "COMMAND_ACK"])) is not None:
        if m.command == FLIP_COMMAND:
            (flips if m.get_type() == "COMMAND_LONG" else acks).append(m)
    assert [(m.param1, m.param2) for m in flips] == [(0.0, 1.0)]
    assert [m.result for m in acks] == [mav.MAV_RESULT_ACCEPTED]
