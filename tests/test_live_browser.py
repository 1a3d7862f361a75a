"""Live mode in a real browser: headless Chromium (Debian's `chromium`, driven by Playwright
through `executable_path`; .ci/run installs it) loads the page from a server on 127.0.0.1."""

import asyncio
import http.server
import json
import os
import re
import subprocess
import threading
import time

import aiohttp
import numpy as np
import pytest
from chromium import chromium_path
from live_process import LiveProcess, Loop, cpu_seconds, loopback2_available
from playwright import sync_api

from taichi_pbf.config import Config, load_config
from taichi_pbf.live.server import Background, LiveServer
from taichi_pbf.live.session import LiveSession

# evil.example resolves to 127.0.0.1 in this browser: DNS rebinding without DNS.
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu",
                 "--host-resolver-rules=MAP evil.example 127.0.0.1"]


@pytest.fixture(scope="module")
def browser():
    with sync_api.sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=chromium_path(), args=CHROMIUM_ARGS,
                               headless=True)
        yield b
        b.close()


def wait_until(cond, timeout=5.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.02)
    return cond()


COUNTS = "[live.received, live.drawn, performance.now()]"
LED_HALVES = """() => {
  const c = document.getElementById('leds');
  const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
  let left = 0, right = 0;
  for (let y = 0; y < c.height; y++) for (let x = 0; x < c.width; x++) {
    const i = (y * c.width + x) * 4, v = d[i] + d[i + 1] + d[i + 2];
    if (x < c.width / 2) left += v; else right += v;
  }
  return [left, right];
}"""


def test_keys_tilt_both_views_a_slider_reaches_the_solver_and_frames_keep_up(browser, capsys,
                                                                              tmp_path):
    session = LiveSession(Config())
    server = LiveServer(session, port=0, takes_dir=tmp_path)
    with Background(server) as bg:
        page = browser.new_page()
        errors = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(bg.url)
        page.wait_for_function("() => window.live && live.drawn > 5", timeout=10000)
        page.wait_for_timeout(500)  # the start block settles on the floor, spread evenly
        r0, d0, w0 = page.evaluate(COUNTS)
        left, right = page.evaluate(LED_HALVES)
        assert left > 0 and right > 0

        page.keyboard.press("ArrowRight")
        assert wait_until(lambda: session.tilt_source == "keys", 2)
        assert session.tilt.tolist() == [1.0, 0.0]
        # The fluid runs to the right wall: the LED canvas goes dark on the left.
        assert wait_until(lambda: (lambda lr: lr[1] > 4 * lr[0])(page.evaluate(LED_HALVES)), 3)
        gx = page.evaluate("live.frame.gx")
        assert gx == 100.0  # the field view's arrow and the caption come from this frame

        slider = page.locator("#tune-sim-restitution")
        slider.fill("0.75")
        assert wait_until(lambda: session.sim.configs[0].sim.restitution == 0.75, 2)
        assert session.cfg.sim.restitution == 0.75
        page.wait_for_function(
            "() => live.status && live.status.values['sim.restitution'] === 0.75", timeout=2000)
        # A slider the solver visibly obeys: the speed clamp, while the fluid still sloshes.
        speeds = []

        def fastest():
            fr = server.last_frame
            speeds.append(float(np.hypot(*fr.velocities.T).max()))
            return fr
        assert wait_until(lambda: fastest() and max(speeds) > 2.5, 2)
        page.locator("#tune-sim-max_speed").fill("2")
        assert wait_until(lambda: session.sim.configs[0].sim.max_speed == 2.0, 2)
        page.wait_for_timeout(100)
        speeds.clear()
        for _ in range(10):
            fastest()
            page.wait_for_timeout(20)
        assert max(speeds) <= 2.0 * (1 + 1e-4)  # (x - x_prev) / dt in float32 rounds

        # A drag on the LED view tilts towards the pointer: up and to the left here.
        leds = page.locator("#leds").bounding_box()
        cx, cy = leds["x"] + leds["width"] / 2, leds["y"] + leds["height"] / 2
        page.mouse.move(cx + 10, cy)
        page.mouse.down()
        page.mouse.move(cx - 60, cy - 60, steps=3)
        page.mouse.up()
        assert wait_until(lambda: session.tilt_source == "drag"
                          and np.allclose(session.tilt, [-0.7071, 0.7071], atol=1e-3), 2)
        page.keyboard.press("ArrowRight")

        # A click on the field view pushes at that point of the tank (x right, y up).
        box = page.locator("#field").bounding_box()
        page.mouse.click(box["x"] + 0.75 * box["width"], box["y"] + 0.75 * box["height"])
        assert wait_until(lambda: len(session.live_pushes) == 1, 2)
        push = session.live_pushes[0]
        assert push[2] == pytest.approx(6.0, abs=0.05) and push[3] == pytest.approx(2.0, abs=0.05)


        # Record: a take starts from the scene; a slider move ends it, and the page says so.
        page.click("#record")
        page.wait_for_function("() => live.status && live.status.recording !== null", timeout=2000)
        assert session.recording is not None and session.recording.parent == tmp_path
        page.wait_for_timeout(300)
        page.locator("#tune-leds-brightness").fill("120")
        page.wait_for_function("() => document.getElementById('notices').textContent"
                               ".includes('leds.brightness changed ends a take')", timeout=2000)
        assert session.recording is None and len(session.recordings) == 1
        assert (session.recordings[0] / "gravity.csv").is_file()

        # Frame rate: the frames the page received and drew over all of the above (2 s at
        # least).
        page.wait_for_timeout(max(0.0, 2000 - (page.evaluate("performance.now()") - w0)))
        r1, d1, w1 = page.evaluate(COUNTS)
        seconds = (w1 - w0) / 1000
        assert (r1 - r0) / seconds >= 30 and (d1 - d0) / seconds >= 30, (r1 - r0, d1 - d0,
                                                                        seconds)
        assert not errors

        # A closed browser: one line, and the simulation runs on.
        page.close()
        done = server.driver.frames_done
        assert wait_until(lambda: server.driver.frames_done > done + 15, 3)
        assert wait_until(lambda: "page closed (0 open); the simulation runs on"
                          in capsys.readouterr().err, 2)


def test_https_page_reads_device_orientation(browser, tmp_path):
    cert, key = tmp_path / "cert.pem", tmp_path / "key.pem"
    subprocess.run(["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "1",
                    "-subj", "/CN=localhost", "-keyout", str(key), "-out", str(cert)],
                   check=True, capture_output=True)
    session = LiveSession(Config())
    # Served "beyond" the default loopback address where it can be (a phone on the LAN's
    # route): HTTPS and the token together.
    host = "127.0.0.2" if loopback2_available() else "127.0.0.1"
    server = LiveServer(session, host=host, port=0, cert=str(cert), key=str(key), quiet=True)
    with Background(server) as bg:
        assert bg.url.startswith(f"https://{host}:")
        assert (server.token is not None) == (host == "127.0.0.2")
        context = browser.new_context(ignore_https_errors=True)
        page = context.new_page()
        page.goto(bg.url)
        page.wait_for_function("() => window.live && live.received > 3", timeout=10000)
        assert page.evaluate("window.isSecureContext")
        page.click("#phone")

        def held(beta: float, gamma: float):
            """A phone sends its orientation continuously (about 60 a second): so does this,
            each poll, until the server has it (the page passes one per 30 ms)."""
            page.evaluate("window.dispatchEvent(new DeviceOrientationEvent('deviceorientation', "
                          f"{{alpha: 0, beta: {beta}, gamma: {gamma}}}))")
            page.wait_for_timeout(35)

        # A phone held upright: gravity straight down the screen.
        assert wait_until(lambda: held(90, 0) or session.tilt_source == "phone", 5)
        assert wait_until(lambda: np.allclose(session.tilt, [0.0, -1.0], atol=1e-9), 2)
        # Lying flat with its right edge tipped 30 degrees down: sin 30 = 0.5 g to the right.
        assert wait_until(lambda: held(0, 30) or np.allclose(session.tilt, [0.5, 0.0],
                                                             atol=1e-9), 5)
        context.close()


# --- a hostile web ---------------------------------------------------------------------------

EVIL_PAGE = """<!doctype html><meta charset="utf-8"><title>evil</title>
<script>
window.result = {open: false, closed: null, messages: 0};
const ws = new WebSocket("ws://127.0.0.1:%(port)d/ws");
ws.onopen = () => { result.open = true;
  ws.send(JSON.stringify({cmd: "tilt", gx: 1, gy: 0, source: "keys"}));
  ws.send(JSON.stringify({cmd: "record"})); };
ws.onmessage = () => { result.messages++; };
ws.onclose = (e) => { result.closed = e.code; };
</script>
<iframe id="framed" src="http://127.0.0.1:%(port)d/"></iframe>
"""


class EvilSite:
    """A page of another origin: a second loopback port, serving EVIL_PAGE."""

    def __init__(self, live_port: int):
        body = (EVIL_PAGE % {"port": live_port}).encode()

        class Handler(http.server.BaseHTTPRequestHandler):
            def do_GET(self):
                self.send_response(200)
                self.send_header("Content-Type", "text/html")
                self.end_headers()
                self.wfile.write(body)

            def log_message(self, *args):
                pass

        self.httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/"
        threading.Thread(target=self.httpd.serve_forever, daemon=True).start()

    def close(self):
        self.httpd.shutdown()
        self.httpd.server_close()


def port_of(url: str) -> int:
    return int(re.search(r":(\d+)/", url).group(1))


def test_a_page_of_another_origin_cannot_drive_frame_or_rebind_it(browser, capsys, tmp_path):
    session = LiveSession(Config())
    server = LiveServer(session, port=0, takes_dir=tmp_path)
    with Background(server) as bg:
        port = port_of(bg.url)
        evil = EvilSite(port)
        try:
            page = browser.new_page()
            page.goto(evil.url)
            page.wait_for_function("() => result.closed !== null", timeout=5000)
            result = page.evaluate("result")
            assert result == {"open": False, "closed": 1006, "messages": 0}
            page.wait_for_timeout(800)  # time for the framed page to connect, if it could
            assert server.clients == set()  # framing refused: the live page never ran
            assert session.tilt_source == "config" and session.recording is None
            assert not any(tmp_path.iterdir())
            # DNS rebinding: evil.example resolves to 127.0.0.1 (--host-resolver-rules).
            response = page.goto(f"http://evil.example:{port}/")
            assert response.status == 403
            assert "not one this server was started for" in page.content()
            page.close()
        finally:
            evil.close()
    err = capsys.readouterr().err
    assert re.search(rf"refused GET '/ws' from 127\.0\.0\.1: Origin 'http://127\.0\.0\.1:"
                     rf"{port_of(evil.url)}' is not this page's", err), err
    assert f"Host 'evil.example:{port}' is not one this server was started for" in err
    assert "page connected" not in err


XSS_IMG = '<img src=x onerror="window.__xss=1">'
XSS_SVG = "<svg onload=window.__xss=2>"
XSS_SCRIPT = '"><script>window.__xss=3</script>'
WATCH_CSP = """window.__violations = [];
document.addEventListener('securitypolicyviolation', (e) => __violations.push(e.violatedDirective));
"""


def test_html_in_every_string_the_page_shows_stays_text(browser, tmp_path):
    # The config's name (its file name), the take folder (notices, the recording line) and
    # every string field of every command (echoed in the error lines) carry HTML payloads.
    cfg_path = tmp_path / f"{XSS_IMG}.yaml"
    cfg_path.write_text(open("configs/patch.yaml").read())
    cfg = load_config(cfg_path)
    assert cfg.name == XSS_IMG
    takes = tmp_path / XSS_SVG.replace("/", "")
    session = LiveSession(cfg)
    server = LiveServer(session, port=0, takes_dir=takes, quiet=True)
    with Background(server) as bg:
        page = browser.new_page()
        page.add_init_script(WATCH_CSP)
        errors = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(bg.url)
        page.wait_for_function("() => window.live && live.drawn > 2", timeout=10000)
        sent = []
        for payload in (XSS_IMG, XSS_SVG, XSS_SCRIPT):
            sent += [{"cmd": payload},
                     {"cmd": "tilt", "gx": payload, "gy": 0},
                     {"cmd": "tilt", "gx": 0, "gy": -1, "source": payload},
                     {"cmd": "push", "x": payload, "y": 1, "pull": payload},
                     {"cmd": "set", "key": payload, "value": 1},
                     {"cmd": "set", "key": "leds.mode", "value": payload},
                     {"cmd": "set", "key": "leds.palette", "value": [payload]},
                     {"cmd": "record", payload: payload}]
        for msg in sent:
            page.evaluate("(m) => send(m)", msg)
        page.wait_for_function(f"() => live.errors.length >= {len(sent)}", timeout=5000)
        page.evaluate("() => send({cmd: 'record'})")  # the take folder's name, in two places
        page.wait_for_function("() => live.status && live.status.recording", timeout=3000)
        page.wait_for_timeout(300)
        assert page.evaluate("() => window.__xss") is None
        assert page.evaluate("() => __violations") == []  # no HTML was parsed, so CSP saw nothing
        assert page.evaluate("() => document.querySelectorAll('img, svg, iframe').length") == 0
        assert page.evaluate("() => document.scripts.length") == 1  # live.js alone
        text = page.inner_text("body")
        assert XSS_IMG in text and XSS_SVG in text and XSS_SCRIPT in text  # shown, as text
        assert session.tilt_source == "config"  # the stored-XSS way in is refused
        assert not errors
        page.close()


@pytest.mark.skipif(not loopback2_available(), reason="127.0.0.2 cannot be bound here")
def test_the_page_needs_the_token_beyond_the_default_loopback_address(browser):
    session = LiveSession(Config())
    server = LiveServer(session, host="127.0.0.2", port=0, quiet=True)
    with Background(server) as bg:
        page = browser.new_page()
        bare = bg.url.split("?")[0]
        assert page.goto(bare).status == 403
        assert page.goto(bare + "static/live.js").status == 403
        assert page.goto(bare + "?token=wrong").status == 403
        response = page.goto(bg.url)  # the printed URL: ?token=...
        assert response.status == 200
        page.wait_for_function("() => window.live && live.drawn > 3", timeout=10000)
        assert page.evaluate("() => document.getElementById('snapshot').href").endswith(
            f"/snapshot.png?token={server.token}")
        page.keyboard.press("ArrowLeft")
        assert wait_until(lambda: session.tilt_source == "keys", 2)
        page.close()


def test_a_flood_from_one_client_leaves_another_page_at_55_fps(browser, tmp_path):
    """The server in a process of its own (live_process.py); this process floods it over three
    connections at once (40 records, 3000 pushes each, as fast as they go, then tilts, tunes and
    deep messages), reconnecting whenever it is closed, for 4 s; the page watches. A timing
    test on a shared 2-core box: a window in which the machine itself stalls the page is tried
    again, up to three windows, after the flooder's 5 s ban; a server that lets the flood
    through fails every window."""
    with LiveProcess(tmp_path) as live:
        page = browser.new_page()
        page.goto(live.url)
        page.wait_for_function("() => window.live && live.drawn > 10", timeout=20000)
        loop = Loop()

        def page_rate(seconds: float) -> float:
            r0, w0 = page.evaluate("[live.received, performance.now()]")
            page.wait_for_timeout(int(seconds * 1000))
            r1, w1 = page.evaluate("[live.received, performance.now()]")
            return (r1 - r0) / ((w1 - w0) / 1000)

        async def flooder(end, counts):
            # The flooding client gets the lowest CPU priority (this thread only, on Linux): a
            # real flood comes over the network from another machine, and on a 2-core test box
            # a client spinning at the server's priority would measure the scheduler splitting
            # the cores, not how the server shares its frames.
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), 19)
            burst = ([json.dumps({"cmd": "record"})] * 40
                     + [json.dumps({"cmd": "push", "x": 4, "y": 2})] * 3000
                     + [json.dumps({"cmd": "tilt", "gx": 1e308, "gy": 1})] * 500
                     + [json.dumps({"cmd": "set", "key": "sim.xsph", "value": 0.01})] * 500
                     + ["[" * 4000] * 100)
            async with aiohttp.ClientSession() as cs:
                while time.monotonic() < end:
                    try:
                        async with cs.ws_connect(live.ws_url) as ws:
                            counts["connected"] += 1
                            for text in burst:
                                if time.monotonic() > end or ws.closed:
                                    break
                                await ws.send_str(text)
                                counts["sent"] += 1
                            await ws.receive(timeout=max(0.05, end - time.monotonic()))
                    except aiohttp.WSServerHandshakeError as err:
                        counts["refused"] += 1  # a flooder is kept out for a while
                        assert err.status == 429
                        await asyncio.sleep(0.01)
                    except (aiohttp.ClientError, ConnectionError, asyncio.TimeoutError):
                        pass

        windows = []
        for attempt in range(3):
            if attempt:
                time.sleep(5.5)  # the last window's flooders are kept out for 5 s
            # The page's rate before the flood, on this machine now (a loaded CI box may not
            # give 60 without any flood: the floor is then that rate, less 2).
            baseline = page_rate(2.0)
            counts = {"sent": 0, "connected": 0, "refused": 0}
            cpu0, t_cpu0 = cpu_seconds(live.proc.pid), time.monotonic()
            r0, w0 = page.evaluate("[live.received, performance.now()]")
            end = time.monotonic() + 4.0
            futures = [loop.start(flooder(end, counts)) for _ in range(3)]
            for f in futures:
                f.result(30)
            r1, w1 = page.evaluate("[live.received, performance.now()]")
            cores = (cpu_seconds(live.proc.pid) - cpu0) / (time.monotonic() - t_cpu0)
            fps = (r1 - r0) / ((w1 - w0) / 1000)
            print(f"flood: {counts['sent']} messages over {counts['connected']} connections in "
                  f"4 s ({counts['refused']} more refused); the page received {fps:.1f} frames "
                  f"a second ({baseline:.1f} before it); server {cores:.2f} cores")
            # A flood: at least 5 x what a connection's budget lets through in those 4 s
            # (100 messages a second; the flooders usually send 12,000).
            assert counts["sent"] > 2000
            windows.append((fps, baseline))
            if fps >= min(55.0, baseline - 2.0):
                break
        loop.close()
        takes = list((tmp_path / "runs" / "live").glob("*")) if (tmp_path / "runs").exists() \
            else []
        assert fps >= min(55.0, baseline - 2.0), windows
        assert 1 <= len(takes) <= 5 * len(windows)  # record: at most once a second
        assert live.proc.poll() is None
        page.close()
    err = "".join(live.lines)
    assert "it flooded" in err and "Traceback" not in err
