"""`taichi-pbf live` as a process of its own for the tests that load it from outside (a fuzzer, a
flood): in the test's own process the clients would share the server's interpreter lock and slow
its driver down, which says nothing about the server. Also a second loop for the clients."""

from __future__ import annotations

import asyncio
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import aiohttp

ROOT = Path(__file__).resolve().parents[1]
URL_LINE = re.compile(r"taichi-pbf live: (https?://\S+/(?:\?token=[\w-]+)?) ")


class LiveProcess:
    """`taichi-pbf live CONFIG --port 0 ARGS` in `cwd` (its takes go to cwd/runs/live); `url`
    is the page's, `lines` what it printed on stderr (read on a thread)."""

    def __init__(self, cwd: Path, *args: str, config: str = "configs/patch.yaml"):
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "taichi_pbf", "live", str(ROOT / config), "--port", "0",
             *args], cwd=cwd, stderr=subprocess.PIPE, text=True)
        self.lines: list[str] = []
        self.url = None
        deadline = time.monotonic() + 60
        for line in self.proc.stderr:
            self.lines.append(line)
            m = URL_LINE.search(line)
            if m:
                self.url = m.group(1)
                break
            if time.monotonic() > deadline:
                break
        if self.url is None:
            self.proc.kill()
            raise RuntimeError("taichi-pbf live did not start:\n" + "".join(self.lines))
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stderr:
            self.lines.append(line)

    @property
    def ws_url(self) -> str:
        base, _, query = self.url.partition("?")
        return base.replace("http", "ws", 1) + "ws" + (f"?{query}" if query else "")

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(10)
        self._reader.join(5)
        return self.proc.returncode

    def __enter__(self) -> LiveProcess:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


class Loop:
    """An asyncio loop on a thread of its own: the test's clients run on it."""

    def __init__(self):
        self.loop = asyncio.new_event_loop()
        self.thread = threading.Thread(target=self.loop.run_forever, daemon=True)
        self.thread.start()

    def run(self, coro, timeout=30):
        return asyncio.run_coroutine_threadsafe(coro, self.loop).result(timeout)

    def start(self, coro):
        return asyncio.run_coroutine_threadsafe(coro, self.loop)

    def close(self):
        self.loop.call_soon_threadsafe(self.loop.stop)
        self.thread.join(5)


class Watcher:
    """A second page's connection: the arrival time and frame number of every frame."""

    def __init__(self, url: str, headers: dict | None = None):
        self.url, self.headers = url, headers or {}
        self.stamps: list[float] = []
        self.frames: list[int] = []
        self.gravity: list[tuple[float, float]] = []
        self.stop = False

    async def run(self) -> None:
        from taichi_pbf.live.protocol import HEADER

        async with aiohttp.ClientSession() as cs, cs.ws_connect(self.url,
                                                                 headers=self.headers) as ws:
            while not self.stop:
                try:
                    msg = await ws.receive(timeout=0.5)
                except asyncio.TimeoutError:
                    continue
                if msg.type == aiohttp.WSMsgType.BINARY:
                    head = HEADER.unpack_from(msg.data)
                    self.stamps.append(time.monotonic())
                    self.frames.append(head[7])
                    self.gravity.append((head[9], head[10]))
                elif msg.type in (aiohttp.WSMsgType.CLOSE, aiohttp.WSMsgType.CLOSED,
                                  aiohttp.WSMsgType.ERROR):
                    return

    def fps(self, t0: float, t1: float) -> float:
        return sum(t0 <= t < t1 for t in self.stamps) / (t1 - t0)


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of process `pid` so far (/proc/PID/stat)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def loopback2_available() -> bool:
    """Whether a second loopback address can be bound (the token tests listen on 127.0.0.2)."""
    try:
        with socket.socket() as s:
            s.bind(("127.0.0.2", 0))
        return True
    except OSError:
        return False
