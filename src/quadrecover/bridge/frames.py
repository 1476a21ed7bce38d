"""Camera frames from the vehicle side to the companion over loopback TCP (127.0.0.1 only): a
stand-in for the camera driver. Standard library only (socket, struct, select).

The producer (the simulated vehicle, ``FrameSender``) listens; the companion
(``FrameReceiver``) connects, and reconnects once a second if the connection drops. Each frame
is one header (``HEADER``, 52 bytes, little-endian) followed by ``nbytes`` of pixels:

=============  ======  ===================================================================
field          type    meaning
=============  ======  ===================================================================
magic          4 s     ``b"QRFM"``
version        u16     1
header_bytes   u16     52
seq            u32     frame number from 0, +1 per frame sent
format         u32     0 = mono8 (one uint8 per pixel, row-major)
t_capture_us   i64     µs, mid-exposure time, the clock of ``HIGHRES_IMU.time_usec``
t_sent_us      i64     µs, same clock: the newest IMU/range stamp sent before the frame
                       (-1: none; the companion then feeds the frame on arrival)
exposure_us    u32     µs, exposure time (0: unknown)
width          u32     px, 1-8192
height         u32     px, 1-8192
stride         u32     bytes per row, >= width
nbytes         u32     bytes of pixels that follow, = stride x height (at most 64 MiB)
=============  ======  ===================================================================

The companion answers each frame it has read with an 8-byte ack, ``b"QRFA"`` + seq (u32).
A lock-step vehicle waits for it before its next IMU or range sample, and the companion feeds
a frame to the stack just before the first IMU or range sample stamped later than
``t_sent_us``: the order the in-process loop has, so that a lock-step run is reproducible.
A header that does not parse (wrong magic, version, format, sizes) or a frame cut short (the
peer closed, or no byte for ``stall_timeout`` s in the middle of one) is one line in
``errors`` and drops the connection; it never raises.

Why TCP and not shared memory: one ordered byte stream carries the frame and its time stamps
together, needs no locking or ring-buffer protocol, and frees itself when either process ends;
at 752x480 and 50 Hz it is 18 MB/s, which loopback TCP carries in well under a millisecond
per frame.
"""

from __future__ import annotations

import errno
import select
import socket
import struct
import time
from dataclasses import dataclass

import numpy as np

MAGIC = b"QRFM"
ACK_MAGIC = b"QRFA"
VERSION = 1
FORMAT_MONO8 = 0
HEADER = struct.Struct("<4sHHIIqqIIIII")
ACK = struct.Struct("<4sI")
MAX_SIDE = 8192  # px
MAX_BYTES = 64 << 20  # bytes of one frame's pixels
NO_TIME = -1


def parse_url(url: str) -> tuple[str, int]:
    """``tcp://127.0.0.1:PORT`` (or ``localhost``) -> (host, port); ValueError for anything
    else: the transport is loopback only."""
    scheme, sep, rest = url.partition("://")
    host, _, port = rest.rpartition(":")
    if scheme != "tcp" or not sep or host not in ("127.0.0.1", "localhost") or not port.isdigit():
        raise ValueError(f"frames URL must be tcp://127.0.0.1:PORT (loopback only), got {url!r}")
    p = int(port)
    if not 0 < p < 65536:
        raise ValueError(f"port must be 1-65535, got {p}")
    return "127.0.0.1", p


def pack_header(
    seq: int, t_capture_us: int, t_sent_us: int, exposure_us: int, width: int, height: int, stride: int
) -> bytes:
    return HEADER.pack(
        MAGIC,
        VERSION,
        HEADER.size,
        seq & 0xFFFFFFFF,
        FORMAT_MONO8,
        t_capture_us,
        t_sent_us,
        exposure_us,
        width,
        height,
        stride,
        stride * height,
    )


def encode(
    image: np.ndarray, seq: int, t_capture: float, t_sent: float | None = None, exposure: float | None = None
) -> bytes:
    """One frame on the wire: header, then the pixels (times in s, see the module doc)."""
    img = np.ascontiguousarray(image, dtype=np.uint8)
    if img.ndim != 2:
        raise ValueError(f"a mono8 frame is 2-D, got shape {img.shape}")
    h, w = img.shape
    t_sent_us = NO_TIME if t_sent is None else _us(t_sent)
    exp_us = 0 if exposure is None else max(0, round(exposure * 1e6))
    return pack_header(seq, _us(t_capture), t_sent_us, exp_us, w, h, w) + img.tobytes()


def _us(t: float) -> int:
    return round(t * 1e6)


@dataclass(slots=True)
class Frame:
    seq: int
    t_capture_us: int  # µs, mid-exposure (the IMU's clock)
    t_sent_us: int  # µs, the newest sensor stamp sent before it, or NO_TIME
    exposure_us: int  # µs, 0 = unknown
    image: np.ndarray  # uint8 (height, width)


class FrameError(ValueError):
    """A header or frame that breaks the format (module doc)."""


def check_header(fields: tuple) -> int:
    """The number of pixel bytes that follow a valid header; FrameError (one line) if not valid."""
    magic, version, header_bytes, seq, fmt, _, _, _, width, height, stride, nbytes = fields
    if magic != MAGIC:
        raise FrameError(f"bad magic {magic!r} (expected {MAGIC!r})")
    if version != VERSION or header_bytes != HEADER.size:
        raise FrameError(f"unsupported version {version} / header of {header_bytes} bytes (expected 1 / 52)")
    if fmt != FORMAT_MONO8:
        raise FrameError(f"frame {seq}: unsupported pixel format {fmt} (expected 0, mono8)")
    if not (1 <= width <= MAX_SIDE and 1 <= height <= MAX_SIDE and width <= stride <= MAX_SIDE):
        raise FrameError(f"frame {seq}: bad size {width}x{height}, stride {stride}")
    if nbytes != stride * height or nbytes > MAX_BYTES:
        raise FrameError(f"frame {seq}: size mismatch: {nbytes} bytes for {height} rows of {stride}")
    return nbytes


class FrameReceiver:
    """The companion's end: connects to ``url`` (``tcp://127.0.0.1:PORT``) and returns the
    frames that have arrived from ``poll()``, never blocking. Problems are one line each in
    ``errors`` (and passed to ``on_error``); the connection is then dropped and retried."""

    def __init__(
        self, url: str, *, stall_timeout: float = 2.0, retry: float = 1.0, on_error=None, clock=None
    ):
        self.address = parse_url(url)
        self.url = url
        self.stall_timeout, self.retry = stall_timeout, retry
        self.on_error = on_error
        self.clock = clock or time.monotonic
        self.sock: socket.socket | None = None
        self.errors: list[str] = []
        self.n_frames = 0
        self.n_connects = 0
        self._buf = bytearray()
        self._need: int | None = None  # pixel bytes of the frame whose header is in _buf
        self._progress = 0.0  # clock of the last byte received
        self._tried = -float("inf")
        self._next_seq: int | None = None
        self.n_gaps = 0  # frames missing from the sequence numbers

    def fileno(self) -> int | None:
        return self.sock.fileno() if self.sock is not None else None

    @property
    def connected(self) -> bool:
        return self.sock is not None

    def connect(self) -> bool:
        """Try once (at most every ``retry`` s); True when connected."""
        if self.sock is not None:
            return True
        now = self.clock()
        if now - self._tried < self.retry:
            return False
        self._tried = now
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.settimeout(0.2)
        try:
            s.connect(self.address)
        except OSError:
            s.close()
            return False
        s.setblocking(False)
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock, self._buf, self._need, self._progress = s, bytearray(), None, now
        self.n_connects += 1
        return True

    def wait(self, timeout: float) -> bool:
        """Block up to ``timeout`` s for data (or a first connection); True if some came."""
        if not self.connect():
            time.sleep(min(timeout, 0.05))
            return False
        r, _, _ = select.select([self.sock], [], [], timeout)
        return bool(r)

    def poll(self) -> list[Frame]:
        """Read what is there, ack and return every complete frame."""
        if not self.connect():
            return []
        frames: list[Frame] = []
        closed = False
        got = False
        while True:
            try:
                data = self.sock.recv(1 << 20)
            except (BlockingIOError, InterruptedError):
                break
            except (ConnectionResetError, BrokenPipeError):
                closed = True  # the peer went away (closing with our acks unread resets)
                break
            except OSError as exc:
                if exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK):
                    break
                self._fail(f"frame transport: {exc}")
                return frames
            if not data:
                closed = True
                break
            got = True
            self._buf += data
            if not self._parse(frames):
                return frames
        now = self.clock()
        if got:
            self._progress = now
        if closed:
            if self._buf:
                self._fail(self._truncated("the peer closed"))
            else:
                self._drop()
        elif self._buf and not got and now - self._progress > self.stall_timeout:
            self._fail(self._truncated(f"nothing more for {self.stall_timeout:.1f} s"))
        return frames

    def close(self) -> None:
        self._drop()

    def _truncated(self, why: str) -> str:
        if self._need is None:
            return f"truncated frame header: {len(self._buf)} of {HEADER.size} bytes, {why}"
        seq = HEADER.unpack_from(self._buf)[3]
        got = len(self._buf) - HEADER.size
        return f"truncated frame {seq}: {got} of {self._need} pixel bytes, {why}"

    def _parse(self, frames: list[Frame]) -> bool:
        """Cut complete frames off the buffer; False after a format error (connection dropped)."""
        buf = self._buf
        while True:
            if self._need is None:
                if len(buf) < HEADER.size:
                    return True
                try:
                    self._need = check_header(HEADER.unpack_from(buf))
                except FrameError as exc:
                    self._fail(f"frame transport: {exc}: dropping the connection")
                    return False
            end = HEADER.size + self._need
            if len(buf) < end:
                return True
            _, _, _, seq, _, t_cap, t_sent, exp_us, w, h, stride, _ = HEADER.unpack_from(buf)
            pixels = np.frombuffer(bytes(buf[HEADER.size : end]), np.uint8).reshape(h, stride)
            image = pixels if stride == w else np.ascontiguousarray(pixels[:, :w])
            del buf[:end]
            self._need = None
            if self._next_seq is not None and seq != self._next_seq:
                self.n_gaps += (seq - self._next_seq) & 0xFFFFFFFF
            self._next_seq = (seq + 1) & 0xFFFFFFFF
            frames.append(Frame(seq, t_cap, t_sent, exp_us, image))
            self.n_frames += 1
            try:
                self.sock.sendall(ACK.pack(ACK_MAGIC, seq))
            except OSError:
                pass  # a producer that does not read acks (or has gone): nothing to do

    def _fail(self, line: str) -> None:
        self.errors.append(line)
        if self.on_error is not None:
            self.on_error(line)
        self._drop()

    def _drop(self) -> None:
        if self.sock is not None:
            self.sock.close()
        self.sock, self._buf, self._need = None, bytearray(), None
        self._tried = self.clock()


class FrameSender:
    """The producer's end (the simulated vehicle): listens on 127.0.0.1 (``port`` 0: a free
    one), accepts one companion at a time, sends frames. ``send(..., wait_ack=True)`` (lock-
    step) returns only once the companion has acknowledged that frame or ``timeout`` s have
    passed. Otherwise (real time) it never blocks, as a camera driver: what the socket does not
    take now is sent by later calls (``flush``), and a frame that comes while the previous one
    is still going out is dropped (``n_dropped``; the companion sees the gap in ``seq``).
    Problems (no companion connected, a timeout, the peer gone) are ``events`` (t, name,
    detail) and never raise."""

    def __init__(self, port: int = 0, *, timeout: float = 10.0, clock=time.monotonic):
        self.server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.server.bind(("127.0.0.1", port))
        self.server.listen(1)
        self.port = self.server.getsockname()[1]
        self.url = f"tcp://127.0.0.1:{self.port}"
        self.timeout, self.clock = timeout, clock
        self.conn: socket.socket | None = None
        self.seq = 0
        self.n_sent = self.n_unsent = self.n_dropped = self.n_ack_timeouts = 0
        self.events: list[tuple[float, str, str]] = []
        self._out = memoryview(b"")  # what is still to go of the frame being sent
        self._acks = bytearray()
        self._said_unconnected = False
        self._t_last = float("nan")  # s, capture time of the last frame sent (for events)

    def accept(self, timeout: float) -> bool:
        """Wait up to ``timeout`` s for the companion's connection; True when connected."""
        if self.conn is not None:
            return True
        r, _, _ = select.select([self.server], [], [], max(0.0, timeout))
        if not r:
            return False
        conn, _ = self.server.accept()
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        conn.setblocking(False)
        self.conn, self._out, self._acks, self._said_unconnected = conn, memoryview(b""), bytearray(), False
        return True

    def send(
        self,
        image: np.ndarray,
        t_capture: float,
        *,
        t_sent: float | None = None,
        exposure: float | None = None,
        wait_ack: bool = False,
    ) -> bool:
        """Send one frame (times in s); False if it is not delivered (see the class doc)."""
        seq = self.seq
        self.seq = (seq + 1) & 0xFFFFFFFF
        self._t_last = t_capture
        if self.conn is None and not self.accept(0.0):
            self.n_unsent += 1
            if not self._said_unconnected:
                self._said_unconnected = True
                self.events.append((t_capture, "frames_unconnected", "no companion on the frame transport"))
            return False
        if wait_ack:
            if not self._push(self.clock() + self.timeout):  # the rest of an earlier frame first
                self.n_unsent += 1
                return False
        elif not self.flush():
            self.n_dropped += 1  # the previous frame is still going out: the companion is busy
            return False
        self._out = memoryview(encode(image, seq, t_capture, t_sent, exposure))
        self.n_sent += 1
        if not wait_ack:
            self.flush()
            return True
        deadline = self.clock() + self.timeout
        if not self._push(deadline):
            return False
        while True:
            for s in self._read_acks(max(0.0, deadline - self.clock())):
                if s == seq:
                    return True
            if self.conn is None:
                return False
            if self.clock() >= deadline:
                self.n_ack_timeouts += 1
                self.events.append(
                    (t_capture, "frames_timeout", f"frame {seq}: no ack within {self.timeout:.1f} s")
                )
                return False

    def flush(self) -> bool:
        """Send what the socket takes now of the frame going out, read the acks; True when
        nothing is left to send."""
        if self.conn is None:
            return True
        self._read_acks(0.0)
        while self._out and self.conn is not None:
            try:
                n = self.conn.send(self._out)
            except (BlockingIOError, InterruptedError):
                return False
            except OSError as exc:
                self._gone(self._t_last, f"frame transport: {exc}")
                return True
            self._out = self._out[n:]
        return True

    def close(self) -> None:
        if self.conn is not None:
            self.conn.close()
            self.conn = None
        self.server.close()

    def _push(self, deadline: float) -> bool:
        """Send all of the frame going out, waiting until ``deadline`` at most."""
        while not self.flush():
            left = deadline - self.clock()
            if left <= 0.0:
                self._gone(self._t_last, f"frame not sent within {self.timeout:.1f} s")
                return False
            select.select([], [self.conn], [], left)
        return self.conn is not None

    def _read_acks(self, timeout: float) -> list[int]:
        """The sequence numbers acknowledged now (waiting up to ``timeout`` s for the first)."""
        if self.conn is None:
            return []
        r, _, _ = select.select([self.conn], [], [], timeout)
        if not r:
            return []
        try:
            data = self.conn.recv(4096)
        except (BlockingIOError, InterruptedError):
            return []
        except OSError as exc:
            self._gone(self._t_last, f"frame transport: {exc}")
            return []
        if not data:
            self._gone(self._t_last, "the companion closed the frame transport")
            return []
        self._acks += data
        out = []
        while len(self._acks) >= ACK.size:
            magic, seq = ACK.unpack_from(self._acks)
            if magic != ACK_MAGIC:
                self._gone(self._t_last, f"bad ack magic {magic!r}")
                return out
            out.append(seq)
            del self._acks[: ACK.size]
        return out

    def _gone(self, t: float, detail: str) -> None:
        self.events.append((t, "frames_lost", detail))
        if self.conn is not None:
            self.conn.close()
        self.conn = None
        self._out = memoryview(b"")
