"""Serving the page: index.html and nothing else, on localhost (a secure context for the
browser on this machine), or with `lan` on every interface over HTTPS with a self-signed
certificate (tls.py), printing a QR code of the address for the phone."""

from __future__ import annotations

import http.server
import ssl
import sys
from pathlib import Path

from .tls import certificate, lan_address

PATHS = ("/", "/index.html")


class PageHandler(http.server.BaseHTTPRequestHandler):
    """GET / and /index.html: the page; anything else 404. No directory listing, no other file
    of the folder (the certificate's key lives beside it)."""

    page: bytes = b""
    server_version = "taichi-pbf-web"
    sys_version = ""

    def do_GET(self) -> None:  # noqa: N802 (the name http.server calls)
        self._answer(body=True)

    def do_HEAD(self) -> None:  # noqa: N802
        self._answer(body=False)

    def _answer(self, body: bool) -> None:
        path = self.path.split("?", 1)[0]
        if path not in PATHS:
            self.send_error(404)
            return
        self.send_response(200)
        self.send_header("Content-Type", "text/html; charset=utf-8")
        self.send_header("Content-Length", str(len(self.page)))
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        # The page's own meta policy does the rest; framing can only be refused by a header.
        self.send_header("Content-Security-Policy", "frame-ancestors 'none'")
        self.send_header("Referrer-Policy", "no-referrer")
        self.end_headers()
        if body:
            self.wfile.write(self.page)

    def log_message(self, format, *args) -> None:  # noqa: A002 (http.server's signature)
        sys.stderr.write(f"{self.address_string()} {format % args}\n")


def make_server(page: Path, host: str, port: int,
                tls: tuple[Path, Path] | None = None) -> http.server.ThreadingHTTPServer:
    """A server of `page` on host:port (port 0: any), HTTPS with (cert, key)."""
    handler = type("Handler", (PageHandler,), {"page": Path(page).read_bytes()})
    server = http.server.ThreadingHTTPServer((host, port), handler)
    server.daemon_threads = True
    if tls is not None:
        ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
        ctx.minimum_version = ssl.TLSVersion.TLSv1_2
        ctx.load_cert_chain(str(tls[0]), str(tls[1]))
        server.socket = ctx.wrap_socket(server.socket, server_side=True)
    return server


def qr_text(url: str) -> str | None:
    """The URL as a QR code in terminal characters (segno), or None without segno."""
    try:
        import segno
    except ImportError:
        return None
    import io

    buf = io.StringIO()
    segno.make(url, error="m").terminal(out=buf, compact=True, border=2)
    return buf.getvalue()


def lan_banner(url: str, folder: Path) -> str:
    qr = qr_text(url)
    lines = [
        "WARNING: the page is served on every interface: anyone on this network can open it "
        f"at {url} while this runs (it is the page only: no other file, nothing it receives).",
        f"The certificate is self-signed (in {folder}): the phone warns once; accept it for "
        "this address. DeviceMotion needs this HTTPS (a secure context).",
        f"Open {url} on the phone" + (", or scan:" if qr else " (pip install segno for a QR "
                                      "code here)"),
    ]
    return "\n".join(lines) + ("\n" + qr if qr else "") + "\n"


def serve(page: Path, *, lan: bool, port: int | None, out=sys.stdout, ready=None) -> None:
    """Serve `page` until interrupted (or until `ready`, called with the server once it
    listens, has it shut down)."""
    page = Path(page)
    if lan:
        ip = lan_address()
        tls_dir = page.parent / ".tls"
        server = make_server(page, "0.0.0.0", 8443 if port is None else port,
                             certificate(tls_dir, ip))
        url = f"https://{ip}:{server.server_address[1]}/"
        out.write(lan_banner(url, tls_dir))
    else:
        server = make_server(page, "127.0.0.1", 8000 if port is None else port)
        out.write(f"serving http://127.0.0.1:{server.server_address[1]}/ on this machine only "
                  "(--lan for a phone); Ctrl-C stops\n")
    out.flush()
    if ready is not None:
        ready(server)
    try:
        server.serve_forever()
    finally:
        server.server_close()
