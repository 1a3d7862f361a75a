"""Gravity sources (values, traces, CSV errors, low-pass) and their effect on the fluid; the
solver's pushes and moving obstacles.

Physics runs use the default patch (8 x 8 box, 128 particles, dt = 0.01, |g| = 100) and share
the compiled kernels: Simulation objects take their state as kernel arguments, so every
Simulation here reuses the first one's compile.
"""

import math
from pathlib import Path

import numpy as np
import pytest

from taichi_pbf.config import Config, load_config
from taichi_pbf.errors import ConfigError
from taichi_pbf.gravity import (
    STANDARD_G,
    KeyframeGravity,
    TraceGravity,
    batch_at,
    gravity_source,
    lowpass,
    read_trace,
    step_times,
)
from taichi_pbf.solver import Simulation

ROOT = Path(__file__).resolve().parent.parent
DT = 0.01


def source(**gravity):
    return gravity_source(Config({"gravity": gravity}))


def write_csv(path: Path, lines) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    return path


def trace_source(tmp_path, lines, name="trace.csv", **gravity):
    write_csv(tmp_path / name, lines)
    cfg = Config({"gravity": {"source": "trace", "trace": name, **gravity}}, base_dir=tmp_path)
    return gravity_source(cfg)


def run(sim, src, seconds, every=1, sims=None):
    """Step `sim` for `seconds` with gravity from `src` (or a list of sources, one per
    simulation), calling every(sim) after each `every` steps; returns the list of its results."""
    out = []
    for _ in range(int(round(seconds / DT)) // every):
        t = step_times(sim.steps, every, DT)
        g = batch_at(src, t) if isinstance(src, list) else src.at(t)
        sim.step(every, gravity=g)
        out.append(None if sims is None else sims(sim))
    return out


# --- values of the analytic sources ----------------------------------------------------------


def test_constant_points_at_angle_with_magnitude():
    g = source(angle=-90).at(np.array([0.0, 1.0, 7.5]))
    assert g.dtype == np.float32 and g.shape == (3, 2)
    np.testing.assert_allclose(g, [[0, -100]] * 3, atol=1e-5)
    np.testing.assert_allclose(source(angle=0, magnitude=50).at([3.0]), [[50, 0]], atol=1e-5)
    np.testing.assert_allclose(source(angle=135, magnitude=2).at([0.0]),
                               [[-math.sqrt(2), math.sqrt(2)]], atol=1e-6)


KEYS = [{"t": 0.0, "angle": -90}, {"t": 1.0, "angle": 90}, {"t": 3.0, "angle": 90, "magnitude": 50}]


def test_linear_keyframes_interpolate_the_angle_itself_and_hold_at_the_ends():
    src = source(source="keyframes", interpolation="linear", keyframes=KEYS)
    t = np.array([-1.0, 0.0, 0.25, 0.5, 1.0, 2.0, 3.0, 10.0])
    angle, mag = src.angle_magnitude(t)
    np.testing.assert_allclose(angle, [-90, -90, -45, 0, 90, 90, 90, 90])
    np.testing.assert_allclose(mag, [100, 100, 100, 100, 100, 75, 50, 50])  # None -> magnitude
    g = src.at(t)
    s = math.sqrt(0.5) * 100
    # Upside down over 1 s turns through 0: half-way, gravity points at the right wall.
    np.testing.assert_allclose(g, [[0, -100], [0, -100], [s, -s], [100, 0], [0, 100], [0, 75],
                                   [0, 50], [0, 50]], atol=1e-4)


def test_smooth_keyframes_use_smoothstep_in_time():
    src = source(source="keyframes", interpolation="smooth", keyframes=KEYS)
    angle, mag = src.angle_magnitude([0.25, 0.5, 0.75, 1.5, 2.5])
    # u = 0.25 -> 3u^2 - 2u^3 = 0.15625; u = 0.75 -> 0.84375.
    np.testing.assert_allclose(angle, [-90 + 180 * 0.15625, 0.0, -90 + 180 * 0.84375, 90, 90])
    np.testing.assert_allclose(mag, [100, 100, 100, 100 - 50 * 0.15625, 100 - 50 * 0.84375])


def test_keyframes_with_equal_times_jump_and_a_single_keyframe_is_constant():
    src = KeyframeGravity([0.0, 1.0, 1.0], [-90, -90, 0], [100, 100, 100], "linear")
    np.testing.assert_allclose(src.at([0.999, 1.0, 1.5]), [[0, -100], [100, 0], [100, 0]],
                               atol=1e-4)
    one = source(source="keyframes", keyframes=[{"t": 2.0, "angle": 0, "magnitude": 10}])
    np.testing.assert_allclose(one.at([0.0, 2.0, 9.0]), [[10, 0]] * 3, atol=1e-5)


def test_rotate_makes_a_full_turn_every_period():
    src = source(source="rotate", angle=-90, period=4.0)
    g = src.at([0.0, 1.0, 2.0, 3.0, 4.0, 0.5])
    s = math.sqrt(0.5) * 100
    np.testing.assert_allclose(g, [[0, -100], [100, 0], [0, 100], [-100, 0], [0, -100],
                                   [s, -s]], atol=1e-3)
    clockwise = source(source="rotate", angle=-90, period=-4.0).at([1.0])
    np.testing.assert_allclose(clockwise, [[-100, 0]], atol=1e-3)


def test_shake_adds_a_lateral_sinusoid_perpendicular_to_gravity():
    src = source(source="shake", angle=-90, shake_amplitude=30, shake_frequency=2)
    # Peaks at t = 1/8 and 3/8 s; the lateral direction is the base turned +90 deg (+x here).
    g = src.at([0.0, 0.125, 0.25, 0.375, 0.5])
    np.testing.assert_allclose(g, [[0, -100], [30, -100], [0, -100], [-30, -100], [0, -100]],
                               atol=1e-3)
    sideways = source(source="shake", angle=0, magnitude=10, shake_amplitude=4,
                      shake_frequency=1).at([0.25])
    np.testing.assert_allclose(sideways, [[10, 4]], atol=1e-4)


def test_step_times_are_the_start_of_each_step():
    np.testing.assert_allclose(step_times(100, 3, 0.01), [1.0, 1.01, 1.02])
    src = source(source="rotate", period=4.0)
    np.testing.assert_array_equal(src.steps(100, 3, 0.01), src.at([1.0, 1.01, 1.02]))


# --- traces ----------------------------------------------------------------------------------

# Upright and tilted 30 degrees to the left: the accelerometer reads +1 g up, in IMU axes.
C30, S30 = math.cos(math.radians(30)), math.sin(math.radians(30))
TILTED_G = [(0.0, 0.0, 0.0, 1.0), (1.0, S30, 0.0, C30)]
EXPECTED = [[0, -100], [-100 * S30, -100 * C30]]


@pytest.mark.parametrize("units,scale,extra", [
    ("g", 1.0, {}),
    ("m/s2", STANDARD_G, {}),
    ("raw", 16384.0, {}),  # MPU-6050 +-2 g
    ("raw", 2048.0, {"trace_lsb_per_g": 2048.0}),  # MPU-6050 +-16 g
])
def test_trace_units_convert_to_sim_gravity(tmp_path, units, scale, extra):
    lines = ["t,ax,ay,az"]
    for t, ax, ay, az in TILTED_G:
        vals = [round(v * scale) if units == "raw" else v * scale for v in (ax, ay, az)]
        lines.append(f"{t},{vals[0]},{vals[1]},{vals[2]}")
    src = trace_source(tmp_path, lines, trace_units=units, trace_loop=False, **extra)
    tol = 100 / scale if units == "raw" else 1e-4  # half a count, at most
    np.testing.assert_allclose(src.at([0.0, 1.0]), EXPECTED, atol=tol)
    # Linear interpolation between samples; held after the last one when not looping.
    np.testing.assert_allclose(src.at([0.5, 5.0]), [
        [-50 * S30, -50 * (1 + C30)], EXPECTED[1]], atol=max(tol, 1e-4))


def test_trace_axis_mapping_and_sign(tmp_path):
    lines = ["t,ax,ay,az", "0,0.1,0.2,0.3"]
    default = trace_source(tmp_path, lines)  # sim +x = IMU +X, sim +y = IMU +Z
    np.testing.assert_allclose(default.at([0.0]), [[-10, -30]], atol=1e-4)
    other = trace_source(tmp_path, lines, trace_x="-Y", trace_y="+X")
    np.testing.assert_allclose(other.at([0.0]), [[20, -10]], atol=1e-4)
    with pytest.raises(ConfigError, match=r"trace_y: -X is the IMU axis of gravity.trace_x"):
        trace_source(tmp_path, lines, trace_x="+X", trace_y="-X")


def test_trace_loop_repeats_with_one_sample_interval_for_the_seam(tmp_path):
    lines = ["# a comment", "t,ax,ay,az"] + [f"{10 + k * 0.5},{k},0,0" for k in range(4)]
    src = trace_source(tmp_path, lines)  # samples at sim t = 0, 0.5, 1, 1.5; period 2 s
    gx = src.at([0.0, 0.25, 1.5, 1.75, 2.0, 2.5, 4.25])[:, 0]
    np.testing.assert_allclose(gx, [0, -50, -300, -150, 0, -100, -50], atol=1e-4)
    held = trace_source(tmp_path, lines, trace_loop=False).at([1.75, 2.5])[:, 0]
    np.testing.assert_allclose(held, [-300, -300], atol=1e-4)


def test_trace_lying_flat_has_no_in_plane_gravity(tmp_path):
    # Lying flat, face up: +1 g up is -1 g on the IMU's Y axis (normal to the patch).
    lines = ["t,ax,ay,az", "0,0,-16384,0", "1,0,-16384,0", "2,0,16384,0"]
    src = trace_source(tmp_path, lines, trace_units="raw")
    np.testing.assert_array_equal(np.abs(src.at(np.linspace(0, 5, 11))), 0.0)


def test_lowpass_attenuates_high_frequencies_without_delay():
    t = np.arange(0, 8.0, 0.005)  # 200 Hz
    slow, fast = np.sin(2 * np.pi * 1.0 * t), 0.5 * np.sin(2 * np.pi * 20.0 * t)
    y = lowpass(t, slow + fast, cutoff=3.0)
    inner = (t >= 2.0) & (t < 6.0)  # whole periods of both, away from the ends

    def amplitude(sig, f):
        s = np.sin(2 * np.pi * f * t[inner])
        c = np.cos(2 * np.pi * f * t[inner])
        return 2 * np.mean(sig[inner] * s), 2 * np.mean(sig[inner] * c)

    a_slow, phase_slow = amplitude(y, 1.0)
    a_fast, _ = amplitude(y, 20.0)
    # Gain 1/(1 + (f/fc')^2), fc' = 3/sqrt(sqrt2 - 1) = 4.66 Hz: 0.956 at 1 Hz, 0.052 at 20 Hz.
    assert a_slow == pytest.approx(0.956, abs=0.02)
    assert abs(phase_slow) < 0.01  # zero phase: no delay
    assert a_fast / 0.5 == pytest.approx(0.052, abs=0.02)
    at_cutoff, _ = amplitude(lowpass(t, np.sin(2 * np.pi * 3.0 * t), 3.0), 3.0)
    assert at_cutoff == pytest.approx(1 / math.sqrt(2), abs=0.03)  # -3 dB at the cut-off
    # Uneven sampling and the edges: a constant stays exactly constant.
    uneven = np.cumsum(np.random.default_rng(1).uniform(0.002, 0.02, 500))
    np.testing.assert_allclose(lowpass(uneven, np.full(500, 7.0), 5.0), 7.0)


def test_trace_lowpass_is_applied_to_the_samples(tmp_path):
    t = np.arange(0, 4.0, 0.01)
    az = 1.0 + 0.5 * np.sin(2 * np.pi * 25.0 * t)
    lines = ["t,ax,ay,az"] + [f"{a:.2f},0,0,{b:.6f}" for a, b in zip(t, az, strict=True)]
    raw = trace_source(tmp_path, lines).at(t[100:300])[:, 1]
    smooth = trace_source(tmp_path, lines, trace_lowpass=2.0).at(t[100:300])[:, 1]
    assert np.ptp(raw) > 90
    assert np.ptp(smooth) < 2 and abs(smooth.mean() + 100) < 0.5


# --- CSV errors: one line naming the file, line and column -----------------------------------


@pytest.mark.parametrize("lines,message", [
    (["# comment", "t,ax,ay,az", "0,0,0,1", "# another", "0.01,0,abc,1"],
     "{f}:5: column 3 (ay): 'abc' is not a number"),
    (["t,ax,ay,az", "0,0,0,1", "0.01,0,0,"], "{f}:3: column 4 (az): '' is not a number"),
    (["t,ax,ay,az", "0,0,0,1", "0.01,nan,0,1"],
     "{f}:3: column 2 (ax): 'nan' is not a finite number"),
    (["t,ax,ay,az", "0,0,0,1", "0.01,0,0,1", "0.01,0,0,1"],
     "{f}:4: column 1 (t): 0.01 is not after the previous row's 0.01 (t must increase)"),
    (["t,ax,ay,az", "0.5,0,0,1", "0.2,0,0,1"],
     "{f}:3: column 1 (t): 0.2 is not after the previous row's 0.5 (t must increase)"),
    (["t,ax,ay,az", "0,0,0,1", "0.01,0,0"], "{f}:3: expected 4 columns (t,ax,ay,az), got 3"),
    (["t,ax,az", "0,0,1"], "{f}:1: header 't,ax,az' lacks column ay (expected t,ax,ay,az)"),
    (["time,x,y,z", "0,0,0,1"],
     "{f}:1: header 'time,x,y,z' lacks columns t, ax, ay, az (expected t,ax,ay,az)"),
    (["0,0,0,1"], "{f}:1: expected the header line t,ax,ay,az before the data, got '0,0,0,1'"),
    ([""], "{f}: empty trace: expected a header line t,ax,ay,az and data rows"),
    (["# only", "# comments"], "{f}: empty trace: expected a header line t,ax,ay,az and data rows"),
    (["# c", "t,ax,ay,az"], "{f}: no data rows after the header (line 2)"),
])
def test_trace_errors_name_file_line_and_column(tmp_path, monkeypatch, lines, message):
    monkeypatch.chdir(tmp_path)
    write_csv(tmp_path / "configs/traces/walk.csv", lines)
    cfg = Config({"gravity": {"source": "trace", "trace": "traces/walk.csv"}},
                 base_dir=Path("configs"))
    with pytest.raises(ConfigError) as err:
        gravity_source(cfg)
    assert str(err.value) == message.format(f="configs/traces/walk.csv")
    assert "\n" not in str(err.value)


def test_trace_missing_file_and_extra_columns(tmp_path):
    with pytest.raises(ConfigError, match=r"nope\.csv: no such trace file"):
        gravity_source(Config({"gravity": {"source": "trace", "trace": "nope.csv"}},
                              base_dir=tmp_path))
    # Extra columns (gyro, temperature) and any column order are fine; CRLF and spaces too.
    path = tmp_path / "extra.csv"
    path.write_bytes(b"ms , az,gx, t,ax,ay\r\n5, 1.0, 3, 0.0, 0.5, 0\r\n")
    tr = read_trace(path)
    np.testing.assert_array_equal(tr.t, [0.0])
    np.testing.assert_array_equal(tr.acc, [[0.5, 0.0, 1.0]])


# --- a torn last line: a file still being written, or cut off ---------------------------------


def test_a_trace_with_a_torn_last_line_plays_without_it_and_warns_once(tmp_path, capsys):
    path = tmp_path / "walk.csv"
    path.write_text("t,ax,ay,az\n0,0,0,1\n0.01,0.5,0,1\n0.02,0.7,0")  # cut mid-row
    cfg = Config({"gravity": {"source": "trace", "trace": "walk.csv"}}, base_dir=tmp_path)
    src = gravity_source(cfg)
    np.testing.assert_array_equal(src.trace.t, [0.0, 0.01])
    err = capsys.readouterr().err
    assert err == (f"taichi-pbf: warning: {path}:4: ignored the torn last line '0.02,0.7,0' "
                   "(no line end: the file is still being written, or was cut off; expected 4 "
                   "columns (t,ax,ay,az), got 3)\n")
    for torn in ("0.02,0.7,0,", "0.02,0.7,0,1e", "0.02,0.7,0,-", "0.0"):  # each way a row breaks
        path.write_text("t,ax,ay,az\n0,0,0,1\n0.01,0.5,0,1\n" + torn)
        assert len(read_trace(path).t) == 2
        assert capsys.readouterr().err.count("\n") == 1
    # A complete last row without a line end (a hand-written file) is kept, without a word.
    path.write_text("t,ax,ay,az\n0,0,0,1\n0.01,0.5,0,1")
    assert len(read_trace(path).t) == 2 and capsys.readouterr().err == ""


@pytest.mark.parametrize("text,message", [
    ("t,ax,ay,az\n0,0,0,1\n0.01,0.5,0\n0.02,0,0,1\n",
     "{f}:3: expected 4 columns (t,ax,ay,az), got 3"),
    # torn in the middle, and the file torn at its end too: the middle one is still an error
    ("t,ax,ay,az\n0,0,0,1\n0.01,0.5,0,1e\n0.02,0,0,1\n0.03,0,",
     "{f}:3: column 4 (az): '1e' is not a number"),
])
def test_a_torn_line_before_the_last_is_a_one_line_error(tmp_path, text, message):
    path = tmp_path / "walk.csv"
    path.write_text(text)
    with pytest.raises(ConfigError) as err:
        read_trace(path)
    assert str(err.value) == message.format(f=path) and "\n" not in str(err.value)


def test_a_recorded_gravity_file_torn_mid_write_replays_the_whole_rows(tmp_path, capsys):
    from taichi_pbf.gravity import read_recorded

    path = tmp_path / "gravity.csv"
    head = "# gravity of every step\nstep,gx,gy\n0,0.0,-100.0\n1,0.0,-100.0\n"
    # "2,50.0,-86.6025390625" caught mid-write: it parses, but is not the row that was meant.
    path.write_text(head + "2,50.0,-86.60")
    g = read_recorded(path)
    assert g.tolist() == [[0.0, -100.0], [0.0, -100.0]]
    err = capsys.readouterr().err
    assert err == (f"taichi-pbf: warning: {path}:5: ignored the torn last line '2,50.0,-86.60' "
                   "(no line end: the file is still being written, or was cut off)\n")
    cfg = Config({"gravity": {"source": "recorded", "recorded": "gravity.csv"}},
                 base_dir=tmp_path)
    assert gravity_source(cfg).gravity.shape == (2, 2)
    capsys.readouterr()
    # Torn in the middle (a file put together from pieces): one line naming file and line.
    path.write_text(head + "2,50.0\n3,0.0,-100.0\n")
    with pytest.raises(ConfigError) as e:
        read_recorded(path)
    assert str(e.value) == f"{path}:5: expected 3 columns (step,gx,gy), got 2"
    # Whole rows only, and the header torn: errors as before, naming the line.
    path.write_text("# gravity\nstep,g")
    with pytest.raises(ConfigError, match=r"gravity\.csv:2: expected the header step,gx,gy"):
        read_recorded(path)
    path.write_text("step,gx,gy\n0,1")
    with pytest.raises(ConfigError, match="no steps"):
        read_recorded(path)
    assert "ignored the torn last line" in capsys.readouterr().err


# --- the shipped synthetic trace and configs ------------------------------------------------


def test_synthetic_trace_is_reproducible_and_tells_its_story(tmp_path):
    import importlib.util

    spec = importlib.util.spec_from_file_location("mk", ROOT / "scripts/make_synthetic_trace.py")
    mk = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mk)
    mk.write(tmp_path / "walk.csv")
    shipped = ROOT / "configs/traces/walk_synthetic.csv"
    assert (tmp_path / "walk.csv").read_bytes() == shipped.read_bytes()
    assert "SYNTHETIC" in shipped.read_text().splitlines()[0]

    cfg = load_config(ROOT / "configs/trace.yaml")
    src = gravity_source(cfg)
    assert isinstance(src, TraceGravity) and src.duration == pytest.approx(16.0, abs=0.01)
    standing = src.at(np.arange(0.2, 1.8, 0.01))
    walking = src.at(np.arange(3.0, 9.0, 0.01))
    flat = src.at(np.arange(12.5, 15.9, 0.01))
    assert np.abs(standing[:, 0]).max() < 3 and np.abs(standing[:, 1] + 100).max() < 3
    assert np.ptp(walking[:, 0]) > 20 and np.ptp(walking[:, 1]) > 20  # sway and bounce
    spectrum = np.abs(np.fft.rfft(walking[:, 1] - walking[:, 1].mean()))
    freqs = np.fft.rfftfreq(len(walking), 0.01)
    assert freqs[np.argmax(spectrum)] == pytest.approx(2.0, abs=0.2)  # the step frequency
    assert np.linalg.norm(flat, axis=1).max() < 3  # only the sensor's zero-g offsets left


def test_shipped_configs_give_their_documented_gravity():
    tilt = gravity_source(load_config(ROOT / "configs/tilt.yaml"))
    angle, _ = tilt.angle_magnitude([0.0, 1.0, 1.5, 2.5, 3.5, 4.0, 6.0])
    np.testing.assert_allclose(angle, [-90, -90, -120, -120, -195, -270, -270])
    g = tilt.at([2.5, 3.5, 6.0])
    np.testing.assert_allclose(g[0], [-50, -100 * C30], atol=1e-3)  # 30 degrees to the left
    assert g[1][0] < -90  # half-way to upside down, the left wall is the floor
    np.testing.assert_allclose(g[2], [0, 100], atol=1e-3)
    shake = load_config(ROOT / "configs/shake.yaml")
    np.testing.assert_allclose(gravity_source(shake).at([0.125]), [[30, -100]], atol=1e-3)
    assert load_config(ROOT / "configs/trace.yaml").output.frames == 960


# --- the fluid under these sources -----------------------------------------------------------


def com(sim, b=0):
    return sim.positions(b).mean(axis=0)


def test_tilting_90_degrees_moves_the_fluid_to_the_new_lowest_wall():
    """Settled at the bottom (2 s), gravity turns to +x: the centre of mass must reach x = 6
    (the right half of the box; settled against the right wall it sits near 6.6) within 0.6 s,
    and the fluid stays there."""
    cfg = Config({"gravity": {"source": "keyframes", "interpolation": "linear", "keyframes": [
        {"t": 0.0, "angle": -90}, {"t": 2.0, "angle": -90}, {"t": 2.0, "angle": 0}]}})
    src = gravity_source(cfg)
    sim = Simulation(cfg)
    assert sim.n == 128
    run(sim, src, 2.0)
    x0 = com(sim)[0]
    assert abs(x0 - 4.0) < 0.5  # settled across the floor
    xs = np.array(run(sim, src, 1.5, sims=lambda s: com(s)[0]))
    t_reach = (np.argmax(xs >= 6.0) + 1) * DT
    assert xs.max() >= 6.0
    free_fall = math.sqrt(2 * (6.0 - x0) / 100.0)  # the COM alone, from rest, under g
    print(f"tilt: COM x {x0:.2f} -> 6.0 in {t_reach:.2f} s (free fall {free_fall:.2f} s); "
          f"after 1.5 s: {xs[-1]:.2f}")
    assert 0.5 * free_fall < t_reach < 0.6
    p = sim.positions()
    assert xs[-1] > 6.2 and np.mean(p[:, 0] > 4.0) > 0.95


def test_upside_down_collects_the_fluid_at_the_top():
    """-90 -> 90 over 1 s (linear, through 0: the right wall is the floor half-way), then held:
    after 3 s the fluid lies against the top wall."""
    cfg = Config({"gravity": {"source": "keyframes", "interpolation": "linear", "keyframes": [
        {"t": 0.0, "angle": -90}, {"t": 1.0, "angle": 90}]}})
    src = gravity_source(cfg)
    sim = Simulation(cfg)
    path = np.array(run(sim, src, 3.0, every=5, sims=com))
    print(f"upside down: max COM x {path[:, 0].max():.2f}, final COM {path[-1].round(2)}")
    assert path[:40, 0].max() > 5.0  # went by the right wall, as the angle interpolation says
    p = sim.positions()
    assert path[-1, 1] > 5.5 and np.mean(p[:, 1] > 4.0) > 0.95


def test_lying_flat_trace_leaves_the_fluid_without_a_preferred_wall(tmp_path):
    """A trace, default mapping: upright (+1 g on IMU Z) for 3 s, then lying flat (-1 g on IMU
    Y, normal to the patch). Flat, the in-plane gravity is exactly zero: compared with a patch
    kept upright, the fluid leaves the floor and spreads, and no side wall draws it."""
    rows = ["t,ax,ay,az"] + [f"{k * 0.01:.2f},0,0,16384" for k in range(300)]
    rows += [f"{k * 0.01:.2f},0,-16384,0" for k in range(300, 500)]
    flat = trace_source(tmp_path, rows, trace_units="raw", trace_loop=False)
    upright = source(angle=-90)
    cfg = Config()
    sim = Simulation([cfg, cfg])
    run(sim, [flat, upright], 3.0)
    np.testing.assert_array_equal(sim.positions(0), sim.positions(1))
    np.testing.assert_array_equal(flat.at(step_times(sim.steps, 100, DT)), 0.0)
    run(sim, [flat, upright], 1.0)
    p, ref = sim.positions(0), sim.positions(1)
    floor, floor_ref = np.mean(p[:, 1] < 1.0), np.mean(ref[:, 1] < 1.0)
    near_side = max(np.mean(p[:, 0] < 1.0), np.mean(p[:, 0] > 7.0))
    print(f"flat: COM {p.mean(0).round(2)} (upright {ref.mean(0).round(2)}), std y "
          f"{p[:, 1].std():.2f} ({ref[:, 1].std():.2f}), on the floor {floor:.2f} "
          f"({floor_ref:.2f}), nearest a side wall {near_side:.2f}")
    assert abs(p[:, 0].mean() - 4.0) < 0.6
    assert p[:, 1].std() > 1.1 * ref[:, 1].std()  # spread out
    assert floor < 0.5 * floor_ref  # off the floor
    assert near_side < 0.25 and p[:, 1].mean() < 5.5  # no side wall, not the top either


# --- the solver's pushes and moving obstacles ------------------------------------------------


def test_push_displaces_particles_outward_during_its_window_only():
    """A 10 g push centred in the settled pool, 1.0 <= t < 1.2 s: nothing differs before the
    window, the particles near the centre move outward and leave a hole during it, the hole
    fills again after it (while a push that goes on keeps it open)."""
    centre = np.array([4.0, 1.5])
    push = {"center": centre.tolist(), "radius": 1.5, "strength": 1000.0, "t0": 1.0}
    cfgs = [Config(), Config({"interaction": {"pushes": [{**push, "t1": 1.2}]}}),
            Config({"interaction": {"pushes": [{**push, "t1": 5.0}]}})]
    sim = Simulation(cfgs)

    def dist(b):
        return np.linalg.norm(sim.positions(b) - centre, axis=1)

    def hole(b):  # particles within 0.75 of the centre
        return int(np.sum(dist(b) < 0.75))

    sim.step(99)  # steps starting at t = 0 .. 0.98: before the window nothing differs
    np.testing.assert_array_equal(sim.positions(0), sim.positions(1))
    np.testing.assert_array_equal(sim.positions(0), sim.positions(2))
    sim.step(1)
    near = dist(0) < 1.0
    assert near.sum() >= 8 and hole(0) >= 5
    sim.step(15)  # t = 1.15, inside both windows
    np.testing.assert_array_equal(sim.positions(1), sim.positions(2))
    outward = (dist(1) - dist(0))[near]
    print(f"push: {near.sum()} particles near the centre moved out by {outward.mean():.2f} "
          f"units in 0.15 s; within 0.75: {hole(1)} (no push: {hole(0)})")
    # The pool still sloshes at t = 1 s (the reference's rules damp little), so a few of the
    # particles near the centre drift inward in the unpushed run's frame anyway.
    assert outward.mean() > 0.3 and np.mean(outward > 0) > 0.8
    assert hole(1) <= 1 and hole(0) >= 5
    sim.step(35)  # t = 1.5: the short push ended at 1.2, the long one goes on
    print(f"push: at t = 1.5 within 0.75: ended {hole(1)}, going on {hole(2)}, none {hole(0)}")
    assert hole(1) >= hole(0) - 2 and hole(2) <= 1


def test_oscillating_obstacle_never_has_particles_inside():
    obstacles = [
        {"lower": [3.0, 0.0], "upper": [5.0, 2.0], "amplitude": [1.5, 0.0], "frequency": 1.0},
        {"lower": [2.5, 3.5], "upper": [5.5, 4.5], "amplitude": [0.0, 2.0], "frequency": 0.75},
    ]
    cfgs = [Config({"scene": {"obstacles": [o]}}) for o in obstacles]
    sim = Simulation(cfgs)
    touching = [0, 0]
    margin = 1e-3
    for _ in range(250):
        sim.step(1)
        t = sim.time
        for b, o in enumerate(obstacles):
            shift = np.array(o["amplitude"]) * math.sin(2 * math.pi * o["frequency"] * t)
            lo, hi = np.array(o["lower"]) + shift, np.array(o["upper"]) + shift
            p = sim.positions(b)
            inside = np.all((p > lo + margin) & (p < hi - margin), axis=1)
            assert not inside.any(), f"obstacle {b} holds {np.flatnonzero(inside)} at t={t}"
            touching[b] += int(np.sum(np.all((p > lo - 0.05) & (p < hi + 0.05), axis=1)))
    print(f"obstacles: particle-steps in contact {touching}")
    assert min(touching) > 100  # the fluid really meets the moving boxes
