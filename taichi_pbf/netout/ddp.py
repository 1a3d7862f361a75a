"""Stream LED frames to a real matrix with DDP (Distributed Display Protocol) over UDP.

UDP has no connection: a WLED that is switched off, rebooting or out of Wi-Fi range makes
sends fail (no route, host unreachable, no buffer space) or vanish silently. Neither should end a
stream that is meant to run until the matrix is back: `TolerantSender` counts failed frames.

Header (10 bytes, no timecode), as in the 3waylabs DDP spec and WLED's handler:

    byte 0   flags: 0x40 (version 1) | 0x01 (push) on the frame's last packet only
    byte 1   sequence number 1..15 (0 would mean "unused"; WLED's late-packet filter needs it)
    byte 2   data type 0x0B: bits 00 001 011 = standard, type RGB, 8 bits per element
    byte 3   destination id 1 (default output device)
    4..7     data offset in bytes, big-endian
    8..9     data length in bytes, big-endian

At most 1440 data bytes (480 RGB LEDs) per packet; one sequence number per frame, shared by
that frame's packets (so a receiver can drop late packets of an older frame).

Colour order and LED order of the payload: a DDP receiver such as WLED reads the data as R, G,
B per LED and applies its *own* colour order and LED mapping when it drives the strip.  The
``wire`` bytes of an ``LedFrame`` are in the data-line colour order (GRB by default); to feed
WLED use ``ddp_payload(frame)`` (RGB, logical row-major order, for a WLED configured as a 2D
matrix or with a ledmap) or ``ddp_payload(frame, order="wire")`` (RGB in wire order, for a
WLED driving the strip as plain 1D).
"""

from __future__ import annotations

import socket
import struct
import time
from collections.abc import Callable, Iterable

import numpy as np

__all__ = [
    "DDP_PORT",
    "DDP_HEADER_LEN",
    "DDP_MAX_DATA",
    "DDP_VERSION_1",
    "DDP_PUSH",
    "DDP_TYPE_RGB8",
    "DDP_ID_DISPLAY",
    "ddp_packets",
    "ddp_payload",
    "parse_header",
    "next_sequence",
    "DdpSender",
    "TolerantSender",
    "play",
]

DDP_PORT = 4048
DDP_HEADER_LEN = 10
DDP_MAX_DATA = 1440
DDP_VERSION_1 = 0x40
DDP_PUSH = 0x01
DDP_TYPE_RGB8 = 0x0B
DDP_ID_DISPLAY = 1
_HEADER = struct.Struct(">BBBBIH")


def next_sequence(seq: int) -> int:
    """Sequence after ``seq``: 1, 2, ..., 15, 1, ... (never 0)."""
    return seq % 15 + 1


def _as_bytes(data) -> bytes:
    if hasattr(data, "wire") and not isinstance(data, (bytes, bytearray, memoryview)):
        data = data.wire
    if isinstance(data, np.ndarray):
        if data.dtype != np.uint8:
            raise ValueError(f"DDP data must be uint8, got {data.dtype}")
        return data.tobytes()
    return bytes(data)


def ddp_packets(wire_bytes, sequence: int, *, destination: int = DDP_ID_DISPLAY,
                data_type: int = DDP_TYPE_RGB8, max_data: int = DDP_MAX_DATA) -> list[bytes]:
    """Split one frame's bytes into DDP packets; the last packet carries the push flag.

    An empty frame gives one header-only push packet.  ``max_data`` must be a multiple of 3
    so no LED is split across packets.
    """
    if not 1 <= int(sequence) <= 15:
        raise ValueError(f"DDP sequence must be 1..15, got {sequence}")
    if max_data <= 0 or max_data % 3 or max_data > 0xFFFF:
        raise ValueError(f"max_data must be a positive multiple of 3 below 65536, got {max_data}")
    data = _as_bytes(wire_bytes)
    if len(data) > 0xFFFFFFFF:
        raise ValueError("frame too large for DDP's 32-bit offset")
    packets = []
    offset = 0
    while True:
        chunk = data[offset:offset + max_data]
        last = offset + len(chunk) >= len(data)
        flags = DDP_VERSION_1 | (DDP_PUSH if last else 0)
        header = _HEADER.pack(flags, int(sequence), data_type, destination, offset, len(chunk))
        packets.append(header + chunk)
        offset += len(chunk)
        if last:
            return packets


def parse_header(packet: bytes) -> dict:
    """Decode a 10-byte DDP header (for tests and receivers)."""
    if len(packet) < DDP_HEADER_LEN:
        raise ValueError(f"DDP packet too short: {len(packet)} bytes")
    flags, seq, dtype, dest, offset, length = _HEADER.unpack_from(packet)
    return {"flags": flags, "version": flags >> 6, "push": bool(flags & DDP_PUSH),
            "sequence": seq, "data_type": dtype, "destination": dest, "offset": offset,
            "length": length, "data": bytes(packet[DDP_HEADER_LEN:DDP_HEADER_LEN + length])}


def ddp_payload(frame, *, order: str = "logical") -> bytes:
    """RGB bytes of an ``LedFrame`` for a DDP receiver that applies its own colour order.

    ``order="logical"``: row-major over the matrix (y*W + x), absent LEDs skipped (WLED with a
    2D matrix / ledmap set up).  ``order="wire"``: wire order (WLED as a plain 1D strip).
    """
    rgb = np.asarray(frame.rgb, dtype=np.uint8)
    index = np.asarray(frame.index)
    present = index >= 0
    if order == "logical":
        return np.ascontiguousarray(rgb[present]).tobytes()
    if order == "wire":
        out = np.zeros((int(present.sum()), 3), dtype=np.uint8)
        out[index[present]] = rgb[present]
        return out.tobytes()
    raise ValueError(f"order: {order!r} is not one of logical, wire")


class DdpSender:
    """UDP sender of DDP frames to ``host:port`` (keeps the sequence counter)."""

    def __init__(self, host: str, port: int = DDP_PORT, *, destination: int = DDP_ID_DISPLAY,
                 data_type: int = DDP_TYPE_RGB8):
        self.address = (host, int(port))
        self.destination = destination
        self.data_type = data_type
        self.sequence = 0  # last sequence used; the first frame gets 1
        self.frames_sent = 0
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def send_frame(self, wire) -> int:
        """Send one frame (bytes, uint8 array or ``LedFrame``); returns the packets sent."""
        self.sequence = next_sequence(self.sequence)
        packets = ddp_packets(wire, self.sequence, destination=self.destination,
                              data_type=self.data_type)
        for pkt in packets:
            self._sock.sendto(pkt, self.address)
        self.frames_sent += 1
        return len(packets)

    def close(self) -> None:
        self._sock.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class TolerantSender:
    """Wraps a DdpSender: a frame whose send fails is counted in `failed`, and the stream goes
    on (the next frame may well get through)."""

    def __init__(self, sender):
        self.sender = sender
        self.failed = 0
        self.last_error: str | None = None

    def send_frame(self, wire) -> int:
        try:
            return self.sender.send_frame(wire)
        except OSError as err:
            self.failed += 1
            self.last_error = err.strerror or str(err)
            return 0


def play(frames: Iterable, fps: float, sender, *, payload: Callable | None = None,
         clock: Callable[[], float] = time.monotonic,
         sleep: Callable[[float], None] = time.sleep) -> dict:
    """Send ``frames`` through ``sender.send_frame`` at ``fps``, paced on a monotonic clock.

    Frame k is due at ``t0 + k / fps`` (absolute deadlines, so timing errors do not
    accumulate); a frame that is already late is sent at once.  ``payload`` maps each frame to
    the bytes to send (default: the frame itself / its ``wire``).  Returns
    ``{"frames", "late", "duration_s"}``.
    """
    if fps <= 0:
        raise ValueError(f"fps must be > 0, got {fps}")
    period = 1.0 / float(fps)
    t0 = clock()
    n = late = 0
    for k, frame in enumerate(frames):
        due = t0 + k * period
        wait = due - clock()
        if wait > 0:
            sleep(wait)
        elif wait < -period:
            late += 1
        sender.send_frame(payload(frame) if payload is not None else frame)
        n += 1
    return {"frames": n, "late": late, "duration_s": clock() - t0}
