"""A self-signed certificate for serving the page over HTTPS on the LAN (a phone's browser
gives DeviceMotion only to a secure context), made with the `openssl` command."""

from __future__ import annotations

import ipaddress
import os
import shutil
import socket
import subprocess
from pathlib import Path

from ..errors import ConfigError

DAYS = 30


def lan_address() -> str:
    """This machine's address on the LAN: the source address of a route to a documentation
    address (a UDP socket's connect sends nothing), else that of the host name."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.connect(("192.0.2.1", 9))
            ip = s.getsockname()[0]
            if not ipaddress.ip_address(ip).is_loopback:
                return ip
        except OSError:
            pass
    try:
        return socket.gethostbyname(socket.gethostname())
    except OSError:
        return "127.0.0.1"


def certificate(folder: Path, ip: str) -> tuple[Path, Path]:
    """cert.pem and key.pem in `folder` (made private to this user) for `ip` and localhost,
    made afresh unless a certificate for that address is already there; their paths."""
    folder.mkdir(parents=True, exist_ok=True)
    os.chmod(folder, 0o700)
    cert, key, tag = folder / "cert.pem", folder / "key.pem", folder / "address"
    if cert.is_file() and key.is_file() and tag.is_file() and tag.read_text() == ip:
        return cert, key
    openssl = shutil.which("openssl")
    if openssl is None:
        raise ConfigError("--lan: HTTPS needs the openssl command (apt-get install openssl)")
    proc = subprocess.run(
        [openssl, "req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1",
         "-nodes", "-keyout", str(key), "-out", str(cert), "-days", str(DAYS),
         "-subj", "/CN=taichi-pbf web", "-addext",
         f"subjectAltName=IP:{ip},IP:127.0.0.1,DNS:localhost"],
        capture_output=True, text=True, timeout=60)
    if proc.returncode != 0:
        raise ConfigError(f"--lan: openssl could not make a certificate: {proc.stderr.strip()}")
    os.chmod(key, 0o600)
    tag.write_text(ip)
    return cert, key
