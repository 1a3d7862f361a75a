"""`taichi-pbf web`: the page's WebAssembly against the host build of the same C (600 frames
under a scripted tilt, byte for byte) and against the Taichi run (the firmware golden test's
tolerances), the build's reproducibility, and the page in headless Chromium (Debian's
`chromium` through Playwright's `executable_path`): no request from file://, the
Content-Security-Policy, the frame rate under 4x CPU throttling, and every input path."""

from __future__ import annotations

import base64
import hashlib
import re
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from chromium import chromium_path

from taichi_pbf.config import load_config

ROOT = Path(__file__).resolve().parent.parent
PATCH = ROOT / "configs" / "patch.yaml"
FRAMES = 600
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu"]

wasmtime = pytest.importorskip("wasmtime")  # a test dependency: the pip line is in docs/web.md


@pytest.fixture(scope="session")
def built(tmp_path_factory):
    """The patch's C tree, its WebAssembly module (built once), the host build, the page."""
    from taichi_pbf.web.build import compile_wasm, host_build, write_tree
    from taichi_pbf.web.page import page_html

    cfg = load_config(PATCH)
    tree = tmp_path_factory.mktemp("web-tree")
    write_tree(cfg, tree)
    t = time.perf_counter()
    wasm = compile_wasm(tree)
    print(f"wasm build {time.perf_counter() - t:.1f} s, {len(wasm)} bytes")
    host = host_build(tree)
    page = tmp_path_factory.mktemp("web-page") / "index.html"
    page.write_text(page_html(cfg, wasm, "patch"))
    return {"cfg": cfg, "tree": tree, "wasm": wasm, "host": host, "page": page}


class Module:
    """The page's module in wasmtime."""

    def __init__(self, wasm: bytes):
        engine = wasmtime.Engine()
        self.store = wasmtime.Store(engine)
        self.module = wasmtime.Module(engine, wasm)
        self.x = wasmtime.Instance(self.store, self.module, []).exports(self.store)
        self.n = self.call("web_n")
        self.count = self.call("web_led_count")

    def call(self, name, *args):
        return self.x[name](self.store, *args)

    def read(self, ptr: int, size: int) -> bytes:
        return bytes(self.x["memory"].read(self.store, ptr, ptr + size))

    def wire(self) -> np.ndarray:
        return np.frombuffer(self.read(self.call("web_wire"), 3 * self.count), np.uint8)

    def positions(self) -> np.ndarray:
        return np.frombuffer(self.read(self.call("web_positions"), 8 * self.n),
                             np.float32).reshape(self.n, 2)


def tilt_script(frames: int) -> list:
    """A scripted hand: readings in g (float32) that tilt left and right, turn the patch over,
    shake it (up to 3.5 g), with frames that have no reading (the firmware keeps the last)."""
    k = np.arange(frames)
    ax = 0.9 * np.sin(k / 40.0) + np.where((k // 150) % 2 == 1, 2.5 * np.sin(k * 1.7), 0.0)
    ay = -np.cos(k / 55.0)
    ax, ay = ax.astype(np.float32), ay.astype(np.float32)
    return [None if i % 7 == 0 else (float(ax[i]), float(ay[i])) for i in range(frames)]


def host_frames(host: Path, script: list) -> tuple[np.ndarray, np.ndarray]:
    lines = "".join("n\n" if a is None else f"{a[0].hex()} {a[1].hex()}\n" for a in script)
    out = subprocess.run([str(host), "positions"], input=lines.encode(), capture_output=True,
                         check=True, timeout=60).stdout
    return np.frombuffer(out, np.uint8).reshape(len(script), -1)


def wasm_frames(m: Module, script: list) -> np.ndarray:
    m.call("web_init")
    rows = []
    for a in script:
        if a is not None:
            m.call("web_set_accel", *a)
        m.call("web_frame")
        rows.append(np.concatenate([m.wire(), m.positions().view(np.uint8).reshape(-1)]))
    return np.stack(rows)


def test_module_imports_nothing_and_builds_the_same_bytes_twice(built, tmp_path):
    """The module asks the page for nothing (an import would be a host function the page
    would have to provide) and a second build, in another folder with empty caches, gives the
    same bytes; so does the command's page."""
    from taichi_pbf.web.build import EXPORTS, compile_wasm, write_tree

    m = Module(built["wasm"])
    assert list(m.module.imports) == []
    assert set(EXPORTS) <= {e.name for e in m.module.exports}
    write_tree(built["cfg"], tmp_path)
    assert compile_wasm(tmp_path) == built["wasm"]
    # The command writes that module into its page.
    from taichi_pbf.cli import main

    out = tmp_path / "site"
    assert main(["web", str(PATCH), "--out", str(out)]) == 0
    text = (out / "index.html").read_text()
    assert len(text.encode()) <= 150 * 1024
    wasm = base64.b64decode(re.search(r'"wasm":"([A-Za-z0-9+/=]+)"', text).group(1))
    assert wasm == built["wasm"]


def test_wasm_matches_the_host_build_for_600_frames(built):
    """The same C under the same scripted tilt: every frame's wire bytes and positions are the
    same bits from wasmtime as from the host cc."""
    script = tilt_script(FRAMES)
    host = host_frames(built["host"], script)
    web = wasm_frames(Module(built["wasm"]), script)
    wire_bytes = 3 * Module(built["wasm"]).count
    assert host.shape == web.shape
    differing = np.nonzero((host != web).any(axis=1))[0]
    assert differing.size == 0, f"frames differ from frame {differing[:1]}"
    # Not a still picture: the tilt moves the fluid and the LEDs.
    assert len({bytes(r[:wire_bytes]) for r in web}) > FRAMES // 2


def test_wasm_agrees_with_the_taichi_run(built):
    """The module against Taichi, by the firmware's own yardsticks: the golden run (gentle
    start, pulled down and to the left) within the golden tolerance at every check with the golden
    frames' bytes exact; and the first frames of `taichi-pbf run`'s own scene under the config's
    constant down (what the board shows before its first IMU reading) within the board test's
    tolerances."""
    from taichi_pbf.firmware import golden as G
    from taichi_pbf.run import led_stage

    cfg = built["cfg"]
    m = Module(built["wasm"])
    gv = G.golden_vectors(cfg)
    m.x["memory"].write(m.store, np.asarray(gv["start"], np.float32).tobytes(),
                        m.call("web_start_xy"))
    m.call("web_init_at")
    check, frame = 0, 0
    for s in range(len(gv["gravity"]) + 1):
        if s > 0:
            m.call("web_step", *(float(v) for v in gv["gravity"][s - 1]))
        if s in gv["check_steps"]:
            err = np.abs(m.positions() - gv["positions"][check]).max()
            assert err <= gv["tolerance"][check], (s, err)
            check += 1
        if s in gv["frame_steps"]:
            m.call("web_led_now")
            assert np.array_equal(m.wire(), gv["wire"][frame]), s
            frame += 1
    assert check == len(gv["check_steps"]) and frame == len(gv["frame_steps"]) > 3

    be = G.board_expect_vectors(cfg)
    own = led_stage(cfg)  # the Python LED stage fed the module's own positions
    m.call("web_init")
    compared = 0
    for f, s in enumerate(be["frame_steps"]):
        m.call("web_frame")
        assert m.call("web_steps") == s
        xy, wire = m.positions(), m.wire()
        err = float(np.abs(xy - be["positions"][f]).max())
        if f == 0:
            assert err == 0.0
        if s <= be["pos_check"][0]:
            assert err <= be["pos_check"][1], (f, err)
        own_wire = own.frame(xy.copy()).wire
        if err <= G.BE_COMPARE_TOL:
            compared += 1
            # Bytes differ only where the positions' own difference explains it: the Python
            # stage on the module's positions gives the module's bytes there.
            bad = (wire != be["wire"][f]) & (wire != own_wire)
            assert not bad.any(), (f, np.nonzero(bad))
    assert compared >= 2


# --- the page in Chromium --------------------------------------------------------------------

@pytest.fixture(scope="module")
def browser():
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=chromium_path(), args=CHROMIUM_ARGS,
                               headless=True)
        yield b
        b.close()


# Set before the page's own script runs: a record of what the page's policy refused, and the
# motion API as each kind of browser offers it, chosen by the page's query string (one tab
# serves every case: a fresh tab costs seconds on a loaded machine, a navigation less).
INIT = """
window.__csp = [];
document.addEventListener('securitypolicyviolation',
                          e => window.__csp.push(e.violatedDirective + ' ' + e.blockedURI));
if (location.search === '?no-api') delete window.DeviceMotionEvent;
if (location.search === '?silent') delete DeviceMotionEvent.requestPermission;
if (location.search === '?asks') {
  // A browser that asks first (iOS Safari): the answer to each tap is window.__answer.
  window.__answer = 'denied';
  DeviceMotionEvent.requestPermission = () => window.__answer === 'throw'
    ? Promise.reject(new DOMException('not from a tap', 'NotAllowedError'))
    : Promise.resolve(window.__answer);
}
"""
READING = ("([x, y]) => { const e = new DeviceMotionEvent('devicemotion', "
           "{accelerationIncludingGravity: {x: x * 9.80665, y: y * 9.80665, z: 0}}); "
           "window.dispatchEvent(e); }")


class Tab:
    def __init__(self, browser):
        self.context = browser.new_context()
        self.page = self.context.new_page()
        self.cdp = self.context.new_cdp_session(self.page)
        self.requests, self.errors = [], []
        self.page.on("request", lambda r: self.requests.append(r.url))
        self.page.on("pageerror", lambda e: self.errors.append(str(e)))
        self.page.add_init_script(INIT)

    def open(self, url: str, ready: bool = True):
        self.requests.clear()
        self.errors.clear()
        self.page.goto(url)
        if ready:
            self.wait("window.pbfPage && window.pbfPage.ready", 15000)

    def js(self, expr, arg=None):
        return self.page.evaluate(expr, arg)

    def wait(self, expr, timeout=5000):
        """Poll `expr` from here: Playwright's wait_for_function compiles its predicate with
        eval inside the page, which the page's policy refuses (as it should)."""
        end = time.monotonic() + timeout / 1000.0
        while not self.js(f"!!({expr})"):
            if time.monotonic() > end:
                raise AssertionError(f"not within {timeout} ms: {expr}")
            time.sleep(0.05)

    def status(self) -> str:
        return self.js("document.getElementById('input').textContent")


@pytest.fixture(scope="module")
def tab(browser):
    t = Tab(browser)
    yield t
    t.context.close()


def policy(text: str) -> dict:
    meta = re.search(r'<meta http-equiv="Content-Security-Policy" content="([^"]+)">', text)
    out = {}
    for part in meta.group(1).replace("&#x27;", "'").split(";"):
        name, *values = part.split()
        out[name] = values
    return out


def inline(text: str, tag: str) -> str:
    return re.search(rf"<{tag}>(.*?)</{tag}>", text, re.S).group(1)


def sha(text: str) -> str:
    return "'sha256-" + base64.b64encode(hashlib.sha256(text.encode()).digest()).decode() + "'"


def test_page_from_file_fetches_nothing_keeps_a_strict_policy_and_gives_the_host_bytes(
        built, tab, tmp_path):
    """From file:// the page fetches nothing (the only request is the page itself); its policy
    allows exactly its own script and style by hash and WebAssembly, and the browser enforces
    it: a changed script does not run, and without 'wasm-unsafe-eval' the module cannot
    start. The module as the page runs it, under the scripted tilt, gives every frame's wire
    bytes as the host build does."""
    text = built["page"].read_text()
    assert len(text.encode()) <= 150 * 1024
    csp = policy(text)
    assert csp["default-src"] == ["'none'"]
    assert csp["script-src"] == [sha(inline(text, "script")), "'wasm-unsafe-eval'"]
    assert csp["style-src"] == [sha(inline(text, "style"))]
    assert "'unsafe-inline'" not in text and "'unsafe-eval'" not in text
    url = built["page"].as_uri()
    tab.open(url)
    tab.wait("pbfPage.frames > 10")
    assert tab.requests == [url] and tab.errors == [] and tab.js("window.__csp") == []
    script = tilt_script(600)
    frames = tab.js("s => pbfPage.replay(s)", script)
    host = host_frames(built["host"], script)[:, :3 * Module(built["wasm"]).count]
    web = np.array([np.frombuffer(bytes.fromhex(h), np.uint8) for h in frames])
    assert web.shape == host.shape and np.array_equal(web, host)
    assert tab.requests == [url]

    tampered = tmp_path / "tampered.html"
    tampered.write_text(text.replace("<script>", "<script>/* injected */", 1))
    tab.open(tampered.as_uri(), ready=False)
    tab.wait("window.__csp.length > 0")
    assert tab.js("typeof window.pbfPage") == "undefined"
    assert "script-src" in tab.js("window.__csp")[0]

    no_wasm = tmp_path / "no-wasm.html"
    no_wasm.write_text(text.replace(" &#x27;wasm-unsafe-eval&#x27;", "", 1))
    assert "wasm-unsafe-eval" not in no_wasm.read_text()
    tab.open(no_wasm.as_uri(), ready=False)
    tab.wait("window.pbfPage && window.pbfPage.error !== ''")
    assert "WebAssembly" in tab.status()


def rate(tab: Tab, expr: str, seconds: float) -> float:
    a, t0 = tab.js(f"[{expr}, performance.now()]")
    time.sleep(seconds)
    b, t1 = tab.js(f"[{expr}, performance.now()]")
    return (b - a) / ((t1 - t0) / 1000.0)


def test_page_holds_55_fps_under_4x_cpu_throttling(built, tab, tmp_path):
    """With the renderer's main thread slowed 4x (DevTools' CPU throttling), the page draws
    and simulates at least 55 frames a second. Measured beside an empty page that only counts
    its animation frames, in the same tab under the same throttling: where even that page
    cannot hold 58 (a machine whose cores other work takes), the frame rate says nothing
    about the page, and the check is on what the page costs instead: the main thread's CPU
    time a frame (CDP's ThreadTime, which under throttling counts the throttled time too)
    must leave room for 55 frames a second on a thread of its own."""
    empty = tmp_path / "empty.html"
    empty.write_text("<!doctype html><script>window.n = 0; (function f() { window.n++; "
                     "requestAnimationFrame(f); })();</script>")
    cdp = tab.cdp
    cdp.send("Performance.enable")
    cdp.send("Emulation.setCPUThrottlingRate", {"rate": 4})

    def sample():
        metrics = {m["name"]: m["value"] for m in cdp.send("Performance.getMetrics")["metrics"]}
        return tab.js("[pbfPage.raf, pbfPage.frames, performance.now()]") + [
            metrics["ThreadTime"]]

    results = []
    try:
        for _attempt in range(3):
            tab.open(empty.as_uri(), ready=False)
            time.sleep(0.3)
            baseline = rate(tab, "window.n", 2.0)
            tab.open(built["page"].as_uri())
            time.sleep(0.5)
            a = sample()
            time.sleep(3.0)
            b = sample()
            seconds = (b[2] - a[2]) / 1000.0
            drawn, simulated = (b[0] - a[0]) / seconds, (b[1] - a[1]) / seconds
            cpu_ms = 1000.0 * (b[3] - a[3]) / max(1, b[0] - a[0])
            print(f"4x throttled: page {drawn:.1f} fps drawn, {simulated:.1f} simulated, main "
                  f"thread {cpu_ms:.1f} ms a frame; empty page {baseline:.1f} fps")
            results.append((round(drawn, 1), round(simulated, 1), round(cpu_ms, 2),
                            round(baseline, 1)))
            if baseline >= 58.0:
                if drawn >= 55.0 and simulated >= 55.0:
                    return
            elif cpu_ms <= 1000.0 / 55.0 and simulated >= min(55.0, drawn - 1.0):
                return
        pytest.fail(f"3 tries (drawn fps, simulated fps, main-thread ms a frame, empty page "
                    f"fps): {results}")
    finally:
        cdp.send("Emulation.setCPUThrottlingRate", {"rate": 1})
        cdp.send("Performance.disable")


@pytest.mark.parametrize("case, says", [
    ("no-api", "no motion sensor: this browser has no DeviceMotion"),
    ("silent", "no motion sensor: no DeviceMotion readings"),
])
def test_without_a_sensor_the_page_falls_back_and_says_why(built, tab, case, says):
    tab.open(built["page"].as_uri() + "?" + case)
    tab.wait(f"document.getElementById('input').textContent.includes({says!r})", 4000)
    assert tab.status() == f"Input: drag, arrow keys, Shake ({says})", case
    assert tab.js("document.getElementById('tilt').hidden") is True


def test_permission_refused_then_granted_tilts_the_fluid(built, tab):
    """A browser that asks first: the page says to tap; a refusal (an answer of 'denied', or a
    rejected request) falls back and says so, the button staying for another try; granted,
    the readings drive the firmware's gravity (1 g along +x: gravity -magnitude in x), and
    the sensor wins over the keys while it reports."""
    tab.open(built["page"].as_uri() + "?asks")
    assert tab.status() == ("Input: drag, arrow keys, Shake (tap \u201cUse the phone's "
                            "tilt\u201d to allow the motion sensor)")
    for answer, says in (("denied", "motion permission refused)"),
                         ("throw", "motion permission refused: not from a tap)")):
        tab.js(f"window.__answer = {answer!r}")
        tab.page.click("#tilt")
        tab.wait(f"document.getElementById('input').textContent.endsWith({says!r})")
        assert tab.status() == f"Input: drag, arrow keys, Shake ({says}"
        assert tab.js("document.getElementById('tilt').hidden") is False
    tab.js("window.__answer = 'granted'")
    tab.page.click("#tilt")
    tab.wait("pbfPage.source === 'waiting for the motion sensor'")
    assert tab.js("document.getElementById('tilt').hidden") is True
    for _ in range(10):
        tab.js(READING, [1.0, 0.0])
        time.sleep(0.02)
    tab.wait("pbfPage.source === 'phone tilt'")
    assert tab.status() == "Input: phone tilt (DeviceMotion)"
    magnitude = float(built["cfg"].gravity.magnitude)
    tab.wait(f"pbfPage.gravity()[0] < {-0.95 * magnitude}")
    gx, gy = tab.js("pbfPage.gravity()")
    assert gx == pytest.approx(-magnitude, rel=0.05) and abs(gy) < 0.05 * magnitude
    tab.page.keyboard.press("ArrowRight")
    assert tab.js("pbfPage.source") == "phone tilt"


def test_insecure_context_keys_drag_and_shake(built, tab):
    """Over plain http on the LAN address the page is no secure context and says so; the
    arrow keys, a drag and the shake button then move gravity as they say."""
    import threading

    from taichi_pbf.web.serve import make_server
    from taichi_pbf.web.tls import lan_address

    ip = lan_address()
    if ip.startswith("127."):
        pytest.skip("no LAN address here for a page that is no secure context")
    server = make_server(built["page"], ip, 0)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        tab.open(f"http://{ip}:{server.server_address[1]}/")
        assert tab.js("window.isSecureContext") is False
        assert "not a secure context" in tab.status()
        magnitude = float(built["cfg"].gravity.magnitude)
        tab.page.keyboard.press("ArrowLeft")
        tab.wait(f"pbfPage.gravity()[0] < {-0.95 * magnitude}")
        assert tab.js("pbfPage.source") == "arrow keys"
        box = tab.page.locator("#fluid").bounding_box()
        cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
        tab.page.mouse.move(cx, cy)
        tab.page.mouse.down()
        tab.page.mouse.move(cx + 40, cy - 40, steps=4)  # up and to the right
        tab.page.mouse.up()
        tab.wait(f"pbfPage.gravity()[0] > {0.6 * magnitude} && "
                 f"pbfPage.gravity()[1] > {0.6 * magnitude}")
        assert tab.js("pbfPage.source") == "drag"
        before = tab.js("pbfPage.gravity()[0]")
        tab.page.click("#shake")
        seen = []
        for _ in range(20):
            seen.append(tab.js("pbfPage.gravity()[0]"))
            time.sleep(0.03)
        assert max(abs(g - before) for g in seen) > magnitude  # a shake of 2.5 g
    finally:
        server.shutdown()
        server.server_close()


# --- serving ---------------------------------------------------------------------------------

def get(url: str, context=None) -> tuple[int, bytes, dict]:
    import urllib.error
    import urllib.request

    try:
        with urllib.request.urlopen(url, timeout=10, context=context) as r:
            return r.status, r.read(), dict(r.headers)
    except urllib.error.HTTPError as err:
        return err.code, b"", dict(err.headers)


def serving(page: Path, **kw):
    """serve() in a thread; (server, what it printed)."""
    import io
    import queue
    import threading

    from taichi_pbf.web.serve import serve

    started, out = queue.Queue(), io.StringIO()
    threading.Thread(target=serve, args=(page,), kwargs=dict(kw, out=out, ready=started.put),
                     daemon=True).start()
    return started.get(timeout=60), out


def test_serve_on_localhost_gives_the_page_and_nothing_else(built):
    server, out = serving(built["page"], lan=False, port=0)
    try:
        port = server.server_address[1]
        assert server.server_address[0] == "127.0.0.1"
        assert f"http://127.0.0.1:{port}/" in out.getvalue()
        code, body, headers = get(f"http://127.0.0.1:{port}/")
        assert code == 200 and body == built["page"].read_bytes()
        assert headers["Content-Security-Policy"] == "frame-ancestors 'none'"
        assert get(f"http://127.0.0.1:{port}/index.html")[1] == body
        for path in ("/.tls/key.pem", "/../index.html", "/x"):
            assert get(f"http://127.0.0.1:{port}{path}")[0] == 404
    finally:
        server.shutdown()
        server.server_close()


def test_serve_lan_is_https_with_its_certificate_a_warning_and_a_qr_code(built, tmp_path):
    """--lan: HTTPS on every interface with a self-signed certificate for the LAN address
    (made once, its key private), a warning that the LAN can reach it and a QR code of the
    address."""
    import ssl

    pytest.importorskip("segno")
    from taichi_pbf.web.serve import qr_text
    from taichi_pbf.web.tls import lan_address

    page = tmp_path / "index.html"
    shutil.copyfile(built["page"], page)
    server, out = serving(page, lan=True, port=0)
    try:
        port, ip = server.server_address[1], lan_address()
        assert server.server_address[0] == "0.0.0.0"
        text = out.getvalue()
        url = f"https://{ip}:{port}/"
        assert text.startswith("WARNING: the page is served on every interface: anyone on "
                               f"this network can open it at {url}")
        qr = qr_text(url)
        assert qr and qr in text and len(qr.splitlines()) >= 12
        cert, key = tmp_path / ".tls" / "cert.pem", tmp_path / ".tls" / "key.pem"
        assert key.stat().st_mode & 0o077 == 0
        ctx = ssl.create_default_context(cafile=str(cert))  # trusts only this certificate
        for host in (ip, "127.0.0.1"):
            code, body, _ = get(f"https://{host}:{port}/", ctx)
            assert code == 200 and body == page.read_bytes()
        with pytest.raises(Exception, match="CERTIFICATE_VERIFY_FAILED"):
            get(f"https://127.0.0.1:{port}/", ssl.create_default_context())
    finally:
        server.shutdown()
        server.server_close()
    made = cert.stat().st_mtime_ns
    from taichi_pbf.web.tls import certificate

    assert certificate(tmp_path / ".tls", ip) == (cert, key)
    assert cert.stat().st_mtime_ns == made  # the same address: the same certificate


@pytest.mark.parametrize("argv, says", [
    (["--set", "leds.palette=speed"], "leds.palette: 'speed' is not supported by the C LED stage"),
    (["--lan"], "--lan: only with --serve"),
    (["--serve", "--port", "70000"], "--port: 70000 is not in 0..65535"),
])
def test_bad_input_is_one_line(argv, says, tmp_path, capsys):
    from taichi_pbf.cli import main

    assert main(["web", str(PATCH), "--out", str(tmp_path / "site"), *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and says in err
    assert not (tmp_path / "site" / "index.html").exists()
