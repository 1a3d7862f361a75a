"""report.md (and report.json): flash, RAM, instructions and ms per frame."""

from __future__ import annotations

from ..config import Config
from ..scene import initial_positions
from .measure import TABLE_ITERATIONS, TABLE_N

MCU_HZ = 84e6  # STM32F401 at its top clock
FRAME_BUDGET_MS = 1000.0 / 60.0
# Cycles per instruction assumed for a Cortex-M4F running from flash at 84 MHz. The executed
# instruction mix of the patch's golden test, weighed by the M4's cycle tables
# (`python -m taichi_pbf.firmware.cpi FOLDER`), gives 1.38 at best and 1.74 at worst; the top
# leaves room for what that model cannot see (see _assumption_lines).
CPI_RANGE = (1.4, 2.0)


def ms_range(instructions: float) -> tuple[float, float]:
    return tuple(instructions * cpi / MCU_HZ * 1e3 for cpi in CPI_RANGE)


def report_text(cfg: Config, figures: dict) -> str:
    n = len(initial_positions(cfg))
    spf = 1.0 / (cfg.render.fps * cfg.sim.dt)
    lines = [f"# Firmware report: {cfg.name}", "",
             f"{n} particles, {cfg.sim.iterations} iterations, dt {cfg.sim.dt:g} s, "
             f"{cfg.render.fps:g} fps ({spf:.4g} steps a frame), "
             f"{cfg.leds.width} x {cfg.leds.height} LEDs ({cfg.leds.mode}).", ""]
    if not figures:
        lines += ["Not measured (written with `--no-measure`): `make arm` and `make emulate` "
                  "here give flash, RAM and the instructions per step; `taichi-pbf firmware` "
                  "without `--no-measure` writes them here with the table over N and "
                  "iterations.", ""]
        return "\n".join(lines)
    if "missing" in figures:
        lines += ["Not measured: " + ", ".join(figures["missing"]) + " not found. On Debian: "
                  "`apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm`, "
                  "then `make arm` and `make emulate` here (or rerun `taichi-pbf firmware`).", ""]
        return "\n".join(lines)
    e = figures["emulate"]
    lo, hi = ms_range(e["frame"])
    lines += [
        "## Memory (`make arm`: arm-none-eabi-gcc -O2, Cortex-M4F hard float)", "",
        "| | flash | RAM |", "| --- | --- | --- |",
        f"| solver + LED stage (pbf.o + led.o) | {figures['flash']:,} B | {figures['ram']:,} B |",
        f"| golden test image (newlib, printf, golden.h) | {figures['image_flash']:,} B | "
        f"{figures['image_ram']:,} B |", "",
        "RAM is static data only (every array is sized at compile time); the stack comes on top "
        "(the solver's frames are small: no recursion, no arrays on the stack).", "",
        "## Cost (`make emulate`: QEMU netduinoplus2, STM32F405, `-icount shift=0`)", "",
        f"- instructions per step: {e['step']:,}",
        f"- instructions per LED frame: {e['led']:,}",
        f"- instructions per frame ({spf:.4g} steps + 1 LED frame): {e['frame']:,}",
        f"- estimated time per frame at 84 MHz: {lo:.2f} - {hi:.2f} ms "
        f"(budget {FRAME_BUDGET_MS:.1f} ms at 60 fps)", "",
        "Instructions were counted on the golden test's 10 steps (gentle start, the config's "
        "gravity) by SysTick under QEMU's instruction counting (one instruction per "
        "nanosecond of virtual time), calibrated on a loop of known length.", "",
    ]
    lines += _table_lines(cfg, figures["table"], spf)
    lines += _assumption_lines()
    return "\n".join(lines)


def _table_lines(cfg: Config, table: dict, spf: float) -> list[str]:
    n0 = len(initial_positions(cfg))
    head = "| N | " + " | ".join(f"{it} iteration{'s' if it > 1 else ''}"
                                 for it in TABLE_ITERATIONS) + " | LED frame |"
    lines = [
        "## ms per frame at 84 MHz against the 16.7 ms budget of 60 fps", "",
        f"Each cell: {spf:.4g} steps + one LED frame, as a range for "
        f"{CPI_RANGE[0]}-{CPI_RANGE[1]} cycles per instruction; "
        "**bold** where even the slow end fits 16.7 ms, *italic* where only the fast end does. "
        f"Scene: the config's fluid area at rest density in the same box (N particles, mass x "
        f"{n0}/N, h x sqrt({n0}/N): every particle keeps about the same number of neighbours); "
        "instructions averaged over 4 steps after 2, gravity down.", "",
        head, "| --- " * (len(TABLE_ITERATIONS) + 2) + "|",
    ]
    fit = {}
    for n in TABLE_N:
        row = table[n]
        cells = []
        for it in TABLE_ITERATIONS:
            instr = row[str(it)] * spf + row["led"]
            lo, hi = ms_range(instr)
            text = f"{lo:.1f}-{hi:.1f}"
            if hi <= FRAME_BUDGET_MS:
                text = f"**{text}**"
            elif lo <= FRAME_BUDGET_MS:
                text = f"*{text}*"
            cells.append(text)
            fit[(n, it)] = (lo, hi)
        led_lo, led_hi = ms_range(row["led"])
        lines.append(f"| {n} | " + " | ".join(cells) + f" | {led_lo:.2f}-{led_hi:.2f} |")
    lines += ["", "Instructions per step (iterations 1-4) and per LED frame, and the static RAM "
              "and flash of the solver and LED stage (pbf.o + led.o) at each N:", "",
              "| N | " + " | ".join(str(it) for it in TABLE_ITERATIONS) + " | LED | RAM | flash |",
              "| --- " * (len(TABLE_ITERATIONS) + 4) + "|"]
    for n in TABLE_N:
        row = table[n]
        lines.append(f"| {n} | " + " | ".join(f"{row[str(it)]:,}" for it in TABLE_ITERATIONS)
                     + f" | {row['led']:,} | {row['ram']:,} B | {row['flash']:,} B |")
    lines += ["", *_limit_lines(cfg, table, fit), ""]
    return lines


def _limit_lines(cfg: Config, table: dict, fit: dict) -> list[str]:
    """What sets the largest N that keeps 60 fps at the config's iterations."""
    it = min(max(cfg.sim.iterations, TABLE_ITERATIONS[0]), TABLE_ITERATIONS[-1])
    sure = [n for n in TABLE_N if fit[(n, it)][1] <= FRAME_BUDGET_MS]
    maybe = [n for n in TABLE_N if fit[(n, it)][0] <= FRAME_BUDGET_MS]
    big = TABLE_N[-1]
    per_particle = (table[big][str(it)] - table[TABLE_N[0]][str(it)]) / (big - TABLE_N[0])
    pass_cost = table[big]["2"] - table[big]["1"]
    rest = table[big]["1"] - pass_cost
    ram_per_particle = (table[big]["ram"] - table[TABLE_N[0]]["ram"]) / (big - TABLE_N[0])
    fits = (f"at most {sure[-1]} particles fit 60 fps for certain" if sure
            else "no N of the table fits 60 fps for certain")
    fits += (f", {maybe[-1]} at the fast end of the range" if maybe and maybe != sure
             else "")
    return [
        f"**What limits N at 60 fps.** With {it} iteration{'s' if it > 1 else ''}, {fits}. "
        "The limit is processor time, not memory: the step costs about "
        f"{per_particle:,.0f} instructions per particle (every particle keeps its neighbours, "
        "so the cost grows linearly in N), while the static RAM grows by about "
        f"{ram_per_particle:,.0f} bytes per particle: {table[big]['ram'] / 1024:.1f} KiB at "
        f"N = {big}, inside the 64-96 KiB of an STM32F401 (the pairs pool, 2 bytes per kept "
        "pair, is the largest part; `-DPBF_NB_POOL=...` shrinks it at the cost of rescans). "
        f"A step is almost all Jacobi passes (at N = {big}: {pass_cost:,.0f} instructions a "
        f"pass, {max(rest, 0):,.0f} for the rest), so fewer iterations, a longer dt (fewer "
        "steps a frame) or a lower frame rate are what buy particles.",
    ]


def _assumption_lines() -> list[str]:
    lo, hi = CPI_RANGE
    return [
        "## Assumptions", "",
        f"Instructions are not cycles. The estimate multiplies the counted instructions by {lo}-"
        f"{hi} cycles per instruction, for a Cortex-M4F at 84 MHz (STM32F401) running from "
        "flash with 2 wait states. Why that range:", "",
        "- `python -m taichi_pbf.firmware.cpi .` (after `make arm`) replays the golden test in "
        "QEMU, logs every executed instruction of the solver, the LED stage and the soft-float "
        "helpers, and weighs each with the Cortex-M4 cycle tables. For the patch it gave 1.38 "
        "cycles per instruction at best and 1.74 at worst: most instructions are single-cycle "
        "(FPU add and multiply, integer ALU); loads take 1-2 cycles; taken branches refill the "
        "pipeline (1-3 cycles, plus 2 wait states on an ART accelerator miss); VSQRT and VDIV "
        "take 14 cycles each but are about 1% of the instructions;",
        f"- {lo} is the best case rounded; {hi} adds to the worst case what the model cannot "
        "see: literal-pool loads from flash that miss the ART data cache, bus contention with "
        "the WS2812 DMA, and the I-cache misses of a firmware larger than this test.", "",
        "Not counted: the MPU-6050 read over I2C and the WS2812 output (a timer with DMA: "
        "about 30 us per LED on the wire, 1.9 ms for 64 LEDs, which overlaps the next step). "
        "No hardware was tested: these are emulator counts and a modelled cycle range, not "
        "timings on a board.", "",
    ]
