"""SPI1 as a transmit-only master (RM0368 §20.3) fed by DMA2 (§9), the WS2812 line's source.

The SPI clock is APB2 / 2^(BR+1) (§20.5.1) of the APB2 the RCC model gives at the time the
transfer starts. A DMA stream moves its NDTR bytes to the SPI only when (stream, channel)
is a request route of SPI1_TX (Table 28: DMA2 stream 3 or 5, channel 3) and SPI1 is enabled
with TXDMAEN; the bytes then leave MOSI back to back (the DMA keeps TXE served), most
significant bit first, and reach the strip only if a pin carries SPI1_MOSI.

Fault `dma-stall`: the stream never receives a request (EN stays set, NDTR never moves, until
software clears EN)."""

from __future__ import annotations

from .memmap import Model

SPI1_DR = 0x4001300C
# RM0368 §9.3.3 Table 28 (DMA2 request mapping), the SPI1 rows; RM0383 Table 27 agrees.
DMA2_ROUTES = {(3, 3): "SPI1_TX", (5, 3): "SPI1_TX", (0, 3): "SPI1_RX", (2, 3): "SPI1_RX",
               (2, 2): "TIM8_CH1", (3, 4): "SDIO", (7, 4): "USART1_TX", (5, 6): "TIM1_UP"}
FLAG_OFFSET = (0, 6, 16, 22)
CR1_CONFIG = 0xFFBF & ~(1 << 8)  # every CR1 bit but SPE and SSI (§20.5.1)


class Spi(Model):
    def __init__(self, periph, machine, rcc, gpio, line):
        super().__init__(periph, machine)
        self.rcc, self.gpio, self.line = rcc, gpio, line
        self.busy_until = 0.0
        self.warned = False

    def enabled_for_dma(self) -> bool:
        return bool(self.reg("CR1") & (1 << 6)) and bool(self.reg("CR2") & 2)

    def bit_time(self) -> float:
        br = (self.reg("CR1") >> 3) & 7
        return 2 ** (br + 1) / self.rcc.pclk2()

    def transmit(self, t0: float, data: bytes) -> None:
        """Bytes leaving MOSI from t0 on, back to back."""
        bt = self.bit_time()
        self.busy_until = max(self.busy_until, t0 + 8 * bt * len(data))
        if self.gpio.pins_for("SPI1_MOSI"):
            self.line.transfer(t0, data, bt)
        elif not self.warned:
            self.warned = True
            self.m.log.flag("gpio.af", "SPI1_MOSI is on no pin: "
                            + ", ".join(self.gpio.describe(p) for p in ("PA7", "PB5")))

    def read(self, r, off):
        if r.name == "SR":
            v = self.regs[off] | 2  # TXE: the DMA or the CPU keeps it served
            busy = self.m.time_s() < self.busy_until
            return (v | 0x80) if busy else (v & ~0x80)
        return self.regs[off]

    def write(self, r, off, value):
        if r.name == "CR1":
            old = self.regs[off]
            if old & (1 << 6) and (old ^ value) & CR1_CONFIG:
                self.m.log.flag("spi.config_spe", f"CR1 0x{old:04x} -> 0x{value:04x} while SPE")
            if value & (1 << 6) and not old & (1 << 6):
                if value & (1 << 2) and value & (1 << 9) and not value & (1 << 8):
                    self.m.log.flag("spi.modf", "master with SSM and SSI clear: mode fault")
                    value &= ~((1 << 6) | (1 << 2))
            self.regs[off] = value
            return
        if r.name == "DR":
            if self.reg("CR1") & (1 << 6):
                self.transmit(max(self.m.time_s(), self.busy_until), bytes([value & 0xFF]))
            return
        self.regs[off] = value


class Dma(Model):
    """DMA2: streams 0-7 (SxCR at 0x10 + 0x18 s) and their flags."""

    def __init__(self, periph, machine, spi: Spi, fault: str = ""):
        super().__init__(periph, machine)
        self.spi = spi
        self.fault = fault
        self.active: dict[int, dict] = {}  # stream -> transfer in flight
        self.on_start = None  # callback(stream, t) when a stream starts moving bytes

    @staticmethod
    def stream_of(off: int):
        if off < 0x10 or off >= 0x10 + 8 * 0x18:
            return None, None
        return (off - 0x10) // 0x18, (off - 0x10) % 0x18

    def flags(self, s: int) -> int:
        reg = "LISR" if s < 4 else "HISR"
        return (self.reg(reg) >> FLAG_OFFSET[s & 3]) & 0x3D

    def _set_flags(self, s: int, bits: int) -> None:
        reg = "LISR" if s < 4 else "HISR"
        self.set(reg, self.reg(reg) | (bits << FLAG_OFFSET[s & 3]))

    def next_event(self):
        ends = [t["end"] for t in self.active.values() if t.get("end") is not None]
        return min(ends) if ends else None

    def busy(self) -> bool:
        return False

    def update(self) -> None:
        if not self.active:
            return
        now = self.m.time_s()
        for s, t in list(self.active.items()):
            if t.get("end") is not None and now >= t["end"]:
                self._complete(s, t["n"])

    def _complete(self, s: int, sent: int) -> None:
        t = self.active.pop(s)
        if sent:
            self.spi.transmit(t["t0"], t["data"][:sent])
        base = 0x10 + 0x18 * s
        self.regs[base] &= ~1  # EN cleared by hardware at the end (§9.3.7)
        self.regs[base + 4] = t["n"] - sent
        if sent == t["n"]:
            self._set_flags(s, 0x20 | 0x10)  # TCIF, HTIF

    def _enable(self, s: int, cr: int) -> None:
        log = self.m.log
        base = 0x10 + 0x18 * s
        if self.flags(s):
            log.flag("dma.flags", f"stream {s} enabled with flags 0x{self.flags(s):02x} set")
        ch = (cr >> 25) & 7
        route = DMA2_ROUTES.get((s, ch), "nothing")
        n = self.regs[base + 4] & 0xFFFF
        par, m0 = self.regs[base + 8], self.regs[base + 0xC]
        spi_tx = self.spi.reg("CR2") & 2
        if spi_tx and route != "SPI1_TX":
            log.flag("dma.request", f"stream {s} channel {ch} serves {route}, not SPI1_TX")
        if route == "SPI1_TX":
            if par != SPI1_DR or not 0x20000000 <= m0 < 0x20000000 + self.m.ram_bytes:
                log.flag("dma.addresses", f"PAR 0x{par:08x}, M0AR 0x{m0:08x}")
            if (cr >> 6) & 3 != 1 or (cr >> 11) & 3 or (cr >> 13) & 3:
                log.flag("dma.addresses", f"SxCR 0x{cr:08x}: not memory-to-peripheral bytes")
        t = {"t0": self.m.time_s(), "n": n, "end": None, "data": b""}
        self.active[s] = t
        if route != "SPI1_TX" or not self.spi.enabled_for_dma() or self.fault == "dma-stall":
            return  # no request ever comes: EN stays set
        try:
            t["data"] = bytes(self.m.uc.mem_read(m0, n))
        except Exception:  # noqa: BLE001 - an unmapped source is a bus error of the stream
            self._set_flags(s, 0x08)
            log.flag("dma.addresses", f"M0AR 0x{m0:08x} + {n} is not memory")
            self.active.pop(s)
            return
        t["end"] = t["t0"] + n * 8 * self.spi.bit_time()
        if self.on_start is not None:
            self.on_start(s, t["t0"])

    def read(self, r, off):
        self.update()
        return self.regs[off]

    def write(self, r, off, value):
        self.update()
        name = r.name
        if name in ("LIFCR", "HIFCR"):
            reg = "LISR" if name == "LIFCR" else "HISR"
            self.set(reg, self.reg(reg) & ~value)
            return
        s, sub = self.stream_of(off)
        if s is None:
            self.regs[off] = value
            return
        base = 0x10 + 0x18 * s
        en = self.regs[base] & 1
        if sub == 0:  # SxCR
            if en and value & 1:
                if (value ^ self.regs[off]) & ~1:
                    self.m.log.flag("dma.config_en", f"S{s}CR 0x{value:08x} while EN")
                return
            if en and not value & 1:  # software stops the stream: it ends after this byte
                t = self.active.get(s)
                if t is not None and t.get("end") is not None:
                    bt = self.spi.bit_time() * 8
                    sent = min(t["n"], int((self.m.time_s() - t["t0"]) / bt) + 1)
                    t["n_sent"] = sent
                    self._complete(s, sent)
                else:
                    self.active.pop(s, None)
                    self.regs[off] = value
                return
            self.regs[off] = value
            if value & 1:
                self._enable(s, value)
            return
        if en and sub in (4, 8, 0xC, 0x10):
            self.m.log.flag("dma.config_en", f"stream {s} register +0x{sub:x} written while EN")
            return
        self.regs[off] = value
