"""Try the command line as a careless user would (broken files, absurd values, impossible
output folders, signals, bad addresses) and print a Markdown table: case -> exit code -> the
line printed. docs/reliability.md holds its latest output.

    python scripts/reliability_tally.py > /tmp/tally.md      # about a minute on 2 cores

Everything happens under a temporary folder; the network cases use the reserved .invalid
names (never resolved) and 127.0.0.1 only. Run as root, the unreadable-file and read-only
folder cases drop the capabilities that let root read and write anything (capsh).
"""

from __future__ import annotations

import os
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PATCH = str(ROOT / "configs" / "patch.yaml")
ENV = dict(os.environ, PYTHONPATH=str(ROOT))
CLI = [sys.executable, "-m", "taichi_pbf"]


def _last_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("[Taichi]")]
    text = lines[-1] if lines else "(nothing)"
    if len(lines) > 1:
        text += f"  [{len(lines)} lines!]"
    return text


def _run(args, *, pre=None, timeout=300, user=False):
    cmd = [*CLI, *args]
    if user and os.geteuid() == 0 and shutil.which("capsh"):
        cmd = ["capsh", "--drop=cap_dac_override,cap_dac_read_search,cap_fowner", "--", "-c",
               " ".join(f"'{c}'" for c in cmd)]
    proc = subprocess.run(cmd, capture_output=True, cwd=ROOT, env=ENV, timeout=timeout,
                          preexec_fn=pre)
    return proc.returncode, _last_line(proc.stderr.decode("utf-8", "replace"))


def _signal_mid_run(tmp: Path, sig) -> tuple[int, str]:
    out = tmp / f"sig{int(sig)}"
    proc = subprocess.Popen([*CLI, "run", PATCH, "--quiet", "--frames", "100000", "--out",
                             str(out)], cwd=ROOT, env=ENV, stderr=subprocess.PIPE, text=True)
    end = time.monotonic() + 120
    while not (out.is_dir() and len(list(out.glob(".*.gif"))) == 3):
        if proc.poll() is not None or time.monotonic() > end:
            break
        time.sleep(0.05)
    time.sleep(0.3)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    left = sorted(p.name for p in out.iterdir()) if out.exists() else []
    return proc.returncode, _last_line(err) + f" (folder afterwards: {left or 'empty'})"


def _holder(out: Path) -> subprocess.Popen:
    """Another process holding `out`'s lock (returns once it holds it)."""
    holder = subprocess.Popen(
        [sys.executable, "-c", "import time; from taichi_pbf import outputs\n"
         f"with outputs.claim([{str(out)!r}]):\n    print('held', flush=True); time.sleep(60)"],
        stdout=subprocess.PIPE, text=True, cwd=ROOT, env=ENV)
    holder.stdout.readline()
    return holder


def _second_writer(tmp: Path) -> tuple[int, str]:
    out = tmp / "locked"
    holder = _holder(out)
    try:
        return _run(["run", PATCH, "--quiet", "--frames", "3", "--out", str(out)])
    finally:
        holder.kill()
        holder.wait()


def _after_crash(tmp: Path) -> tuple[int, str]:
    out = tmp / "crashed"
    holder = _holder(out)
    holder.send_signal(signal.SIGKILL)
    holder.wait()
    code, line = _run(["run", PATCH, "--quiet", "--frames", "3", "--out", str(out)])
    return code, line if line != "(nothing)" else "(ran: the dead holder's lock was free)"


def cases(tmp: Path):
    def f(name, data: bytes | str = b"", *, mode=None):
        p = tmp / name
        if isinstance(data, str):
            data = data.encode()
        p.write_bytes(data)
        if mode is not None:
            p.chmod(mode)
        return str(p)

    bomb = "a0: &a0 [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]\n" + "".join(
        f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]\n" for i in range(1, 10))
    (tmp / "folder.yaml").mkdir()
    os.symlink(tmp / "loop_b", tmp / "loop_a")
    os.symlink(tmp / "loop_a", tmp / "loop_b")
    os.symlink(tmp / "nothing", tmp / "dangling.yaml")
    with open(tmp / "huge.yaml", "wb") as h:
        h.truncate(17 << 20)
    with open(tmp / "huge.csv", "wb") as h:
        h.truncate(513 << 20)
    os.mkfifo(tmp / "fifo.yaml")
    (tmp / "a_file").write_text("x")
    ro = tmp / "read_only"
    ro.mkdir()
    ro.chmod(0o555)
    binary = b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR"
    latin1 = "# Gr\u00f6\u00dfe\nsim: {h: 1}\n".encode("latin-1")
    never = ["--out", str(tmp / "never")]

    def run(*args, **kw):
        return lambda: _run(["run", PATCH, "--quiet", *never, *args], **kw)

    def cfg(path, **kw):
        return lambda: _run(["run", path, "--quiet", *never], **kw)

    def sweep(path):
        return lambda: _run(["sweep", path, "--quiet", "--out", str(tmp / "never_sweep")])

    def trace(path):
        return run("--set", "gravity.source=trace", "--set", f"gravity.trace={path}")

    def ledmap(path):
        return run("--set", f"leds.ledmap={path}")

    yield "config file", [
        ("binary", cfg(f("bin.yaml", binary))),
        ("not UTF-8 (Latin-1)", cfg(f("latin1.yaml", latin1))),
        ("empty", cfg(f("empty.yaml"))),
        ("only comments", cfg(f("comments.yaml", "# later\n"))),
        ("a folder", cfg(str(tmp / "folder.yaml"))),
        ("symlink loop", cfg(str(tmp / "loop_a"))),
        ("dangling symlink", cfg(str(tmp / "dangling.yaml"))),
        ("17 MiB (sparse)", cfg(str(tmp / "huge.yaml"))),
        ("a FIFO", cfg(str(tmp / "fifo.yaml"))),
        ("/dev/zero", cfg("/dev/zero")),
        ("unreadable (mode 000, as a user)", cfg(f("secret.yaml", "sim: {h: 1}\n", mode=0),
                                                 user=True)),
        ("billion laughs (nested aliases)", cfg(f("bomb.yaml", bomb))),
        ("nested 50000 deep", cfg(f("deep.yaml", "[" * 50000 + "]" * 50000))),
        ("a 5000-digit integer", cfg(f("digits.yaml", "sim: {h: " + "9" * 5000 + "}\n"))),
        ("a list at the top", cfg(f("list.yaml", "[1, 2]\n"))),
        ("malformed YAML", cfg(f("bad.yaml", "sim: {h: [1, 2\n"))),
    ]
    yield "sweep spec", [
        ("binary", sweep(f("bin_spec.yaml", binary))),
        ("empty", sweep(f("empty_spec.yaml"))),
        ("only comments", sweep(f("comments_spec.yaml", "# later\n"))),
        ("a folder", sweep(str(tmp / "folder.yaml"))),
        ("billion laughs", sweep(f("bomb_spec.yaml", bomb))),
        ("base: a binary file", sweep(f("base_spec.yaml", f"base: {tmp / 'bin.yaml'}\n"))),
        ("random.n: 10^9", sweep(f("n_spec.yaml", "random: {n: 1000000000, params: "
                                                  "{sim.h: {range: [0.5, 1]}}}\n"))),
        ("a grid of 204800 runs", sweep(f("grid_spec.yaml", "grid:\n  sim.iterations: ["
                                          + ", ".join(map(str, range(1, 101))) + "]\n"
                                          "  leds.brightness: [" + ", ".join(
                                              map(str, range(256))) + "]\n"
                                          "  sim.tensile_n: [1, 2, 3, 4, 5, 6, 7, 8]\n"))),
    ]
    yield "trace CSV", [
        ("binary", trace(f("bin.csv", binary))),
        ("not UTF-8", trace(f("latin1.csv", latin1))),
        ("a folder", trace(str(tmp / "folder.yaml"))),
        ("513 MiB (sparse)", trace(str(tmp / "huge.csv"))),
        ("symlink loop", trace(str(tmp / "loop_a"))),
    ]
    yield "ledmap", [
        ("binary", ledmap(f("bin.json", binary))),
        ("a folder", ledmap(str(tmp / "folder.yaml"))),
        ("not JSON", ledmap(f("broken.json", '{"width": 2,'))),
        ("a 5000-digit number", ledmap(f("digits.json", '{"map": [' + "9" * 5000 + "]}"))),
        ("nested 50000 deep", ledmap(f("deep.json", "[" * 50000 + "]" * 50000))),
    ]
    yield "--set values", [
        ("no '='", run("--set", "sim.h")),
        ("a list for a number", run("--set", "sim.h=[[[[1]]]]")),
        ("a 400-digit number", run("--set", "sim.h=" + "9" * 400)),
        ("a 100 KB string", run("--set", "sim.arch=" + "x" * 100_000)),
        ("nested aliases", run("--set", "sim.h=&a [1, 1]")),
        ("NaN", run("--set", "sim.dt=.nan")),
        ("-inf", run("--set", "gravity.magnitude=-.inf")),
        ("unknown key", run("--set", "sim.hh=1")),
    ]
    yield "resources", [
        ("sim.h: 1e12", run("--set", "sim.h=1e12")),
        ("sim.rest_density: 1e12", run("--set", "sim.rest_density=1e12")),
        ("sim.h: 1e-4 (cells)", run("--set", "sim.h=1e-4")),
        ("output.frames: 10^12", run("--set", "output.frames=1000000000000")),
        ("1024 x 1024 LEDs, 10^5 frames", run("--set", "leds.width=1024", "--set",
                                              "leds.height=1024", "--set",
                                              "output.frames=100000")),
        ("a 409600 px wide field view", run("--set", "sim.box=[100, 1]", "--set",
                                            "render.height=4096", "--set",
                                            "scene.blocks=[{origin: [0.1, 0.1], "
                                            "count: [2, 2]}]")),
        ("--max-memory 100M", run("--max-memory", "100M")),
        ("--max-memory lots", run("--max-memory", "lots")),
    ]
    yield "output folder", [
        ("--out under /proc", lambda: _run(["run", PATCH, "--quiet", "--out", "/proc/x/y"])),
        ("--out a file", lambda: _run(["run", PATCH, "--quiet", "--out", str(tmp / "a_file")])),
        ("--out below a file", lambda: _run(["run", PATCH, "--quiet", "--out",
                                             str(tmp / "a_file" / "run")])),
        ("--out read-only (as a user)", lambda: _run(["run", PATCH, "--quiet", "--out", str(ro)],
                                                     user=True)),
        ("a second run into one --out", lambda: _second_writer(tmp)),
        ("--out after its holder was SIGKILLed", lambda: _after_crash(tmp)),
        ("files limited to 300 KB (ulimit -f)", lambda: _run(
            ["run", PATCH, "--quiet", "--frames", "60", "--out", str(tmp / "full")],
            pre=lambda: resource.setrlimit(resource.RLIMIT_FSIZE, (300_000, 300_000)))),
    ]
    yield "signals", [
        ("SIGTERM mid-run", lambda: _signal_mid_run(tmp, signal.SIGTERM)),
        ("SIGINT mid-run", lambda: _signal_mid_run(tmp, signal.SIGINT)),
    ]
    yield "stream", [
        (f"--ddp {a}", (lambda a=a: _run(["stream", PATCH, "--frames", "2", "--ddp", a])))
        for a in ("wled.invalid", "127.0.0.1:99999", "127.0.0.1:abc", ":4048")
    ]


def main() -> int:
    tmp = Path(tempfile.mkdtemp(prefix="taichi-pbf-tally."))
    rows, codes = [], {}
    try:
        for group, items in cases(tmp):
            for name, attempt in items:
                code, line = attempt()
                codes[code] = codes.get(code, 0) + 1
                line = line.replace(str(tmp), "$TMP").replace(str(ROOT), ".").replace("|", "\\|")
                if len(line) > 220:
                    line = line[:217] + "..."
                rows.append(f"| {group} | {name} | {code} | `{line}` |")
    finally:
        for p in tmp.rglob("*"):
            if p.is_dir() and not p.is_symlink():
                p.chmod(0o755)
        shutil.rmtree(tmp, ignore_errors=True)
    print("| input | case | exit | the line printed |")
    print("| --- | --- | --- | --- |")
    print("\n".join(rows))
    print(f"\n{len(rows)} cases: " + ", ".join(f"{n} ended with exit {c}"
                                                for c, n in sorted(codes.items())))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
