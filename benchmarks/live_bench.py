"""Live mode figures: sustained simulation rate against the config's fps, the server's CPU use,
and the latency from a key press to a changed LED frame, with a real page connected.

    python benchmarks/live_bench.py                       # the patch, 10 s, 8 key presses
    python benchmarks/live_bench.py --seconds 30 --presses 12 --json out.json
    python benchmarks/live_bench.py --screenshot docs/live.png

`taichi-pbf live CONFIG --port 0` runs as a subprocess (so its CPU time is its own), headless
Chromium (Debian's `chromium`) shows the page, and:

- sustained rate: simulated seconds per wall second times fps, from the frames the page
  received (each carries the simulation time), over the whole measurement;
- CPU: the server process's user + system time (/proc/PID/stat) over the same wall time, in
  cores (0.5 = half a core);
- latency: a key press (the page's keydown time stamp) to the first received LED frame with a
  byte more than 8 levels away from the frame shown when the key went down (a settled patch
  flickers by up to about 5); presses alternate right and down, 1.5 s apart, so the fluid has
  come to rest and has somewhere to go. This includes the wait for the next frame (up to
  1/fps), the physics moving the fluid far enough, encoding, the WebSocket and the page. Also
  reported: key press to the first frame simulated with the new gravity (no physics in it).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import shutil
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

from playwright.sync_api import sync_playwright

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))  # live_process: the tests' helpers for a live process

from live_process import cpu_seconds  # noqa: E402

URL_LINE = re.compile(r"taichi-pbf live: (https?://\S+/) ")


def start_server(config: str, extra: list[str]):
    proc = subprocess.Popen([sys.executable, "-m", "taichi_pbf", "live", config, "--port", "0",
                             *extra], cwd=ROOT, stderr=subprocess.PIPE, text=True)
    lines: list[str] = []
    url = None
    deadline = time.monotonic() + 60
    while url is None:
        line = proc.stderr.readline()
        if not line:
            raise SystemExit(f"taichi-pbf live exited: {''.join(lines)}")
        lines.append(line)
        m = URL_LINE.search(line)
        if m:
            url = m.group(1)
        if time.monotonic() > deadline:
            raise SystemExit("taichi-pbf live did not start within 60 s")
    # Keep draining stderr so the server never blocks on a full pipe.
    threading.Thread(target=lambda: lines.extend(proc.stderr), daemon=True).start()
    return proc, url, lines


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default="configs/patch.yaml")
    ap.add_argument("--seconds", type=float, default=10.0, help="rate and CPU window")
    ap.add_argument("--presses", type=int, default=8, help="key presses for the latency")
    ap.add_argument("--json", help="write the figures here too")
    ap.add_argument("--screenshot", help="save a PNG of the page while it runs")
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    args = ap.parse_args()
    chromium = os.environ.get("CHROMIUM") or shutil.which("chromium")
    if not chromium:
        raise SystemExit("no chromium on PATH (apt-get install -y chromium)")

    extra = [a for kv in args.overrides for a in ("--set", kv)]
    proc, url, server_log = start_server(args.config, extra)
    load_before = os.getloadavg()
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=chromium, headless=True,
                                         args=["--headless", "--no-sandbox", "--disable-gpu"])
            page = browser.new_page(viewport={"width": 1120, "height": 700})
            page.goto(url)
            page.wait_for_function("() => window.live && live.drawn > 10", timeout=30000)
            page.wait_for_timeout(1500)  # past the start-up and the first settling

            # Sustained rate and CPU, with the page connected and drawing.
            state = "[performance.now(), live.frame.t, live.received, live.drawn]"
            w0, t0, r0, d0 = page.evaluate(state)
            c0, wall0 = cpu_seconds(proc.pid), time.perf_counter()
            page.wait_for_timeout(args.seconds * 1000)
            w1, t1, r1, d1 = page.evaluate(state)
            c1, wall1 = cpu_seconds(proc.pid), time.perf_counter()
            hello_fps = page.evaluate("live.hello.fps")
            wall = (w1 - w0) / 1000
            sim_rate = (t1 - t0) * hello_fps / wall
            cpu = (c1 - c0) / (wall1 - wall0)

            if args.screenshot:
                page.keyboard.press("ArrowLeft")
                page.wait_for_timeout(700)
                page.screenshot(path=args.screenshot)

            page.evaluate("live.latencies = []; live.inputLatencies = []")
            keys = ["ArrowRight", "ArrowDown"]
            for i in range(args.presses):
                page.wait_for_timeout(1500)  # the fluid comes (mostly) to rest
                page.keyboard.press(keys[i % 2])
                page.wait_for_function("() => live.pendingKey === null", timeout=5000, polling=10)
            latencies = page.evaluate("live.latencies")
            inputs = page.evaluate("live.inputLatencies")
            browser.close()
    finally:
        proc.terminate()
        proc.wait(timeout=30)
    result = {
        "config": args.config, "target_fps": hello_fps,
        "sustained_fps": round(sim_rate, 2), "page_received_fps": round((r1 - r0) / wall, 1),
        "page_drawn_fps": round((d1 - d0) / wall, 1), "server_cpu_cores": round(cpu, 3),
        "window_s": round(wall, 2),
        "latency_ms": {"median": round(statistics.median(latencies), 1),
                       "max": round(max(latencies), 1),
                       "all": [round(v, 1) for v in latencies]},
        "input_latency_ms": {"median": round(statistics.median(inputs), 1),
                             "max": round(max(inputs), 1)},
        "stalls": sum("behind the clock" in line for line in server_log),
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                    "load_before": [round(v, 2) for v in load_before],
                    "load_after": [round(v, 2) for v in os.getloadavg()]},
    }
    print(f"{args.config}: simulation {result['sustained_fps']:.1f} fps sustained (target "
          f"{hello_fps:g}) over {wall:.1f} s; page received {result['page_received_fps']} fps, "
          f"drew {result['page_drawn_fps']} fps")
    print(f"server CPU: {cpu:.3f} cores (goal: <= 0.5 at 60 fps)")
    print(f"key press -> changed LED frame: median {result['latency_ms']['median']} ms, max "
          f"{result['latency_ms']['max']} ms over {len(latencies)} presses (the first frame "
          f"simulated with the new gravity: median {result['input_latency_ms']['median']} ms)")
    print(f"load average before/after: {result['machine']['load_before']} / "
          f"{result['machine']['load_after']} on {os.cpu_count()} CPUs")
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
