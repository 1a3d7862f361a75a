"""The page: web/page/page.html, .css and .js with the config's data and the WebAssembly
module filled in, into one self-contained index.html.

Everything the page needs is inside it (the module as base64, the layout, the tables), so it
works from file:// and makes no request at all. Its Content-Security-Policy allows exactly its
own inline script and style (by their SHA-256) and WebAssembly compilation
('wasm-unsafe-eval'); nothing may be fetched, framed or posted."""

from __future__ import annotations

import base64
import hashlib
import html
import json
import math
from pathlib import Path

import numpy as np

from ..config import Config

PAGE_DIR = Path(__file__).resolve().parent / "page"
MAX_BYTES = 150 * 1024  # the page's budget (a phone on a slow link; tests check it)
# An unlit LED as the run's LED view draws it (render/leds.py: led_view's `unlit`).
UNLIT = (18, 18, 22)


def csp(script: str, style: str) -> str:
    """The policy for a page whose only script and style are these inline texts."""
    def sha(text: str) -> str:
        return "'sha256-" + base64.b64encode(hashlib.sha256(text.encode()).digest()).decode() + "'"

    return ("default-src 'none'; "
            f"script-src {sha(script)} 'wasm-unsafe-eval'; "
            f"style-src {sha(style)}; "
            "img-src data:; connect-src 'none'; base-uri 'none'; form-action 'none'")


def page_data(cfg: Config, wasm: bytes) -> dict:
    """What the script reads: the module, the matrix (wire index of each LED, row 0 at the
    top), the colour order, the display table, the box and the config's down."""
    from render.palette import light_to_srgb8

    from ..gravity import direction
    from ..leds.pipeline import color_order_perm
    from ..run import led_stage
    from ..scene import initial_positions

    stage = led_stage(cfg)
    down = direction(cfg.gravity.angle)
    return {
        "wasm": base64.b64encode(wasm).decode(),
        "fps": float(cfg.render.fps),
        "n": len(initial_positions(cfg)),
        "count": int(stage.count), "width": int(stage.width), "height": int(stage.height),
        "index": [int(v) for v in stage.index.reshape(-1)],
        "order": color_order_perm(cfg.leds.color_order),
        "srgb": [int(v) for v in light_to_srgb8(np.arange(256))],
        "unlit": list(UNLIT),
        "box": [float(v) for v in cfg.sim.box],
        # The reading (in g) of an accelerometer whose gravity is the config's down.
        "down": [float(-down[0]), float(-down[1])],
        "radius": 0.5 * math.sqrt(float(cfg.sim.mass) / float(cfg.sim.rest_density)),
        "obstacles": [[float(o.lower[0]), float(o.lower[1]), float(o.upper[0]),
                       float(o.upper[1])] for o in cfg.scene.obstacles],
    }


def page_html(cfg: Config, wasm: bytes, title: str) -> str:
    """index.html for `cfg` running `wasm`."""
    data = json.dumps(page_data(cfg, wasm), separators=(",", ":")).replace("<", "\\u003c")
    script = (PAGE_DIR / "page.js").read_text().replace("{{DATA}}", data)
    style = (PAGE_DIR / "page.css").read_text()
    out = (PAGE_DIR / "page.html").read_text()
    # The inline texts go in last, so nothing inside them is taken for a placeholder.
    for key, value in (("{{CSP}}", html.escape(csp(script, style))),
                       ("{{TITLE}}", html.escape(title)),
                       ("{{SUMMARY}}", html.escape(summary(cfg))),
                       ("{{STYLE}}", style), ("{{SCRIPT}}", script)):
        out = out.replace(key, value)
    return out


def summary(cfg: Config) -> str:
    """The page's one line about the config."""
    from ..scene import initial_positions

    s, led = cfg.sim, cfg.leds
    return (f"{len(initial_positions(cfg))} particles, {s.iterations} iterations, dt {s.dt:g} s, "
            f"{led.width} x {led.height} LEDs ({led.mode}, {led.color_order}), "
            f"{cfg.render.fps:g} fps: the firmware's C in WebAssembly")
