"""`taichi-pbf web`: the tuned patch on any phone. One self-contained index.html runs the
firmware's own C (compiled to WebAssembly) under the phone's tilt. One job a module:

- `build`: the C tree for a config (the firmware's solver, LED stage and frame rule, and the
  page's shim, web/c/web_main.c) and its WebAssembly and host builds;
- `page`: the page template (web/page/) filled in: data, module, Content-Security-Policy;
- `serve`: serving the folder on localhost, or over HTTPS on the LAN with a QR code (`tls`
  makes the self-signed certificate).
"""

from __future__ import annotations

from pathlib import Path

from ..config import Config


def write_page(cfg: Config, out: Path, title: str) -> Path:
    """Build the module for `cfg` and write `out`/index.html (atomically); its path."""
    from ..atomic import write_text
    from ..outputs import make_folder
    from .build import build_wasm
    from .page import page_html

    path = make_folder(out) / "index.html"
    write_text(path, page_html(cfg, build_wasm(cfg), title))
    return path
