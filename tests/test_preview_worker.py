"""The preview worker: a run's pictures drawn over two processes are the pictures drawn in one,
and a worker that dies is one line and leaves no file behind."""

import os
import signal
from pathlib import Path

from taichi_pbf import preview_worker
from taichi_pbf import run as run_module
from taichi_pbf.cli import main
from taichi_pbf.config import load_config
from taichi_pbf.previews import Views
from taichi_pbf.solver import Simulation

ROOT = Path(__file__).resolve().parents[1]
PATCH = ROOT / "configs" / "patch.yaml"
FILES = ("field.gif", "leds.gif", "side_by_side.gif", "preview.png")


def test_a_run_writes_the_bytes_that_one_process_draws(tmp_path):
    out = tmp_path / "split"
    assert main(["run", str(PATCH), "--frames", "24", "--out", str(out), "--quiet"]) == 0
    # The same frames, every picture drawn and encoded here, in this process.
    cfg = load_config(PATCH).replace({"output.frames": 24})
    alone = tmp_path / "alone"
    alone.mkdir()
    stage = run_module.led_stage(cfg)
    views = Views(cfg, stage, alone)
    clock = dict.fromkeys(("simulate", "readback", "leds"), 0.0)
    for (fr,) in run_module.frames([cfg], Simulation([cfg]), [stage], clock):
        if fr.index % cfg.render.stride == 0:
            views.add(fr)
    assert sorted(views.close(alone)) == sorted(FILES)
    for name in FILES:
        assert (out / name).read_bytes() == (alone / name).read_bytes(), name


def test_a_killed_worker_stops_the_run_in_one_line_and_leaves_nothing(tmp_path, monkeypatch,
                                                                       capsys):
    real_add = preview_worker.RemoteViews.add
    calls = {"n": 0}

    def add_after_the_worker_died(self, fr):
        calls["n"] += 1
        if calls["n"] == 3:
            proc = self._worker.proc
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)
        real_add(self, fr)

    monkeypatch.setattr(preview_worker.RemoteViews, "add", add_after_the_worker_died)
    out = tmp_path / "killed"
    assert main(["run", str(PATCH), "--frames", "20", "--out", str(out), "--quiet"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("taichi-pbf: error: the preview worker ended (exit code -9)")
    assert err.count("\n") == 1
    assert list(out.iterdir()) == []  # nor the worker's temporary files
    monkeypatch.undo()
    # The next run gets a worker of its own.
    assert main(["run", str(PATCH), "--frames", "4", "--out", str(tmp_path / "next"),
                 "--quiet"]) == 0
