"""Tests for taichi_pbf.leds.export: npz, C header, ledmap.json, power CSV; atomic writes."""

import json
import os
import re
import shutil
import subprocess

import numpy as np
import pytest

from taichi_pbf import atomic
from taichi_pbf.config import Config
from taichi_pbf.leds import LedStage, export, read_ledmap


def make_frames(n=5, shape="rect"):
    leds = Config({"leds": dict(width=6, height=4, mode="density", palette="level",
                                colors=[[0, 0, 40], [30, 90, 255]], gamma=2.6,
                                color_order="GRB", shape=shape, start="bottom-left")}).leds
    stage = LedStage(leds, box=(6.0, 4.0), h=1.0, mass=0.25, rest_density=1.0)
    rng = np.random.default_rng(11)
    frames = [stage.frame(rng.uniform(0, [6, 4], size=(60, 2))) for _ in range(n)]
    return stage, frames


def test_write_leds_npz(tmp_path):
    stage, frames = make_frames()
    path = tmp_path / "leds.npz"
    export.write_leds_npz(path, frames)
    with np.load(path) as z:
        assert sorted(z.files) == ["current_ma", "index", "rgb", "wire"]
        assert z["rgb"].shape == (5, 4, 6, 3) and z["rgb"].dtype == np.uint8
        assert z["wire"].shape == (5, 72) and z["wire"].dtype == np.uint8
        assert z["index"].shape == (4, 6) and z["index"].dtype == np.int32
        assert z["current_ma"].shape == (5,) and z["current_ma"].dtype == np.float64
        for k, f in enumerate(frames):
            np.testing.assert_array_equal(z["rgb"][k], f.rgb)
            np.testing.assert_array_equal(z["wire"][k], f.wire)
            assert z["current_ma"][k] == f.current_ma
        np.testing.assert_array_equal(z["index"], stage.index)
    assert os.listdir(tmp_path) == ["leds.npz"]
    with pytest.raises(ValueError):
        export.write_leds_npz(tmp_path / "none.npz", [])


def _parse_header(text):
    defines = dict(re.findall(r"^#define (LED_\w+) (\S+)$", text, flags=re.M))
    body = text.split("led_frames[LED_FRAMES][LED_COUNT*3] = {", 1)[1].rsplit("};", 1)[0]
    body = re.sub(r"/\*.*?\*/", "", body)
    frames = [[int(v, 16) for v in re.findall(r"0x[0-9a-f]{2}", block)]
              for block in re.findall(r"\{([^{}]*)\}", body)]
    return defines, frames


def test_write_header(tmp_path):
    stage, frames = make_frames(3)
    path = tmp_path / "led_frames.h"
    export.write_header(path, frames, fps=30)
    text = path.read_text()
    assert "static const uint8_t led_frames[LED_FRAMES][LED_COUNT*3] = {" in text
    assert "#include <stdint.h>" in text
    defines, body = _parse_header(text)
    assert defines["LED_WIDTH"] == "6" and defines["LED_HEIGHT"] == "4"
    assert defines["LED_COUNT"] == "24" and defines["LED_FRAMES"] == "3"
    assert defines["LED_FPS"] == "30" and defines["LED_COLOR_ORDER"] == '"GRB"'
    assert body == [f.wire.tolist() for f in frames]
    # also from a raw wire array, with a fractional fps
    wire = np.stack([f.wire for f in frames])
    export.write_header(tmp_path / "raw.h", wire, fps=29.97, width=6, height=4)
    defines, body = _parse_header((tmp_path / "raw.h").read_text())
    assert defines["LED_FPS"] == "29.97"
    assert body == wire.tolist()
    with pytest.raises(ValueError):
        export.write_header(tmp_path / "x.h", wire, fps=30)  # width/height missing
    with pytest.raises(ValueError):
        export.write_header(tmp_path / "x.h", [], fps=30)


@pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None,
                    reason="no C compiler")
def test_header_compiles_and_holds_the_bytes(tmp_path):
    _, frames = make_frames(2, shape="round")
    export.write_header(tmp_path / "led_frames.h", frames, fps=25)
    src = tmp_path / "main.c"
    src.write_text(
        '#include <stdio.h>\n#include "led_frames.h"\n'
        "int main(void) {\n  unsigned s = 0;\n  for (int f = 0; f < LED_FRAMES; f++) {\n"
        "    for (int i = 0; i < LED_COUNT * 3; i++) { s = s * 31u + led_frames[f][i]; }\n"
        '  }\n  printf("%d %d %u\\n", LED_COUNT, LED_FRAMES, s);\n  return 0;\n}\n')
    cc = shutil.which("cc") or shutil.which("gcc")
    exe = tmp_path / "main"
    subprocess.run([cc, "-std=c99", "-Wall", "-Werror", "-o", str(exe), str(src)], check=True,
                   capture_output=True, timeout=60)
    out = subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout.split()
    expect = 0
    for f in frames:
        for b in f.wire.tolist():
            expect = (expect * 31 + b) % 2**32
    assert out == [str(frames[0].wire.size // 3), "2", str(expect)]


def test_write_ledmap_round_trip(tmp_path):
    stage, _ = make_frames(1, shape="round")
    path = tmp_path / "ledmap.json"
    export.write_ledmap(path, stage.index, name="round patch")
    obj = json.loads(path.read_text())
    assert obj["n"] == "round patch" and obj["width"] == 6 and obj["height"] == 4
    assert obj["map"] == stage.index.ravel().tolist()
    assert -1 in obj["map"]
    np.testing.assert_array_equal(read_ledmap(path), stage.index)


def test_write_power_csv(tmp_path):
    path = tmp_path / "power.csv"
    export.write_power_csv(path, [0.0, 1 / 30, 2 / 30], [704.0, 650.25, 64.0])
    assert path.read_text() == ("frame,t,mA\n0,0.000000,704.000\n1,0.033333,650.250\n"
                                "2,0.066667,64.000\n")
    with pytest.raises(ValueError):
        export.write_power_csv(path, [0.0], [1.0, 2.0])
    assert path.read_text().startswith("frame,t,mA\n0,")  # untouched by the failed call


def test_atomic_write_keeps_old_file_on_error(tmp_path):
    path = tmp_path / "out.txt"
    atomic.write_text(path, "old\n")
    with pytest.raises(RuntimeError):
        with atomic.atomic_open(path, "w", encoding="utf-8") as f:
            f.write("half-written")
            raise RuntimeError("boom")
    assert path.read_text() == "old\n"
    assert os.listdir(tmp_path) == ["out.txt"]  # no temp file left behind
    atomic.write_bytes(path, b"new")
    assert path.read_bytes() == b"new"
    assert os.listdir(tmp_path) == ["out.txt"]
    assert (os.stat(path).st_mode & 0o777) == (0o666 & ~atomic.UMASK)
