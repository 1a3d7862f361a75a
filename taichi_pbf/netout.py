"""`taichi-pbf stream`'s side of the network: the --ddp address checked and resolved once,
before anything is simulated, and a sender that outlives its receiver.

UDP has no connection: a WLED that is switched off, rebooting or out of Wi-Fi range makes
sends fail (no route, host unreachable, no buffer space) or vanish silently. Neither should end a
stream that is meant to run until the matrix is back: failed frames are counted, not raised.
"""

from __future__ import annotations

import socket

from .errors import ConfigError
from .leds.ddp import DDP_PORT


def ddp_target(address: str) -> tuple[str, int]:
    """`HOST[:PORT]` -> (IPv4 address, port); ConfigError (one line) if it is not one, the port
    is out of range or the host name does not resolve."""
    text = str(address).strip()
    host, sep, port = text.rpartition(":")
    if not sep:
        host, port = text, ""
    if not host:
        raise ConfigError(f"--ddp: {address!r} has no host: expected HOST[:PORT], e.g. "
                          "wled.local or 192.168.1.50:4048")
    if port:
        if not port.isdigit():
            raise ConfigError(f"--ddp: {address!r}: port {port!r} is not a number: expected "
                              "HOST[:PORT]")
        port_n = int(port)
        if not 1 <= port_n <= 65535:
            raise ConfigError(f"--ddp: {address!r}: port {port_n} is out of range: allowed is "
                              "1..65535 (DDP: 4048)")
    else:
        port_n = DDP_PORT
    try:
        infos = socket.getaddrinfo(host, port_n, socket.AF_INET, socket.SOCK_DGRAM)
    except socket.gaierror as err:
        raise ConfigError(f"--ddp: host {host!r} does not resolve to an IPv4 address "
                          f"({err.strerror})") from None
    except UnicodeError:  # a label longer than 63 characters, or one IDNA cannot encode
        raise ConfigError(f"--ddp: {host!r} is not a valid host name") from None
    return infos[0][4][0], port_n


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
