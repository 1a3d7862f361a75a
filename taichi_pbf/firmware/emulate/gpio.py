"""GPIO ports: the mode, output type and alternate function of each pin (RM0368 §8.4), and
which peripheral signal a pin carries (the datasheets' alternate-function tables).

A peripheral model asks `Gpio.pins_for(signal)` when it drives a signal; a signal no pin
carries does not reach the outside (a WS2812 strip on PA7 sees nothing when PA7 is on AF4)."""

from __future__ import annotations

from .memmap import Model

# (pin, AF) -> signal: the rows of DS10086 Table 9 (STM32F401) and DS10314 Table 9 (STM32F411)
# for the signals this board uses; both chips agree on these.
AF_TABLE = {
    ("PA5", 5): "SPI1_SCK", ("PA6", 5): "SPI1_MISO", ("PA7", 5): "SPI1_MOSI",
    ("PB3", 5): "SPI1_SCK", ("PB4", 5): "SPI1_MISO", ("PB5", 5): "SPI1_MOSI",
    ("PB6", 4): "I2C1_SCL", ("PB7", 4): "I2C1_SDA", ("PB8", 4): "I2C1_SCL",
    ("PB9", 4): "I2C1_SDA", ("PA9", 7): "USART1_TX", ("PB6", 7): "USART1_TX",
    ("PA15", 7): "USART1_TX",
}
MODE_AF, MODE_OUT = 2, 1


class Port(Model):
    def __init__(self, periph, machine, letter: str):
        super().__init__(periph, machine)
        self.letter = letter
        self.out_edges: dict[int, int] = {}  # pin -> output transitions while an output

    def mode(self, pin: int) -> int:
        return (self.reg("MODER") >> (2 * pin)) & 3

    def af(self, pin: int) -> int:
        reg = "AFRL" if pin < 8 else "AFRH"
        return (self.reg(reg) >> (4 * (pin & 7))) & 0xF

    def open_drain(self, pin: int) -> bool:
        return bool((self.reg("OTYPER") >> pin) & 1)

    def write(self, r, off, value):
        if r.name == "BSRR":  # set/reset the output data register; BSRR itself reads 0
            odr = self.reg("ODR")
            new = (odr | (value & 0xFFFF)) & ~((value >> 16) & ~value & 0xFFFF)
            for pin in range(16):
                if (odr ^ new) >> pin & 1 and self.mode(pin) == MODE_OUT:
                    self.out_edges[pin] = self.out_edges.get(pin, 0) + 1
            self.set("ODR", new)
            return
        self.regs[off] = value


class Gpio:
    """The ports of the chip (the models of GPIOA, GPIOB, ...)."""

    def __init__(self, ports: dict):
        self.ports = ports  # letter -> Port

    def signal(self, pin: str) -> str | None:
        port = self.ports.get(pin[1])
        if port is None:
            return None
        n = int(pin[2:])
        if port.mode(n) != MODE_AF:
            return None
        return AF_TABLE.get((pin, port.af(n)))

    def pins_for(self, signal: str) -> list[str]:
        out = []
        for letter, port in self.ports.items():
            for n in range(16):
                name = f"P{letter}{n}"
                if port.mode(n) == MODE_AF and AF_TABLE.get((name, port.af(n))) == signal:
                    out.append(name)
        return out

    def open_drain(self, pin: str) -> bool:
        return self.ports[pin[1]].open_drain(int(pin[2:]))

    def describe(self, pin: str) -> str:
        port = self.ports.get(pin[1])
        if port is None:
            return f"{pin}: no port"
        n = int(pin[2:])
        return (f"{pin}: mode {port.mode(n)}, AF{port.af(n)}, "
                f"{'open-drain' if port.open_drain(n) else 'push-pull'}")
