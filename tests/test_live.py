"""Live mode without a browser: the session driven frame by frame, record -> replay bit for bit,
live tuning, the wall-clock driver on a scripted clock, IMU input (a pty pair for serial, UDP on
loopback, with its token), DDP on loopback, and bad input. Every socket is on a loopback address
(127.0.0.1, or 127.0.0.2 for a UDP port "beyond" the default one)."""

import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
import urllib.request

import numpy as np
import pytest

from taichi_pbf import cli
from taichi_pbf.config import Config, load_config
from taichi_pbf.errors import ConfigError, SimulationError
from taichi_pbf.gravity import gravity_source, read_recorded, step_times, write_recorded
from taichi_pbf.live import imu
from taichi_pbf.live.driver import Driver
from taichi_pbf.live.protocol import decode_frame, encode_frame, grid_shape
from taichi_pbf.live.server import Background, LiveServer
from taichi_pbf.live.session import LiveSession
from taichi_pbf.netout.ddp import DDP_HEADER_LEN, ddp_payload, parse_header


def patch(**overrides) -> Config:
    return Config().replace(overrides) if overrides else Config()


def wait_until(cond, timeout=3.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.01)
    return cond()


def centre_x(session) -> float:
    return float(session.sim.positions()[:, 0].mean())


# --- record -> replay --------------------------------------------------------------------------


def test_recording_replays_bit_for_bit(tmp_path):
    # Hysteresis and smoothing carry LED state from frame to frame, so the replay must also
    # see every frame in order; the tuned value must reach the replay's config.
    s = LiveSession(patch(**{"leds.mode": "hysteresis", "leds.smoothing": 0.3}))
    for _ in range(7):
        s.next_frame()
    assert s.tune("sim.tensile_k", 0.02) is None
    s.start_recording(tmp_path / "take")
    shown, steps = [], []
    for f in range(50):
        if f == 8:
            s.set_tilt(1.0, 0.0, "keys")
        if f == 18:
            assert s.push(3.0, 1.2) is None  # a click, recorded as a push in simulation time
        if f == 28:
            s.set_tilt(-0.61, 1.23, "dial")  # not a round number in float32
        if f == 40:
            assert s.push(2.5, 6.1, pull=True) is None
        fr = s.next_frame()
        shown.append(fr.led.rgb.copy())
        steps.append(fr.steps)
    assert fr.sim_frame == 49 and sum(steps) == s.sim.steps
    out = s.stop_recording()
    assert out == tmp_path / "take" and s.recording is None
    assert "recorded 50 frames" in s.notices[-1]

    cfg = load_config(out / "config.yaml")
    assert cfg.sim.tensile_k == 0.02 and cfg.gravity.source == "recorded"
    # The replay runs live mode's kernels (constants from the table), so the same bits are
    # promised with fast math too (docs/reproducibility.md).
    assert cfg.sim.constants == "table"
    assert [(p.center, p.strength > 0) for p in cfg.interaction.pushes] == [
        ([3.0, 1.2], True), ([2.5, 6.1], False)]
    assert cfg.output.frames == 50
    # The gravity of every step comes back exactly.
    g = gravity_source(cfg).at(step_times(0, s.sim.steps, cfg.sim.dt))
    assert g[0].tolist() == [0.0, -100.0] and np.float32(-61.0) in g[:, 0]
    assert cli.main(["run", str(out / "config.yaml"), "--out", str(tmp_path / "replay"),
                     "--quiet"]) == 0
    live_npz, replay_npz = np.load(out / "leds.npz"), np.load(tmp_path / "replay" / "leds.npz")
    assert np.array_equal(live_npz["rgb"], np.array(shown))
    assert np.array_equal(replay_npz["rgb"], live_npz["rgb"])
    assert np.array_equal(replay_npz["wire"], live_npz["wire"])
    # The tilt moved the fluid, so the test is not comparing two still pictures.
    assert not np.array_equal(shown[7], shown[-1])


def test_a_parameter_change_ends_the_take(tmp_path):
    s = LiveSession(patch())
    s.start_recording(tmp_path / "a")
    for _ in range(5):
        s.next_frame()
    assert s.tune("leds.brightness", 80) is None
    assert s.recording is None and (tmp_path / "a" / "leds.npz").is_file()
    assert "leds.brightness changed ends a take" in s.notices[-1]
    assert load_config(tmp_path / "a" / "config.yaml").leds.brightness == 255
    # Gravity is recorded per step, so its magnitude may change during a take.
    s.start_recording(tmp_path / "b")
    s.next_frame()
    assert s.tune("gravity.magnitude", 150.0) is None and s.recording is not None


def test_recorded_gravity_file_round_trip_and_errors(tmp_path):
    g = np.array([[0.1, -100.0], [np.float32(1e-7), np.float32(33.333333)]], np.float32)
    write_recorded(tmp_path / "g.csv", g)
    assert read_recorded(tmp_path / "g.csv").tobytes() == g.tobytes()
    cases = {"step,gx,gy\n1,0,0\n": "column 1 (step): '1' is not 0",
             "t,ax\n": "expected the header step,gx,gy",
             "step,gx,gy\n0,a,0\n": "gx and gy must be numbers",
             "step,gx,gy\n": "no steps"}
    for text, message in cases.items():
        (tmp_path / "bad.csv").write_text(text)
        with pytest.raises(ConfigError, match=re.escape(message)):
            read_recorded(tmp_path / "bad.csv")


# --- live tuning -------------------------------------------------------------------------------


def test_tuning_keeps_the_state_and_reaches_the_solver():
    s = LiveSession(patch())
    for _ in range(30):
        s.next_frame()
    before = s.sim.positions()
    assert s.tune("sim.restitution", 0.9) is None
    assert s.sim.configs[0].sim.restitution == 0.9
    assert np.array_equal(s.sim.positions(), before)  # no reset, no lost state
    assert s.tune("leds.brightness", 40) is None
    assert s.next_frame().led.rgb.max() <= 40
    assert s.tune("leds.color", [255, 0, 0]) is None and s.tune("leds.mode", "occupancy") is None
    rgb = s.next_frame().led.rgb
    assert rgb[..., 0].max() > 0 and rgb[..., 1:].max() == 0  # red only, on/off levels
    assert set(np.unique(rgb[..., 0])) <= {0, int(rgb[..., 0].max())}
    assert "sim.restitution" in s.tune("sim.restitution", 7)  # declaration: [0, 1]
    assert "not tunable live" in s.tune("sim.box", [4, 4])


def test_no_slider_recompiles_the_solver():
    # Live mode keeps its tunable keys out of the kernels' constants (solver/tables.py
    # COMPILED_IN), so a slider never stalls a frame on a compile.
    from taichi_pbf.solver import drivers

    s = LiveSession(patch())
    s.next_frame()
    kernel = drivers.advance_alone._primal.compiled_kernels
    seen = len(kernel)
    assert "tensile_k" not in s.sim.constants and "scorr_exp" not in s.sim.constants
    for key, value in (("sim.tensile_k", 0.05), ("sim.tensile_n", 2), ("sim.tensile_dq", 0.5),
                       ("sim.clamp", -0.02), ("sim.iterations", 3), ("sim.xsph", 0.05),
                       ("sim.vorticity", 0.5), ("sim.reynolds", 100.0), ("sim.max_speed", 20.0)):
        assert s.tune(key, value) is None
        s.next_frame()
    assert len(kernel) == seen


def test_a_click_pushes_the_fluid_away_from_that_point():
    pushed, calm = LiveSession(patch()), LiveSession(patch())
    for s in (pushed, calm):
        for _ in range(90):  # settled on the floor
            s.next_frame()
    assert pushed.push(4.0, 2.0) is None  # the middle of the pool
    assert "outside the 8 x 8 box" in pushed.push(9.0, 1.0)

    def near(s):
        xy = s.sim.positions()
        return int((np.hypot(xy[:, 0] - 4.0, xy[:, 1] - 2.0) < 0.8).sum())

    for _ in range(6):
        pushed.next_frame(), calm.next_frame()
    assert near(pushed) == 0 < near(calm)  # a hole opened at the click
    # The push is over after 0.3 s and leaves the solver's table once it can no longer act.
    for _ in range(20):
        pushed.next_frame()
    assert pushed.live_pushes == []


def test_tilt_input_is_clipped_and_finite():
    s = LiveSession(patch())
    s.set_tilt(1e9, 0, "keys")  # a glitch is clipped to MAX_TILT_G, never infinite
    assert s.tilt.tolist() == [4.0, 0.0]
    with pytest.raises(ValueError, match="not finite"):
        s.set_tilt(float("nan"), 0.0)


def test_a_diverging_simulation_ends_the_take_and_restarts(tmp_path, monkeypatch):
    s = LiveSession(patch())
    s.start_recording(tmp_path / "take")
    for _ in range(10):
        s.next_frame()

    def diverge(n, gravity=None):
        raise SimulationError("simulation diverged at step 17 (t = 0.17 s): a particle left "
                              "the box (particle 3)")

    monkeypatch.setattr(s.sim, "step", diverge)  # this simulation only; the restart is fresh
    fr = s.next_frame()
    assert fr.sim_frame == 0 and fr.index == 10 and s.recording is None
    assert any("diverged" in n and "restarted" in n for n in s.notices)
    assert load_config(tmp_path / "take" / "config.yaml").output.frames == 10
    assert s.next_frame().steps == 2


# --- the wall-clock driver ---------------------------------------------------------------------


class ScriptedClock:
    """Time that passes only when the driver waits (or a test jumps it)."""

    def __init__(self):
        self.t = 100.0

    def now(self):
        return self.t

    def wait(self, seconds):
        self.t += seconds


def test_driver_follows_the_clock_in_whole_steps_and_skips_a_stall():
    s = LiveSession(patch())
    clock = ScriptedClock()
    shown = []

    def publish(fr, driver):
        shown.append(fr)
        if len(shown) == 60:
            clock.t += 2.0  # a 2 s stall
        if len(shown) == 120:
            driver.stop()

    d = Driver(s, publish, clock=clock.now, wait=clock.wait).start()
    assert wait_until(lambda: not d.running, 10)
    assert d.error is None
    # No frame is late on a clock that waits exactly: one frame per 1/60 s, each at the step
    # round(f / fps / dt) of its simulation (never drifting), and the stall skipped ahead once.
    assert [fr.index for fr in shown[:60]] == list(range(60))
    assert 118 <= d.skipped <= 121
    assert any("behind the clock" in n for n in s.notices)
    assert [fr.sim_frame for fr in shown] == list(range(120))  # the simulation goes on unbroken
    for fr in shown:
        assert round(fr.t / s.dt) == round(fr.sim_frame / s.fps / s.dt)


# --- IMU input ---------------------------------------------------------------------------------


def test_imu_lines_map_like_a_trace():
    raw = patch(**{"gravity.trace_units": "raw"})
    m = imu.ImuMapping(raw)
    assert m.tilt((0, 0, 16384)) == (0.0, -1.0)  # upright: +1 g on Z, the fluid falls
    assert m.tilt((16384, 0, 0)) == (-1.0, 0.0)  # top leaning left: the fluid runs left
    assert m.tilt((0, -16384, 0)) == (0.0, 0.0)  # flat: no in-plane gravity
    assert imu.parse_line("1.5, 0.25 ,-1\r\n") == (1.5, 0.25, -1.0)
    assert imu.parse_line("3.217,163,-134,16641") == (163.0, -134.0, 16641.0)
    for skipped in ("", "# comment", "t,ax,ay,az", "ax,ay,az"):
        assert imu.parse_line(skipped) is None
    for bad, message in (("1,2", "got 2 fields"), ("1,x,3", "'x' is not a number"),
                         ("1,inf,3", "finite")):
        with pytest.raises(ValueError, match=message):
            imu.parse_line(bad)
    assert imu.parse_source("/dev/ttyUSB0") == ("serial", "/dev/ttyUSB0", 115200)
    assert imu.parse_source("serial:/dev/ttyACM1@57600") == ("serial", "/dev/ttyACM1", 57600)
    assert imu.parse_source("udp:9000") == ("udp", "127.0.0.1", 9000)
    assert imu.parse_source("udp:0.0.0.0:9000") == ("udp", "0.0.0.0", 9000)
    for bad in ("udp:x", "udp:70000", "serial:", "/dev/tty@fast"):
        with pytest.raises(Exception, match="--imu"):
            imu.parse_source(bad)


def test_imu_low_pass_follows_the_trace_setting():
    clock = ScriptedClock()
    got = []
    feed = imu.LineFeed(imu.ImuMapping(patch()), lambda gx, gy: got.append((gx, gy)),
                        imu.Complainer("test"), cutoff=2.0, clock=clock.now)
    feed.feed("0,0,1")  # upright: the first reading is taken as it is
    for _ in range(3):
        clock.wait(0.01)
        feed.feed("1,0,0")  # then the top leans left, a step in the reading
    # Each 10 ms sample moves the filter by 1 - exp(-2 pi 2 Hz 0.01 s) = 11.8% of the gap.
    alpha = 1 - np.exp(-2 * np.pi * 2.0 * 0.01)
    expected_x = [-(1 - (1 - alpha) ** k) for k in (1, 2, 3)]
    assert np.allclose([g[0] for g in got[1:]], expected_x)
    assert got[0] == (0.0, -1.0)


def test_serial_imu_through_a_pty_and_bad_lines(capsys):
    s = LiveSession(patch(**{"gravity.trace_units": "raw"}))
    master, slave = os.openpty()
    path = os.ttyname(slave)
    src = imu.open_imu(f"serial:{path}@115200", s.cfg, lambda gx, gy: s.set_tilt(gx, gy, "imu"))
    try:
        assert src.connected.wait(3)
        os.write(master, b"# MPU-6050\nt,ax,ay,az\n0.010,-16384,0,0\n")
        assert wait_until(lambda: s.tilt_source == "imu")
        assert s.tilt.tolist() == [1.0, 0.0]  # the right edge down: gravity along +x
        os.write(master, b"0.020,12,abc,16384\n0.030,0,0,16384\n")
        assert wait_until(lambda: s.tilt.tolist() == [0.0, -1.0])
        assert src.feed.bad == 1 and src.feed.good == 2
        err = capsys.readouterr().err
        assert err.count("ignored line '0.020,12,abc,16384': 'abc' is not a number") == 1
        for _ in range(3):
            s.next_frame()  # the simulation is unaffected by what the port sent
        os.close(master)  # the device vanishes (a pulled USB cable)
        master = None
        assert wait_until(lambda: "went away" in capsys.readouterr().err, 3)
        s.next_frame()
    finally:
        src.stop()
        if master is not None:
            os.close(master)
        os.close(slave)
    err = capsys.readouterr().err
    assert "went away" not in err  # said once, not once per retry


def test_a_missing_serial_device_is_one_line_and_the_patch_runs_on(capsys):
    s = LiveSession(patch())
    src = imu.open_imu("/dev/no-such-imu", s.cfg, lambda gx, gy: None)
    try:
        time.sleep(1.3)  # two attempts; the second stays quiet
        for _ in range(3):
            s.next_frame()
    finally:
        src.stop()
    lines = [x for x in capsys.readouterr().err.splitlines() if "no-such-imu" in x]
    assert len(lines) == 1 and "cannot open /dev/no-such-imu" in lines[0]
    assert "retrying" in lines[0]


def test_udp_imu_and_a_port_in_use(capsys):
    s = LiveSession(patch())
    src = imu.open_imu("udp:127.0.0.1:0", s.cfg, lambda gx, gy: s.set_tilt(gx, gy, "udp"))
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
            tx.sendto(b"0,1,0\n0,0,-1\n", src.address)  # flat, then upside down: the last wins
            assert wait_until(lambda: s.tilt_source == "udp" and src.feed.good == 2)
        assert s.tilt.tolist() == [0.0, 1.0]
        with pytest.raises(imu.ImuUnavailable, match="cannot listen on UDP"):
            imu.open_imu(f"udp:127.0.0.1:{src.address[1]}", s.cfg, lambda gx, gy: None)
        # The server says so in one line and serves the page without the IMU.
        server = LiveServer(LiveSession(patch()), port=0, imu=f"udp:127.0.0.1:{src.address[1]}",
                            quiet=True)
        with Background(server):
            assert server.imu is None
            assert wait_until(lambda: server.driver.frames_done > 5)
    finally:
        src.stop()
    err = capsys.readouterr().err
    assert f"IMU udp:127.0.0.1:{src.address[1]}: cannot listen on UDP" in err
    assert "running without it" in err


def test_udp_imu_beyond_loopback_drops_datagrams_without_the_token(capsys):
    # 127.0.0.2 is a loopback address beyond the default one: the token rule of the page
    # (access.needs_token) applies, as it would on 0.0.0.0, with no packet leaving the machine.
    from live_process import loopback2_available

    host = "127.0.0.2" if loopback2_available() else None
    s = LiveSession(patch())
    tilts = []
    if host:
        src = imu.open_imu(f"udp:{host}:0", s.cfg, lambda gx, gy: tilts.append((gx, gy)),
                           token="sekrit-token")
    else:  # the same source, its token given as open_imu gives it beyond loopback
        c = imu.Complainer("IMU test")
        feed = imu.LineFeed(imu.ImuMapping(s.cfg), lambda gx, gy: tilts.append((gx, gy)), c)
        src = imu.UdpImu("127.0.0.1", 0, feed, c, token="sekrit-token").start()
    try:
        assert src.token == "sekrit-token"
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
            for bad in (b"0,1,0\n",  # no token line
                        b"token=wrong\n0,1,0\n", b"token=\n0,1,0\n",
                        b"token=sekrit-tokenX\n0,1,0\n",
                        b"0,1,0\ntoken=sekrit-token\n",  # the token line must come first
                        b"", b"\xff\xfe" * 100):
                tx.sendto(bad, src.address)
            assert wait_until(lambda: src.dropped == 7)
            tx.sendto(b"token=sekrit-token\r\n0,1,0\n0,0,-1\n", src.address)
            assert wait_until(lambda: src.feed.good == 2)
        assert tilts == [(0.0, 0.0), (0.0, 1.0)] and src.dropped == 7  # both lines, in order
        assert src.feed.bad == 0  # a dropped datagram never reaches the line parser
    finally:
        src.stop()
    err = capsys.readouterr().err
    drops = [line for line in err.splitlines() if "without the token" in line]
    assert len(drops) == 1, err  # seven drops, one line (then quiet for QUIET_S)
    assert "1 dropped so far" in drops[0] and "token=TOKEN" in drops[0]
    if host:
        assert "each datagram must start with the line token=sekrit-token" in err


def test_udp_imu_on_the_default_loopback_needs_no_token_and_skips_a_token_line(capsys):
    s = LiveSession(patch())
    src = imu.open_imu("udp:127.0.0.1:0", s.cfg, lambda gx, gy: s.set_tilt(gx, gy, "udp"))
    try:
        assert src.token is None
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
            tx.sendto(b"token=anything\n0,1,0\n", src.address)  # a sender set up with one
            assert wait_until(lambda: src.feed.good == 1)
        assert src.dropped == 0 and src.feed.bad == 0
    finally:
        src.stop()
    assert "(loopback: no token needed)" in capsys.readouterr().err


def test_a_udp_flood_is_read_at_most_at_the_budget_and_the_rest_dropped_unread():
    s = LiveSession(patch())
    src = imu.open_imu("udp:127.0.0.1:0", s.cfg, lambda gx, gy: None)
    try:
        t0 = time.monotonic()
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
            for _ in range(2000):
                tx.sendto(b"0,0,-1\n", src.address)
        time.sleep(0.3)
        read, elapsed = src.feed.good, time.monotonic() - t0
    finally:
        src.stop()
    # At most the burst plus the rate over the time it ran: the rest never reached Python (the
    # kernel dropped what the small receive buffer could not hold).
    assert 0 < read <= imu.DATAGRAM_BURST + imu.DATAGRAMS_PER_S * elapsed + 1, (read, elapsed)
    assert read < 2000 and src.paced >= 1


def test_the_server_gives_a_udp_imu_beyond_loopback_its_own_token(tmp_path):
    from live_process import loopback2_available

    if not loopback2_available():
        pytest.skip("127.0.0.2 cannot be bound here")
    server = LiveServer(LiveSession(patch()), host="127.0.0.2", port=0, imu="udp:127.0.0.2:0",
                        takes_dir=tmp_path, quiet=True)
    with Background(server):
        assert server.token and server.imu.token == server.token  # one token to copy
    # A loopback page with a UDP port beyond it: the port still gets a token.
    server = LiveServer(LiveSession(patch()), port=0, imu="udp:127.0.0.2:0", takes_dir=tmp_path,
                        quiet=True)
    with Background(server):
        assert server.token is None and server.imu.token and len(server.imu.token) >= 24


# --- server pieces -----------------------------------------------------------------------------


def test_frame_message_layout():
    s = LiveSession(patch())
    fr = s.next_frame()
    shape = grid_shape(s.cfg.sim.box)
    data = encode_frame(fr, s.stage, s.cfg, shape, sim_fps=59.5, cpu=0.25)
    assert len(data) == 40 + 8 * 8 * 3 + shape[0] * shape[1]
    msg = decode_frame(data)
    assert np.array_equal(msg["rgb"], s.stage.unorient(fr.led.rgb))
    assert msg["lit"] == fr.led.lit and msg["gravity"] == (0.0, -100.0)
    assert msg["sim_fps"] == 59.5 and msg["cpu"] == 0.25
    # The density grid (row 0 on top, 8 rows per unit) shows the start block, x 1..4.75 and
    # y 1..2.75, packed denser than rest density, and nothing a kernel radius above it.
    rho = msg["density"]
    assert rho[46:54, 12:36].min() > 1.0 and rho[:28].max() == 0.0


def test_ddp_frames_on_loopback_and_tilt_command():
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(2.0)
    server = LiveServer(LiveSession(patch()), port=0, ddp=f"127.0.0.1:{rx.getsockname()[1]}",
                        quiet=True)
    packets = []
    with Background(server):
        assert server.handle(json.dumps({"cmd": "tilt", "gx": 1, "gy": 0})) is None
        assert "not JSON" in server.handle("{oops")["text"]
        assert "unknown command" in server.handle('{"cmd": "fly"}')["text"]
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            packets.append(rx.recv(2048))
    rx.settimeout(0.2)
    try:
        while True:
            packets.append(rx.recv(2048))
    except TimeoutError:
        pass
    rx.close()
    heads = [parse_header(p) for p in packets]
    assert len(packets) >= 20 and all(h["push"] and h["length"] == 192 for h in heads)
    assert packets[-1][DDP_HEADER_LEN:] == ddp_payload(server.last_frame.led, order="wire")


def test_bad_command_line_input_is_one_line_exit_2(tmp_path, capsys):
    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen()
    port = busy.getsockname()[1]
    cases = [(["--port", str(port)], f"cannot listen on 127.0.0.1:{port}"),
             (["--port", "70000"], "--port: 70000 is not in 0..65535"),
             (["--cert", str(tmp_path / "none.pem"), "--key", "k.pem"], "no such file"),
             (["--cert", "c.pem"], "--cert and --key go together"),
             (["--imu", "udp:nope"], "--imu: 'udp:nope'"),
             (["--ddp", "host:port"], "--ddp: 'host:port': port 'port' is not a number")]
    try:
        for extra, message in cases:
            assert cli.main(["live", "configs/patch.yaml", *extra]) == 2
            err = capsys.readouterr().err.strip().splitlines()
            assert err[-1].startswith("taichi-pbf: error: ") and message in err[-1], err
            assert "Traceback" not in "\n".join(err)
    finally:
        busy.close()


def test_page_and_renderer_picture_are_served():
    server = LiveServer(LiveSession(patch()), port=0, quiet=True)
    with Background(server) as bg:
        assert wait_until(lambda: server.last_frame is not None)
        with urllib.request.urlopen(bg.url, timeout=5) as r:
            assert b'<canvas id="leds"' in r.read()
        with urllib.request.urlopen(bg.url + "static/live.js", timeout=5) as r:
            assert b"DeviceOrientationEvent" in r.read()
        with urllib.request.urlopen(bg.url + "snapshot.png", timeout=10) as r:
            png = r.read()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_page_is_told_the_obstacles_to_draw():
    cfg = load_config("configs/paddle.yaml")
    hello = LiveServer(LiveSession(cfg), port=0, quiet=True).hello()
    assert hello["obstacles"][0] == {"lower": [3.7, 2.0], "upper": [4.3, 4.5],
                                     "amplitude": [1.5, 0.0], "frequency": 0.5}
    assert len(hello["obstacles"]) == 2 and hello["box"] == [8.0, 8.0]


def test_the_command_records_until_sigterm_and_run_replays_it(tmp_path):
    out = tmp_path / "take"
    proc = subprocess.Popen([sys.executable, "-m", "taichi_pbf", "live", "configs/patch.yaml",
                             "--port", "0", "--record", str(out), "--set", "leds.gamma=2.2"],
                            stderr=subprocess.PIPE, text=True)
    try:
        for line in proc.stderr:
            if "taichi-pbf live: http://127.0.0.1:" in line:
                break
        time.sleep(0.6)
    finally:
        proc.send_signal(signal.SIGTERM)
        rest = proc.communicate(timeout=30)[1]
    assert proc.returncode == 0
    assert f"replay: taichi-pbf run {out / 'config.yaml'}" in rest
    assert load_config(out / "config.yaml").leds.gamma == 2.2
    assert cli.main(["run", str(out / "config.yaml"), "--out", str(tmp_path / "replay"),
                     "--quiet"]) == 0
    live_npz, replay_npz = np.load(out / "leds.npz"), np.load(tmp_path / "replay" / "leds.npz")
    assert len(live_npz["rgb"]) > 10
    assert np.array_equal(replay_npz["wire"], live_npz["wire"])


def test_live_never_imports_the_command_line():
    # cli hands live a loaded Config; an import of cli from live would be a circle.
    import ast
    from pathlib import Path

    for path in Path("taichi_pbf/live").glob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                names = [node.module or ""] + [a.name for a in node.names]
                assert not any(n == "cli" or n.endswith(".cli") for n in names), path
            elif isinstance(node, ast.Import):
                assert not any(a.name.endswith(".cli") for a in node.names), path
