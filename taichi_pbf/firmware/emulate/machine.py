"""The board: the chip's models wired together (RCC, FLASH, PWR, GPIO, I2C1 with the
MPU-6050, SPI1, DMA2, the WS2812 strip) around the CPU harness, and the loop that runs it."""

from __future__ import annotations

from . import cpu as cpu_mod
from .cpu import COARSE, FINE, HANDLER, Core, Cpu, Elf, Stop
from .gpio import Gpio, Port
from .i2c import I2c, Mpu6050
from .memmap import Bus
from .rcc import CHIPS, HSI_HZ, Flash, Pwr, Rcc
from .rules import Log
from .spidma import Dma, Spi
from .svd import load
from .ws2812 import Strip

FAULTS = ("no-hse", "imu-nack", "imu-wrong-id", "sda-stuck", "imu-unplugged", "dma-stall")


class Machine:
    def __init__(self, elf: Elf, chip: str, hse_hz: int, leds: int, accel, fault: str = "",
                 unplug_s: float = 0.0):
        self.log = Log(self.time_s)
        self.chip = chip
        self.board_hse_hz = hse_hz
        lim = CHIPS[chip]
        self.ram_bytes = lim.ram_bytes
        self.cycles = 0
        self.accesses_in_chunk = 0
        self.t_base, self.c_base, self.hz = 0.0, 0, float(HSI_HZ)
        svd = load(chip)
        self.bus = Bus(svd, self.log, lambda reg, bit: self.rcc.enabled(reg, bit))
        self.rcc = Rcc(svd["RCC"], self, lim, crystal=fault != "no-hse")
        self.flash = Flash(svd["FLASH"], self, lim)
        self.pwr = Pwr(svd["PWR"], self, lim)
        self.rcc.flash, self.rcc.pwr, self.flash.rcc, self.pwr.rcc = (self.flash, self.pwr,
                                                                       self.rcc, self.rcc)
        ports = {}
        for letter in "ABCDEH":
            name = f"GPIO{letter}"
            if name in svd:
                ports[letter] = Port(svd[name], self, letter)
        self.gpio = Gpio(ports)
        self.strip = Strip(self.log, leds)
        self.spi = Spi(svd["SPI1"], self, self.rcc, self.gpio, self.strip)
        self.dma = Dma(svd["DMA2"], self, self.spi, fault)
        who = 0x70 if fault == "imu-wrong-id" else 0x68
        self.mpu = Mpu6050(accel, who)
        self.i2c = I2c(svd["I2C1"], self, self.rcc, self.gpio, self.mpu, fault, unplug_s)
        for model in (self.rcc, self.flash, self.pwr, *ports.values(), self.spi, self.dma,
                      self.i2c):
            self.bus.attach(model)
        self.core = Core(self)
        self.cpu = Cpu(self, elf, lim.flash_bytes, lim.ram_bytes)
        self.uc = self.cpu.uc
        self.frame_now = lambda: None  # the image's own frame count, when the runner knows it
        self.handler_entries = 0
        self.instructions = 0

    # --- time -------------------------------------------------------------------------------
    def cycle_now(self) -> int:
        return self.cycles + self.accesses_in_chunk

    def time_s(self) -> float:
        return self.t_base + (self.cycle_now() - self.c_base) / self.hz

    def clock_changed(self, before: float, after: float) -> None:
        self.t_base = self.time_s()
        self.c_base = self.cycle_now()
        self.hz = float(after)

    def _cycles_until(self, t: float) -> int:
        return max(0, int((t - self.time_s()) * self.hz + 0.999))

    # --- the loop ---------------------------------------------------------------------------
    def step(self) -> None:
        """One chunk of execution (or one sleep until the next event)."""
        core, c = self.core, self.cpu
        if core.next_tick is not None and core.next_tick <= self.cycles:
            core.tick()
        if core.pending and c.can_take():
            core.pending = False
            if self.handler_entries == 0 and (core.cpacr >> 20) & 0xF != 0xF:
                self.log.flag("fw.fpu", f"CPACR 0x{core.cpacr:08x} when main runs")
            self.handler_entries += 1
            c.take(15)
        self.i2c.update()
        self.dma.update()
        budget = FINE if self.i2c.busy() else HANDLER if c.in_handler else COARSE
        if core.next_tick is not None:
            budget = min(budget, max(1, core.next_tick - self.cycles))
        for t in (self.i2c.next_event(), self.dma.next_event()):
            if t is not None:
                budget = min(budget, max(1, self._cycles_until(t)))
        self.accesses_in_chunk = 0
        asleep = c.run(budget)
        self.accesses_in_chunk = 0
        self.cycles += budget
        self.instructions += budget
        if asleep and not core.pending and not c.in_handler:
            if core.next_tick is None:
                self.log.flag("fw.hang", "WFI with no interrupt that could wake it")
                raise Stop("asleep for ever")
            if core.next_tick > self.cycles:
                self.cycles = core.next_tick


__all__ = ["Machine", "FAULTS", "Stop", "cpu_mod"]
