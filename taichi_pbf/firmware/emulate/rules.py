"""The rules the emulator checks, each with the document and section it comes from, and the
record of the ones broken.

RM0368 is ST's reference manual of the STM32F401 (rev. 5), RM0383 that of the STM32F411
(rev. 3), DS10086 / DS10314 their datasheets, PM0214 the Cortex-M4 programming manual; the
WS2812B figures are the Worldsemi datasheet's. Each rule is one short sentence a reader can
check against its section; the models in this package apply them to what the image does, not
to what its drivers meant."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Rule:
    id: str
    source: str
    text: str


RULES = {r.id: r for r in (
    # memory map and register access (the SVD, RM0368 §2.3 and each peripheral's register map)
    Rule("bus.unmapped", "RM0368 §2.3 Table 1 / SVD",
         "every peripheral access hits a register the SVD describes"),
    Rule("bus.width", "RM0368 §6.3, §8.4, §9.5, §18.6, §20.5 (access widths)",
         "each peripheral is accessed with a width its register map allows"),
    Rule("bus.read_only", "SVD access / RM0368 register maps",
         "no write to a read-only register"),
    Rule("bus.write_only", "SVD access / RM0368 register maps",
         "no read of a write-only register"),
    Rule("bus.reserved", "RM0368 §1.2 (rw, reserved: 'must be kept at reset value')",
         "a write keeps the register's reserved bits at their reset value"),
    Rule("bus.clock_gate", "RM0368 §6.3.9-§6.3.12 (RCC_AHB1ENR, RCC_APB1ENR, RCC_APB2ENR)",
         "a peripheral's registers are used only after its RCC clock-enable bit is set "
         "(before, writes are ignored and reads return 0)"),
    Rule("bus.fault", "PM0214 §2.4 (faults)", "the image takes no fault and no reset"),
    # clocks
    Rule("rcc.pll_while_on", "RM0368 §6.3.2 (RCC_PLLCFGR: 'written only if PLL is disabled')",
         "PLLCFGR is written only while the PLL is off"),
    Rule("rcc.vco_in", "RM0368 §6.3.2 (PLLM: VCO input 1-2 MHz)",
         "the PLL's input (source / PLLM) lies in 1-2 MHz"),
    Rule("rcc.vco_out", "RM0368 §6.3.2 (PLLN: VCO output 192-432 MHz); RM0383 §6.3.2 (100-432)",
         "the VCO output (input x PLLN) lies in the chip's range"),
    Rule("rcc.pll_fields", "RM0368 §6.3.2 (PLLM 2-63, PLLN 50-432, PLLQ 2-15)",
         "PLLM, PLLN and PLLQ hold allowed values when the PLL starts"),
    Rule("rcc.sysclk_max", "RM0368 §6.2 (84 MHz); RM0383 §6.2 (100 MHz)",
         "SYSCLK/HCLK never exceed the chip's maximum"),
    Rule("rcc.apb1_max", "RM0368 §6.2 (APB1 <= 42 MHz); RM0383 §6.2 (<= 50 MHz)",
         "APB1 never exceeds its maximum"),
    Rule("rcc.apb2_max", "RM0368 §6.2 (APB2 <= 84 MHz); RM0383 §6.2 (<= 100 MHz)",
         "APB2 never exceeds its maximum"),
    Rule("rcc.switch_not_ready", "RM0368 §6.3.3 (SW: a source not ready is not selected)",
         "SYSCLK is switched only to a ready source"),
    Rule("flash.latency", "RM0368 §3.4.1 Table 6; RM0383 §3.4.1 Table 5 (2.7-3.6 V)",
         "the flash wait states suit HCLK whenever it changes (raised before a faster clock)"),
    Rule("pwr.vos", "RM0368 §5.1.4 / §5.4.1 (VOS scale 2: <= 84 MHz; scale 3: <= 60 MHz); "
         "RM0383 §5.1.4 (scale 1 <= 100, 2 <= 84, 3 <= 64)",
         "the regulator scale allows HCLK"),
    Rule("pwr.vos_pll_on", "RM0368 §5.4.1 (PWR_CR VOS: 'can be modified only when the PLL is OFF')",
         "VOS changes only while the PLL is off"),
    # pins
    Rule("gpio.af", "DS10086 Table 9 / DS10314 Table 9 (alternate function mapping); "
         "RM0368 §8.3.2", "a peripheral signal in use is on a pin in alternate-function mode "
         "with that signal's AF number"),
    Rule("gpio.i2c_open_drain", "RM0368 §18.3.1 / §8.3.7 (I2C pins open-drain)",
         "the I2C pins are open-drain outputs"),
    # I2C
    Rule("i2c.freq", "RM0368 §18.6.2 (I2C_CR2 FREQ = APB1 in MHz; 2-42 MHz, Fm >= 4 MHz)",
         "CR2.FREQ equals the APB1 clock in MHz, within its range"),
    Rule("i2c.config_pe", "RM0368 §18.6.8 / §18.6.9 (CCR and TRISE 'only when PE = 0')",
         "CCR and TRISE are written only while the peripheral is disabled"),
    Rule("i2c.scl", "RM0368 §18.6.8 (Fm: SCL <= 400 kHz; tLOW >= 1.3 us, tHIGH >= 0.6 us)",
         "the SCL the registers give is a legal fast-mode clock"),
    Rule("i2c.trise", "RM0368 §18.6.9 (TRISE = 300 ns x FREQ + 1 in Fm)",
         "TRISE matches the rise time for the bus clock"),
    Rule("i2c.last_byte_nack", "RM0368 §18.3.3 (master receiver: NACK the last byte, EV7_1 "
         "'before the ACK pulse of the current byte')",
         "the last byte of a read is NACKed and followed by STOP"),
    Rule("i2c.sequence", "RM0368 §18.3.3 (master transmitter/receiver event sequences)",
         "the master follows START, address, data, STOP in order"),
    # SPI / DMA
    Rule("spi.config_spe", "RM0368 §20.3.3 / §20.5.1 (BR, MSTR and the mode are set before SPE)",
         "SPI1's BR, MSTR and mode do not change while SPE is set"),
    Rule("spi.modf", "RM0368 §20.3.10 (mode fault: master with NSS low)",
         "a master with software NSS keeps SSI set"),
    Rule("dma.request", "RM0368 §9.3.3 Table 28 (SPI1_TX: DMA2 stream 3 or 5, channel 3)",
         "an enabled stream is routed to the request it serves"),
    Rule("dma.config_en", "RM0368 §9.5.5 (SxCR, SxNDTR, SxPAR, SxM0AR written only with EN = 0)",
         "a stream is configured only while it is disabled"),
    Rule("dma.flags", "RM0368 §9.3.17 (clear the stream's flags before enabling it)",
         "a stream is enabled only with its event flags cleared"),
    Rule("dma.addresses", "RM0368 §9.3.6 (PAR the peripheral's data register, M0AR in RAM)",
         "the stream moves RAM to SPI1_DR"),
    # the LEDs (the WS2812B datasheet)
    Rule("ws2812.t0h", "WS2812B datasheet (T0H 0.4 us +-150 ns)", "every 0's high time"),
    Rule("ws2812.t1h", "WS2812B datasheet (T1H 0.8 us +-150 ns)", "every 1's high time"),
    Rule("ws2812.bit", "WS2812B datasheet (a bit 1.25 us +-600 ns)", "every bit's period"),
    Rule("ws2812.gap", "WS2812B datasheet (reset: low > 280 us)",
         "a low gap is a bit's low time or a reset, nothing between"),
    Rule("ws2812.frame", "WS2812B datasheet (24 bits a LED, GRB)",
         "a latched frame holds 24 bits for every LED"),
    # the firmware's contract (docs/firmware.md)
    Rule("fw.hang", "docs/firmware.md (every wait bounded)",
         "the image keeps sending frames: none is missing for longer than the bound"),
    Rule("fw.fpu", "PM0214 §4.6.1 (CPACR CP10/CP11 before FPU instructions)",
         "the FPU is enabled before main runs the solver"),
    Rule("core.irq", "PM0214 §4.2 (NVIC)", "no interrupt the harness does not model is enabled"),
)}


@dataclass
class Violation:
    rule: str
    time_s: float
    detail: str

    def line(self) -> str:
        r = RULES[self.rule]
        return f"{self.rule} at {self.time_s * 1e3:.3f} ms: {self.detail} [{r.source}]"


class Log:
    """The violations seen, each rule's first few kept in full, all counted."""

    KEEP = 5

    def __init__(self, clock):
        self.clock = clock  # () -> seconds of emulated time
        self.counts: dict[str, int] = {}
        self.items: list[Violation] = []

    def flag(self, rule: str, detail: str) -> None:
        assert rule in RULES, rule
        n = self.counts.get(rule, 0)
        self.counts[rule] = n + 1
        if n < self.KEEP:
            self.items.append(Violation(rule, self.clock(), detail))

    def total(self) -> int:
        return sum(self.counts.values())
