"""Accelerometer input for live mode: a serial port (pyserial) or UDP packets.

Both carry text lines `ax,ay,az` (or `t,ax,ay,az`, as the trace recorder prints them), in the
units and IMU axes of the config's trace settings (`gravity.trace_units`, `trace_lsb_per_g`,
`trace_x`, `trace_y`; docs/gravity.md), so the sketch that records a trace also drives the live
patch. Header lines (`t,ax,ay,az`), `#` comments and blank lines are skipped. A UDP datagram
holds one or more such lines, after a first line `token=TOKEN` when the port is bound beyond the
default loopback addresses (the rule of the page's token, access.py): anyone on the network can
send a datagram, so one without the token printed at start is dropped whole, counted, and
reported at most once per `QUIET_S` (with the count and the sender).

A bad line gives one line on stderr (the same complaint at most once per `QUIET_S`); a missing
port, or one that vanishes, one line until it opens again (it is retried every `REOPEN_S`
seconds). The simulation runs on through all of them.
"""

from __future__ import annotations

import contextlib
import hmac
import math
import secrets
import socket
import sys
import threading
import time
from collections.abc import Callable

import numpy as np

from ..errors import ConfigError
from ..gravity import axis_matrix, units_per_g
from .access import TOKEN_BYTES, needs_token

REOPEN_S = 1.0
QUIET_S = 5.0
HEADER_WORDS = {"t", "ax", "ay", "az", "gx", "gy", "gz"}
MAX_READING_G = 1000.0
TOKEN_LINE = "token="  # a UDP datagram's first line: token=TOKEN, then the readings
MAX_DATAGRAM = 4096
# Datagrams read a second, all senders together: an IMU sends 50-200, and the simulation uses
# one tilt a frame (60 a second). Beyond, the reader waits until a burst's worth is due (one
# wake-up per burst, not per datagram) and the kernel drops what its small receive buffer cannot
# hold, so a flood costs the server at most this many reads a second (each takes the
# interpreter lock from the simulation's thread and the page's loop), and the readings read are
# at most RECEIVE_BUFFER's worth old.
DATAGRAMS_PER_S, DATAGRAM_BURST = 250.0, 25.0
RECEIVE_BUFFER = 16 << 10  # bytes (the kernel doubles it); a few dozen small datagrams


class ImuUnavailable(Exception):
    """The IMU source cannot be opened now (the live patch runs on without it)."""


class ImuMapping:
    """IMU reading (the config's trace units, IMU axes) -> tilt in g along sim x and y."""

    def __init__(self, cfg):
        g = cfg.gravity
        self.matrix = axis_matrix(g.trace_x, g.trace_y)
        self.per_g = units_per_g(g.trace_units, g.trace_lsb_per_g)
        self.units = g.trace_units

    def tilt(self, acc) -> tuple[float, float]:
        # An accelerometer at rest reads +1 g pointing up; the fluid falls the other way.
        v = -(self.matrix @ np.asarray(acc, np.float64)) / self.per_g
        return float(v[0]), float(v[1])


def parse_line(line: str) -> tuple[float, float, float] | None:
    """(ax, ay, az) of one line; None for a header, comment or blank line; ValueError saying
    what is wrong otherwise."""
    text = line.strip()
    if not text or text.startswith("#"):
        return None
    fields = [f.strip() for f in text.split(",")]
    if all(f.lower() in HEADER_WORDS for f in fields):
        return None
    if len(fields) not in (3, 4):
        raise ValueError(f"expected ax,ay,az or t,ax,ay,az, got {len(fields)} fields")
    try:
        values = [float(f) for f in fields]
    except ValueError:
        bad = next(f for f in fields if not _is_number(f))
        raise ValueError(f"{bad[:20]!r} is not a number") from None
    if not all(math.isfinite(v) for v in values):
        raise ValueError("values must be finite")
    ax, ay, az = values[-3:]
    return ax, ay, az


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


class Complainer:
    """One line per distinct complaint, repeated at most every QUIET_S seconds."""

    def __init__(self, label: str, out=None, notify: Callable[[str], None] | None = None):
        self.label, self.out, self.notify = label, out, notify
        self._last: dict[str, float] = {}

    def __call__(self, message: str, key: str | None = None) -> None:
        key = key or message
        now = time.monotonic()
        if now - self._last.get(key, -math.inf) < QUIET_S:
            return
        self._last[key] = now
        line = f"taichi-pbf live: {self.label}: {message}"
        print(line, file=self.out or sys.stderr, flush=True)
        if self.notify:
            self.notify(f"{self.label}: {message}")


class LineFeed:
    """Text lines in, tilts out; counts what it took and what it refused. With
    `gravity.trace_lowpass` > 0 the tilt is low-passed as it arrives: a first-order filter with
    that -3 dB frequency, on the readings' arrival times (live, it cannot look ahead as the
    trace's zero-phase filter does, so it lags by about 1 / (2 pi f))."""

    def __init__(self, mapping: ImuMapping, on_tilt: Callable[[float, float], None],
                 complain: Complainer, *, cutoff: float = 0.0, clock=time.monotonic):
        self.mapping, self.on_tilt, self.complain = mapping, on_tilt, complain
        self.cutoff, self.clock = float(cutoff), clock
        self.good = self.bad = 0
        self._state: np.ndarray | None = None
        self._last = 0.0

    def feed(self, line: str) -> None:
        try:
            acc = parse_line(line)
        except ValueError as err:
            self.bad += 1
            self.complain(f"ignored line {line.strip()[:40]!r}: {err}", key="bad line")
            return
        if acc is None:
            return
        tilt = np.array(self.mapping.tilt(acc))
        # A reading beyond MAX_READING_G is a glitch, not a tilt; it must not reach the filter,
        # whose state it would make infinite for good.
        if not (np.isfinite(tilt).all() and np.abs(tilt).max() <= MAX_READING_G):
            self.bad += 1
            self.complain(f"ignored line {line.strip()[:40]!r}: beyond {MAX_READING_G:g} g",
                          key="bad line")
            return
        self.good += 1
        if self.cutoff > 0:
            now = self.clock()
            if self._state is None:
                self._state = tilt
            else:
                alpha = 1.0 - math.exp(-2.0 * math.pi * self.cutoff * max(now - self._last, 0.0))
                self._state = self._state + alpha * (tilt - self._state)
            self._last = now
            tilt = self._state
        self.on_tilt(float(tilt[0]), float(tilt[1]))


def parse_source(text: str) -> tuple[str, str, int]:
    """`--imu` value -> (kind, address, number): ("serial", "/dev/ttyUSB0", baud) or
    ("udp", host, port). Forms: serial:PATH[@BAUD], PATH[@BAUD] (a path), udp:PORT,
    udp:HOST:PORT."""
    if text.startswith("udp:"):
        rest = text[4:]
        host, _, port = rest.rpartition(":")
        try:
            number = int(port)
        except ValueError:
            raise ConfigError(f"--imu: {text!r}: expected udp:PORT or udp:HOST:PORT") from None
        if not 0 <= number < 65536:  # 0: any free port (printed at start)
            raise ConfigError(f"--imu: {text!r}: port {number} is not in 0..65535")
        return "udp", host or "127.0.0.1", number
    path = text[7:] if text.startswith("serial:") else text
    path, _, baud = path.partition("@")
    try:
        rate = int(baud) if baud else 115200
    except ValueError:
        raise ConfigError(f"--imu: {text!r}: baud rate {baud!r} is not a number") from None
    if not path:
        raise ConfigError(f"--imu: {text!r}: expected serial:PATH[@BAUD] or udp:[HOST:]PORT")
    return "serial", path, rate


class SerialImu:
    """Reads lines from a serial port on a thread of its own; reopens a port that vanished."""

    def __init__(self, path: str, baud: int, feed: LineFeed, complain: Complainer):
        self.path, self.baud, self.feed, self.complain = path, baud, feed, complain
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="imu-serial", daemon=True)
        self.connected = threading.Event()

    def start(self) -> SerialImu:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2 * REOPEN_S)

    def _run(self) -> None:
        import serial

        told = False  # said once until the port opens: a retry every second is no news
        while not self._stop.is_set():
            try:
                port = serial.Serial(self.path, self.baud, timeout=0.2)
            except (serial.SerialException, OSError, ValueError) as err:
                if not told:
                    self.complain(f"cannot open {self.path}: {_reason(err)}; retrying every "
                                  f"{REOPEN_S:g} s (tilt with the page meanwhile)", key="open")
                    told = True
                self._stop.wait(REOPEN_S)
                continue
            told = False
            self.connected.set()
            print(f"taichi-pbf live: IMU on {self.path} at {self.baud} baud", file=sys.stderr,
                  flush=True)
            try:
                self._read(port)
            except (serial.SerialException, OSError) as err:
                self.complain(f"{self.path} went away: {_reason(err)}; reopening", key="lost")
            finally:
                self.connected.clear()
                port.close()

    def _read(self, port) -> None:
        pending = b""
        while not self._stop.is_set():
            chunk = port.read(port.in_waiting or 1)
            if not chunk:
                continue
            pending += chunk
            *lines, pending = pending.split(b"\n")
            for raw in lines:
                self.feed.feed(raw.decode("ascii", "replace"))
            if len(pending) > 256:  # no line end in sight: not this protocol
                self.feed.feed(pending.decode("ascii", "replace"))
                pending = b""


def _reason(err: Exception) -> str:
    text = str(err).strip() or type(err).__name__
    return text.splitlines()[0]


class UdpImu:
    """Reads datagrams of lines on a thread of its own. With a `token` (access.needs_token of
    the bind address), a datagram counts only when its first line is `token=TOKEN`; the rest
    are dropped whole and counted in `dropped`. It reads at most DATAGRAMS_PER_S; beyond that
    the kernel drops what does not fit the socket's receive buffer."""

    def __init__(self, host: str, port: int, feed: LineFeed, complain: Complainer,
                 token: str | None = None):
        from .limits import Budget

        self.feed, self.complain, self.token = feed, complain, token
        self.dropped = 0  # datagrams without the token
        self.paced = 0  # times the reader waited for its budget (a flood: the kernel drops)
        self.budget = Budget(DATAGRAMS_PER_S, DATAGRAM_BURST)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        with contextlib.suppress(OSError):
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER)
        try:
            self.sock.bind((host, port))
        except OSError as err:
            self.sock.close()
            raise ImuUnavailable(f"cannot listen on UDP {host}:{port}: "
                                 f"{err.strerror or err}") from None
        self.sock.settimeout(0.2)
        self.address = self.sock.getsockname()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="imu-udp", daemon=True)

    def start(self) -> UdpImu:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
        self.sock.close()

    def _run(self) -> None:
        while not self._stop.is_set():
            if not self.budget.take():
                self.paced += 1
                if self.paced == 1 or self.paced % 1000 == 0:
                    self.complain(f"more than {DATAGRAMS_PER_S:g} datagrams a second: reading "
                                  f"at most that many, the rest dropped unread", key="paced")
                self._stop.wait(DATAGRAM_BURST / DATAGRAMS_PER_S)
                continue
            try:
                data, sender = self.sock.recvfrom(MAX_DATAGRAM)
            except TimeoutError:
                continue
            except OSError as err:
                if self._stop.is_set():
                    return
                self.complain(f"UDP receive failed: {_reason(err)}", key="recv")
                continue
            self.datagram(data, sender)

    def datagram(self, data: bytes, sender=None) -> None:
        """One datagram: its token line checked (when one is needed), then its lines fed."""
        lines = data.decode("ascii", "replace").splitlines()
        first = lines[0].strip() if lines else ""
        has_token_line = first.startswith(TOKEN_LINE)
        if self.token is not None and not (has_token_line and self._token_ok(first)):
            self.dropped += 1
            where = f" from {sender[0]}:{sender[1]}" if sender else ""
            self.complain(f"dropped a datagram{where} without the token ({self.dropped} "
                          "dropped so far; the first line must be token=TOKEN as printed at "
                          "start)", key="token")
            return
        for line in lines[1:] if has_token_line else lines:
            self.feed.feed(line)

    def _token_ok(self, line: str) -> bool:
        given = line[len(TOKEN_LINE):].strip().encode("utf-8", "replace")
        return hmac.compare_digest(given, self.token.encode())


def open_imu(text: str, cfg, on_tilt: Callable[[float, float], None],
             notify: Callable[[str], None] | None = None, token: str | None = None):
    """Start the `--imu` source named by `text`; returns it (call .stop() at the end). A UDP
    source bound beyond the default loopback addresses needs `token` in every datagram (a fresh
    one when none is given); it says so on stderr, with the token, once at start."""
    kind, address, number = parse_source(text)
    complain = Complainer(f"IMU {text}", notify=notify)
    feed = LineFeed(ImuMapping(cfg), on_tilt, complain, cutoff=cfg.gravity.trace_lowpass)
    if kind == "udp":
        if needs_token(address):
            token = token or secrets.token_urlsafe(TOKEN_BYTES)
        else:
            token = None
        src = UdpImu(address, number, feed, complain, token=token).start()
        host, port = src.address[:2]
        if token:
            print(f"taichi-pbf live: IMU on UDP {host}:{port}: each datagram must start with "
                  f"the line token={token} (others are dropped; docs/live.md)", file=sys.stderr,
                  flush=True)
        else:
            print(f"taichi-pbf live: IMU on UDP {host}:{port} (loopback: no token needed)",
                  file=sys.stderr, flush=True)
        return src
    return SerialImu(address, number, feed, complain).start()
