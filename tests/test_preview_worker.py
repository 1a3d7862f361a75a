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


def drawn_here(cfgs, folders):
    """Every picture of these configs' frames drawn and encoded in this process, one batch."""
    stages = [run_module.led_stage(c) for c in cfgs]
    views = [Views(c, s, f) for c, s, f in zip(cfgs, stages, folders, strict=True)]
    clock = dict.fromkeys(("simulate", "readback", "leds"), 0.0)
    for frames in run_module.frames(cfgs, Simulation(cfgs), stages, clock):
        for fr, v, c in zip(frames, views, cfgs, strict=True):
            if fr.index % c.render.stride == 0:
                v.add(fr)
    return [sorted(v.close(f)) for v, f in zip(views, folders, strict=True)]


def test_a_run_writes_the_bytes_that_one_process_draws(tmp_path):
    out = tmp_path / "split"
    assert main(["run", str(PATCH), "--frames", "24", "--out", str(out), "--quiet"]) == 0
    cfg = load_config(PATCH).replace({"output.frames": 24})
    alone = tmp_path / "alone"
    alone.mkdir()
    assert drawn_here([cfg], [alone]) == [sorted(FILES)]
    for name in FILES:
        assert (out / name).read_bytes() == (alone / name).read_bytes(), name


def test_a_batch_s_runs_share_the_worker_frame_by_frame_and_keep_their_own_files(tmp_path):
    base = load_config(PATCH)
    cfgs = [base.replace({"output.frames": 16, "render.height": height, "sim.tensile_k": tk})
            for height, tk in ((96, 0.001), (128, 0.002))]
    outs = [tmp_path / f"run{k}" for k in range(2)]
    results = run_module.run_batch(cfgs, outs, progress=False)
    assert all(r.error is None for r in results)
    here = [tmp_path / f"here{k}" for k in range(2)]
    for f in here:
        f.mkdir()
    assert drawn_here(cfgs, here) == [sorted(FILES)] * 2
    for out, alone in zip(outs, here, strict=True):
        for name in FILES:
            assert (out / name).read_bytes() == (alone / name).read_bytes(), (out, name)
    # Different sizes: a frame handed to the wrong run's views would have failed or shown.
    assert (outs[0] / "field.gif").read_bytes() != (outs[1] / "field.gif").read_bytes()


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


class _FailsToUnpickle:
    """A request whose unpickling raises what no pickle error is (as a half-imported module
    did, on the worker's reader thread)."""

    def __reduce__(self):
        return (getattr, (0, "no_such_attribute"))


def test_a_request_the_worker_cannot_read_ends_it_with_its_reason():
    # The reader thread used to die silently on it: the worker then waited for requests for
    # ever, and its parent on a full pipe.
    import concurrent.futures

    worker = preview_worker._Worker()
    pool = concurrent.futures.ThreadPoolExecutor(1)
    try:
        asked = pool.submit(worker.ask, _FailsToUnpickle())
        err = asked.exception(timeout=120)  # a hang fails here instead of hanging the suite
        assert isinstance(err, preview_worker.PreviewWorkerError)
        assert "no attribute 'no_such_attribute'" in str(err)
        assert worker.proc.wait(timeout=60) == 0
    finally:
        worker.proc.kill()
        pool.shutdown(wait=False)
