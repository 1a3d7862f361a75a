"""Live mode under a flood: the simulation's sustained rate and the frames a WebSocket client
receives, first without and then with HTTP GET requests and UDP IMU datagrams flooding the
server at once, side by side in one run. No browser: a WebSocket client in this process reads
the frames (each carries its simulation time).

    python benchmarks/live_flood.py                      # 5 s before, 5 s of flood
    python benchmarks/live_flood.py --seconds 10 --json out.json

`taichi-pbf live configs/patch.yaml --port 0 --host H --imu udp:H:0` runs as a subprocess, with
H = 127.0.0.2 where that address can be bound (a loopback address beyond the default one: the
page and the UDP port then need the session's token, so the flood exercises the refusals) and
127.0.0.1 otherwise. Everything is sent to that loopback address only, and the flood is bounded
in count and in time: `--get-workers` processes of keep-alive GET requests (a third with the
token, a third without it, a third for a missing file; most end as 429 once the address's
budget is spent) and one process of UDP datagrams (half with the token and a reading, half
without: dropped), each stopping after `--max-gets` / `--max-datagrams` or the flood's seconds,
whichever comes first. The flooding processes run at the lowest CPU priority (nice 19): a real
flood comes over the network from other machines, and on a 2-core box a sender spinning at the
server's priority would measure the scheduler splitting the cores, not the server.

Figures: sustained rate = simulated seconds per wall second x fps, from the first and last frame
received in the window; received = frames per wall second; the server's CPU (user + system,
/proc) in cores; what the flood sent and how the server answered. Exit code 1 when the rate
under the flood is below `--floor` (55 fps).
"""

from __future__ import annotations

import argparse
import asyncio
import collections
import json
import multiprocessing as mp
import os
import platform
import re
import socket
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

import aiohttp

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))  # live_process: the tests' helpers for a live process

from live_process import cpu_seconds, loopback2_available  # noqa: E402

from taichi_pbf.live.protocol import decode_frame  # noqa: E402

URL_LINE = re.compile(r"taichi-pbf live: (https?://\S+/(?:\?token=[\w-]+)?) ")
UDP_LINE = re.compile(r"IMU on UDP ([\d.]+):(\d+)(?::|\s|$)")
UDP_TOKEN = re.compile(r"token=([\w-]+) \(others are dropped")
CONCURRENT = 8  # connections of one GET flooder


def start_server(config: str, host: str):
    proc = subprocess.Popen(
        [sys.executable, "-m", "taichi_pbf", "live", config, "--port", "0", "--host", host,
         "--imu", f"udp:{host}:0"], cwd=ROOT, stderr=subprocess.PIPE, text=True)
    lines: list[str] = []
    url = udp = udp_token = None
    deadline = time.monotonic() + 90
    while url is None:
        line = proc.stderr.readline()
        if not line:
            raise SystemExit("taichi-pbf live exited:\n" + "".join(lines))
        lines.append(line)
        if m := UDP_LINE.search(line):
            udp = (m.group(1), int(m.group(2)))
        if m := UDP_TOKEN.search(line):
            udp_token = m.group(1)
        if m := URL_LINE.search(line):
            url = m.group(1)
        if time.monotonic() > deadline:
            proc.kill()
            raise SystemExit("taichi-pbf live did not start within 90 s")
    threading.Thread(target=lambda: lines.extend(proc.stderr), daemon=True).start()
    if udp is None:
        proc.kill()
        raise SystemExit("the server printed no UDP IMU port:\n" + "".join(lines))
    return proc, url, udp, udp_token, lines


# --- the flood (each in a process of its own, at nice 19) -------------------------------------


def get_flooder(host: str, port: int, token: str | None, end: float, limit: int, rate: float,
                out) -> None:
    """GET requests on `CONCURRENT` keep-alive connections (aiohttp, one process): a third
    with the token, a third without it, a third for a missing file."""
    os.nice(19)
    paths = [f"/static/live.js?token={token}" if token else "/static/live.js",
             "/static/live.js", "/no-such-file"]
    counts: collections.Counter = collections.Counter()
    sent = 0

    t0 = time.time()

    async def one_connection(cs):
        nonlocal sent
        while sent < limit and time.time() < end:
            path = paths[sent % 3]
            slot = t0 + sent / rate  # the requests go out at `rate` a second, all together
            sent += 1
            if slot > time.time():
                await asyncio.sleep(slot - time.time())
            try:
                async with cs.get(f"http://{host}:{port}{path}") as r:
                    await r.read()
                    counts[r.status] += 1
            except (aiohttp.ClientError, OSError, asyncio.TimeoutError):
                counts["error"] += 1

    async def run():
        timeout = aiohttp.ClientTimeout(total=5)
        connector = aiohttp.TCPConnector(limit=CONCURRENT)
        async with aiohttp.ClientSession(timeout=timeout, connector=connector) as cs:
            await asyncio.gather(*(one_connection(cs) for _ in range(CONCURRENT)))

    asyncio.run(run())
    out.put(("get", sent, dict(counts)))


def udp_flooder(host: str, port: int, token: str | None, end: float, limit: int, rate: float,
                out) -> None:
    os.nice(19)
    good = (f"token={token}\n" if token else "").encode() + b"0.1,0,0.99\n"
    bad = b"0.9,0,0.1\n"  # no token line: dropped beyond the default loopback
    sent = {"with_token": 0, "without": 0}
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        n, t0 = 0, time.time()
        while n < limit and time.time() < end:
            if n % 2:
                s.sendto(bad, (host, port))
                sent["without"] += 1
            else:
                s.sendto(good, (host, port))
                sent["with_token"] += 1
            n += 1
            if n % 20 == 0:  # at `rate` a second, in batches of 20
                ahead = t0 + n / rate - time.time()
                if ahead > 0:
                    time.sleep(ahead)
    out.put(("udp", n, sent))


def burner(end: float, out) -> None:
    """The control: a process at nice 19 that only spins (no network), as long as a flooder."""
    os.nice(19)
    n = 0
    while time.time() < end:
        n += 1
    out.put(("burn", n, {}))


# --- the measuring client ---------------------------------------------------------------------


async def watch(ws_url: str, until: float, frames: list) -> None:
    async with aiohttp.ClientSession() as cs, cs.ws_connect(ws_url, max_msg_size=0) as ws:
        while time.time() < until:
            try:
                msg = await ws.receive(timeout=max(0.05, until - time.time()))
            except asyncio.TimeoutError:
                continue
            if msg.type == aiohttp.WSMsgType.BINARY:
                f = decode_frame(msg.data)
                frames.append((time.perf_counter(), f["t"], f["frame"]))
            elif msg.type in (aiohttp.WSMsgType.CLOSED, aiohttp.WSMsgType.ERROR):
                break


def rates(frames: list, t0: float, t1: float, fps: float) -> dict:
    inside = [f for f in frames if t0 <= f[0] <= t1]
    if len(inside) < 2:
        return {"sustained_fps": 0.0, "received_fps": 0.0, "frames": len(inside)}
    wall = inside[-1][0] - inside[0][0]
    return {"sustained_fps": round((inside[-1][1] - inside[0][1]) * fps / wall, 2),
            "received_fps": round((len(inside) - 1) / wall, 2), "frames": len(inside)}


def flood(host, port, token, udp, udp_token, seconds, args) -> tuple[float, float, list]:
    """One flood window: the flooding processes started together, waited for; (start, end,
    their results)."""
    end = time.time() + seconds
    out = mp.Queue()
    workers = [mp.Process(target=get_flooder, args=(host, port, token, end, args.max_gets,
                                                    args.get_rate / args.get_workers, out))
               for _ in range(args.get_workers)]
    if args.max_datagrams > 0:
        workers.append(mp.Process(target=udp_flooder, args=(*udp, udp_token, end,
                                                            args.max_datagrams, args.udp_rate,
                                                            out)))
    if args.control:  # as many processes, spinning without sending anything
        workers = [mp.Process(target=burner, args=(end, out)) for _ in workers]
    t0 = time.perf_counter()
    for w in workers:
        w.start()
    results = [out.get(timeout=seconds + 60) for _ in workers]
    for w in workers:
        w.join(10)
    return t0, time.perf_counter(), results


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default="configs/patch.yaml")
    ap.add_argument("--seconds", type=float, default=4.0, help="each window, quiet or flood")
    ap.add_argument("--rounds", type=int, default=3, help="quiet window, flood window, ... ")
    ap.add_argument("--get-workers", type=int, default=1, help="GET processes (each with "
                    f"{CONCURRENT} connections)")
    ap.add_argument("--max-gets", type=int, default=50_000, help="per GET process and window")
    ap.add_argument("--max-datagrams", type=int, default=100_000, help="per window")
    ap.add_argument("--get-rate", type=float, default=200.0,
                    help="GET requests a second, all GET processes together (4x the budget)")
    ap.add_argument("--udp-rate", type=float, default=2000.0,
                    help="UDP datagrams a second (8x what the server reads)")
    ap.add_argument("--floor", type=float, default=55.0)
    ap.add_argument("--control", action="store_true",
                    help="instead of flooding, run as many nice-19 processes that only spin: "
                         "what the flooders' CPU use alone costs the frames on this machine")
    ap.add_argument("--json", help="write the figures here too")
    args = ap.parse_args()

    host = "127.0.0.2" if loopback2_available() else "127.0.0.1"
    proc, url, udp, udp_token, server_log = start_server(args.config, host)
    base, _, query = url.partition("?")
    token = query.removeprefix("token=") or None
    ws_url = base.replace("http", "ws", 1) + "ws" + (f"?{query}" if query else "")
    port = int(re.search(r":(\d+)/", url).group(1))
    fps = 60.0
    frames: list = []
    load_before = os.getloadavg()
    rounds = []
    try:
        total = 2.0 + 2 * args.rounds * args.seconds + 30
        watcher = threading.Thread(
            target=lambda: asyncio.run(watch(ws_url, time.time() + total, frames)), daemon=True)
        watcher.start()
        time.sleep(2.0)  # the page's client connected, the first frames past
        for _ in range(args.rounds):
            c0, q0 = cpu_seconds(proc.pid), time.perf_counter()
            time.sleep(args.seconds)
            c1, q1 = cpu_seconds(proc.pid), time.perf_counter()
            f0, f1, results = flood(host, port, token, udp, udp_token, args.seconds, args)
            c2 = cpu_seconds(proc.pid)
            rounds.append({"quiet": {**rates(frames, q0, q1, fps),
                                     "cpu_cores": round((c1 - c0) / (q1 - q0), 3)},
                           "flood": {**rates(frames, f0, f1, fps),
                                     "cpu_cores": round((c2 - c1) / (f1 - f0), 3),
                                     "seconds": round(f1 - f0, 2), "sent": results}})
        alive = proc.poll() is None
    finally:
        proc.terminate()
        proc.wait(timeout=30)
    text = "".join(server_log)
    drops = [int(m) for m in re.findall(r"\((\d+) dropped so far", text)]
    result = {"config": args.config, "host": host, "token_needed": token is not None,
              "udp_token_needed": udp_token is not None, "rounds": rounds,
              "server_reported_udp_dropped_at_least": max(drops) if drops else 0,
              "server_alive": alive, "tracebacks": text.count("Traceback"),
              "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                          "load_before": [round(v, 2) for v in load_before],
                          "load_after": [round(v, 2) for v in os.getloadavg()]}}
    print(f"{args.config} on {host} (token {'needed' if token else 'not needed'}), "
          f"{os.cpu_count()} CPUs, load before {result['machine']['load_before']}, after "
          f"{result['machine']['load_after']}")
    for i, r in enumerate(rounds, 1):
        q, f = r["quiet"], r["flood"]
        gets = collections.Counter()
        ngets = nudp = 0
        for kind, n, counts in f["sent"]:
            if kind == "burn":
                continue
            if kind == "get":
                ngets += n
                gets.update({str(k): v for k, v in counts.items()})
            else:
                nudp = n
        print(f"round {i}: quiet {q['sustained_fps']:.1f} fps sustained, {q['received_fps']:.1f} "
              f"received, {q['cpu_cores']:.2f} cores | flood {f['sustained_fps']:.1f} sustained, "
              f"{f['received_fps']:.1f} received, {f['cpu_cores']:.2f} cores; "
              f"{ngets / f['seconds']:.0f} GETs/s {dict(sorted(gets.items()))}, "
              f"{nudp / f['seconds']:.0f} datagrams/s (half without the token)")
    worst = min(r["flood"]["received_fps"] for r in rounds)
    med = statistics.median(r["flood"]["received_fps"] for r in rounds)
    medq = statistics.median(r["quiet"]["received_fps"] for r in rounds)
    print(f"received under the flood: median {med:.1f}, worst {worst:.1f} frames/s (quiet: "
          f"median {medq:.1f}); server reported >= {result['server_reported_udp_dropped_at_least']}"
          " datagrams dropped without the token")
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1) + "\n")
    ok = med >= args.floor and alive and not result["tracebacks"]
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
