"""Who may talk to the live server, and the headers every response carries.

- **Host allow-list.** Only the Host names the server was started for are served: the loopback
  names, the `--host` value and, bound to every interface (0.0.0.0, ::), this machine's own
  names and addresses. A page at any other name (DNS rebinding: evil.example resolving to
  127.0.0.1) gets 403.
- **Origin.** The WebSocket accepts only the page's own origin (scheme, host and port of the Host
  it was served on). A browser always sends Origin on a WebSocket; a client without one is no
  web page (a script, a test) and is let through, as a Jupyter server does.
- **Token.** Bound to anything but the default loopback addresses (127.0.0.1, ::1, localhost),
  every request and the WebSocket need the session's token: `?token=` in the URL (the printed
  page URL carries it), an `Authorization: token ...` header, or the cookie the page gets when
  it is opened with the token. Compared in constant time.
- **Headers.** A Content-Security-Policy without inline script or framing, nosniff, no referrer
  (the URL holds the token), same-origin resources only.

A refused request is 403 and one line on stderr (the same kind of refusal from one address at
most once per `QUIET_S`, with a count).
"""

from __future__ import annotations

import hmac
import ipaddress
import re
import secrets
import socket
import time

LOOPBACK_NAMES = ("127.0.0.1", "localhost", "::1")
WILDCARDS = ("", "0.0.0.0", "::")
QUIET_S = 10.0
TOKEN_BYTES = 24
_HOST_CHARS = re.compile(r"^[A-Za-z0-9.\-_:%]{1,255}$")


def needs_token(bind_host: str) -> bool:
    """A token is required unless the server is bound to a default loopback address."""
    return bind_host not in LOOPBACK_NAMES


def beyond_loopback(bind_host: str) -> bool:
    """Whether other machines can reach the port (a wildcard or a non-loopback address)."""
    if bind_host in WILDCARDS:
        return True
    if bind_host == "localhost":
        return False
    try:
        return not ipaddress.ip_address(bind_host).is_loopback
    except ValueError:  # a name: assume it resolves beyond this machine
        return True


def host_name(header: str | None) -> str | None:
    """The host of a Host header ('[::1]:8000' -> '::1', 'Name:80' -> 'name'); None when it is
    not a plausible host."""
    if not header or len(header) > 300:
        return None
    text = header.strip()
    if text.startswith("["):
        end = text.find("]")
        if end < 0:
            return None
        name, rest = text[1:end], text[end + 1:]
        if rest and not (rest.startswith(":") and rest[1:].isdigit()):
            return None
    else:
        name, sep, port = text.rpartition(":")
        if not sep:
            name = text
        elif not port.isdigit() or ":" in name:
            return None
    name = name.lower().rstrip(".")
    return name if _HOST_CHARS.match(name) else None


def interface_addresses() -> set[str]:
    """The addresses of this machine's network interfaces (Linux: read locally, nothing is
    sent); empty where they cannot be read."""
    out: set[str] = set()
    try:
        import fcntl
        import struct

        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            for _, name in socket.if_nameindex():
                try:
                    packed = fcntl.ioctl(s.fileno(), 0x8915,  # SIOCGIFADDR
                                         struct.pack("256s", name[:15].encode()))
                    out.add(socket.inet_ntoa(packed[20:24]))
                except OSError:
                    pass
    except (ImportError, OSError, AttributeError):
        pass
    try:
        with open("/proc/net/if_inet6") as f:
            for line in f:
                hexa = line.split()[0]
                out.add(str(ipaddress.ip_address(bytes.fromhex(hexa))))
    except (OSError, ValueError, IndexError):
        pass
    return out


def local_names() -> set[str]:
    """This machine's own names and addresses (for a server bound to every interface)."""
    names = {socket.gethostname()}
    try:
        names |= {info[4][0] for info in socket.getaddrinfo(socket.gethostname(), None)}
    except (OSError, UnicodeError):
        pass
    names |= interface_addresses()
    names |= {f"{n}.local" for n in list(names) if n and "." not in n and ":" not in n}
    return {n.lower() for n in names if n}


def allowed_hosts(bind_host: str) -> frozenset[str]:
    names = set(LOOPBACK_NAMES)
    if bind_host in WILDCARDS:
        names |= local_names()
    else:
        names.add(bind_host.lower().strip("[]"))
    return frozenset(names)


def shown(text, limit: int = 80) -> str:
    """Something a client sent, safe for a log line (no control characters, bounded)."""
    return ascii(str(text)[:limit])


class Access:
    """The checks of one server: `refusal(request)` for any request, `origin_refusal(request)`
    for the WebSocket; each None when allowed, else the one-line reason."""

    def __init__(self, bind_host: str, scheme: str, token: str | None = None):
        self.scheme = scheme
        self.hosts = allowed_hosts(bind_host)
        self.token = (token or secrets.token_urlsafe(TOKEN_BYTES)) if needs_token(bind_host) \
            else None
        self.cookie = "taichi-pbf-live"
        self._said: dict[tuple, list] = {}

    def set_port(self, port: int) -> None:
        self.cookie = f"taichi-pbf-live-{port}"  # cookies are per host, not per port

    def refusal(self, request) -> str | None:
        host = request.headers.get("Host")
        name = host_name(host)
        if name is None or name not in self.hosts:
            return f"Host {shown(host)} is not one this server was started for"
        if self.token is not None and not self.token_ok(request):
            return "no valid token (open the URL printed at start, with its ?token=)"
        return None

    def token_ok(self, request) -> bool:
        given = [request.query.get("token"), request.cookies.get(self.cookie)]
        auth = request.headers.get("Authorization", "")
        if auth[:6].lower() == "token ":
            given.append(auth[6:].strip())
        want = self.token.encode()
        # Every candidate is compared (constant time each), so timing says nothing of which.
        ok = False
        for g in given:
            if g is not None:
                ok |= hmac.compare_digest(g.encode("utf-8", "replace"), want)
        return ok

    def origin_refusal(self, request) -> str | None:
        origin = request.headers.get("Origin")
        if origin is None:
            return None  # no browser: browsers always send Origin on a WebSocket
        own = f"{self.scheme}://{request.headers.get('Host', '')}".lower()
        if origin.lower() != own:
            return f"Origin {shown(origin)} is not this page's ({shown(own)})"
        return None

    def headers(self, request) -> dict[str, str]:
        """Headers for every response."""
        host = request.headers.get("Host", "")
        ws = f" ws://{host} wss://{host}" if host_name(host) in self.hosts else ""
        return {
            "Content-Security-Policy": (
                "default-src 'none'; script-src 'self'; style-src 'self'; "
                f"img-src 'self' data:; connect-src 'self'{ws}; frame-ancestors 'none'; "
                "base-uri 'none'; form-action 'none'"),
            "X-Content-Type-Options": "nosniff",
            "X-Frame-Options": "DENY",
            "Referrer-Policy": "no-referrer",
            "Cross-Origin-Resource-Policy": "same-origin",
            "Cross-Origin-Opener-Policy": "same-origin",
        }

    def should_log(self, kind: str, remote) -> tuple[bool, int]:
        """(say it now, how many like it were kept quiet since the last time)."""
        now = time.monotonic()
        key = (kind, remote)
        if len(self._said) > 1000:
            self._said.clear()
        entry = self._said.get(key)
        if entry is None or now - entry[0] >= QUIET_S:
            quiet = entry[1] if entry else 0
            self._said[key] = [now, 0]
            return True, quiet
        entry[1] += 1
        return False, 0


__all__ = ["Access", "LOOPBACK_NAMES", "allowed_hosts", "beyond_loopback", "host_name",
           "needs_token", "shown"]
