"""`taichi-pbf stream`: a bad --ddp address is one line and exit 2 before anything is simulated;
a receiver that vanishes mid-stream does not end it. Loopback (127.0.0.1) and the reserved
.invalid names (which never resolve) only."""

import socket
import threading
from pathlib import Path

import pytest

from taichi_pbf.cli import main
from taichi_pbf.errors import ConfigError
from taichi_pbf.netout import TolerantSender, ddp_target
from taichi_pbf.netout.ddp import ddp_packets, parse_header

ROOT = Path(__file__).resolve().parents[1]
PATCH = str(ROOT / "configs" / "patch.yaml")


@pytest.mark.parametrize("address,message", [
    ("taichi-pbf-test.invalid", "host 'taichi-pbf-test.invalid' does not resolve"),
    ("wled.taichi-pbf-test.invalid:4048", "does not resolve to an IPv4 address"),
    ("127.0.0.1:99999", "port 99999 is out of range: allowed is 1..65535"),
    ("127.0.0.1:0", "port 0 is out of range"),
    ("127.0.0.1:abc", "port 'abc' is not a number"),
    ("127.0.0.1:-1", "port '-1' is not a number"),
    (":4048", "has no host"),
    ("", "has no host"),
    ("a" * 70 + ".invalid", "is not a valid host name"),
])
def test_a_bad_ddp_address_is_one_line_and_exit_2(capsys, address, message):
    code = main(["stream", PATCH, "--frames", "2", "--ddp", address])
    out, err = capsys.readouterr()
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err, err
    assert err.startswith("taichi-pbf: error: --ddp") and message in err, err
    assert out == ""  # nothing was simulated or sent


def test_the_address_resolves_once_to_numbers():
    assert ddp_target("127.0.0.1") == ("127.0.0.1", 4048)
    assert ddp_target("localhost:5000") == ("127.0.0.1", 5000)


def test_a_receiver_that_vanishes_mid_stream_does_not_end_it(capsys):
    receiver = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    receiver.bind(("127.0.0.1", 0))
    receiver.settimeout(30.0)
    port = receiver.getsockname()[1]
    got = []

    def take_three_then_vanish():
        try:
            for _ in range(3):
                got.append(receiver.recvfrom(2048)[0])
        finally:
            receiver.close()

    t = threading.Thread(target=take_three_then_vanish)
    t.start()
    try:
        code = main(["stream", PATCH, "--frames", "30", "--ddp", f"127.0.0.1:{port}"])
    finally:
        t.join(30)
    out, err = capsys.readouterr()
    assert code == 0, err
    assert "sent 30 frames" in out
    assert [parse_header(p)["sequence"] for p in got] == [1, 2, 3]


class ConnectedSender:
    """A DDP sender on a connected UDP socket: there the kernel reports the ICMP 'port
    unreachable' of a receiver that is gone as ECONNREFUSED on a later send."""

    def __init__(self, port):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.connect(("127.0.0.1", port))
        self.seq = 0

    def send_frame(self, wire):
        self.seq = self.seq % 15 + 1
        for pkt in ddp_packets(wire, self.seq):
            self.sock.send(pkt)
        return 1


def test_send_errors_of_a_vanished_receiver_are_counted_not_raised():
    receiver = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    receiver.bind(("127.0.0.1", 0))
    port = receiver.getsockname()[1]
    inner = ConnectedSender(port)
    sender = TolerantSender(inner)
    assert sender.send_frame(b"\x00" * 192) == 1
    receiver.close()  # gone: the next sends draw ECONNREFUSED
    for _ in range(20):
        sender.send_frame(b"\x00" * 192)
    inner.sock.close()
    assert sender.failed >= 1 and "refused" in sender.last_error.lower()
    with pytest.raises(ConnectionRefusedError):  # what the stream would have died of
        s = ConnectedSender(port)
        s.send_frame(b"\x00" * 192)
        for _ in range(20):
            s.send_frame(b"\x00" * 192)
    s.sock.close()


def test_the_address_is_checked_by_the_python_api_too():
    from taichi_pbf.config import Config
    from taichi_pbf.stream import stream

    with pytest.raises(ConfigError, match="does not resolve"):
        stream(Config(), "nowhere.invalid")
