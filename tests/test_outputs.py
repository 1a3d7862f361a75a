"""Every output path: an --out that cannot be made or written (exit 2, one line), two runs in
one folder (the second refuses; a crash leaves no stale lock), a disk that fills partway
(exit 1, one line, no truncated file under a final name), and SIGTERM / Ctrl-C (exit 143 / 130,
nothing truncated; a killed sweep resumes and loses nothing)."""

import json
import os
import resource
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from PIL import Image

from taichi_pbf import outputs
from taichi_pbf.cli import main
from taichi_pbf.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]
PATCH = str(ROOT / "configs" / "patch.yaml")
ENV = dict(os.environ, PYTHONPATH=str(ROOT))


def _one_line(err: str) -> str:
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


def _cli(capsys, *args):
    code = main(["run", PATCH, "--frames", "3", "--quiet", *args])
    return code, _one_line(capsys.readouterr().err)


def _complete(folder: Path) -> None:
    """Every file under a final name is whole; no temporary file is left."""
    if not folder.exists():
        return
    names = sorted(p.name for p in folder.iterdir())
    assert not [n for n in names if n.startswith(".")], names
    for p in folder.iterdir():
        if p.suffix in (".gif", ".png"):
            with Image.open(p) as im:
                for i in range(getattr(im, "n_frames", 1)):
                    im.seek(i)
                    im.load()
        elif p.suffix == ".json":
            json.loads(p.read_text())
        elif p.suffix == ".npz":
            import numpy as np

            with np.load(p) as z:
                [z[k] for k in z.files]


@pytest.mark.parametrize("where,message", [
    ("/proc/taichi-pbf-test/run", "cannot create this folder"),
    ("/sys/kernel/taichi-pbf-test", "cannot create this folder"),
])
def test_an_out_that_cannot_be_made_is_one_line(capsys, where, message):
    code, err = _cli(capsys, "--out", where)
    assert code == 2 and err.startswith(f"taichi-pbf: error: --out {where}: {message}")


def test_a_file_where_the_folder_should_be_is_one_line(tmp_path, capsys):
    (tmp_path / "f").write_text("x")
    code, err = _cli(capsys, "--out", str(tmp_path / "f"))
    assert code == 2 and f"{tmp_path / 'f'} is a file, not a folder" in err
    code, err = _cli(capsys, "--out", str(tmp_path / "f" / "run"))
    assert code == 2 and "is a file, not a folder (in the way of" in err
    code = main(["sweep", str(ROOT / "configs" / "sweep_tensile.yaml"), "--quiet",
                 "--out", str(tmp_path / "f")])
    assert code == 2 and "is a file, not a folder" in _one_line(capsys.readouterr().err)


def test_a_refused_run_leaves_no_empty_folder(tmp_path, capsys):
    out = tmp_path / "a" / "b"
    code, err = _cli(capsys, "--out", str(out), "--max-memory", "1M")
    assert code == 2 and "allowed by --max-memory" in err
    assert not (tmp_path / "a").exists()


def _as_ordinary_user(cmd: list[str]) -> list[str]:
    """root writes into any folder: drop the capabilities that let it, as a user is."""
    if os.geteuid() != 0:
        return cmd
    capsh = shutil.which("capsh")
    if capsh is None:
        pytest.skip("running as root without capsh: no way to make a folder read-only")
    return [capsh, "--drop=cap_dac_override,cap_dac_read_search,cap_fowner", "--", "-c",
            " ".join(f"'{c}'" for c in cmd)]


def test_a_read_only_folder_is_one_line(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    cmd = [sys.executable, "-m", "taichi_pbf", "run", PATCH, "--quiet", "--out", str(ro)]
    proc = subprocess.run(_as_ordinary_user(cmd), capture_output=True, text=True, cwd=ROOT,
                          env=ENV, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr == (f"taichi-pbf: error: --out {ro}: cannot write into this folder: "
                           "permission denied\n")


def test_a_second_writer_into_one_folder_refuses(tmp_path, capsys):
    out = tmp_path / "o"
    with outputs.claim([out]):
        code, err = _cli(capsys, "--out", str(out))
        assert code == 2
        assert err == (f"taichi-pbf: error: --out {out}: another taichi-pbf (pid {os.getpid()}) "
                       "is writing into this folder now; wait for it to finish or choose "
                       "another folder\n")
        with pytest.raises(ConfigError, match="another taichi-pbf"):
            with outputs.claim([out]):
                pass
    # Released: the folder is usable, and the lock file is gone with the claim.
    code, err = main(["run", PATCH, "--frames", "3", "--quiet", "--out", str(out)]), ""
    assert code == 0 and not (out / outputs.LOCK_NAME).exists()


def test_a_crashed_writer_leaves_no_stuck_lock(tmp_path):
    out = tmp_path / "o"
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from taichi_pbf import outputs\n"
         f"with outputs.claim([{str(out)!r}]):\n    print('held', flush=True); time.sleep(60)"],
        stdout=subprocess.PIPE, text=True, cwd=ROOT, env=ENV)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(ConfigError, match=f"pid {holder.pid}"):
            with outputs.claim([out]):
                pass
        holder.kill()  # SIGKILL: no clean-up ran, the lock file stays behind
        holder.wait(10)
    finally:
        if holder.poll() is None:
            holder.kill()
    assert (out / outputs.LOCK_NAME).exists()
    with outputs.claim([out]) as held:
        assert held == [out]


def test_a_disk_that_fills_partway_is_exit_1_one_line_and_no_truncated_file(tmp_path):
    out = tmp_path / "full"

    def small_files():  # every file may grow to 300 KB: the GIFs outgrow it mid-run
        resource.setrlimit(resource.RLIMIT_FSIZE, (300_000, 300_000))

    proc = subprocess.run([sys.executable, "-m", "taichi_pbf", "run", PATCH, "--quiet",
                           "--frames", "60", "--out", str(out)], capture_output=True,
                          text=True, cwd=ROOT, env=ENV, timeout=180, preexec_fn=small_files)
    err = proc.stderr.replace("[Taichi] version", "").splitlines()
    err = [ln for ln in err if not ln.startswith(" 1.7.4")]
    assert proc.returncode == 1, proc.stderr
    assert len(err) == 1 and err[0].startswith("taichi-pbf: error: writing"), proc.stderr
    assert "file size limit" in err[0]
    _complete(out)


def test_a_full_disk_stops_a_sweep_in_one_line_and_it_resumes(tmp_path):
    spec = tmp_path / "spec.yaml"
    spec.write_text(f"base: {PATCH}\nset:\n  output.frames: 3\n  render.gif: false\n"
                    "grid:\n  sim.iterations: [1, 2]\ncontact: {gif: false}\n")
    cmd = [sys.executable, "-m", "taichi_pbf", "sweep", str(spec), "--quiet",
           "--out", str(tmp_path / "s"), "--executor", "sequential"]

    def small_files():  # the summary fits; a run's layout.png (27 KB) does not
        resource.setrlimit(resource.RLIMIT_FSIZE, (20_000, 20_000))

    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, env=ENV, timeout=180,
                          preexec_fn=small_files)
    lines = [ln for ln in proc.stderr.splitlines() if not ln.startswith("[Taichi]")]
    assert proc.returncode == 1 and len(lines) == 1, proc.stderr
    assert lines[0].startswith("taichi-pbf: error: writing")
    for folder in [tmp_path / "s", *(tmp_path / "s").iterdir()]:
        if folder.is_dir():
            _complete(folder)
    # Not recorded as failed runs: with room again, the sweep resumes and does them all.
    again = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, env=ENV, timeout=180)
    assert again.returncode == 0, again.stderr
    summary = json.loads((tmp_path / "s" / "summary.json").read_text())
    assert summary["counts"] == {"done": 2, "failed": 0, "pending": 0, "total": 2}


def _sigint_default() -> None:
    # A job started in the background by a non-interactive shell inherits SIGINT ignored, and
    # Python then installs no KeyboardInterrupt handler: the child gets the default back.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _wait_for(predicate, proc, timeout=120.0):
    end = time.monotonic() + timeout
    while not predicate():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < end, "timed out"
        time.sleep(0.05)


@pytest.mark.parametrize("sig,code,word", [(signal.SIGTERM, 143, "terminated"),
                                           (signal.SIGINT, 130, "interrupted")])
def test_a_signal_mid_run_aborts_the_gifs_and_truncates_nothing(tmp_path, sig, code, word):
    out = tmp_path / "o"
    proc = subprocess.Popen([sys.executable, "-m", "taichi_pbf", "run", PATCH, "--quiet",
                             "--frames", "100000", "--out", str(out)], cwd=ROOT, env=ENV,
                            stderr=subprocess.PIPE, text=True, preexec_fn=_sigint_default)
    try:  # the partial GIFs exist once frames are being drawn
        _wait_for(lambda: out.is_dir() and len(list(out.glob(".*.gif"))) == 3, proc)
        time.sleep(0.3)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    lines = [ln for ln in err.splitlines() if not ln.startswith("[Taichi]")]
    assert proc.returncode == code and len(lines) == 1 and word in lines[0], err
    _complete(out)
    assert not out.exists() or not list(out.glob("*.gif"))


@pytest.mark.parametrize("sig,code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_a_sweep_killed_by_a_signal_resumes_and_loses_nothing(tmp_path, sig, code):
    spec = tmp_path / "spec.yaml"
    spec.write_text(f"base: {PATCH}\nset:\n  output.frames: 60\n  render.height: 48\n"
                    "grid:\n  sim.iterations: [1, 2, 3, 4, 5]\n"
                    "contact: {size: 32, frames: 2, gif: false}\n")
    out = tmp_path / "s"
    cmd = [sys.executable, "-m", "taichi_pbf", "sweep", str(spec), "--quiet", "--out", str(out),
           "--executor", "sequential"]
    proc = subprocess.Popen(cmd, cwd=ROOT, env=ENV, stderr=subprocess.PIPE, text=True,
                            preexec_fn=_sigint_default)
    try:
        _wait_for(lambda: len(list(out.glob("*/metrics.json"))) >= 2, proc)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == code, err
    finished = {p.parent.name: p.stat().st_mtime_ns for p in out.glob("*/metrics.json")}
    assert 2 <= len(finished) < 5
    summary = json.loads((out / "summary.json").read_text())
    assert summary["counts"]["done"] == len(finished)
    assert summary["counts"]["total"] == 5
    assert not (out / outputs.LOCK_NAME).exists()

    again = subprocess.run(cmd[:-2], cwd=ROOT, env=ENV, capture_output=True, text=True,
                           timeout=300)
    assert again.returncode == 0, again.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["counts"] == {"done": 5, "failed": 0, "pending": 0, "total": 5}
    for name, mtime in finished.items():  # finished before the signal: kept, not redone
        assert (out / name / "metrics.json").stat().st_mtime_ns == mtime
    for run in out.iterdir():
        if run.is_dir() and run.name != "plots":
            _complete(run)


def test_validate_checks_its_out_before_any_case_runs(tmp_path, capsys):
    (tmp_path / "f").write_text("x")
    for where, message in (("/proc/taichi-pbf-test", "cannot create this folder"),
                           (str(tmp_path / "f"), "is a file, not a folder")):
        t0 = time.perf_counter()
        code = main(["validate", "hydrostatic", "--out", where])
        err = _one_line(capsys.readouterr().err)
        assert code == 2 and f"--out {where}: " in err and message in err, err
        assert time.perf_counter() - t0 < 5


def test_sigterm_stops_a_sweep_in_worker_processes_promptly(tmp_path):
    spec = tmp_path / "spec.yaml"
    spec.write_text(f"base: {PATCH}\nset:\n  output.frames: 2000\n  render.gif: false\n"
                    "grid:\n  sim.iterations: [1, 2, 3, 4]\ncontact: {gif: false}\n")
    out = tmp_path / "s"
    proc = subprocess.Popen([sys.executable, "-m", "taichi_pbf", "sweep", str(spec), "--quiet",
                             "--out", str(out), "--executor", "processes", "--workers", "2"],
                            cwd=ROOT, env=ENV, stderr=subprocess.PIPE, text=True)
    try:  # both workers are inside a run once its folder has a lock
        _wait_for(lambda: len(list(out.glob("*/.taichi-pbf.lock"))) == 2, proc)
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
        waited = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 143, err
    assert waited < 10, f"waited {waited:.1f} s for the running runs"  # a run takes far longer
    summary = json.loads((out / "summary.json").read_text())
    assert summary["counts"]["done"] == len(list(out.glob("*/metrics.json")))
