"""Camera frames over the local transport (bridge/frames.py): round trip, bad input on the
companion's end (wrong magic, size mismatch, truncated frames, the peer gone), the order in
which the companion feeds frames between IMU samples, and an indoor vision throw flown over
MAVLink + frames against the same throw in process. Loopback only; every wait is bounded."""

from __future__ import annotations

import contextlib
import socket
import struct
import threading
import time

import numpy as np
import pytest

from quadrecover.bridge.frames import (
    ACK,
    ACK_MAGIC,
    HEADER,
    FrameReceiver,
    FrameSender,
    encode,
    pack_header,
    parse_url,
)


def _poll_until(receiver: FrameReceiver, n: int, seconds: float = 5.0, errors: int = 0) -> list:
    """Poll until ``n`` frames (or ``errors`` error lines) have come, at most ``seconds``."""
    frames: list = []
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline and len(frames) < n and len(receiver.errors) < max(errors, 1):
        receiver.wait(0.05)
        frames += receiver.poll()
        if errors and len(receiver.errors) >= errors:
            break
    return frames


@contextlib.contextmanager
def _raw_server():
    """A listening loopback socket and a receiver connected to it: (server side conn, receiver)."""
    srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    srv.settimeout(5.0)
    rx = FrameReceiver(f"tcp://127.0.0.1:{srv.getsockname()[1]}", stall_timeout=0.3)
    assert rx.connect()
    conn, _ = srv.accept()
    conn.settimeout(5.0)
    try:
        yield conn, rx
    finally:
        rx.close()
        conn.close()
        srv.close()


def test_frames_round_trip_with_their_stamps_and_acks():
    rng = np.random.default_rng(1)
    big = rng.integers(0, 256, (480, 752), dtype=np.uint8)
    odd = rng.integers(0, 256, (7, 13), dtype=np.uint8)
    sender = FrameSender()
    rx = FrameReceiver(sender.url)
    try:
        assert rx.connect() and sender.accept(5.0)
        assert sender.send(big, 1.234567, t_sent=1.240, exposure=0.002)
        assert sender.send(odd, 1.254567)  # no t_sent: fed on arrival; exposure unknown
        frames = _poll_until(rx, 2)
        assert [f.seq for f in frames] == [0, 1]
        a, b = frames
        assert (a.t_capture_us, a.t_sent_us, a.exposure_us) == (1234567, 1240000, 2000)
        assert (b.t_capture_us, b.t_sent_us, b.exposure_us) == (1254567, -1, 0)
        np.testing.assert_array_equal(a.image, big)
        np.testing.assert_array_equal(b.image, odd)
        assert a.image.dtype == np.uint8 and a.image.flags.c_contiguous
        assert rx.errors == [] and sender.events == [] and rx.n_gaps == 0
        # lock-step: send returns once the companion has read (and acknowledged) the frame
        stop = threading.Event()
        got: list = []

        def read():
            while not stop.is_set():
                rx.wait(0.05)
                got.extend(rx.poll())

        th = threading.Thread(target=read, daemon=True)
        th.start()
        try:
            for k in range(5):
                assert sender.send(big, 2.0 + 0.02 * k, wait_ack=True)
                assert rx.n_frames == 3 + k  # acked means read
        finally:
            stop.set()
            th.join(timeout=5)
        assert sender.n_ack_timeouts == 0 and sender.n_sent == 7 and len(got) == 5
    finally:
        rx.close()
        sender.close()


def test_in_real_time_a_busy_companion_costs_frames_not_a_blocked_vehicle():
    """Without acks (real time) the vehicle never waits: a companion that does not read makes
    it drop frames (seq gaps); what it does send arrives whole once the companion reads."""
    sender = FrameSender(timeout=2.0)
    rx = FrameReceiver(sender.url)
    try:
        assert rx.connect() and sender.accept(5.0)
        img = np.full((480, 752), 7, np.uint8)
        for k in range(60):  # about 22 MB: more than loopback buffers hold
            sender.send(img, 1.0 + 0.02 * k, t_sent=1.0 + 0.02 * k)
        assert sender.n_dropped > 0 and sender.n_sent + sender.n_dropped == 60
        assert not [e for e in sender.events if e[1] == "frames_lost"]  # it did not give up
        frames: list = []
        deadline = time.monotonic() + 10.0
        while len(frames) < sender.n_sent and time.monotonic() < deadline:
            sender.flush()
            rx.wait(0.01)
            frames += rx.poll()
        assert len(frames) == sender.n_sent and rx.errors == []
        assert all((f.image == 7).all() and f.image.shape == (480, 752) for f in frames)
        assert rx.n_gaps == sender.n_dropped - (59 - frames[-1].seq)
    finally:
        rx.close()
        sender.close()


def test_a_padded_stride_is_cut_to_the_width():
    with _raw_server() as (conn, rx):
        img = np.arange(4 * 6, dtype=np.uint8).reshape(4, 6)  # width 5, stride 6
        conn.sendall(pack_header(0, 10, 5, 0, 5, 4, 6) + img.tobytes())
        (f,) = _poll_until(rx, 1)
        np.testing.assert_array_equal(f.image, img[:, :5])
        assert f.image.flags.c_contiguous
        assert conn.recv(ACK.size) == ACK.pack(ACK_MAGIC, 0)


@pytest.mark.parametrize(
    ("header", "said"),
    [
        (b"JUNK" + pack_header(0, 1, 1, 0, 4, 4, 4)[4:], "bad magic b'JUNK'"),
        (pack_header(3, 1, 1, 0, 4, 4, 4)[:-4] + struct.pack("<I", 17), "frame 3: size mismatch: 17 bytes"),
        (pack_header(0, 1, 1, 0, 9000, 4, 9000), "bad size 9000x4"),
        (pack_header(0, 1, 1, 0, 8, 4, 4), "bad size 8x4, stride 4"),
        (HEADER.pack(b"QRFM", 2, 52, 0, 0, 1, 1, 0, 4, 4, 4, 16), "unsupported version 2"),
        (HEADER.pack(b"QRFM", 1, 52, 5, 3, 1, 1, 0, 4, 4, 4, 16), "unsupported pixel format 3"),
    ],
)
def test_a_bad_header_is_one_error_line_and_a_dropped_connection(header, said):
    lines: list[str] = []
    with _raw_server() as (conn, rx):
        rx.on_error = lines.append
        conn.sendall(header + bytes(16))
        assert _poll_until(rx, 1, errors=1) == []
        assert len(rx.errors) == 1 and said in rx.errors[0] and "\n" not in rx.errors[0]
        assert lines == rx.errors
        assert not rx.connected
        assert rx.poll() == []  # after the error: no frame, no exception, no wait


def test_a_frame_cut_short_by_the_peer_closing():
    with _raw_server() as (conn, rx):
        conn.sendall(
            encode(np.zeros((4, 4), np.uint8), 0, 1.0) + encode(np.ones((8, 8), np.uint8), 1, 1.02)[:60]
        )
        conn.close()
        frames = _poll_until(rx, 2, errors=1)
        assert [f.seq for f in frames] == [0]  # the complete one still arrives
        assert rx.errors == ["truncated frame 1: 8 of 64 pixel bytes, the peer closed"]
        assert not rx.connected


def test_a_frame_that_stops_arriving_midway_is_given_up_without_freezing():
    with _raw_server() as (conn, rx):
        conn.sendall(encode(np.zeros((10, 10), np.uint8), 0, 1.0)[:30])  # not even a whole header
        t0 = time.monotonic()
        assert _poll_until(rx, 1, seconds=5.0, errors=1) == []
        assert time.monotonic() - t0 < 5.0
        assert rx.errors == ["truncated frame header: 30 of 52 bytes, nothing more for 0.3 s"]


def test_the_peer_closing_between_frames_is_no_error_and_both_ends_carry_on():
    sender = FrameSender(timeout=2.0)
    rx = FrameReceiver(sender.url, retry=0.1)
    try:
        assert rx.connect() and sender.accept(5.0)
        assert sender.send(np.zeros((4, 4), np.uint8), 1.0)
        assert len(_poll_until(rx, 1)) == 1
        rx.close()  # the companion goes away: the vehicle notes it and never raises
        img = np.zeros((480, 752), np.uint8)
        deadline = time.monotonic() + 5.0
        while sender.conn is not None and time.monotonic() < deadline:
            sender.send(img, 1.02, wait_ack=True)
        assert sender.conn is None
        assert any(name == "frames_lost" for _, name, _ in sender.events)
        assert not sender.send(img, 1.04)  # nobody connected: not sent, said once
        assert [e[1] for e in sender.events].count("frames_unconnected") == 1
        time.sleep(0.15)
        assert rx.connect()  # it comes back, and frames flow again
        deadline = time.monotonic() + 5.0
        while not sender.send(img, 1.06) and time.monotonic() < deadline:
            time.sleep(0.01)
        frames = _poll_until(rx, 1)
        assert frames and frames[-1].t_capture_us == 1060000
        # the vehicle closes cleanly between frames: no error on the companion
        sender.conn.close()
        sender.conn = None
        deadline = time.monotonic() + 2.0
        while rx.connected and time.monotonic() < deadline:
            rx.wait(0.05)
            rx.poll()
        assert not rx.connected and rx.errors == []
    finally:
        rx.close()
        sender.close()


def test_only_loopback_urls():
    assert parse_url("tcp://127.0.0.1:14560") == ("127.0.0.1", 14560)
    assert parse_url("tcp://localhost:5") == ("127.0.0.1", 5)
    for bad in (
        "tcp://0.0.0.0:14560",
        "tcp://10.0.0.2:14560",
        "udp://127.0.0.1:1",
        "127.0.0.1:1",
        "tcp://127.0.0.1:x",
    ):
        with pytest.raises(ValueError, match="loopback only|port"):
            parse_url(bad)


def test_the_companion_feeds_each_frame_between_the_samples_it_was_sent_between():
    """A fake lock-step vehicle: IMU samples (each answered), range samples, frames with the
    stamp of the newest sample sent before them. The stack sees them in that order."""
    from quadrecover.bridge.companion import Companion
    from quadrecover.bridge.mavlink import FLU_FRD, connect, mav
    from quadrecover.onboard.stack import OnboardConfig, OnboardStack
    from quadrecover.vehicle import load_vehicle

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    vconn = connect(f"udpin:127.0.0.1:{port}", mav.MAV_COMP_ID_AUTOPILOT1)
    sender = FrameSender(timeout=5.0)
    stack = OnboardStack(load_vehicle(), OnboardConfig.load(overrides={"stack.output": "rates_thrust"}))
    Companion.warm_up(stack)  # numba compiles on the first call: not while the vehicle waits
    seen: list[tuple[str, int]] = []
    for kind in ("imu", "range", "image"):
        orig = getattr(stack, f"update_{kind}")

        def record(msg, orig=orig, kind=kind):
            seen.append((kind, round(msg.t * 1e6)))
            return orig(msg)

        setattr(stack, f"update_{kind}", record)
    comp = Companion(
        connect(f"udpout:127.0.0.1:{port}", mav.MAV_COMP_ID_ONBOARD_COMPUTER),
        stack,
        frames=FrameReceiver(sender.url),
    )
    stop = threading.Event()

    def run():
        while not stop.is_set():
            comp.step(0.01)

    th = threading.Thread(target=run, daemon=True)
    th.start()
    try:
        deadline = time.monotonic() + 10.0
        while vconn.recv_match(blocking=True, timeout=0.1) is None and time.monotonic() < deadline:
            pass
        assert sender.accept(5.0)
        img = np.zeros((48, 64), np.uint8)
        sent: list[tuple[str, int]] = []
        a = np.array([0.0, 0.0, 9.81]) * FLU_FRD
        last = -1
        for k in range(1, 41):  # 1 ms ticks: IMU on even ms, range every 5 ms, a frame every 7 ms
            t_us = k * 1000
            if k % 2 == 0:
                vconn.mav.highres_imu_send(t_us, *a, 0.0, 0.0, 0.0, 0, 0, 0, 0, 0, 0, 0, 63, 0)
                sent.append(("imu", t_us))
                last = t_us
                end = time.monotonic() + 5.0
                while time.monotonic() < end:  # lock-step: its setpoint first
                    m = vconn.recv_match(blocking=True, timeout=0.05)
                    if m is not None and m.get_type() == "SET_ATTITUDE_TARGET" and m.time_boot_ms == k:
                        break
                else:
                    pytest.fail(f"no setpoint for the sample at {k} ms")
            if k % 5 == 0:
                vconn.mav.distance_sensor_send(k, 20, 1400, 120, 0, 0, 25, 255, 0.0, 0.0, [1, 0, 0, 0], 100)
                sent.append(("range", t_us))
                last = t_us
            if k % 7 == 0:
                assert sender.send(img, (t_us - 500) * 1e-6, t_sent=last * 1e-6, wait_ack=True)
                sent.append(("image", t_us - 500))
        vconn.mav.highres_imu_send(42000, *a, 0.0, 0.0, 0.0, 0, 0, 0, 0, 0, 0, 0, 63, 0)
        sent.append(("imu", 42000))
        deadline = time.monotonic() + 5.0
        while len(seen) < len(sent) and time.monotonic() < deadline:
            time.sleep(0.01)
        assert seen == sent
        assert comp.n_frames == 5 and comp.frames.errors == []
    finally:
        stop.set()
        th.join(timeout=5)
        comp.close()
        sender.close()
        vconn.close()


def test_the_cli_refuses_what_it_cannot_carry(capsys):
    from quadrecover.cli.main import main

    assert main(["onboard", "--mavlink", "udpout:127.0.0.1:14540", "--vo", "own"]) != 0
    assert "needs camera frames" in capsys.readouterr().err
    assert main(["onboard", "--mavlink", "udpout:127.0.0.1:14540", "--frames", "tcp://10.1.1.1:5"]) != 0
    assert "loopback only" in capsys.readouterr().err
    assert main(["throw", "--frames", "tcp://127.0.0.1:5", "--vo", "own"]) != 0
    assert "need --link mavlink" in capsys.readouterr().err


@pytest.mark.slow
def test_an_indoor_vision_throw_over_the_link_locks_position_as_in_process(tmp_path):
    """``throw --link mavlink --vo own --envelope indoor`` (lock-step): the companion process
    gets every camera frame over the transport, its vision initialises and it locks position,
    judged as the in-process throw is; the same throw in process (rates_thrust) gives the same
    outcome and stage sequence, its lock within 0.1 s and 5 cm. Two lock-step runs over the
    link give the same log, bit for bit."""
    import json

    from quadrecover.cli.main import main

    argv = ["throw", "--vo", "own", "--envelope", "indoor", "--duration", "5", "--mcap-frames", "0"]
    link, local = tmp_path / "link", tmp_path / "local"
    assert main([*argv, "--link", "mavlink", "--out", str(link)]) == 0
    assert main([*argv, "--set", "stack.output=rates_thrust", "--out", str(local)]) == 0
    a, b = (json.loads((d / "summary.json").read_text()) for d in (link, local))
    assert a["outcome"] == b["outcome"] == "recovered"
    assert a["t_stage_s"].keys() == b["t_stage_s"].keys() == {"1", "2", "3", "4", "5"}
    assert a["t_lock_s"] == pytest.approx(b["t_lock_s"], abs=0.1)
    assert a["metrics"]["n_locks"] == b["metrics"]["n_locks"] == 1
    names = [e[1] for e in a["events"]]
    assert not [n for n in names if n.startswith("frame")]  # no transport trouble on either end
    vision = [e for e in a["events"] if e[1] == "stage 4"]
    assert vision and "vision initialised" in vision[0][2]  # the frames reached the front-end
    lock = {k: [e[2] for e in s["events"] if e[1] == "position_lock"][0] for k, s in (("a", a), ("b", b))}
    p = {k: np.array([float(x) for x in v.split("(")[1].split(")")[0].split(",")]) for k, v in lock.items()}
    assert np.linalg.norm(p["a"] - p["b"]) < 0.05
    # the telemetry the companion sent shows vision in use (stage 5 flies on the vision estimate)
    import pandas as pd

    log = pd.read_csv(link / "log.csv")
    assert (log["est_vision_ready"] == 1.0).any() and log["est_vis_p_x"].notna().any()

    # reproducible: the same short throw twice over the link, lock-step
    from quadrecover.bridge.vehicle import remote_stack
    from quadrecover.sim import run_throw, throw_seed
    from quadrecover.world.scenario import throw_for_index

    runs = []
    for _ in range(2):
        ov = {"stack.output": "rates_thrust"}
        with remote_stack(ov, vo="own", exposure=0.002) as remote:
            r = run_throw(
                throw_for_index("indoor", 0, 0),
                seed=throw_seed(0, 0),
                vo="own",
                duration=1.5,
                config_overrides=ov,
                stack=remote,
                record=True,
            )
        assert remote.frames.n_sent > 50 and remote.frames.n_ack_timeouts == 0 and remote.n_timeouts == 0
        runs.append(r)
    assert runs[0].t_stage.keys() >= {4, 5}
    assert runs[0].events == runs[1].events
    pd.testing.assert_frame_equal(runs[0].log, runs[1].log)
