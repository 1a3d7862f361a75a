"""The boards `taichi-pbf firmware --board` builds for, declared once (no Taichi, no numpy).

Each board names its chip's memory map (its own linker script and start-up file under
``c/boards/<name>/``), its clock tree (crystal, PLL, bus dividers, flash wait states), the I2C
pins of the MPU-6050 and the pin and peripheral that drive the WS2812 data line. `BOARDS` is
what the CLI's ``--help``, the config's ``firmware.board`` choices, docs/firmware.md and the
cost model (`cost.py`) read.

Pins are given as ``PB6``; each choice names its alternate function. The config may override
the board's default pins (``firmware.i2c_scl``, ``firmware.i2c_sda``, ``firmware.led_pin``)
with any pin this table lists for the board; `resolve_pins` checks them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ..errors import ConfigError


@dataclass(frozen=True)
class Clock:
    """The clock tree: SYSCLK = HSE / pllm * plln / pllp; AHB = SYSCLK / ahb_div; APBx = AHB /
    apbx_div. A start-up that finds no crystal falls back to the 16 MHz internal oscillator
    (HSI) with the buses undivided, and reports it."""

    hse_hz: int
    pllm: int
    plln: int
    pllp: int
    pllq: int
    ahb_div: int
    apb1_div: int
    apb2_div: int
    flash_latency: int  # wait states at sysclk_hz and 3.3 V

    @property
    def sysclk_hz(self) -> int:
        return self.hse_hz // self.pllm * self.plln // self.pllp

    @property
    def apb1_hz(self) -> int:
        return self.sysclk_hz // self.ahb_div // self.apb1_div

    @property
    def apb2_hz(self) -> int:
        return self.sysclk_hz // self.ahb_div // self.apb2_div


HSI_HZ = 16_000_000


@dataclass(frozen=True)
class Pin:
    """A pin with its alternate function for a peripheral signal."""

    name: str  # "PB6"
    af: int

    @property
    def port(self) -> int:  # 0 = A
        return "ABCDEFGHI".index(self.name[1])

    @property
    def number(self) -> int:
        return int(self.name[2:])


@dataclass(frozen=True)
class Board:
    name: str
    mcu: str
    summary: str
    flash_bytes: int
    ram_bytes: int
    clock: Clock
    i2c: str  # peripheral: "I2C1"
    i2c_scl: tuple[Pin, ...]  # the first is the default
    i2c_sda: tuple[Pin, ...]
    led_spi: str  # "SPI1": MOSI drives the WS2812 data line, fed by DMA
    led_pin: tuple[Pin, ...]
    led_dma: tuple[int, int, int] = (2, 3, 3)  # controller, stream, channel of SPI1_TX
    emulated: bool = False  # True: QEMU's model, not a board anyone flashes
    flash_origin: int = 0x08000000
    ram_origin: int = 0x20000000
    extra: dict = field(default_factory=dict)

    @property
    def clock_hz(self) -> int:
        return self.clock.sysclk_hz

    @property
    def dir(self) -> str:
        """Folder of its linker script and start-up file, under c/boards/."""
        return self.name


_I2C1_SCL = (Pin("PB6", 4), Pin("PB8", 4))
_I2C1_SDA = (Pin("PB7", 4), Pin("PB9", 4))
_SPI1_MOSI = (Pin("PA7", 5), Pin("PB5", 5))

BOARDS: dict[str, Board] = {b.name: b for b in (
    Board("blackpill-f401", "STM32F401CCU6",
          "WeAct black pill with an STM32F401CCU6 (the patch's board): 256 KB flash, 64 KB RAM, "
          "25 MHz crystal, 84 MHz",
          256 * 1024, 64 * 1024,
          Clock(hse_hz=25_000_000, pllm=25, plln=336, pllp=4, pllq=7, ahb_div=1, apb1_div=2,
                apb2_div=1, flash_latency=2),
          "I2C1", _I2C1_SCL, _I2C1_SDA, "SPI1", _SPI1_MOSI),
    Board("blackpill-f411", "STM32F411CEU6",
          "WeAct black pill with an STM32F411CEU6: 512 KB flash, 128 KB RAM, 25 MHz crystal, "
          "100 MHz",
          512 * 1024, 128 * 1024,
          Clock(hse_hz=25_000_000, pllm=25, plln=400, pllp=4, pllq=9, ahb_div=1, apb1_div=2,
                apb2_div=1, flash_latency=3),
          "I2C1", _I2C1_SCL, _I2C1_SDA, "SPI1", _SPI1_MOSI),
    Board("qemu-f405", "STM32F405RGT6",
          "QEMU 7.2's netduinoplus2 (STM32F405, 1 MB flash, 128 KB RAM): the emulator target of "
          "the cost figures and `make board-test`; its clock tree is the F405's 168 MHz one",
          1024 * 1024, 128 * 1024,
          Clock(hse_hz=25_000_000, pllm=25, plln=336, pllp=2, pllq=7, ahb_div=1, apb1_div=4,
                apb2_div=2, flash_latency=5),
          "I2C1", _I2C1_SCL, _I2C1_SDA, "SPI1", _SPI1_MOSI, emulated=True),
)}

DEFAULT_BOARD = "blackpill-f401"
BOARD_NAMES = tuple(BOARDS)


def board(name: str) -> Board:
    """The board called `name`, or a ConfigError listing the boards."""
    try:
        return BOARDS[name]
    except KeyError:
        raise ConfigError(f"--board: {name!r} is not a board; allowed: "
                          + ", ".join(BOARDS)) from None


def help_text() -> str:
    """One line per board, for `taichi-pbf firmware --help`."""
    return "; ".join(f"{b.name}: {b.mcu} {b.clock_hz // 1_000_000} MHz, "
                     f"{b.flash_bytes // 1024} KB flash, {b.ram_bytes // 1024} KB RAM"
                     + (" (emulator)" if b.emulated else "") for b in BOARDS.values())


@dataclass(frozen=True)
class Pins:
    scl: Pin
    sda: Pin
    led: Pin


def resolve_pins(b: Board, scl: str = "", sda: str = "", led: str = "") -> Pins:
    """The board's pins with the config's overrides ("" keeps the board's); a ConfigError
    naming the key for a pin the board cannot use there."""

    def pick(key: str, value: str, options: tuple[Pin, ...]) -> Pin:
        if not value:
            return options[0]
        for p in options:
            if p.name == value.strip().upper():
                return p
        raise ConfigError(f"firmware.{key}: {value!r} cannot be that signal on {b.name}; "
                          f"allowed: {', '.join(p.name for p in options)} (or empty: "
                          f"{options[0].name})")

    return Pins(pick("i2c_scl", scl, b.i2c_scl), pick("i2c_sda", sda, b.i2c_sda),
                pick("led_pin", led, b.led_pin))
