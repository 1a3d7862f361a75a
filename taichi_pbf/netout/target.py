"""The one reader of `HOST[:PORT]` addresses (`--ddp` of stream and live): checked and
resolved once, before anything is simulated."""

from __future__ import annotations

import socket

from ..errors import ConfigError
from .ddp import DDP_PORT


def host_port(address: str, default_port: int = DDP_PORT) -> tuple[str, int]:
    """`HOST[:PORT]` -> (host, port), unresolved; ConfigError (one line) if it is not one or
    the port is out of range."""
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
        port_n = default_port
    return host, port_n


def ddp_target(address: str) -> tuple[str, int]:
    """`HOST[:PORT]` -> (IPv4 address, port); ConfigError (one line) if it is not one, the port
    is out of range or the host name does not resolve."""
    host, port_n = host_port(address)
    try:
        infos = socket.getaddrinfo(host, port_n, socket.AF_INET, socket.SOCK_DGRAM)
    except socket.gaierror as err:
        raise ConfigError(f"--ddp: host {host!r} does not resolve to an IPv4 address "
                          f"({err.strerror})") from None
    except UnicodeError:  # a label longer than 63 characters, or one IDNA cannot encode
        raise ConfigError(f"--ddp: {host!r} is not a valid host name") from None
    return infos[0][4][0], port_n
