"""Measuring the firmware in QEMU: builds, sizes, instruction counts (`-icount`)."""

from __future__ import annotations

import math
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

from ..config import Config
from ..scene import initial_positions
from .folder import SOURCES, source_dir
from .golden import gentle_start
from .headers import config_header

TABLE_N = (64, 128, 256, 512)
TABLE_ITERATIONS = (1, 2, 3, 4)
QEMU_TIMEOUT_S = 120


def missing_tools() -> list[str]:
    """The cross tools `make arm` and `make emulate` need that are not on PATH."""
    return [t for t in ("arm-none-eabi-gcc", "arm-none-eabi-size", "qemu-system-arm", "make")
            if shutil.which(t) is None]


def _make(folder: Path, target: str) -> str:
    try:
        proc = subprocess.run(["make", "-s", "-C", str(folder), target], capture_output=True,
                              text=True, timeout=QEMU_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        raise RuntimeError(f"make {target} in {folder} took more than {QEMU_TIMEOUT_S} s") from None
    if proc.returncode != 0 or "No such file" in proc.stderr:
        raise RuntimeError(f"make {target} in {folder} failed:\n{proc.stdout}{proc.stderr}")
    return proc.stdout


def parse_sizes(text: str) -> dict:
    m = re.search(r"solver \+ LED stage.*?flash (\d+) bytes, RAM (\d+) bytes", text)
    g = re.search(r"golden test image.*?flash (\d+) bytes, RAM (\d+) bytes", text)
    if not (m and g):
        raise RuntimeError(f"make arm printed no sizes:\n{text}")
    return {"flash": int(m[1]), "ram": int(m[2]), "image_flash": int(g[1]),
            "image_ram": int(g[2])}


def parse_emulate(text: str) -> dict:
    m = re.search(r"instructions: (\d+) per step, (\d+) per LED frame, (\d+) per frame", text)
    if not m or "golden: PASS" not in text:
        raise RuntimeError(f"make emulate did not pass:\n{text}")
    return {"step": int(m[1]), "led": int(m[2]), "frame": int(m[3])}


def bench_config(cfg: Config, n: int) -> Config:
    """The config's fluid at another resolution: the same box and fluid area, n particles at rest
    density on the floor, mass and h scaled so each particle keeps its number of neighbours."""
    n0 = len(initial_positions(cfg))
    ratio = n0 / n
    scaled = cfg.replace({"sim.mass": cfg.sim.mass * ratio, "sim.h": cfg.sim.h * math.sqrt(ratio),
                          "scene.blocks": [],
                          "scene.fills": [{"lower": [0.0, 0.0], "upper": list(cfg.sim.box),
                                           "n": n}]})
    return scaled


def measure_table(cfg: Config) -> dict:
    """Instructions per step (iterations 1-4) and per LED frame for each N of the table, each
    built from the source folder into a scratch folder and run under QEMU."""
    table = {}
    with tempfile.TemporaryDirectory(prefix="taichi-pbf-bench-") as tmp:
        for n in TABLE_N:
            folder = Path(tmp) / f"n{n}"
            folder.mkdir()
            bc = bench_config(cfg, n)
            for name in SOURCES:
                shutil.copy(source_dir() / name, folder / name)
            (folder / "fluid_config.h").write_text(config_header(bc, gentle_start(bc)))
            (folder / "golden.h").write_text("")
            text = _make(folder, "bench") + _make(folder, "size")
            sizes = re.search(r"solver \+ LED stage.*?flash (\d+) bytes, RAM (\d+) bytes", text)
            row = {"flash": int(sizes[1]), "ram": int(sizes[2])}
            for it, val in re.findall(r"^bench \d+ (\w+) (\d+)$", text, re.M):
                row[it] = int(val)
            table[n] = row
    return table


def measure_folder(cfg: Config, out: Path) -> dict:
    missing = missing_tools()
    if missing:
        return {"missing": missing}
    figures = parse_sizes(_make(out, "arm"))
    figures["emulate"] = parse_emulate(_make(out, "emulate"))
    figures["table"] = measure_table(cfg)
    return figures
