"""Live mode in a real browser: headless Chromium (Debian's `chromium`, driven by Playwright
through `executable_path`; .ci/run installs it) loads the page from a server on 127.0.0.1."""

import os
import shutil
import subprocess
import time

import numpy as np
import pytest
from playwright import sync_api

from taichi_pbf.config import Config
from taichi_pbf.live.server import Background, LiveServer
from taichi_pbf.live.session import LiveSession

CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu"]


def chromium_path() -> str:
    path = os.environ.get("CHROMIUM") or shutil.which("chromium") or shutil.which(
        "chromium-browser")
    if not path:
        # CI installs it (.ci/run) and must not pass without these tests; elsewhere they skip.
        why = "no chromium on PATH: apt-get install -y chromium (or set CHROMIUM)"
        if os.environ.get("CI"):
            pytest.fail(why)
        pytest.skip(why)
    return path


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
    server = LiveServer(session, port=0, cert=str(cert), key=str(key), quiet=True)
    with Background(server) as bg:
        assert bg.url.startswith("https://127.0.0.1:")
        context = browser.new_context(ignore_https_errors=True)
        page = context.new_page()
        page.goto(bg.url)
        page.wait_for_function("() => window.live && live.received > 3", timeout=10000)
        assert page.evaluate("window.isSecureContext")
        page.click("#phone")
        # A phone held upright: gravity straight down the screen.
        page.evaluate("window.dispatchEvent(new DeviceOrientationEvent('deviceorientation', "
                      "{alpha: 0, beta: 90, gamma: 0}))")
        assert wait_until(lambda: session.tilt_source == "phone", 2)
        assert np.allclose(session.tilt, [0.0, -1.0], atol=1e-9)
        page.wait_for_timeout(50)  # the page sends at most one orientation per 30 ms
        # Lying flat with its right edge tipped 30 degrees down: sin 30 = 0.5 g to the right.
        page.evaluate("window.dispatchEvent(new DeviceOrientationEvent('deviceorientation', "
                      "{alpha: 0, beta: 0, gamma: 30}))")
        assert wait_until(lambda: np.allclose(session.tilt, [0.5, 0.0], atol=1e-9), 2)
        context.close()
