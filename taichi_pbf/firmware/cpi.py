"""Cycles per instruction of the firmware's own code on a Cortex-M4F, from the instruction mix
QEMU executes: ``python -m taichi_pbf.firmware.cpi FOLDER`` (a folder written by
``taichi-pbf firmware``, after ``make arm``).

QEMU logs every translated block's instructions (``-d in_asm``) and every block it executes
(``-d exec,nochain``); this script weighs each executed instruction of the solver, the LED stage
and the soft-float helpers they call with its cycle count from the Cortex-M4 technical reference
manual (integer and FPU timing tables), twice: with branch refills and loads at their best
(an ART accelerator hit: P = 1, back-to-back loads pipelined) and at their worst (P = 3, every
load 2 cycles, plus the flash's 2 wait states on every taken branch, as on a prefetch miss at
84 MHz). A third count, `art`, is the worst case except that a taken branch pays the wait
states only where its target misses the ART accelerator's instruction cache, simulated as 64
lines of 128 bits, fully associative, least recently used (RM0368 gives the size, not the
organisation), filled by every block QEMU executes. What none of them sees: bus contention,
the ART's real replacement rule and its prefetch of the next line (taken as hiding the wait
states of straight-line code).
"""

from __future__ import annotations

import re
import subprocess
import sys
import tempfile
from collections import Counter, OrderedDict
from pathlib import Path

_INSN = re.compile(r"^0x([0-9a-f]+):\s+((?:[0-9a-f]{4} ?){1,2})\s+(\S+)\s*(.*)$")
_IN = re.compile(r"^IN: ?(\S*)")
_TRACE = re.compile(r"^Trace \d+: 0x[0-9a-f]+ \[[0-9a-f]+/([0-9a-f]+)/")
_OWN = re.compile(r"^(pbf_|led_|jacobi_pass|bin$|project|reflect|density_cells|levels|colour|"
                  r"stencil_d2|half_plane|__aeabi_|__.*[ds]f[0-9]?$|__.*df.*|sqrtf$)")
WAIT_STATES = 2  # STM32F401 flash at 84 MHz, 3.3 V
ART_LINES, ART_LINE_BYTES = 64, 16  # the ART accelerator's instruction cache (RM0368 3.5.2)


def _cycles(mnemonic: str, operands: str, taken: bool, prev_load: bool, worst: bool,
            miss: bool = True) -> float:
    """Cycles of one instruction; `miss`: in the worst case, whether a taken branch's target
    misses the instruction cache (then it pays the flash's wait states)."""
    m = mnemonic.split(".")[0]
    base = re.sub(r"(eq|ne|cs|hs|cc|lo|mi|pl|vs|vc|hi|ls|ge|lt|gt|le|al)$", "", m)
    refill = 3 if worst else 1
    branch_extra = (refill + (WAIT_STATES if worst and miss else 0)) if taken else 0
    nregs = operands.count(",") + 1 if "{" in operands else 1
    if base in ("vsqrt", "vdiv"):
        return 14
    if base in ("vmla", "vmls", "vnmla", "vnmls", "vfma", "vfms"):
        return 3
    if base in ("vldr", "vstr"):
        return 2
    if base in ("vpush", "vpop", "vldmia", "vstmia", "vldmdb", "vstmdb", "vldm", "vstm"):
        return 1 + nregs
    if base in ("sdiv", "udiv"):
        return 12 if worst else 2
    if base in ("pop", "ldm", "ldmia", "ldmdb", "push", "stm", "stmia", "stmdb"):
        return 1 + nregs + (branch_extra if "pc" in operands and base in ("pop", "ldm") else 0)
    if base.startswith("ldr"):
        if "pc" in operands.split(",")[0]:
            return 2 + branch_extra
        if base == "ldrd":
            return 3
        return 1 if (prev_load and not worst) else 2
    if base.startswith("str"):
        return 2 if base == "strd" else 1
    if base in ("b", "bl", "bx", "blx", "cbz", "cbnz", "tbb", "tbh"):
        return 1 + (1 if base in ("tbb", "tbh") else 0) + branch_extra
    return 1


class _Art:
    """The ART instruction cache: lines of ART_LINE_BYTES, ART_LINES of them, LRU."""

    def __init__(self) -> None:
        self.lines: OrderedDict[int, None] = OrderedDict()

    def hit(self, addr: int) -> bool:
        return addr // ART_LINE_BYTES in self.lines

    def fill(self, lo: int, hi: int) -> None:
        for line in range(lo // ART_LINE_BYTES, (hi - 1) // ART_LINE_BYTES + 1):
            self.lines[line] = None
            self.lines.move_to_end(line)
            if len(self.lines) > ART_LINES:
                self.lines.popitem(last=False)


def instruction_mix(log: Path) -> tuple[int, float, float, Counter, Counter, float]:
    """(instructions, best-case cycles, worst-case cycles, mnemonic counts, instructions per
    function, worst-case cycles with the ART cache simulated) of the firmware's own blocks in
    a QEMU in_asm + exec log."""
    blocks: dict[int, list[tuple[int, int, str, str]]] = {}
    names: dict[int, str] = {}
    cur: list | None = None
    cur_name = ""
    execs = []
    with open(log, errors="replace") as f:
        for line in f:
            if line.startswith("IN:"):
                cur_name = _IN.match(line)[1]
                cur = []
                continue
            if cur is not None:
                m = _INSN.match(line)
                if m:
                    size = len(m[2].replace(" ", "")) // 2
                    cur.append((int(m[1], 16), size, m[3], m[4]))
                    continue
                if cur:
                    blocks[cur[0][0]] = cur
                    names[cur[0][0]] = cur_name
                cur = None
            if line.startswith("Trace"):
                t = _TRACE.match(line)
                if t:
                    execs.append(int(t[1], 16))
    count = 0
    best = worst = art_cycles = 0.0
    mix: Counter = Counter()
    per_function: Counter = Counter()
    art = _Art()
    for k, pc in enumerate(execs):
        block = blocks.get(pc)
        if not block:
            continue
        last_addr, last_size = block[-1][0], block[-1][1]
        art.fill(block[0][0], last_addr + last_size)
        if not _OWN.match(names.get(pc, "")):
            continue
        per_function[names[pc]] += len(block)
        nxt = execs[k + 1] if k + 1 < len(execs) else None
        taken = nxt is not None and nxt != last_addr + last_size
        miss = not (nxt is not None and art.hit(nxt))
        prev_load = False
        for i, (_addr, _size, mnem, ops) in enumerate(block):
            is_last = i == len(block) - 1
            t = taken and is_last
            best += _cycles(mnem, ops, t, prev_load, False)
            worst += _cycles(mnem, ops, t, prev_load, True)
            art_cycles += _cycles(mnem, ops, t, prev_load, True, miss)
            prev_load = mnem.startswith("ldr") or mnem.startswith("vldr")
            mix[mnem.split(".")[0]] += 1
            count += 1
    return count, best, worst, mix, per_function, art_cycles


def run(folder: Path, elf: str = "build/golden.elf"):
    folder = Path(folder)
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "qemu.log"
        subprocess.run(["qemu-system-arm", "-M", "netduinoplus2", "-nographic",
                        "-semihosting-config", "enable=on,target=native", "-icount", "shift=0",
                        "-kernel", str(folder / elf), "-d", "in_asm,exec,nochain", "-D",
                        str(log)], check=True, capture_output=True, timeout=600)
        return instruction_mix(log)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv:
        print("usage: python -m taichi_pbf.firmware.cpi FOLDER [ELF]", file=sys.stderr)
        return 2
    count, best, worst, mix, per_function, art = run(Path(argv[0]), *argv[1:2])
    print(f"{count} instructions of the solver, LED stage and soft-float helpers")
    print(f"cycles per instruction: {best / count:.2f} (best case) - {worst / count:.2f} "
          f"(worst case); {art / count:.2f} (worst case, wait states only on ART cache misses)")
    heavy = {k: v for k, v in mix.items() if k in ("vsqrt", "vdiv")}
    print("14-cycle instructions: " + ", ".join(f"{k} {v} ({v / count:.1%})"
                                                 for k, v in sorted(heavy.items())))
    loads = sum(v for k, v in mix.items() if k.startswith(("ldr", "vldr")))
    print(f"loads: {loads / count:.1%}; most frequent: "
          + ", ".join(f"{k} {v / count:.1%}" for k, v in mix.most_common(8)))
    print("instructions by function: "
          + ", ".join(f"{k} {v / count:.1%}" for k, v in per_function.most_common(10)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
