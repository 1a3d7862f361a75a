"""The Cortex-M4 harness: unicorn runs the ELF as linked; this module adds what unicorn lacks
(PM0214 / the ARMv7-M ARM): the memory map of the chip, SysTick (§4.5), exception entry and
return for the one interrupt the image uses, WFI as sleep until the next event, the SCB
registers the start-up touches (CPACR, AIRCR) and the NVIC's enable registers (an enabled
peripheral interrupt is flagged: the harness does not model one).

Time: one core cycle per executed instruction (as QEMU's -icount; the Cortex-M4 cycle model
of cpi.py applies on top). Execution runs in chunks of known instruction counts, bounded by
the next event (SysTick underflow, a peripheral's next change) and kept short (FINE cycles)
while an I2C transaction is on the bus; a peripheral sees the time of its chunk's start plus
one cycle per access so far in the chunk. Exceptions are taken at chunk boundaries (outside
IT blocks); the FP registers are kept by the harness across the handler instead of being
stacked (the handler's result is the same; only the stack depth differs)."""

from __future__ import annotations

import struct

from elftools.elf.elffile import ELFFile
from elftools.elf.sections import SymbolTableSection
from unicorn import UC_ARCH_ARM, UC_HOOK_INTR, UC_MODE_MCLASS, UC_MODE_THUMB, Uc, UcError
from unicorn import arm_const as A

COARSE, FINE = 4000, 128
EXC_EXIT = 8  # unicorn's interrupt number for an EXC_RETURN branch (QEMU EXCP_EXCEPTION_EXIT):
# unicorn reports it but does not unstack; the harness does, stops the chunk and resumes at the
# stacked PC (a chunk that ends so is counted whole: handler chunks are kept to HANDLER cycles).
HANDLER = 512
STACKED = (A.UC_ARM_REG_R0, A.UC_ARM_REG_R1, A.UC_ARM_REG_R2, A.UC_ARM_REG_R3,
           A.UC_ARM_REG_R12, A.UC_ARM_REG_LR)
FP_REGS = [getattr(A, f"UC_ARM_REG_S{k}") for k in range(16)] + [A.UC_ARM_REG_FPSCR]


class Stop(Exception):
    """The run ends (a fault, a reset, the frames done)."""


class Elf:
    def __init__(self, path):
        self.path = path
        with open(path, "rb") as f:
            elf = ELFFile(f)
            self.segments = [(s["p_paddr"], s.data()) for s in elf.iter_segments()
                             if s["p_type"] == "PT_LOAD" and s["p_filesz"]]
            self.symbols = {}
            self.funcs = []
            for sec in elf.iter_sections():
                if isinstance(sec, SymbolTableSection):
                    for sym in sec.iter_symbols():
                        if sym["st_info"]["type"] in ("STT_OBJECT", "STT_FUNC"):
                            self.symbols.setdefault(sym.name, (sym["st_value"], sym["st_size"]))
                        if sym["st_info"]["type"] == "STT_FUNC":
                            self.funcs.append((sym["st_value"] & ~1, sym["st_size"]))

    def symbol(self, name: str) -> tuple[int, int]:
        if name not in self.symbols:
            raise KeyError(f"{self.path}: no symbol {name!r}")
        return self.symbols[name]


class Core:
    """SysTick, NVIC enables and the SCB registers used (the System Control Space)."""

    def __init__(self, machine):
        self.m = machine
        self.csr = self.rvr = 0
        self.cvr_at = 0  # cycle at which CVR was last written (counter restarted at 0)
        self.countflag = False
        self.pending = False
        self.cpacr = 0
        self.iser = [0] * 8
        self.next_tick = None

    def _period(self) -> int:
        return (self.rvr + 1) * (1 if self.csr & 4 else 8)

    def cvr(self) -> int:
        if not self.csr & 1 or self.rvr == 0:
            return 0
        k = (self.m.cycle_now() - self.cvr_at) // (1 if self.csr & 4 else 8)
        return 0 if k == 0 else self.rvr - ((k - 1) % (self.rvr + 1))

    def schedule(self) -> None:
        if self.csr & 1 and self.rvr:
            p = self._period()
            now = self.m.cycles
            k = max(0, (now - self.cvr_at) // p) + 1
            self.next_tick = self.cvr_at + k * p
        else:
            self.next_tick = None

    def tick(self) -> None:  # an underflow at self.next_tick
        self.countflag = True
        if self.csr & 2:
            self.pending = True
        self.schedule()

    def read(self, addr: int, size: int) -> int:
        if addr == 0xE000E010:
            v = self.csr | (0x10000 if self.countflag else 0)
            self.countflag = False
            return v
        if addr == 0xE000E014:
            return self.rvr
        if addr == 0xE000E018:
            return self.cvr()
        if addr == 0xE000E01C:
            return 0  # CALIB: no reference clock
        if 0xE000E100 <= addr < 0xE000E120:
            return self.iser[(addr - 0xE000E100) // 4]
        if addr == 0xE000ED88:
            return self.cpacr
        if addr in (0xE000ED00,):
            return 0x410FC241  # CPUID of a Cortex-M4 r0p1
        if addr in (0xE000ED04, 0xE000ED08, 0xE000ED0C, 0xE000ED10, 0xE000ED14, 0xE000ED18,
                    0xE000ED1C, 0xE000ED20, 0xE000ED24, 0xE000EF34):
            return 0
        self.m.log.flag("bus.unmapped", f"read at 0x{addr:08x} in the System Control Space")
        return 0

    def write(self, addr: int, size: int, value: int) -> None:
        if addr == 0xE000E010:
            self.csr = value & 7
            self.schedule()
        elif addr == 0xE000E014:
            self.rvr = value & 0xFFFFFF
            self.schedule()
        elif addr == 0xE000E018:  # any write clears the counter and COUNTFLAG
            self.cvr_at = self.m.cycle_now()
            self.countflag = False
            self.schedule()
        elif 0xE000E100 <= addr < 0xE000E120:
            self.iser[(addr - 0xE000E100) // 4] |= value
            if value:
                self.m.log.flag("core.irq", f"NVIC_ISER{(addr - 0xE000E100) // 4} = "
                                f"0x{value:08x}: a peripheral interrupt the harness lacks")
        elif addr == 0xE000ED88:
            self.cpacr = value
        elif addr == 0xE000ED0C:
            if (value >> 16) == 0x05FA and value & 4:
                self.m.log.flag("bus.fault", "SYSRESETREQ: the image reset itself (a fault)")
                raise Stop("reset")
        elif addr in (0xE000ED04, 0xE000ED08, 0xE000ED10, 0xE000ED14, 0xE000ED18, 0xE000ED1C,
                      0xE000ED20, 0xE000ED24, 0xE000EF34):
            pass
        else:
            self.m.log.flag("bus.unmapped", f"write at 0x{addr:08x} in the System Control Space")


class Cpu:
    """unicorn with the chip's flash and RAM, the peripheral space answered by `bus`."""

    def __init__(self, machine, elf: Elf, flash_bytes: int, ram_bytes: int):
        self.m = machine
        uc = self.uc = Uc(UC_ARCH_ARM, UC_MODE_THUMB | UC_MODE_MCLASS)
        uc.mem_map(0x08000000, flash_bytes, 5)
        uc.mem_map(0x00000000, flash_bytes, 5)  # boot from main flash: aliased at 0
        uc.mem_map(0x20000000, ram_bytes, 3)
        for addr, data in elf.segments:
            if not (0x08000000 <= addr and addr + len(data) <= 0x08000000 + flash_bytes):
                raise ValueError(f"{elf.path}: a segment at 0x{addr:08x} is outside the flash")
            uc.mem_write(addr, data)
            uc.mem_write(addr - 0x08000000, data)
        uc.mmio_map(0x40000000, 0x80000, self._pread, None, self._pwrite, None)
        uc.mmio_map(0x50000000, 0x40000, self._pread2, None, self._pwrite2, None)
        uc.mmio_map(0xE0000000, 0x100000, self._cread, None, self._cwrite, None)
        uc.hook_add(UC_HOOK_INTR, self._intr)
        sp, pc = struct.unpack("<II", bytes(uc.mem_read(0, 8)))
        uc.reg_write(A.UC_ARM_REG_SP, sp)
        self.pc = pc
        self.wfi = set()
        for lo, size in elf.funcs:
            code = bytes(uc.mem_read(lo, size)) if size else b""
            for k in range(0, len(code) - 1, 2):
                if code[k:k + 2] == b"\x30\xbf":
                    self.wfi.add(lo + k + 2)  # the address after a WFI
        self.in_handler = False
        self.resume = None
        self.saved_fp = None
        self.stop_reason = None

    # --- MMIO callbacks ---------------------------------------------------------------------
    def _pread(self, uc, off, size, data):
        return self.m.bus.read(0x40000000 + off, size, self.m)

    def _pwrite(self, uc, off, size, value, data):
        self.m.bus.write(0x40000000 + off, size, value, self.m)

    def _pread2(self, uc, off, size, data):
        return self.m.bus.read(0x50000000 + off, size, self.m)

    def _pwrite2(self, uc, off, size, value, data):
        self.m.bus.write(0x50000000 + off, size, value, self.m)

    def _cread(self, uc, off, size, data):
        self.m.accesses_in_chunk += 1
        return self.m.core.read(0xE0000000 + off, size)

    def _cwrite(self, uc, off, size, value, data):
        self.m.accesses_in_chunk += 1
        try:
            self.m.core.write(0xE0000000 + off, size, value)
        except Stop as exc:
            self.stop_reason = str(exc)
            uc.emu_stop()

    def _intr(self, uc, intno, data):
        if intno == EXC_EXIT and self.in_handler:
            self._exception_return()
            uc.emu_stop()
            return
        pc = uc.reg_read(A.UC_ARM_REG_PC)
        self.m.log.flag("bus.fault", f"CPU exception {intno} at pc 0x{pc:08x}")
        self.stop_reason = f"exception {intno} at 0x{pc:08x}"
        uc.emu_stop()

    # --- exceptions -------------------------------------------------------------------------
    def can_take(self) -> bool:
        x = self.uc.reg_read(A.UC_ARM_REG_XPSR)
        it = ((x >> 25) & 3) | ((x >> 8) & 0xFC)
        return not self.in_handler and it == 0 and not self.uc.reg_read(A.UC_ARM_REG_PRIMASK)

    def take(self, number: int) -> None:
        uc = self.uc
        sp = uc.reg_read(A.UC_ARM_REG_SP)
        xpsr = uc.reg_read(A.UC_ARM_REG_XPSR)
        align = sp & 4
        sp = (sp - 32) & ~7
        frame = [uc.reg_read(r) for r in STACKED] + [self.pc & ~1,
                                                     (xpsr & ~0x1FF) | (0x200 if align else 0)]
        uc.mem_write(sp, struct.pack("<8I", *frame))
        self.saved_fp = [uc.reg_read(r) for r in FP_REGS]
        uc.reg_write(A.UC_ARM_REG_SP, sp)
        uc.reg_write(A.UC_ARM_REG_LR, 0xFFFFFFF9)  # thread mode, main stack, basic frame
        uc.reg_write(A.UC_ARM_REG_IPSR, number)
        self.pc = struct.unpack("<I", bytes(uc.mem_read(4 * number, 4)))[0]
        self.in_handler = True

    def _exception_return(self) -> None:
        uc = self.uc
        sp = uc.reg_read(A.UC_ARM_REG_SP)
        fr = struct.unpack("<8I", bytes(uc.mem_read(sp, 32)))
        for r, v in zip(STACKED, fr[:6], strict=True):
            uc.reg_write(r, v)
        for r, v in zip(FP_REGS, self.saved_fp, strict=True):
            uc.reg_write(r, v)
        uc.reg_write(A.UC_ARM_REG_SP, sp + 32 + (4 if fr[7] & 0x200 else 0))
        uc.reg_write(A.UC_ARM_REG_XPSR, fr[7] & ~0x3FF)
        self.resume = fr[6] | 1
        self.in_handler = False

    # --- running ----------------------------------------------------------------------------
    def run(self, count: int) -> bool:
        """Run `count` instructions (fewer if it sleeps); True if it stopped in WFI."""
        try:
            self.uc.emu_start(self.pc | 1, 0xFFFFFFFF, 0, count)
        except UcError as exc:
            pc = self.uc.reg_read(A.UC_ARM_REG_PC)
            self.m.log.flag("bus.fault", f"{exc} at pc 0x{pc:08x}")
            raise Stop(f"{exc} at 0x{pc:08x}") from None
        if self.stop_reason:
            raise Stop(self.stop_reason)
        if self.resume is not None:
            self.pc, self.resume = self.resume, None
            return False
        self.pc = self.uc.reg_read(A.UC_ARM_REG_PC)
        return self.pc in self.wfi
