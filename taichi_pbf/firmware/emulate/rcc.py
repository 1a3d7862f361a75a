"""RCC, FLASH and PWR: the clock tree the registers actually produce, from RM0368 §6 (RM0383
§6 for the F411), the flash wait states of §3.4.1 and the regulator scale of §5.

The oscillators start after their datasheet times (HSE: 2 ms, DS10086 §6.3.7 t_SU(HSE);
PLL lock: 100 us, §6.3.10 t_LOCK) unless the fault `no-hse` removes the crystal. SYSCLK follows
CFGR.SW once the chosen source is ready; the other models read `hclk`, `pclk1`, `pclk2`."""

from __future__ import annotations

from dataclasses import dataclass

from .memmap import Model

HSI_HZ = 16_000_000
HSE_STARTUP_S = 2e-3
PLL_LOCK_S = 100e-6


@dataclass(frozen=True)
class Limits:
    """A chip's clock limits (the RM section each comes from is in rules.py)."""

    sysclk_max: float
    apb1_max: float
    apb2_max: float
    vco_out: tuple[float, float]
    latency: tuple[tuple[float, int], ...]  # (HCLK up to, wait states) at 2.7-3.6 V
    vos: dict  # PWR_CR.VOS value -> highest HCLK
    vos_reset: int
    flash_bytes: int
    ram_bytes: int


CHIPS = {
    # RM0368 §6.2, §6.3.2, §3.4.1 Table 6, §5.1.4 / PWR_CR (VOS 01 scale 3 <= 60 MHz, 10 scale 2
    # <= 84 MHz; the reserved codes 00 and 11 select scale 3 and scale 2); reset VOS = 10.
    "STM32F401": Limits(84e6, 42e6, 84e6, (192e6, 432e6),
                        ((30e6, 0), (60e6, 1), (84e6, 2)),
                        {0: 60e6, 1: 60e6, 2: 84e6, 3: 84e6}, 2, 256 * 1024, 64 * 1024),
    # RM0383 §6.2, §6.3.2 (VCO 100-432 MHz), §3.4.1 Table 5, §5.1.4 (01 scale 3 <= 64, 10
    # scale 2 <= 84, 11 scale 1 <= 100); reset VOS = 11.
    "STM32F411": Limits(100e6, 50e6, 100e6, (100e6, 432e6),
                        ((30e6, 0), (64e6, 1), (90e6, 2), (100e6, 3)),
                        {0: 64e6, 1: 64e6, 2: 84e6, 3: 100e6}, 3, 512 * 1024, 128 * 1024),
}

AHB_DIV = {8: 2, 9: 4, 10: 8, 11: 16, 12: 64, 13: 128, 14: 256, 15: 512}
APB_DIV = {4: 2, 5: 4, 6: 8, 7: 16}


class Rcc(Model):
    def __init__(self, periph, machine, limits: Limits, crystal: bool):
        super().__init__(periph, machine)
        self.lim = limits
        self.crystal = crystal
        self.hse_on_at = None  # time HSEON was set
        self.pll_on_at = None
        self.sw = 0  # the source SYSCLK runs from: 0 HSI, 1 HSE, 2 PLL
        self.flash = None  # the Flash model (latency)
        self.pwr = None

    # --- state ------------------------------------------------------------------------------
    def hse_ready(self) -> bool:
        return (self.crystal and self.hse_on_at is not None
                and self.m.time_s() - self.hse_on_at >= HSE_STARTUP_S)

    def pll_input(self) -> float:
        cfg = self.reg("PLLCFGR")
        src = HSI_HZ if not (cfg >> 22) & 1 else (self.m.board_hse_hz if self.crystal else 0)
        return src / max(cfg & 0x3F, 1)

    def pll_hz(self) -> float:
        cfg = self.reg("PLLCFGR")
        n = (cfg >> 6) & 0x1FF
        p = 2 * (((cfg >> 16) & 3) + 1)
        return self.pll_input() * n / p

    def pll_ready(self) -> bool:
        if self.pll_on_at is None or self.m.time_s() - self.pll_on_at < PLL_LOCK_S:
            return False
        cfg = self.reg("PLLCFGR")
        return not ((cfg >> 22) & 1) or self.hse_ready()

    def sysclk(self) -> float:
        return (HSI_HZ, self.m.board_hse_hz, self.pll_hz())[self.sw]

    def hclk(self) -> float:
        return self.sysclk() / AHB_DIV.get((self.reg("CFGR") >> 4) & 0xF, 1)

    def pclk1(self) -> float:
        return self.hclk() / APB_DIV.get((self.reg("CFGR") >> 10) & 7, 1)

    def pclk2(self) -> float:
        return self.hclk() / APB_DIV.get((self.reg("CFGR") >> 13) & 7, 1)

    def enabled(self, reg: str, bit: int) -> bool:
        return bool((self.reg(reg) >> bit) & 1)

    # --- registers --------------------------------------------------------------------------
    def read(self, r, off):
        if r.name == "CR":
            v = self.regs[off] & ~((1 << 1) | (1 << 17) | (1 << 25))
            v |= 1 << 1 if v & 1 else 0  # HSIRDY: the HSI runs from reset
            v |= (1 << 17) if self.hse_ready() else 0
            v |= (1 << 25) if self.pll_ready() else 0
            return v
        if r.name == "CFGR":
            return (self.regs[off] & ~0xC) | (self.sw << 2)
        return self.regs[off]

    def write(self, r, off, value):
        log = self.m.log
        if r.name == "CR":
            old = self.regs[off]
            if value & (1 << 16) and not old & (1 << 16):
                self.hse_on_at = self.m.time_s()
            if not value & (1 << 16):
                if self.sw == 1 or (self.sw == 2 and (self.reg("PLLCFGR") >> 22) & 1):
                    value |= 1 << 16  # the hardware keeps a source in use running (§6.3.1)
                else:
                    self.hse_on_at = None
            if value & (1 << 24) and not old & (1 << 24):
                self._pll_start()
            if not value & (1 << 24):
                if self.sw == 2:
                    value |= 1 << 24
                else:
                    self.pll_on_at = None
            self.regs[off] = value
            return
        if r.name == "PLLCFGR":
            if self.regs[self._off("CR")] & (1 << 24):
                log.flag("rcc.pll_while_on", f"PLLCFGR = 0x{value:08x} while PLLON (ignored)")
                return
            self.regs[off] = value
            return
        if r.name == "CFGR":
            before = self.hclk()
            self.regs[off] = value
            want = value & 3
            if want != self.sw:
                ready = (True, self.hse_ready(), self.pll_ready(), False)[want]
                if not ready:
                    log.flag("rcc.switch_not_ready",
                             f"SW = {want} while that source is not ready (stays on {self.sw})")
                else:
                    self.sw = want
            self.clock_changed(before)
            return
        self.regs[off] = value

    def _pll_start(self):
        log = self.m.log
        cfg = self.reg("PLLCFGR")
        m, n, q = cfg & 0x3F, (cfg >> 6) & 0x1FF, (cfg >> 24) & 0xF
        if not (2 <= m <= 63 and 50 <= n <= 432 and 2 <= q <= 15):
            log.flag("rcc.pll_fields", f"PLLM {m}, PLLN {n}, PLLQ {q}")
        vin = self.pll_input()
        if not 1e6 <= vin <= 2e6 + 1:
            log.flag("rcc.vco_in", f"VCO input {vin / 1e6:g} MHz")
        vout = vin * n
        lo, hi = self.lim.vco_out
        if vin and not lo <= vout <= hi:
            log.flag("rcc.vco_out", f"VCO output {vout / 1e6:g} MHz (allowed {lo / 1e6:g}-"
                     f"{hi / 1e6:g})")
        if self.pwr is not None:
            self.pwr.pll_started()
        self.pll_on_at = self.m.time_s()

    def clock_changed(self, before: float) -> None:
        """Check the limits after a change of the clock tree (a switch, a divider, latency)."""
        log = self.m.log
        h = self.hclk()
        if h > self.lim.sysclk_max:
            log.flag("rcc.sysclk_max", f"HCLK {h / 1e6:g} MHz")
        if self.pclk1() > self.lim.apb1_max:
            log.flag("rcc.apb1_max", f"APB1 {self.pclk1() / 1e6:g} MHz")
        if self.pclk2() > self.lim.apb2_max:
            log.flag("rcc.apb2_max", f"APB2 {self.pclk2() / 1e6:g} MHz")
        if self.flash is not None:
            self.flash.check(h)
        if self.pwr is not None:
            self.pwr.check(h)
        if h != before:
            self.m.clock_changed(before, h)


class Flash(Model):
    """FLASH_ACR.LATENCY against HCLK (RM0368 §3.4.1: raise the wait states before a faster
    clock, lower them after a slower one)."""

    def __init__(self, periph, machine, limits: Limits):
        super().__init__(periph, machine)
        self.lim = limits
        self.rcc = None

    def needed(self, hclk: float) -> int:
        for top, ws in self.lim.latency:
            if hclk <= top + 1:
                return ws
        return self.lim.latency[-1][1] + 1

    def check(self, hclk: float) -> None:
        have = self.reg("ACR") & 0xF
        need = self.needed(hclk)
        if have < need:
            self.m.log.flag("flash.latency", f"{have} wait states at HCLK {hclk / 1e6:g} MHz "
                            f"(needs {need})")

    def write(self, r, off, value):
        self.regs[off] = value
        if r.name == "ACR" and self.rcc is not None:
            self.check(self.rcc.hclk())


class Pwr(Model):
    def __init__(self, periph, machine, limits: Limits):
        super().__init__(periph, machine)
        self.lim = limits
        self.rcc = None
        self.set("CR", (self.reg("CR") & ~(3 << 14)) | (limits.vos_reset << 14))

    def vos(self) -> int:
        return (self.reg("CR") >> 14) & 3

    def check(self, hclk: float) -> None:
        top = self.lim.vos[self.vos()]
        if hclk > top + 1:
            self.m.log.flag("pwr.vos", f"VOS {self.vos()} allows {top / 1e6:g} MHz, HCLK "
                            f"{hclk / 1e6:g} MHz")

    def pll_started(self) -> None:
        pass

    def write(self, r, off, value):
        if r.name == "CR" and self.rcc is not None and (value ^ self.regs[off]) & (3 << 14):
            if self.rcc.regs[self.rcc._off("CR")] & (1 << 24):
                self.m.log.flag("pwr.vos_pll_on", f"VOS {self.vos()} -> {(value >> 14) & 3}")
        self.regs[off] = value
