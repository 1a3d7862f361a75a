"""Where the time goes inside one launch: perf samples of Taichi's JIT code, per hot address
range (in practice a loop), for the per-simulation driver, whose steps are one launch that
Taichi's kernel profiler sees as a single task.

    python benchmarks/jit_profile.py                       # the patch, 6 s of stepping
    python benchmarks/jit_profile.py --seconds 10 --top 10
    python benchmarks/jit_profile.py --set sim.skin=0.1    # any Config override
    python benchmarks/jit_profile.py --n 100000            # bench.py's pbf2d tank instead
    python benchmarks/jit_profile.py --n 100000 --annotate 3   # and the 3 hottest ranges' code
    PYTHONPATH=/path/to/other/checkout python benchmarks/jit_profile.py

Needs Linux perf (Debian: linux-perf; kernel.perf_event_paranoid <= 2) and objdump (binutils).
A child process steps the patch for --seconds under `perf record` (cpu-clock, 5 kHz), then
copies its executable anonymous mappings (the JIT code) to files. Samples are grouped into
address ranges (gaps under 48 bytes); each is printed with its share of the JIT samples and an
instruction summary from objdump: vector width, gathers, square roots, divisions and integer
adds, enough to tell the lambda loop (8-wide, 2 gathers, int32 adds) from the correction loop
(4-wide floats, 3 gathers, int64 adds) and their scalar tails. `--annotate K` prints the K
hottest ranges' disassembly with each instruction's samples, which is what tells a loop that
the summary leaves ambiguous (the list build's candidate test, the lambda loop and the
correction loop with its scalar tail all hold a square root or a division). Prints
JIT_PROFILE_JSON.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

GAP = 48  # bytes: samples closer than this belong to one range


def config(n: int | None, overrides: dict):
    from taichi_pbf.config import Config

    if n is None:
        return Config().replace({"sim.arch": "cpu", **overrides})
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_workers import matched_config

    return matched_config(n, overrides=overrides)


def child(out: Path, seconds: float, n: int | None, overrides: dict) -> None:
    import taichi as ti

    from taichi_pbf.solver import Simulation

    sim = Simulation(config(n, overrides))
    chunk = 3000 if n is None else max(1, int(3e6 / n))
    sim.step(400 if n is None else 5)
    ti.sync()
    t0 = time.perf_counter()
    steps = 0
    while time.perf_counter() - t0 < seconds:
        sim.step(chunk)
        steps += chunk
    ti.sync()
    rate = steps * sim.n / (time.perf_counter() - t0)
    rows = []
    with open("/proc/self/maps") as maps, open("/proc/self/mem", "rb") as mem:
        for line in maps:
            fields = line.split()
            if "x" not in fields[1] or len(fields) > 5:  # executable and anonymous only
                continue
            lo, hi = (int(v, 16) for v in fields[0].split("-"))
            mem.seek(lo)
            path = out / f"jit_{lo:x}.bin"
            path.write_bytes(mem.read(hi - lo))
            rows.append({"lo": lo, "hi": hi, "file": str(path)})
    (out / "regions.json").write_text(json.dumps({"regions": rows, "particle_steps_per_s": rate,
                                                  "driver": sim.driver}))


def ranges(ips: Counter) -> list[tuple[int, int, int]]:
    """(first, last, samples) of each run of sampled addresses with gaps under GAP bytes,
    hottest first."""
    addrs = sorted(ips)
    if not addrs:
        return []
    out, first, last = [], addrs[0], addrs[0]
    total = ips[first]
    for a in addrs[1:]:
        if a - last < GAP:
            last, total = a, total + ips[a]
        else:
            out.append((first, last, total))
            first, last, total = a, a, ips[a]
    out.append((first, last, total))
    return sorted(out, key=lambda r: -r[2])


def summary(asm: list[str]) -> dict:
    """What a range's instructions do, counted from objdump's mnemonics and operands."""
    text = "\n".join(asm)
    packed = [line for line in asm if re.search(r"\bv\w+p[sd]\b", line)]
    return {
        "instructions": len(asm),
        "width": ("8 floats (ymm)" if any("%ymm" in line for line in packed)
                  else "4 floats (xmm)" if packed else "scalar"),
        "gathers": len(re.findall(r"gather", text)),
        "sqrt": len(re.findall(r"sqrt", text)),
        "div": len(re.findall(r"\bv?div", text)),
        "int32_adds": len(re.findall(r"\bvpaddd\b", text)),
        "int64_adds": len(re.findall(r"\bvpaddq\b", text)),
    }


def disassemble(region: dict, lo: int, hi: int) -> list[tuple[int, str]]:
    """The instructions of [lo, hi]: (address, text) pairs."""
    cmd = ["objdump", "-D", "-b", "binary", "-m", "i386:x86-64", f"--adjust-vma={region['lo']:#x}",
           f"--start-address={lo:#x}", f"--stop-address={hi + 16:#x}", region["file"]]
    lines = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout.splitlines()
    return [(int(line.split(":")[0], 16), line.split("\t")[2]) for line in lines
            if line.count("\t") >= 2 and ":" in line]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=6.0)
    ap.add_argument("--top", type=int, default=8, help="hot ranges to print")
    ap.add_argument("--annotate", type=int, default=0, metavar="K",
                    help="also print the K hottest ranges' instructions with their samples")
    ap.add_argument("--n", type=lambda v: int(float(v)), default=None,
                    help="particles of bench.py's pbf2d tank (default: the patch)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a Config override (YAML value), e.g. sim.skin=0.1")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    opts = ap.parse_args(argv)
    import yaml

    overrides = {k: yaml.safe_load(v) for k, v in (s.split("=", 1) for s in opts.set)}
    if opts.child:
        child(Path(opts.child), opts.seconds, opts.n, overrides)
        return 0
    from taichi_pbf.errors import ConfigError

    try:
        config(opts.n, overrides)
    except ConfigError as err:
        print(f"jit_profile: {err}", file=sys.stderr)
        return 2
    for tool in ("perf", "objdump"):
        if shutil.which(tool) is None:
            print(f"jit_profile: {tool} not found (Debian: apt-get install linux-perf binutils)",
                  file=sys.stderr)
            return 2
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        cmd = [sys.executable, __file__, "--child", tmp, "--seconds", str(opts.seconds),
               *(["--n", str(opts.n)] if opts.n else []),
               *[a for s in opts.set for a in ("--set", s)]]
        recorded = subprocess.run(["perf", "record", "-q", "-F", "5000", "-o",
                                   str(out / "perf.data"), *cmd], stdout=subprocess.DEVNULL)
        if recorded.returncode or not (out / "regions.json").is_file():
            print("jit_profile: the profiled process failed (perf record exit status "
                  f"{recorded.returncode}; is kernel.perf_event_paranoid <= 2?)", file=sys.stderr)
            return 1
        script = subprocess.run(["perf", "script", "-i", str(out / "perf.data"), "-F", "ip,dso"],
                                capture_output=True, text=True, check=True).stdout
        info = json.loads((out / "regions.json").read_text())
        dsos, ips = Counter(), Counter()
        for line in script.splitlines():
            fields = line.split()
            if len(fields) < 2:
                continue
            dso = fields[1].strip("()")
            jit = "/perf-" in dso or dso.startswith("[JIT]") or dso == "[unknown]"
            dsos["JIT code" if jit else Path(dso).name] += 1
            if jit:
                ips[int(fields[0], 16)] += 1
        jit_total = sum(ips.values())
        rate = info["particle_steps_per_s"]
        what = ("the patch" if opts.n is None else f"the pbf2d tank, {opts.n} particles") + (
            " " + " ".join(opts.set) if opts.set else "")
        print(f"{what}, {info['driver']} driver: {rate / 1e6:.2f} M particle-steps/s under perf; "
              "samples: "
              + ", ".join(f"{name} {100 * n / sum(dsos.values()):.1f}%"
                          for name, n in dsos.most_common(4)))
        rows = []
        for lo, hi, n in ranges(ips)[:opts.top]:
            region = next((r for r in info["regions"] if r["lo"] <= lo < r["hi"]), None)
            code = disassemble(region, lo, hi) if region else []
            row = {"range": f"{lo:#x}-{hi:#x}", "bytes": hi - lo, "share": n / jit_total,
                   **(summary([text for _, text in code]) if region else {})}
            rows.append(row)
            print(f"{100 * row['share']:5.1f}%  {hi - lo:5d} B  " + ", ".join(
                f"{k} {v}" for k, v in row.items() if k not in ("range", "bytes", "share")))
            if len(rows) <= opts.annotate:
                for addr, text in code:
                    print(f"    {ips.get(addr, 0):6d}  {addr:#x}  {text}")
        print("JIT_PROFILE_JSON " + json.dumps({"particle_steps_per_s": rate, "n": opts.n,
                                                "driver": info["driver"],
                                                "samples": dict(dsos), "ranges": rows}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
