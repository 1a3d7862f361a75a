"""The Python API: bad input to Config, run, run_batch, run_sweep and load_spec raises a
one-line ConfigError naming the key path (or argument); no Taichi, NumPy or OS exception."""

from pathlib import Path

import pytest

from taichi_pbf import Config, ConfigError, Simulation
from taichi_pbf.run import run, run_batch
from taichi_pbf.sweep import load_spec, run_sweep

ROOT = Path(__file__).resolve().parents[1]
GRID = {"grid": {"sim.iterations": [1, 2]}}


@pytest.mark.parametrize("call,message", [
    (lambda: Config({"sim": {"h": 1000}}), "sim.h = 1000"),  # in range, too big a table
    (lambda: Config({"sim": {"rest_density": 1e12}}), "sim.rest_density = 1e+12"),
    (lambda: Config({"output": {"frames": float("nan")}}), "output.frames: nan is not"),
    (lambda: Config({"output": {"frames": 10**5000}}), "output.frames: an integer of about"),
    (lambda: Config({"sim": {"h": 10**400}}), "sim.h: an integer of about 400 digits"),
    (lambda: Config({"scene": {"blocks": [{"count": [float("inf"), 2]}]}}),
     "scene.blocks[0].count[0]: inf is not"),
    (lambda: Config({"leds": {"colors": [[0, 0, 0]] * 10**5 + [[1, 2]]}}),
     "leds.colors[100000]: [1, 2] is not [r, g, b]"),
    (lambda: Config().replace({"sim.h": [[[[1]]]]}), "sim.h: [[[[...]]]] is not a number"),
    (lambda: run({"sim": {}}, "/tmp/never"), "run: expected a Config, got dict"),
    (lambda: Simulation(Config(), varying="sim.tensile_k"), "varying: 'sim.tensile_k' is not"),
    (lambda: run(Config(), 12), "--out: 12 is not a folder path"),
    (lambda: run(Config(), "/proc/never/made"), "--out /proc/never/made: cannot create"),
    (lambda: run_batch([Config(), Config({"sim": {"dt": 0.02}})], ["/tmp/a", "/tmp/b"]),
     "run_batch: configs differ"),
    (lambda: run_sweep(12), "sweep: expected a spec file, a mapping or a Sweep, got int"),
    (lambda: run_sweep(GRID, "/proc/never"), "--out /proc/never: cannot create"),
    (lambda: run_sweep(GRID, "/tmp/never", workers="2"), "--workers: '2' is out of range"),
    (lambda: run_sweep(GRID, "/tmp/never", executor="gpu"), "--executor: 'gpu' is not one of"),
    (lambda: run_sweep(ROOT / "nowhere.yaml"), "nowhere.yaml: no such sweep spec"),
    (lambda: load_spec({"grid": {"sim.h": [1000]}}), "grid.sim.h: 1000: sim.h = 1000"),
    (lambda: load_spec({"random": {"n": 10**9, "params": {"sim.h": {"range": [0.5, 1]}}}}),
     "random.n: 1000000000 is more runs than a sweep plans"),
    (lambda: load_spec({"repeats": 10**12}), "repeats: 1000000000000 is more runs"),
    (lambda: load_spec({"grid": {"sim.iterations": list(range(1, 101)),
                                 "leds.brightness": list(range(256)),
                                 "sim.tensile_n": [1, 2, 3, 4, 5, 6, 7, 8]}}),
     "the spec expands to 204800 runs"),
])
def test_bad_input_to_the_api_is_a_config_error(call, message):
    with pytest.raises(ConfigError) as info:
        call()
    assert message in str(info.value) and "\n" not in str(info.value), str(info.value)
    assert not Path("/tmp/never").exists()


def test_a_config_that_validates_can_be_simulated():
    # A wide neighbour table (1.6e6 slots a particle) that passes Config allocates cleanly.
    cfg = Config({"sim": {"h": 1.0, "rest_density": 1e5, "mass": 0.25}, "scene": {"blocks": [
        {"origin": [1.0, 1.0], "count": [2, 2], "spacing": 0.5}]}})
    sim = Simulation(cfg)
    assert sim.memory_bytes() > 4 * 4 * 1e5
