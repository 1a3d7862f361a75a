"""Tests for taichi_pbf.netout.ddp: packet layout, a loopback receiver, pacing.

Only ever sends to 127.0.0.1.
"""

import socket

import numpy as np
import pytest

from taichi_pbf.config import Config
from taichi_pbf.leds import LedStage
from taichi_pbf.netout.ddp import (
    DDP_PORT,
    DdpSender,
    ddp_packets,
    ddp_payload,
    next_sequence,
    parse_header,
    play,
)


def frame_bytes(n_leds, seed=0):
    return np.random.default_rng(seed).integers(0, 256, size=n_leds * 3, dtype=np.uint8)


def test_packet_layout_600_leds():
    wire = frame_bytes(600)
    pkts = ddp_packets(wire, 7)
    assert len(pkts) == 2
    assert pkts[0][:10] == bytes([0x40, 7, 0x0B, 0x01, 0, 0, 0, 0, 0x05, 0xA0])  # 1440 bytes
    assert pkts[1][:10] == bytes([0x41, 7, 0x0B, 0x01, 0, 0, 0x05, 0xA0, 0x01, 0x68])  # 360
    assert len(pkts[0]) == 10 + 1440 and len(pkts[1]) == 10 + 360
    assert pkts[0][10:] + pkts[1][10:] == wire.tobytes()
    assert DDP_PORT == 4048


def test_packet_edge_cases():
    one = ddp_packets(frame_bytes(480), 1)  # exactly 1440 bytes: one packet, pushed
    assert len(one) == 1 and one[0][0] == 0x41 and one[0][8:10] == b"\x05\xa0"
    three = ddp_packets(frame_bytes(961), 15)
    assert [parse_header(p)["offset"] for p in three] == [0, 1440, 2880]
    assert [parse_header(p)["length"] for p in three] == [1440, 1440, 3]
    assert [parse_header(p)["push"] for p in three] == [False, False, True]
    empty = ddp_packets(b"", 3)
    assert empty == [bytes([0x41, 3, 0x0B, 1, 0, 0, 0, 0, 0, 0])]
    for bad in (0, 16, -1):
        with pytest.raises(ValueError, match="sequence"):
            ddp_packets(b"\x00\x00\x00", bad)
    assert [next_sequence(s) for s in (0, 1, 14, 15)] == [1, 2, 15, 1]


@pytest.fixture
def receiver():
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(2.0)
    yield sock
    sock.close()


def receive(sock, n):
    return [sock.recv(65535) for _ in range(n)]


def reassemble(packets):
    """Parse packets into frames: every packet checked, frames end at a push."""
    frames, current, seqs = [], bytearray(), []
    for pkt in packets:
        hdr = parse_header(pkt)
        assert hdr["version"] == 1 and hdr["flags"] & ~0x41 == 0
        assert hdr["data_type"] == 0x0B and hdr["destination"] == 1
        assert 1 <= hdr["sequence"] <= 15
        assert len(pkt) == 10 + hdr["length"] and hdr["length"] <= 1440
        assert hdr["offset"] == len(current)  # contiguous, in order
        if not current:
            seqs.append(hdr["sequence"])
        else:
            assert hdr["sequence"] == seqs[-1]  # one sequence number per frame
        current += hdr["data"]
        if hdr["push"]:
            frames.append(bytes(current))
            current = bytearray()
    assert not current  # the last packet pushed
    return frames, seqs


def test_loopback_multi_packet_frames(receiver):
    port = receiver.getsockname()[1]
    sent = [frame_bytes(600, seed=k) for k in range(17)]
    with DdpSender("127.0.0.1", port) as sender:
        for w in sent:
            assert sender.send_frame(w) == 2
        assert sender.frames_sent == 17
    packets = receive(receiver, 34)
    frames, seqs = reassemble(packets)
    assert seqs == list(range(1, 16)) + [1, 2]  # cycles 1..15, never 0
    assert len(frames) == 17
    for got, w in zip(frames, sent, strict=True):
        assert got == w.tobytes()  # every byte of every frame
    pushes = [parse_header(p)["push"] for p in packets]
    assert pushes == [False, True] * 17


def test_play_sends_ledframes_to_loopback(receiver):
    port = receiver.getsockname()[1]
    leds = Config({"leds": dict(width=30, height=20, mode="occupancy", color=[255, 10, 0])}).leds
    stage = LedStage(leds, box=(30.0, 20.0), h=1.0, mass=0.25, rest_density=1.0)
    rng = np.random.default_rng(5)
    frames = [stage.frame(rng.uniform(0, [30, 20], size=(300, 2))) for _ in range(4)]
    with DdpSender("127.0.0.1", port) as sender:
        stats = play(frames, 200.0, sender)
    assert stats["frames"] == 4
    assert stats["duration_s"] >= 3 / 200.0 - 1e-3
    got, seqs = reassemble(receive(receiver, 8))
    assert seqs == [1, 2, 3, 4]
    assert got == [f.wire.tobytes() for f in frames]
    # RGB payloads for receivers that apply their own colour order (WLED)
    f = frames[0]
    logical = ddp_payload(f)
    assert logical == f.rgb.reshape(-1, 3).tobytes()
    wire_rgb = np.frombuffer(ddp_payload(f, order="wire"), dtype=np.uint8).reshape(-1, 3)
    for y, x in [(0, 0), (0, 29), (1, 0), (19, 17)]:
        assert wire_rgb[f.index[y, x]].tolist() == f.rgb[y, x].tolist()


class FakeClock:
    def __init__(self):
        self.t = 1000.0
        self.sends = []

    def clock(self):
        return self.t

    def sleep(self, dt):
        assert dt > 0
        self.t += dt


class RecordingSender:
    def __init__(self, clk, work):
        self.clk, self.work = clk, work

    def send_frame(self, data):
        self.clk.sends.append(self.clk.t)
        self.clk.t += self.work  # time spent producing/sending


def test_play_paces_without_drift():
    clk = FakeClock()
    stats = play([b"\x00\x00\x00"] * 50, 30.0, RecordingSender(clk, 0.004),
                 clock=clk.clock, sleep=clk.sleep)
    assert stats["frames"] == 50 and stats["late"] == 0
    due = 1000.0 + np.arange(50) / 30.0
    np.testing.assert_allclose(clk.sends, due, atol=1e-9)  # absolute deadlines: no drift


def test_play_late_frames_are_sent_at_once_and_counted():
    clk = FakeClock()
    # each send takes 2.5 periods: every frame after the first is late
    stats = play([b""] * 5, 10.0, RecordingSender(clk, 0.25), clock=clk.clock, sleep=clk.sleep)
    assert stats["frames"] == 5
    np.testing.assert_allclose(np.diff(clk.sends), 0.25)
    assert stats["late"] >= 3
    with pytest.raises(ValueError):
        play([], 0, RecordingSender(clk, 0))
