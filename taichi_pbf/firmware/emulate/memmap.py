"""The chip's memory map and the check of every peripheral access against the SVD.

`Bus` answers unicorn's MMIO callbacks for the peripheral space: it finds the register the
address names in ST's SVD (svd.py), checks the access (its width, the register's access type,
the reserved bits a write would change, the peripheral's RCC clock gate) and hands it to the
peripheral's model. A peripheral nobody modelled is a plain register file with the SVD's reset
values, so an unexpected access is still checked and remembered."""

from __future__ import annotations

from .rules import Log
from .svd import Peripheral, Register

# Allowed access widths (bytes) per peripheral family, from each chapter's register-map
# preamble: RCC, GPIO, FLASH accept bytes, half-words and words (RM0368 §6.3, §8.4, §3.8);
# DMA words only (§9.5); I2C, SPI, USART, PWR half-words and words (§18.6, §20.5, §19.6, §5.5).
WIDTHS = {"RCC": (1, 2, 4), "GPIO": (1, 2, 4), "FLASH": (1, 2, 4), "DMA": (4,),
          "I2C": (2, 4), "SPI": (2, 4), "USART": (2, 4), "PWR": (2, 4)}

# RCC clock-enable bits (RM0368 §6.3.9, §6.3.11, §6.3.12; RM0383 the same): peripheral ->
# (enable register, bit).
GATES = {
    **{f"GPIO{p}": ("AHB1ENR", i) for i, p in enumerate("ABCDEH") if p != "H"},
    "GPIOH": ("AHB1ENR", 7), "CRC": ("AHB1ENR", 12), "DMA1": ("AHB1ENR", 21),
    "DMA2": ("AHB1ENR", 22),
    "TIM2": ("APB1ENR", 0), "TIM3": ("APB1ENR", 1), "TIM4": ("APB1ENR", 2),
    "TIM5": ("APB1ENR", 3), "WWDG": ("APB1ENR", 11), "SPI2": ("APB1ENR", 14),
    "SPI3": ("APB1ENR", 15), "USART2": ("APB1ENR", 17), "I2C1": ("APB1ENR", 21),
    "I2C2": ("APB1ENR", 22), "I2C3": ("APB1ENR", 23), "PWR": ("APB1ENR", 28),
    "TIM1": ("APB2ENR", 0), "USART1": ("APB2ENR", 4), "USART6": ("APB2ENR", 5),
    "ADC1": ("APB2ENR", 8), "SDIO": ("APB2ENR", 11), "SPI1": ("APB2ENR", 12),
    "SPI4": ("APB2ENR", 13), "SYSCFG": ("APB2ENR", 14), "TIM9": ("APB2ENR", 16),
    "TIM10": ("APB2ENR", 17), "TIM11": ("APB2ENR", 18), "SPI5": ("APB2ENR", 20),
}


def family(name: str) -> str:
    for f in WIDTHS:
        if name.startswith(f):
            return f
    return ""


class Model:
    """A peripheral: a register file holding the SVD's reset values. Subclasses override
    `read`/`write` for the registers whose behaviour matters (the value passed to `write` is
    the full register after the access)."""

    def __init__(self, periph: Peripheral, machine):
        self.p = periph
        self.m = machine
        self.regs = {off: r.reset for off, r in periph.registers.items()}
        self.offsets = {r.name: off for off, r in periph.registers.items()}

    def reg(self, name: str) -> int:
        return self.regs[self.offsets[name]]

    def set(self, name: str, value: int) -> None:
        self.regs[self.offsets[name]] = value & 0xFFFFFFFF

    def _off(self, name: str) -> int:
        return self.offsets[name]

    def read(self, r: Register, off: int) -> int:
        return self.regs[off]

    def write(self, r: Register, off: int, value: int) -> None:
        self.regs[off] = value


class Bus:
    def __init__(self, svd: dict, log: Log, rcc_enabled):
        self.log = log
        self.rcc_enabled = rcc_enabled  # (register name, bit) -> bool
        self.models: dict[str, Model] = {}
        self.blocks = sorted((p.base, p.base + p.size, p) for p in svd.values()
                             if 0x40000000 <= p.base < 0x60000000)
        self.svd = svd
        self.pages: dict = {}
        self.families: dict = {}
        self.cache: dict = {}
        self.accesses = 0

    def attach(self, model: Model) -> None:
        self.models[model.p.name] = model

    def model(self, name: str, machine) -> Model:
        if name not in self.models:
            self.attach(Model(self.svd[name], machine))
        return self.models[name]

    def _find(self, addr: int):
        page = addr >> 10  # every peripheral block is 1 KiB-aligned
        if page not in self.pages:
            self.pages[page] = next((p for lo, hi, p in self.blocks if lo <= addr < hi), None)
        return self.pages[page]

    def _resolve(self, addr: int, size: int):
        """What an access at addr of size bytes reaches: (peripheral, register, offset, gate
        register offset or -1, gate bit, width allowed, lane); None for no register."""
        p = self._find(addr)
        if p is None:
            return None
        off = (addr - p.base) & ~3
        r = p.registers.get(off)
        if r is None:
            return None
        fam = family(p.name)
        gate = GATES.get(p.name)
        rcc = self.models.get("RCC")
        goff = rcc.offsets[gate[0]] if gate and rcc is not None else -1
        return (p, r, off, goff, gate[1] if gate else 0, not fam or size in WIDTHS[fam],
                (addr - p.base) & 3, gate)

    def _locate(self, addr: int, size: int, write: bool):
        key = (addr, size)
        hit = self.cache.get(key)
        if hit is None:
            hit = self.cache[key] = self._resolve(addr, size) or ()
        kind = "write" if write else "read"
        if not hit:
            p = self._find(addr)
            where = (f"{p.name}+0x{(addr - p.base) & ~3:x} is no register" if p is not None
                     else "no peripheral")
            self.log.flag("bus.unmapped", f"{kind} of {size} at 0x{addr:08x}: {where}")
            return None
        p, r, off, goff, gbit, width_ok, lane, gate = hit
        if not width_ok:
            self.log.flag("bus.width", f"{size}-byte {kind} of {p.name}.{r.name}")
        if goff >= 0 and not (self.models["RCC"].regs[goff] >> gbit) & 1:
            self.log.flag("bus.clock_gate", f"{kind} of {p.name}.{r.name} while RCC_{gate[0]} "
                          f"bit {gate[1]} is clear ({'ignored' if write else 'reads 0'})")
            return p, r, off, False, lane
        return p, r, off, True, lane

    def read(self, addr: int, size: int, machine) -> int:
        self.accesses += 1
        machine.accesses_in_chunk += 1
        hit = self._locate(addr, size, False)
        if hit is None:
            return 0
        p, r, off, clocked, lane = hit
        if not clocked:
            return 0
        if r.access == "write-only":
            self.log.flag("bus.write_only", f"read of {p.name}.{r.name}")
        value = self.models[p.name].read(r, off) if p.name in self.models else \
            self.model(p.name, machine).read(r, off)
        if size == 4:
            return value
        return (value >> (8 * lane)) & ((1 << (8 * size)) - 1)

    def write(self, addr: int, size: int, value: int, machine) -> None:
        self.accesses += 1
        machine.accesses_in_chunk += 1
        hit = self._locate(addr, size, True)
        if hit is None:
            return
        p, r, off, clocked, lane = hit
        if not clocked:
            return
        if r.access == "read-only":
            self.log.flag("bus.read_only", f"write of 0x{value:x} to {p.name}.{r.name}")
            return
        model = self.model(p.name, machine)
        if size < 4:  # a narrow write replaces its lanes of the register
            mask = ((1 << (8 * size)) - 1) << (8 * lane)
            old = model.regs.get(off, r.reset)
            value = (old & ~mask) | ((value << (8 * lane)) & mask)
        if (value ^ r.reset) & r.reserved:
            self.log.flag("bus.reserved", f"{p.name}.{r.name} = 0x{value:08x}: reserved bits "
                          f"0x{(value ^ r.reset) & r.reserved:08x} differ from the reset value "
                          f"0x{r.reset:08x}")
        model.write(r, off, value & 0xFFFFFFFF)
