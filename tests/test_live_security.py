"""Live mode against a hostile client, without a browser: wrong Host, foreign Origin, the token
beyond the default loopback address, every message type fuzzed against a running server, bad
values in every field, the fair-sharing limits, takes that survive SIGKILL. Every socket is on a
loopback address (127.0.0.1, or 127.0.0.2 for a server "beyond" the default one)."""

import http.client
import json
import math
import re
import signal
import subprocess
import sys
import time

import aiohttp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from live_process import LiveProcess, Loop, Watcher, loopback2_available

from taichi_pbf import cli
from taichi_pbf.config import Config, load_config
from taichi_pbf.errors import SimulationError
from taichi_pbf.gravity import read_recorded
from taichi_pbf.live import session as live_session
from taichi_pbf.live import take as live_take
from taichi_pbf.live.access import (
    allowed_hosts,
    beyond_loopback,
    host_name,
    interface_addresses,
    needs_token,
)
from taichi_pbf.live.commands import COMMANDS, MAX_MESSAGE_BYTES
from taichi_pbf.live.limits import Budget
from taichi_pbf.live.server import Background, LiveServer
from taichi_pbf.live.session import MAX_TILT_G, LiveSession, clamp_tilt
from taichi_pbf.live.tunables import TUNABLES, param, tunable_specs

XSS = '<img src=x onerror="window.__xss=1">'
HOSTILE_NUMBERS = [1e308, -1e308, float("nan"), float("inf"), 10**400, -(10**30), True, None,
                   "1e999", [1, 2], {"a": 1}, XSS]


def port_of(url: str) -> int:
    return int(re.search(r":(\d+)/", url).group(1))


def get(host: str, port: int, path: str, headers: dict | None = None):
    conn = http.client.HTTPConnection(host, port, timeout=5)
    try:
        conn.request("GET", path, headers=headers or {})
        r = conn.getresponse()
        return r.status, {k.lower(): v for k, v in r.getheaders()}, r.read()
    finally:
        conn.close()


def upgrade(host: str, port: int, path: str = "/ws", headers: dict | None = None) -> int:
    """The status of a WebSocket upgrade request (101 accepted)."""
    h = {"Upgrade": "websocket", "Connection": "Upgrade", "Sec-WebSocket-Version": "13",
         "Sec-WebSocket-Key": "dGhlIHNhbXBsZSBub25jZQ=="} | (headers or {})
    status, _, _ = get(host, port, path, h)
    return status


# --- who may connect ---------------------------------------------------------------------------


def test_a_wrong_host_is_refused_and_every_response_has_the_headers(capsys, tmp_path):
    server = LiveServer(LiveSession(Config()), port=0, takes_dir=tmp_path)
    with Background(server) as bg:
        port = port_of(bg.url)
        for path in ("/", "/static/live.js", "/snapshot.png"):
            status, headers, body = get("127.0.0.1", port, path, {"Host": "evil.example"})
            assert status == 403 and b"not one this server was started for" in body
        # DNS rebinding asks with the attacker's name: refused for the WebSocket too.
        assert upgrade("127.0.0.1", port, headers={"Host": f"evil.example:{port}"}) == 403
        assert upgrade("127.0.0.1", port, headers={"Host": f"127.0.0.1:{port}"}) == 101
        for host in (f"localhost:{port}", f"127.0.0.1:{port}", "LOCALHOST"):
            assert get("127.0.0.1", port, "/", {"Host": host})[0] == 200
        status, headers, _ = get("127.0.0.1", port, "/")
        csp = headers["content-security-policy"]
        assert "script-src 'self'" in csp and "unsafe-inline" not in csp
        assert "frame-ancestors 'none'" in csp and headers["x-content-type-options"] == "nosniff"
        assert headers["referrer-policy"] == "no-referrer"
        assert get("127.0.0.1", port, "/static/live.js")[1]["x-content-type-options"] == "nosniff"
        # A page of another origin (another loopback port) is no page of this server's.
        assert upgrade("127.0.0.1", port, headers={"Origin": f"http://127.0.0.1:{port + 1}"}) \
            == 403
        assert upgrade("127.0.0.1", port, headers={"Origin": "null"}) == 403
        assert upgrade("127.0.0.1", port, headers={"Origin": f"http://127.0.0.1:{port}"}) == 101
    err = capsys.readouterr().err
    lines = [x for x in err.splitlines() if "refused" in x]
    assert any("Host 'evil.example' is not one this server was started for" in x for x in lines)
    assert any(f"Origin 'http://127.0.0.1:{port + 1}' is not this page's" in x for x in lines)
    assert all(x.startswith("taichi-pbf live: refused GET") for x in lines)
    assert "Traceback" not in err


def test_host_names_and_where_a_token_is_needed():
    assert host_name("127.0.0.1:8000") == "127.0.0.1" and host_name("[::1]:80") == "::1"
    assert host_name("Example.COM.") == "example.com"
    for bad in (None, "", "a b", "x:y", "[::1", "h" * 400, "a\r\nb"):
        assert host_name(bad) is None
    assert not needs_token("127.0.0.1") and not needs_token("::1")
    assert needs_token("127.0.0.2") and needs_token("0.0.0.0") and needs_token("")
    assert not beyond_loopback("127.0.0.2") and not beyond_loopback("localhost")
    assert beyond_loopback("0.0.0.0") and beyond_loopback("192.168.1.20")
    # Bound to every interface, a phone uses this computer's LAN address: it is allowed.
    everywhere = allowed_hosts("0.0.0.0")
    assert interface_addresses() <= everywhere and "127.0.0.1" in everywhere
    assert allowed_hosts("127.0.0.2") == {"127.0.0.1", "localhost", "::1", "127.0.0.2"}


@pytest.mark.skipif(not loopback2_available(), reason="127.0.0.2 cannot be bound here")
def test_the_token_is_required_beyond_the_default_loopback_address(tmp_path):
    server = LiveServer(LiveSession(Config()), host="127.0.0.2", port=0, takes_dir=tmp_path,
                        quiet=True)
    with Background(server) as bg:
        token = server.token
        assert token and len(token) >= 24 and bg.url.endswith(f"/?token={token}")
        port = port_of(bg.url)
        host = {"Host": f"127.0.0.2:{port}"}
        for path in ("/", "/static/live.js", "/snapshot.png", "/?token=", f"/?token={token}x",
                     f"/?token={token[:-1]}A" if token[-1] != "A" else f"/?token={token[:-1]}B"):
            assert get("127.0.0.2", port, path, host)[0] == 403, path
        assert upgrade("127.0.0.2", port, headers=host) == 403
        status, headers, _ = get("127.0.0.2", port, f"/?token={token}", host)
        assert status == 200
        cookie = headers["set-cookie"]
        assert f"taichi-pbf-live-{port}={token}" in cookie and "HttpOnly" in cookie
        assert "SameSite=Strict" in cookie
        # The page's later requests carry the cookie; scripts may say Authorization: token.
        jar = {"Cookie": f"taichi-pbf-live-{port}={token}"}
        assert get("127.0.0.2", port, "/static/live.js", host | jar)[0] == 200
        assert get("127.0.0.2", port, "/static/live.js",
                   host | {"Authorization": f"token {token}"})[0] == 200
        assert upgrade("127.0.0.2", port, f"/ws?token={token}", headers=host) == 101
        origin = {"Origin": f"http://127.0.0.2:{port}"}
        assert upgrade("127.0.0.2", port, f"/ws?token={token}", headers=host | origin) == 101
        assert upgrade("127.0.0.2", port, f"/ws?token={token}",
                       headers=host | {"Origin": f"http://127.0.0.1:{port}"}) == 403
    assert server.refused >= 8


def test_http_requests_have_a_budget_per_address_and_a_bounded_table():
    from taichi_pbf.live.limits import Requests

    now = [0.0]
    r = Requests(rate=10.0, burst=20.0, max_addresses=100, clock=lambda: now[0])
    assert all(r.admit("10.0.0.1") is None for _ in range(20))  # the burst
    wait = r.admit("10.0.0.1")
    assert wait is not None and 0 < wait <= 0.1 + 1e-9 and Requests.retry_after(wait) == "1"
    assert r.admit("10.0.0.2") is None  # another address has a budget of its own
    now[0] += 0.5  # 5 more at 10 a second
    assert [r.admit("10.0.0.1") is None for _ in range(6)] == [True] * 5 + [False]
    assert r.refused == 2
    # A sender cycling through addresses: the table stays at its bound, and the addresses
    # forgotten are the ones seen longest ago, not one just refused.
    r.admit("10.0.0.1")
    for i in range(5000):
        r.admit(f"fd00::{i:x}")
        if i % 50 == 0:
            assert r.admit("10.0.0.1") is not None  # still out of budget: still remembered
        assert len(r) <= 100
    assert len(r) == 100 and "10.0.0.2" not in r._budgets


def test_a_running_server_answers_429_beyond_the_budget_and_warns_off_loopback(tmp_path,
                                                                              capsys):
    from taichi_pbf.live.limits import Requests
    from taichi_pbf.live.server import network_warnings

    server = LiveServer(LiveSession(Config()), port=0, takes_dir=tmp_path)
    server.requests = Requests(rate=2.0, burst=10.0)  # small, so a test reaches it quickly
    with Background(server) as bg:
        port = port_of(bg.url)
        codes = [get("127.0.0.1", port, "/static/live.js")[0] for _ in range(25)]
        status, headers, body = get("127.0.0.1", port, "/")
        if loopback2_available():  # another address is not held back by the first one's use
            conn = http.client.HTTPConnection("127.0.0.1", port, timeout=5,
                                              source_address=("127.0.0.2", 0))
            conn.request("GET", "/static/live.js")
            assert conn.getresponse().status == 200
            conn.close()
    assert codes[:10] == [200] * 10 and codes.count(429) >= 14, codes
    assert status == 429 and int(headers["retry-after"]) >= 1 and b"429 Too Many" in body
    assert "content-security-policy" in headers  # a refusal carries the headers too
    err = capsys.readouterr().err
    lines = [x for x in err.splitlines() if "requests a second" in x]
    assert len(lines) == 1, err
    assert "refused GET '/static/live.js' from 127.0.0.1: more than 2 requests a second" in \
        lines[0]
    assert "Traceback" not in err
    # Bound beyond loopback, one warning at start (and one for a UDP IMU port beyond it).
    for host in ("127.0.0.1", "127.0.0.2", "::1", "localhost"):
        assert network_warnings(host) == []
    for host in ("0.0.0.0", "192.168.1.20", ""):
        (line,) = network_warnings(host)
        assert line.startswith("warning: open to the network") and "requests a second" in line
    assert len(network_warnings("127.0.0.1", "udp:0.0.0.0:9000")) == 1
    assert network_warnings("127.0.0.1", "udp:9000") == []
    assert len(network_warnings("0.0.0.0", "udp:0.0.0.0:9000")) == 2


# --- every inbound value -----------------------------------------------------------------------


def test_the_tilt_clamp_holds_for_any_input():
    LiveSession(Config())  # Taichi is started: hypot overflows to nan, denormals flush
    for gx, gy in ((1e308, 1e308), (-1e308, 5.0), (10**400, -(10**400)), (2**1023, 0),
                   (1e6, 1e-310), (5e-324, 5e-324), (3.0, 4.0), (0, 0)):
        x, y = clamp_tilt(gx, gy)
        assert math.isfinite(x) and math.isfinite(y)
        assert x * x + y * y <= MAX_TILT_G**2 * (1 + 1e-12)
    assert clamp_tilt(1e308, 1e308) == pytest.approx((2**0.5 * 2, 2**0.5 * 2))
    assert clamp_tilt(5e-324, 1.0) == (0.0, 1.0)
    for bad in ((float("nan"), 0), (0, float("inf")), ("1", 0), (True, 0), (None, 0)):
        with pytest.raises(ValueError):
            clamp_tilt(*bad)


def test_an_imu_reading_of_1e308_is_a_bad_line_and_the_filter_survives():
    from taichi_pbf.live import imu

    got = []
    feed = imu.LineFeed(imu.ImuMapping(Config()), lambda gx, gy: got.append(clamp_tilt(gx, gy)),
                        imu.Complainer("test"), cutoff=2.0)
    feed.feed("0,0,1")
    for line in ("1e308,1e308,1e308", "-1e308,0,1e308", "1e300,0,0"):
        feed.feed(line)
    feed.feed("0,0,1")
    assert feed.bad == 3 and feed.good == 2
    assert got == [(0.0, -1.0), (0.0, -1.0)]


def test_every_field_of_every_command_refuses_bad_values_in_one_line(tmp_path):
    session = LiveSession(Config())
    server = LiveServer(session, port=0, takes_dir=tmp_path, quiet=True)
    before = session.cfg
    fields = {"tilt": {"gx": 0.5, "gy": -1, "source": "keys"},
              "push": {"x": 4, "y": 2, "pull": False},
              "set": {"key": "sim.vorticity", "value": 1.0}}
    replies = 0
    for cmd, good in fields.items():
        for name in good:
            for bad in HOSTILE_NUMBERS:
                if name == "pull" and bad is True:
                    continue
                msg = json.dumps({"cmd": cmd, **good, name: bad})
                reply = server.handle(msg)
                assert reply and reply["type"] == "error", msg
                assert "\n" not in reply["text"] and len(reply["text"]) < 400
                replies += 1
    for key in TUNABLES:  # every tunable refuses what its declaration (live range) refuses
        for bad in HOSTILE_NUMBERS + [param(key).hi * 2 + 1 if param(key).hi else "zzz"]:
            if param(key).kind == "bool" and bad is True:
                continue
            reply = server.handle(json.dumps({"cmd": "set", "key": key, "value": bad}))
            assert reply and reply["type"] == "error" and key in reply["text"], (key, bad)
    for text in ("[" * 3000, "{" * 2000, '{"cmd":' * 500, "x" * (MAX_MESSAGE_BYTES + 1),
                 '{"cmd": "tilt", "gx": 1, "gy": 0, "extra": 1}', '{"cmd": "fly"}',
                 '{"cmd": "tilt", "gx": NaN, "gy": 0}', '{"cmd": "tilt", "gx": Infinity}',
                 b"\x00\xff binary", '"just a string"', "[]", "null", "\ud800"):
        reply = server.handle(text)
        assert reply and reply["type"] == "error" and "\n" not in reply["text"], text[:30]
    # The simulation never saw any of it.
    assert session.cfg == before and np.isfinite(session.tilt).all()
    assert session.pending_push is None and session.recording is None
    assert server.handle('{"cmd": "ping"}') == {"type": "pong"}
    # A denormal is a number in range: taken, and harmless (0 where it acts).
    assert server.handle('{"cmd": "tilt", "gx": 5e-324, "gy": -1}') is None
    assert session.tilt.tolist() == [0.0, -1.0]
    # What the page offers is what the server takes: the slider's ends are accepted.
    for spec in tunable_specs(session.cfg):
        if "hi" in spec:
            assert server.handle(json.dumps({"cmd": "set", "key": spec["key"],
                                             "value": spec["hi"]})) is None, spec["key"]


# --- a running server, fuzzed ------------------------------------------------------------------


json_leaf = (st.none() | st.booleans() | st.integers(-(10**400), 10**400)
             | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=40)
             | st.sampled_from([XSS, "sim.vorticity", "leds.mode", "keys", "density"]))
json_value = st.recursive(json_leaf, lambda inner: st.lists(inner, max_size=4)
                          | st.dictionaries(st.text(max_size=8), inner, max_size=4),
                          max_leaves=12)
FIELDS = ["cmd", "gx", "gy", "source", "x", "y", "pull", "key", "value"]


@st.composite
def messages(draw):
    """Any command with any fields of any type: a JSON text (NaN and Infinity included), or
    something that is not JSON at all, or very deep nesting."""
    kind = draw(st.sampled_from(["command", "command", "command", "deep", "junk"]))
    if kind == "deep":  # up to 4000 bytes: parsed (not refused for its size), and within the
        # connection's byte budget at this pace
        prefix = draw(st.sampled_from(["[", '{"a":', '{"cmd": "set", "value": [']))
        return prefix * draw(st.integers(100, 4000 // len(prefix)))
    if kind == "junk":
        return draw(st.text(max_size=60))
    msg = {"cmd": draw(st.sampled_from(COMMANDS) | json_value)}
    for name in draw(st.lists(st.sampled_from(FIELDS), max_size=5, unique=True)):
        msg[name] = draw(json_value)
    return json.dumps(msg)


def test_fuzzing_every_message_type_against_a_running_server(tmp_path):
    """`taichi-pbf live` (its own process) fuzzed by hypothesis over one connection while a
    second one watches: each message is answered with at most one line (exactly one where it
    is refused), and the second connection keeps its frames."""
    loop = Loop()
    with LiveProcess(tmp_path) as live:
        watcher = Watcher(live.ws_url)
        watching = loop.start(watcher.run())

        async def connect():
            cs = aiohttp.ClientSession()
            return cs, await cs.ws_connect(live.ws_url, max_msg_size=0)

        cs, ws = loop.run(connect())
        seen = {"examples": 0, "errors": 0}

        async def exchange(text):
            """Send one message and a ping; the replies to that message (errors) before the
            pong (status, notices and frames aside)."""
            await ws.send_str(text)
            await ws.send_str('{"cmd": "ping"}')
            errors, status = [], None
            while True:
                msg = await ws.receive(timeout=5)
                assert msg.type in (aiohttp.WSMsgType.TEXT, aiohttp.WSMsgType.BINARY), msg
                if msg.type == aiohttp.WSMsgType.TEXT:
                    reply = json.loads(msg.data)
                    if reply["type"] == "pong":
                        return errors, status
                    if reply["type"] == "error":
                        errors.append(reply["text"])
                    if reply["type"] == "status":
                        status = reply

        statuses = []
        time.sleep(0.5)
        # The rate before the fuzzing, on this machine now (a loaded CI box may not give 60
        # without any fuzzing: the floor is then that rate, less 2).
        b0 = time.monotonic()
        time.sleep(1.5)
        t0 = time.monotonic()
        baseline = watcher.fps(b0, t0)

        @settings(max_examples=150, deadline=None, database=None,
                  suppress_health_check=list(HealthCheck))
        @given(messages())
        def fuzz(text):
            errors, status = loop.run(exchange(text))
            assert len(errors) <= 1, errors
            assert all("\n" not in e and len(e) < 600 for e in errors)
            assert "too many messages" not in "".join(errors)  # the pace is within budget
            if status:
                statuses.append(status)
            seen["examples"] += 1
            seen["errors"] += len(errors)
            time.sleep(0.015)  # two messages per example: under 100 a second, the budget

        try:
            fuzz()
            t1 = time.monotonic()
            for bad in ('{"cmd": "tilt", "gx": NaN, "gy": 0}', "[" * 4000, '{"cmd": 1}'):
                assert len(loop.run(exchange(bad))[0]) == 1  # refused: exactly one line
            fps = watcher.fps(t0, t1)
            got = [f for t, f in zip(watcher.stamps, watcher.frames, strict=True) if t0 <= t < t1]
            print(f"fuzz: {seen['examples']} examples in {t1 - t0:.1f} s, {seen['errors']} "
                  f"refused; the other connection got {fps:.1f} frames a second ({baseline:.1f} "
                  "before; simulated "
                  f"{(got[-1] - got[0]) / (t1 - t0):.1f}, {len(got) / (got[-1] - got[0] + 1):.1%}"
                  " of them delivered)")
            assert live.proc.poll() is None  # it stays up
            assert seen["errors"] >= seen["examples"] // 3  # most fuzz is refused
            assert fps >= min(55.0, baseline - 2.0), (fps, baseline)
            # Nothing bad reached the simulation: gravity finite and within 4 g, every tuned
            # value within its declared (live) range.
            g = np.array(watcher.gravity)
            assert np.isfinite(g).all()
            assert np.hypot(g[:, 0], g[:, 1]).max() <= MAX_TILT_G * param("gravity.magnitude").hi
            for status in statuses:
                for key, v in status["values"].items():
                    p = param(key)
                    assert p.lo is None or p.lo <= v <= p.hi, (key, v)
        finally:
            watcher.stop = True
            loop.run(ws.close())
            loop.run(cs.close())
            watching.result(5)
            loop.close()
    err = "".join(live.lines)
    assert "Traceback" not in err and "internal error" not in err, err[-2000:]


# --- fair sharing ------------------------------------------------------------------------------


def test_budget_pushes_coalesce_and_record_reset_once_a_second(tmp_path, monkeypatch):
    t = [0.0]
    b = Budget(10, 20, clock=lambda: t[0])
    assert sum(b.take() for _ in range(50)) == 20  # the burst, then nothing
    t[0] += 1.0
    assert sum(b.take() for _ in range(50)) == 10  # the rate

    session = LiveSession(Config())
    for _ in range(3):
        session.next_frame()
    for k in range(50):  # a burst of clicks between two frames: the last one acts
        assert session.push(1 + k * 0.1, 2.0) is None
    session.next_frame()
    assert [p[2] for p in session.live_pushes] == [pytest.approx(5.9)]

    server = LiveServer(session, port=0, takes_dir=tmp_path, quiet=True)
    assert server.handle('{"cmd": "reset"}') is None
    assert "reset: at most once a second" in server.handle('{"cmd": "reset"}')["text"]
    assert server.handle('{"cmd": "record"}') is None and session.recording is not None
    assert "record: at most once a second" in server.handle('{"cmd": "record"}')["text"]
    server.once.last.clear()  # a second later
    assert server.handle('{"cmd": "record"}') is None and session.recording is None
    # A take of no frame at all writes nothing.
    assert session.recordings == [] and not any(tmp_path.iterdir())
    assert "nothing written" in session.notices[-1]
    # Takes are capped in number and by the disk, with a message that says so.
    monkeypatch.setattr(live_session, "MAX_TAKES", session.take)
    assert "its most" in session.start_recording(tmp_path / "more")
    monkeypatch.setattr(live_session, "MAX_TAKES", 100)
    monkeypatch.setattr(live_take, "MIN_FREE_BYTES", 1 << 62)
    assert "free on the disk" in session.start_recording(tmp_path / "more")
    assert not (tmp_path / "more").exists()


def test_a_diverging_tuned_value_goes_back_and_the_page_is_told(tmp_path):
    session = LiveSession(Config())
    told = []
    session.on_revert = lambda key, value, why: told.append((key, value, why))
    for _ in range(5):
        session.next_frame()
    assert session.tune("sim.vorticity", 20.0) is None
    assert session.trial == {"sim.vorticity": 0.0}

    def diverge(n, gravity=None):
        raise SimulationError("simulation diverged at step 9 (t = 0.09 s): NaN in particle 3")

    session.sim.step = diverge  # this simulation only; the restart is a fresh one
    fr = session.next_frame()
    assert fr.sim_frame == 0 and session.cfg.sim.vorticity == 0.0
    assert list(session.reverted) == told == [
        ("sim.vorticity", 0.0, "the simulation diverged (simulation diverged at step 9 "
         "(t = 0.09 s): NaN in particle 3)")]
    assert session.notices[-1].startswith("sim.vorticity = 20.0: the simulation diverged (")
    assert "back to 0.0, its last good value; restarted" in session.notices[-1]
    # A value the solver survives for PROBATION_S is the good one from then on.
    assert session.tune("sim.xsph", 0.1) is None
    for _ in range(int(live_session.PROBATION_S * session.fps) + 2):
        session.next_frame()
    assert session.trial == {}


# --- takes -------------------------------------------------------------------------------------


def test_a_take_is_on_disk_as_it_happens_and_its_figures_are_sane(tmp_path, monkeypatch):
    session = LiveSession(Config())
    out = tmp_path / "take"
    assert session.start_recording(out) is None
    monkeypatch.setattr(live_take, "FLUSH_S", 0.0)  # every frame: a kill loses nothing
    for _ in range(10):
        session.next_frame()
    cfg = load_config(out / "config.yaml")
    assert cfg.output.frames == 10 and cfg.output.dir == "runs/take-replay"
    assert len(read_recorded(out / "gravity.csv")) == session.sim.steps
    assert len(live_take.read_kept_leds(out, (8, 8))) == 10
    done = session.stop_recording()
    metrics = json.loads((done / "metrics.json").read_text())
    assert 10 < metrics["summary"]["steps_per_s"] < 1e7  # was 2.26e12: no time measured
    assert (done / "leds.npz").is_file() and not (done / "leds.rgb").exists()
    # A take of frame 0 alone is a take: one frame, and the gravity row its replay needs.
    assert session.start_recording(tmp_path / "one") is None
    session.next_frame()
    one = session.stop_recording()
    assert np.load(one / "leds.npz")["rgb"].shape[0] == 1
    assert len(read_recorded(one / "gravity.csv")) == 1
    # A take ends at its caps, with a message.
    monkeypatch.setattr(live_take, "MAX_TAKE_S", 3 / session.fps)
    assert session.start_recording(tmp_path / "capped") is None
    for _ in range(4):
        session.next_frame()
    assert session.recording is None and "reached its cap of" in session.notices[-1]
    assert "minutes ends a take" in session.notices[-1]
    assert np.load(tmp_path / "capped" / "leds.npz")["rgb"].shape[0] == 3
    # A full disk mid-take ends the take with a message; the simulation goes on.
    assert session.start_recording(tmp_path / "full") is None
    session.next_frame()

    def no_space(fd):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(live_take.os, "fsync", no_space)
    session.next_frame()
    assert session.recording is None
    assert "No space left on device" in session.notices[-1]
    assert "what was flushed before is kept" in session.notices[-1]
    assert session.next_frame().steps > 0


def test_sigkill_mid_take_keeps_the_take_up_to_the_last_second_and_it_replays(tmp_path):
    """The command itself, bound to 127.0.0.2 (so its URL carries the token), recording from
    the start, killed with SIGKILL; `taichi-pbf run` then replays what was kept bit for bit."""
    out = tmp_path / "take"
    host = "127.0.0.2" if loopback2_available() else "127.0.0.1"
    proc = subprocess.Popen([sys.executable, "-m", "taichi_pbf", "live", "configs/patch.yaml",
                             "--host", host, "--port", "0", "--record", str(out)],
                            stderr=subprocess.PIPE, text=True)
    lines = []
    try:
        for line in proc.stderr:
            lines.append(line)
            if f"taichi-pbf live: http://{host}:" in line:
                break
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and not (out / "config.yaml").is_file():
            time.sleep(0.05)
        time.sleep(1.6)  # at least one more flush
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=30)
    if host == "127.0.0.2":
        assert re.search(r"http://127\.0\.0\.2:\d+/\?token=[\w-]{24,} ", lines[-1]), lines
    cfg = load_config(out / "config.yaml")
    kept = cfg.output.frames
    assert kept >= 60, kept  # more than a second of a take that ran for about two
    leds = live_take.read_kept_leds(out, (cfg.leds.height, cfg.leds.width))
    assert len(leds) >= kept and not (out / "leds.npz").exists()
    assert cli.main(["run", str(out / "config.yaml"), "--out", str(tmp_path / "replay"),
                     "--quiet"]) == 0
    replay = np.load(tmp_path / "replay" / "leds.npz")["rgb"]
    assert replay.shape[0] == kept and np.array_equal(replay, leds[:kept])
