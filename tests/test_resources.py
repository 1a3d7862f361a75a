"""Resources are checked from the validated config before anything is allocated: values that
are each in range but together ask for more than Taichi or the machine can hold are one line
naming the keys and the estimate; the estimate itself tracks the solver and real run folders."""

import io
import sys
from pathlib import Path

import pytest

from taichi_pbf import geometry, inputs, machine, resources
from taichi_pbf.cli import main
from taichi_pbf.config import Config
from taichi_pbf.errors import ConfigError
from taichi_pbf.progress import Progress
from taichi_pbf.run import run
from taichi_pbf.solver import Simulation

ROOT = Path(__file__).resolve().parents[1]
PATCH = str(ROOT / "configs" / "patch.yaml")


@pytest.mark.parametrize("raw", [
    {},  # the patch: 128 particles
    {"sim": {"h": 0.5, "mass": 0.01},
     "scene": {"blocks": [{"origin": [0.2, 0.2], "count": [40, 30], "spacing": 0.1}]}},
    {"sim": {"box": [40.0, 20.0], "h": 0.3, "mass": 0.02},
     "scene": {"blocks": [], "fills": [{"lower": [0, 0], "upper": [20, 10], "n": 5000}]}},
    {"sim": {"h": 2.0, "rest_density": 4.0}},  # a wide neighbour table
])
def test_the_solver_estimate_is_within_a_factor_2_of_what_it_allocates(raw):
    cfg = Config(raw)
    measured = Simulation(cfg).memory_bytes()
    estimated = resources.solver_bytes([cfg])
    assert measured / 2 <= estimated <= measured * 2, (estimated, measured)


def test_a_batch_estimate_is_within_a_factor_2_too():
    cfgs = [Config({"sim": {"iterations": i}}) for i in (1, 2, 3)] + [
        Config({"sim": {"h": 1.5}})]
    measured = Simulation(cfgs).memory_bytes()
    assert measured / 2 <= resources.solver_bytes(cfgs) <= measured * 2


@pytest.mark.parametrize("key,value,message", [
    ("sim.h", "1000", "sim.h = 1000, sim.rest_density = 1, sim.mass = 0.25: the neighbour "
                      "table would need 1.81e+07 slots per particle x 128 particles"),
    ("sim.rest_density", "1e12", "the neighbour table would need 1.81e+13 slots per particle"),
    ("sim.h", "0.0001", "sim.box = [8, 8], sim.h = 0.0001: 4.44e+09 binning cells"),
    ("output.frames", "1000000000000", "output.frames, leds.width, leds.height: this run needs "
                                       "about"),
])
def test_values_in_range_that_no_run_could_hold_are_one_line(capsys, key, value, message):
    code = main(["run", PATCH, "--quiet", "--out", "/nonexistent/never-made", "--set",
                 f"{key}={value}"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err, err
    assert message in err, err
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        Config({key.split(".")[0]: {key.split(".")[1]: float(value)}})


def test_an_animation_wider_than_a_gif_allows_is_refused():
    raw = {"sim": {"box": [100.0, 1.0]}, "render": {"height": 4096},
           "scene": {"blocks": [{"origin": [0.1, 0.1], "count": [2, 2]}]}}
    with pytest.raises(ConfigError, match=r"render\.height, sim\.box: the field view would be "
                                          r"4.1e\+05 px wide"):
        Config(raw)
    # Without animations the preview still is drawn, and its memory is what refuses it.
    with pytest.raises(ConfigError, match=r"render\.height, sim\.box: this run needs about .* "
                                          r"for the previews \(409600 x 4096 px field view\)"):
        Config({**raw, "render": {"height": 4096, "gif": False}})


def test_max_memory_refuses_runs_and_sweeps_naming_keys_and_estimate(tmp_path, capsys):
    out = tmp_path / "o"
    code = main(["run", PATCH, "--quiet", "--out", str(out), "--max-memory", "200M",
                 "--set", "output.particles=true", "--set", "output.frames=2000000"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1, err
    assert err.startswith("taichi-pbf: error: output.frames, leds.width, leds.height, "
                          "output.particles: this run needs about ")
    assert "more than the 200 MiB allowed by --max-memory" in err
    assert not out.exists()
    spec = tmp_path / "spec.yaml"
    spec.write_text(f"base: {PATCH}\nset:\n  output.frames: 4000\ngrid:\n"
                    "  sim.iterations: [1, 2, 3, 4, 5, 6, 7, 8]\n")
    code = main(["sweep", str(spec), "--quiet", "--out", str(tmp_path / "s"),
                 "--max-memory", "300M"])
    err = capsys.readouterr().err
    assert code == 2 and "the sweep: its largest batch (8 runs) needs about" in err, err
    assert not (tmp_path / "s").exists()
    code = main(["run", PATCH, "--quiet", "--max-memory", "lots"])
    assert code == 2 and "--max-memory: 'lots' is not a size" in capsys.readouterr().err


@pytest.mark.parametrize("text,size", [("512M", 512 << 20), ("8G", 8 << 30), ("1.5GiB", 3 << 29),
                                       ("2e9", 2_000_000_000), ("10 MB", 10_000_000)])
def test_sizes(text, size):
    assert inputs.parse_size(text, "--max-memory") == size


@pytest.mark.parametrize("text", ["", "-1G", "0", "1X", "nan", "1e99G"])
def test_sizes_that_are_not(text):
    with pytest.raises(ConfigError, match="is not a size"):
        inputs.parse_size(text, "--max-memory")


def test_a_disk_too_small_for_the_run_is_refused_before_it_starts(tmp_path, monkeypatch):
    monkeypatch.setattr(resources, "free_disk", lambda path: 100_000.0)
    with pytest.raises(ConfigError, match=r"output\.frames, render\.stride, render\.height: this "
                                          r"run writes about .* more than the 97.7 KiB free"):
        run(Config(), tmp_path / "o", progress=False)
    assert not (tmp_path / "o").exists()


def test_the_disk_estimate_is_within_a_factor_2_of_a_real_run_folder(tmp_path):
    cfg = Config({"output": {"frames": 60, "particles": True}})
    result = run(cfg, tmp_path / "o", progress=False)
    written = sum(p.stat().st_size for p in result.out_dir.iterdir())
    estimated = resources.estimate(cfg).disk_bytes
    assert written / 2 <= estimated <= written * 2, (estimated, written)


def test_the_progress_line_says_the_expected_size(monkeypatch):
    class Tty(io.StringIO):
        def isatty(self):
            return True

    tty = Tty()
    monkeypatch.setattr(sys, "stderr", tty)
    note = resources.estimate(Config()).note()
    bar = Progress(10, True)
    bar.update(10, f"100 steps/s  ({note})")
    assert note.startswith("~") and " RAM, ~" in note and note.endswith(" disk")
    assert f"({note})" in tty.getvalue()


def test_machine_and_free_memory_are_read_and_the_user_limit_wins(monkeypatch):
    total, _ = machine.machine_memory()
    free, _ = machine.free_memory()
    assert 0 < free <= total < float("inf")
    monkeypatch.setenv(machine.MEMORY_ENV, "1000")
    assert machine.free_memory() == (1000.0, "allowed by --max-memory")


def test_a_batch_too_big_for_one_taichi_array_is_refused_though_each_run_fits(monkeypatch):
    monkeypatch.setattr(resources, "TAICHI_MAX_DIM", 100_000)  # instead of 2^31 - 1 configs
    cfg = Config({"sim": {"rest_density": 20.0}})  # 362 slots x 128 particles each
    one = geometry.particle_count(cfg) * resources.neighbour_slots(cfg)
    assert one == 46336
    with pytest.raises(ConfigError, match=r"batch_size: this batch of 4 runs would need 1.85e\+05 "
                                          r"neighbour-table slots"):
        resources.check_run([cfg] * 4, None)
    with pytest.raises(ConfigError, match="a batch of 4 runs would need"):
        resources.check_sweep([[cfg] * 4], Path("."), previews=False)
    resources.check_run([cfg], None)  # alone it fits


def test_the_check_for_simulations_built_directly(monkeypatch):
    cfg = Config()
    resources.check_simulation([cfg] * 3)
    monkeypatch.setenv(machine.MEMORY_ENV, "1000")
    with pytest.raises(ConfigError, match=r"the solver's arrays for 3 simulation\(s\) need about "
                                          r".* KiB, more than the 1000 bytes allowed by"):
        resources.check_simulation([cfg] * 3)
