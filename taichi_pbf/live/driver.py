"""The wall-clock driver of live mode: it steps a `LiveSession` at render.fps against a monotonic
clock, on a thread of its own, and hands each shown frame to `publish(frame, driver)`.

It knows nothing of sockets: the server (`server.py`) passes a `publish` that encodes the frame
and hands it to the pages; a test passes a scripted clock.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from collections import deque

from .session import LiveSession

MAX_LAG_S = 0.25  # behind by more than this (a stall), the driver skips ahead instead
RATE_WINDOW_S = 1.0


def log(message: str) -> None:
    print(f"taichi-pbf live: {message}", file=sys.stderr, flush=True)


class Driver:
    """Runs the session at render.fps against a monotonic clock: frame k is due at t0 + k/fps,
    and every due frame is simulated (whole steps, so the simulation never drifts from the
    wall clock); only the newest is shown. After a stall longer than MAX_LAG_S it skips ahead."""

    def __init__(self, session: LiveSession, publish, *, clock=time.perf_counter, wait=None):
        """`clock` (seconds) and `wait(seconds)` are the real ones unless a test drives time."""
        self.session, self.publish, self.clock = session, publish, clock
        self._stop = threading.Event()
        self.wait = wait or self._stop.wait
        self._thread = threading.Thread(target=self._run, name="live-driver", daemon=True)
        self.frames_done = 0
        self.skipped = 0
        self.sim_fps = 0.0
        self.cpu = 0.0
        self._stamps: deque[float] = deque()
        self._cpu_mark = (time.perf_counter(), time.process_time())
        self.error: BaseException | None = None

    def start(self) -> Driver:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout=5)

    @property
    def running(self) -> bool:
        return self._thread.is_alive()

    def _run(self) -> None:
        s = self.session
        fps = s.fps
        max_lag = max(1, int(MAX_LAG_S * fps))
        try:
            self.publish(s.next_frame(), self)
            t0 = self.clock() - (s.frame - 1) / fps  # that frame is shown now
            while not self._stop.is_set():
                # The epsilon: a wait that ends on a frame's due time makes it due, rounding
                # or not (else the loop would spin on a wait of 0).
                due = int(math.floor((self.clock() - t0) * fps + 1e-6))
                if due - s.frame > max_lag:
                    n = s.skip_to(due)
                    self.skipped += n
                    s.notice(f"the simulation fell {n / fps:.2f} s behind the clock (a stall); "
                             "skipped ahead")
                fr = None
                while s.frame <= due and not self._stop.is_set():
                    fr = s.next_frame()
                    self._count()
                if fr is not None:
                    self.publish(fr, self)
                wait = t0 + s.frame / fps - self.clock()
                if wait > 0:
                    self.wait(wait)
        except BaseException as err:  # reported by the server; the page says so too
            self.error = err
            log(f"the driver stopped: {type(err).__name__}: {err}")

    def _count(self) -> None:
        now = time.perf_counter()
        self.frames_done += 1
        self._stamps.append(now)
        while self._stamps and now - self._stamps[0] > RATE_WINDOW_S:
            self._stamps.popleft()
        if len(self._stamps) > 1:
            self.sim_fps = (len(self._stamps) - 1) / max(self._stamps[-1] - self._stamps[0],
                                                         1e-9)
        t_mark, cpu_mark = self._cpu_mark
        if now - t_mark >= RATE_WINDOW_S:
            cpu = time.process_time()
            self.cpu = (cpu - cpu_mark) / (now - t_mark)
            self._cpu_mark = (now, cpu)


__all__ = ["Driver", "MAX_LAG_S"]
