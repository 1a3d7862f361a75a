"""The WS2812B's view of its data line: pulses timed from the SPI clock the registers
produce, judged against the datasheet (T0H 0.4 us, T1H 0.8 us, each +-150 ns; a bit
1.25 us +-600 ns; reset/latch: low for more than 280 us), decoded into bytes (24 bits a LED,
in wire order). A frame is latched by a reset; what violates a tolerance is flagged and the
pulse is still read as the nearer of 0 and 1, as a part would do at best."""

from __future__ import annotations

import numpy as np

T0H, T1H, TOL = 400e-9, 800e-9, 150e-9
BIT, BIT_TOL = 1250e-9, 600e-9
RESET = 280e-6


class Strip:
    def __init__(self, log, leds: int):
        self.log = log
        self.leds = leds
        self.bits: list[int] = []
        self.frames: list[tuple[float, bytes]] = []  # (latch time, wire bytes)
        self.last_t = 0.0  # end of the last transfer (the line idles low after it)
        self.level, self.dur = 0, 0.0  # the run in progress
        self.high = None  # a high pulse whose low is still running
        self.pulses = 0
        self.worst = {"t0h": [1.0, 0.0], "t1h": [1.0, 0.0], "bit": [1.0, 0.0]}

    def _judge(self, high: float, low: float) -> None:
        """One high pulse and the low after it (low = inf: the line stays low)."""
        self.pulses += 1
        one = abs(high - T1H) < abs(high - T0H)
        key = "t1h" if one else "t0h"
        w = self.worst[key]
        w[0], w[1] = min(w[0], high), max(w[1], high)
        if abs(high - (T1H if one else T0H)) > TOL:
            self.log.flag(f"ws2812.{key}", f"high {high * 1e9:.0f} ns")
        self.bits.append(1 if one else 0)
        if low > RESET:
            self._latch()
            return
        period = high + low
        self.worst["bit"][0] = min(self.worst["bit"][0], period)
        self.worst["bit"][1] = max(self.worst["bit"][1], period)
        if abs(period - BIT) > BIT_TOL:
            if low > BIT + BIT_TOL:
                self.log.flag("ws2812.gap", f"low {low * 1e6:.2f} us: neither a bit nor a reset")
            else:
                self.log.flag("ws2812.bit", f"bit {period * 1e9:.0f} ns")

    def _latch(self) -> None:
        n = len(self.bits)
        if n:
            if n != 24 * self.leds:
                self.log.flag("ws2812.frame", f"{n} bits latched, {24 * self.leds} expected")
            b = np.packbits(np.array(self.bits[: n - n % 8], np.uint8)).tobytes()
            self.frames.append((self.last_t, b))
        self.bits = []

    def _push(self, level: int, dur: float) -> None:
        if level == self.level:
            self.dur += dur
            return
        self._close()
        self.level, self.dur = level, dur

    def _close(self) -> None:
        if self.level == 1:
            self.high = self.dur
        elif self.high is not None:
            self._judge(self.high, self.dur)
            self.high = None
        elif self.dur > RESET:
            self._latch()

    def transfer(self, t0: float, data: bytes, bit_time: float) -> None:
        """Bytes leaving MOSI at `bit_time` a bit from t0 on (the line idles low between)."""
        bits = np.unpackbits(np.frombuffer(data, np.uint8))
        if not len(bits):
            return
        if t0 > self.last_t:
            self._push(0, t0 - self.last_t)
        edges = np.flatnonzero(np.diff(bits)) + 1
        starts = np.concatenate([[0], edges])
        lens = np.diff(np.concatenate([starts, [len(bits)]]))
        for v, n in zip(bits[starts].tolist(), lens.tolist(), strict=True):
            self._push(v, n * bit_time)
        self.last_t = max(self.last_t, t0) + len(bits) * bit_time
        if self.level == 0 and self.dur > RESET:  # latched already: decode it now
            self._close()
            self.dur = 0.0

    def finish(self, t_end: float) -> None:
        if t_end > self.last_t:
            self._push(0, t_end - self.last_t)
            self.last_t = t_end
        if self.level == 1:  # a line left high: its pulse is as long as the run
            self._close()
            self.level, self.dur = 0, 2 * RESET
        self._close()
