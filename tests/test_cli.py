"""The main job end to end: `taichi-pbf run`, its run folder, its errors, every shipped config."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from taichi_pbf import run as run_module
from taichi_pbf.cli import main

ROOT = Path(__file__).resolve().parents[1]
PATCH = str(ROOT / "configs" / "patch.yaml")


def run_cli(args, capsys):
    code = main(args)
    out, err = capsys.readouterr()
    return code, out, err


def test_run_writes_the_whole_run_folder(tmp_path, capsys):
    out = tmp_path / "patch"
    code, stdout, err = run_cli(["run", PATCH, "--frames", "12", "--out", str(out)], capsys)
    assert code == 0, err
    assert str(out) in stdout
    for name in ("config.yaml", "metrics.json", "field.gif", "leds.gif", "side_by_side.gif",
                 "preview.png", "leds.npz", "leds.h", "ledmap.json", "power.csv", "layout.png"):
        assert (out / name).stat().st_size > 0, name
    assert not list(out.glob(".*")), "temporary files left behind"
    m = json.loads((out / "metrics.json").read_text())
    assert len(m["frames"]) == 12 and m["frames"][0]["t"] == 0.0
    assert m["summary"]["steps"] == round(11 / 60 / 0.01)
    assert {"simulate", "leds", "render", "write", "total"} <= set(m["wall_time_s"])
    assert m["versions"]["taichi"] == "1.7.4" and m["arch"] == "cpu"
    leds = np.load(out / "leds.npz")
    assert leds["rgb"].shape == (12, 8, 8, 3) and leds["wire"].shape == (12, 192)
    assert leds["index"][7, 0] == 0  # bottom-left start
    with Image.open(out / "side_by_side.gif") as gif:
        assert gif.n_frames == 6  # stride 2
    # The resolved config reproduces the run exactly.
    again = tmp_path / "again"
    assert main(["run", str(out / "config.yaml"), "--out", str(again), "--quiet"]) == 0
    np.testing.assert_array_equal(np.load(again / "leds.npz")["wire"], leds["wire"])


def test_particles_npz_on_request(tmp_path):
    out = tmp_path / "p"
    assert main(["run", PATCH, "--frames", "5", "--out", str(out), "--quiet",
                 "--set", "output.particles=true", "--set", "render.gif=false"]) == 0
    p = np.load(out / "particles.npz")
    assert p["positions"].shape == (5, 128, 2) and p["positions"].dtype == np.float32
    # t is the time of the state shown: whole solver steps nearest to f / fps.
    np.testing.assert_allclose(p["t"], np.round(np.arange(5) / 60 / 0.01) * 0.01, atol=1e-9)
    assert not (out / "field.gif").exists()


@pytest.mark.parametrize("args, message", [
    (["--set", "leds.start=top-centre"], "leds.start: 'top-centre' is not one of top-left"),
    (["--set", "sim.tensil_k=0.1"], "sim.tensil_k: unknown key (did you mean 'tensile_k'?)"),
    (["--set", "sim.dt=abc"], "sim.dt: 'abc' is not a number"),
    (["--set", "sim.iterations=0"], "sim.iterations: 0 is out of range"),
    (["--frames", "0"], "--frames: 0 is out of range"),
])
def test_bad_input_is_one_line_and_exit_2(args, message, capsys, tmp_path):
    code, out, err = run_cli(["run", PATCH, "--out", str(tmp_path), *args], capsys)
    assert code == 2
    assert message in err
    assert err.count("\n") == 1 and "Traceback" not in err


def test_bad_files_are_one_line_and_exit_2(tmp_path, capsys):
    code, _, err = run_cli(["run", str(tmp_path / "nope.yaml")], capsys)
    assert code == 2 and "no such config file" in err and err.count("\n") == 1
    bad = tmp_path / "bad.yaml"
    bad.write_text("sim:\n  h: [1\n")
    code, _, err = run_cli(["run", str(bad)], capsys)
    assert code == 2 and "line 3" in err and err.count("\n") == 1


def test_a_bad_ledmap_is_one_line_and_exit_2(tmp_path, capsys):
    (tmp_path / "map.json").write_text('{"n": "x", "width": 8, "height": 8, "map": [0, 1]}')
    code, _, err = run_cli(["run", PATCH, "--set", f"leds.ledmap={tmp_path / 'map.json'}",
                            "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and err.startswith("taichi-pbf: error: leds.ledmap: ")
    assert err.count("\n") == 1 and "Traceback" not in err


def test_divergence_exits_1_naming_the_frame(tmp_path, capsys):
    cfg = tmp_path / "nan.yaml"
    cfg.write_text("sim: {eps: 0.0}\nscene:\n  blocks:\n"
                   + "    - {origin: [4, 4], count: [1, 1]}\n" * 3)
    code, _, err = run_cli(["run", str(cfg), "--frames", "10", "--out", str(tmp_path / "o")],
                           capsys)
    assert code == 1
    assert "frame 1: simulation diverged at step 1" in err and err.count("\n") == 1


def test_an_interrupted_run_leaves_no_truncated_outputs(tmp_path, monkeypatch):
    calls = {"n": 0}
    real_add = run_module.RemoteViews.add

    def add_then_interrupt(self, fr):
        calls["n"] += 1
        if calls["n"] == 4:
            raise KeyboardInterrupt
        real_add(self, fr)

    monkeypatch.setattr(run_module.RemoteViews, "add", add_then_interrupt)
    out = tmp_path / "killed"
    assert main(["run", PATCH, "--frames", "20", "--out", str(out), "--quiet"]) == 130
    assert list(out.iterdir()) == []  # no GIF stub, no hidden temp file


def test_python_m_entry_point_and_help():
    r = subprocess.run([sys.executable, "-m", "taichi_pbf", "--help"], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0 and "sweep SPEC" in r.stdout and "validate" in r.stdout
    r = subprocess.run([sys.executable, "-m", "taichi_pbf", "run", "--help"],
                       capture_output=True, text=True, timeout=60)
    assert "--frames" in r.stdout and "--set" in r.stdout


RUN_CONFIGS = sorted(p for p in (ROOT / "configs").glob("*.yaml")
                     if not p.name.startswith(("sweep", "tune_")))  # specs, not configs


@pytest.mark.parametrize("path", RUN_CONFIGS, ids=[p.stem for p in RUN_CONFIGS])
def test_every_shipped_config_runs(path, tmp_path):
    out = tmp_path / path.stem
    code = main(["run", str(path), "--frames", "3", "--out", str(out), "--quiet",
                 "--set", "render.height=64"])
    assert code == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "done" and len(m["frames"]) == 3


def test_stream_plays_every_frame_to_a_loopback_ddp_receiver(tmp_path, capsys):
    import socket

    from taichi_pbf.netout.ddp import parse_header

    # The frames a normal run of the same config produces, for comparison byte by byte.
    out = tmp_path / "ref"
    assert main(["run", PATCH, "--frames", "6", "--out", str(out), "--quiet",
                 "--set", "render.gif=false"]) == 0
    leds = np.load(out / "leds.npz")
    index = leds["index"]
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(5.0)
    port = sock.getsockname()[1]
    try:
        code, stdout, _ = run_cli(["stream", PATCH, "--ddp", f"127.0.0.1:{port}",
                                   "--frames", "6"], capsys)
        assert code == 0 and "sent 6 frames" in stdout
        packets = [sock.recvfrom(2048)[0] for _ in range(6)]  # 64 LEDs: one packet a frame
    finally:
        sock.close()
    for f, pkt in enumerate(packets):
        head = parse_header(pkt)
        assert head["push"] and head["offset"] == 0 and head["length"] == 192
        assert head["sequence"] == f + 1
        # Default payload: RGB in wire order (WLED set up as a plain strip applies its GRB).
        want = np.zeros((64, 3), np.uint8)
        want[index.ravel()] = leds["rgb"][f].reshape(64, 3)
        assert pkt[10:] == want.tobytes()


def test_the_program_leaves_taichis_offline_cache_written(tmp_path):
    """The program ends with a frozen heap (cli.main); Taichi writes its offline cache only when
    its program ends, so cli.main ends it first: a second run then loads every kernel."""
    cache = tmp_path / "ticache"
    env = dict(os.environ, TI_OFFLINE_CACHE_FILE_PATH=str(cache))
    r = subprocess.run([sys.executable, "-m", "taichi_pbf", "run", PATCH, "--frames", "2",
                        "--out", str(tmp_path / "run"), "--quiet"], capture_output=True,
                       text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stderr
    assert (cache / "ticache.tcb").is_file()  # the cache's index, written at the end
    assert len(list(cache.glob("*.tic"))) >= 3  # the run's kernels
