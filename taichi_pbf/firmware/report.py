"""report.md and report.json: what the firmware costs on its board.

report.json holds exactly: board, flash_bytes, ram_bytes, flash_limit, ram_limit,
instructions_per_particle_step, led_frame_instructions, worst_frame_ms, mean_frame_ms,
max_particles_60fps (iterations -> N), clock_hz, worst_case_frame_ms, worst_case_scenario,
worst_case_ahead_ms, worst_case_ahead_scenario. worst_frame_ms is the typical worst frame (the
most steps a frame takes, at rest density); worst_case_frame_ms is the costliest frame
measured over the five scenarios of measure.worst_case (the config's start, a block 4 x denser
than rest, a 3 g shake, a tilt sweep through 360 degrees, resting in a corner), and
worst_case_scenario names the one that set it; worst_case_ahead_ms is the shortest frame
period at which the main loop, running ahead into its AHEAD_SLOTS snapshots, shows every frame
of every scenario on time (measure.ahead_period), with the scenario that needs it;
emulated_frames, emulated_violations, emulated_worst_frame_ms, emulated_mean_frame_ms are the
image on the chip model (F401, F411: measure.emulated), its own SysTick frame counts at the
same cycles per instruction. Values that need the toolchain (or the emulator) are null when it
was missing or `--no-measure` was given (report.md says which).

Time per frame is instructions (counted in QEMU with `-icount`) times the cycles per
instruction of the Cortex-M4 cycle model (`cpi.py`, its worst case, stored with the cost
model's calibration) over the board's clock, plus the IMU burst's wall time on the I2C bus.
"""

from __future__ import annotations

from pathlib import Path

from ..atomic import write_json, write_text
from ..config import Config
from ..scene import initial_positions
from . import cost
from .boards import BOARDS, Board
from .measure import (
    AHEAD_SLOTS,
    SCENARIOS,
    TABLE_ITERATIONS,
    TABLE_N,
    ahead_period,
    pair_cost,
    worst_frame,
)

FPS_TARGET = 60.0
REPORT_KEYS = ("board", "flash_bytes", "ram_bytes", "flash_limit", "ram_limit",
               "instructions_per_particle_step", "led_frame_instructions", "worst_frame_ms",
               "mean_frame_ms", "max_particles_60fps", "clock_hz", "worst_case_frame_ms",
               "worst_case_scenario", "worst_case_ahead_ms", "worst_case_ahead_scenario",
               "emulated_frames", "emulated_violations", "emulated_worst_frame_ms",
               "emulated_mean_frame_ms")
# Kept for the callers of the seed's report: the F401's clock and the CPI range the report
# quotes (the cycle model's best and worst case).
MCU_HZ = BOARDS["blackpill-f401"].clock_hz


def cpi_range() -> tuple[float, float]:
    c = cost.calibration()
    return float(c.get("cpi_best", c["cpi"])), float(c["cpi"])


CPI_RANGE = cpi_range()


def ms_range(instructions: float, hz: float = MCU_HZ) -> tuple[float, float]:
    return tuple(instructions * cpi / hz * 1e3 for cpi in CPI_RANGE)


def frame_figures(cfg: Config, board: Board, row: dict) -> dict:
    """Worst and mean frame ms at the board's clock from a measured bench row."""
    it = str(min(max(cfg.sim.iterations, 1), 4))
    step = row[it] if cfg.sim.iterations <= 4 else row["4"] * cfg.sim.iterations / 4
    worst_steps = cost.frame_steps_max(cfg.render.fps, cfg.sim.dt)
    mean_steps = 1.0 / (cfg.render.fps * cfg.sim.dt)
    other = row["led"] + row.get("wire", 0)
    cpi = CPI_RANGE[1]
    imu_ms = cost.IMU_BITS / cost.I2C_HZ * 1e3

    def ms(instr):
        return instr * cpi / board.clock_hz * 1e3 + imu_ms

    return {"step": step, "worst_ms": ms(worst_steps * step + other),
            "mean_ms": ms(mean_steps * step + other), "worst_steps": worst_steps,
            "mean_steps": mean_steps, "imu_ms": imu_ms, "cpi": cpi}


def max_particles(cfg: Config, board: Board, table: dict | None) -> dict:
    """Iterations 1-4 -> the largest N whose worst frame holds 60 fps on `board` (the cost
    model at the config's neighbours), capped by what the board's RAM holds (RAM per particle
    from the measured table, when there is one)."""
    out = {}
    cap = None
    if table:
        ns = sorted(table)
        per = (table[ns[-1]]["solver_ram"] - table[ns[0]]["solver_ram"]) / (ns[-1] - ns[0])
        fit = [n for n in ns if table[n].get("fits")]
        if fit:  # the image's RAM = the solver's, growing `per` a particle, + the rest
            base = table[fit[0]]["ram"] - per * fit[0]
            cap = int((board.ram_bytes - base) / per)
    for it in TABLE_ITERATIONS:
        n = cost.max_particles(cfg, board.name, iterations=it, fps=FPS_TARGET)
        out[str(it)] = min(n, cap) if cap is not None else n
    return out


def report_data(cfg: Config, board: Board, figures: dict) -> dict:
    measured = bool(figures) and "missing" not in figures
    data = dict.fromkeys(REPORT_KEYS)
    data.update(board=board.name, flash_limit=board.flash_bytes, ram_limit=board.ram_bytes,
                clock_hz=board.clock_hz,
                max_particles_60fps=max_particles(cfg, board, figures.get("table")))
    if measured:
        row = figures["bench"]
        n = len(initial_positions(cfg))
        fr = frame_figures(cfg, board, row)
        data.update(flash_bytes=figures["board_flash"], ram_bytes=figures["board_ram"],
                    instructions_per_particle_step=round(fr["step"] / n, 1),
                    led_frame_instructions=row["led"],
                    worst_frame_ms=round(fr["worst_ms"], 3), mean_frame_ms=round(fr["mean_ms"], 3))
        if figures.get("worst"):
            name, w = worst_frame(figures["worst"])
            ahead = {k: ahead_ms(v, board) for k, v in figures["worst"].items()}
            slow = max(SCENARIOS, key=lambda k: ahead[k])
            data.update(worst_case_frame_ms=round(worst_ms(w["total"], board), 3),
                        worst_case_scenario=name, worst_case_ahead_ms=round(ahead[slow], 3),
                        worst_case_ahead_scenario=slow)
        em = figures.get("emulator") or {}
        if "worst_cycles" in em:
            cpi = CPI_RANGE[1]
            data.update(emulated_frames=em["frames"], emulated_violations=em["violations"],
                        emulated_worst_frame_ms=round(em["worst_cycles"] * cpi
                                                      / em["sysclk_hz"] * 1e3, 3),
                        emulated_mean_frame_ms=round(em["mean_cycles"] * cpi
                                                     / em["sysclk_hz"] * 1e3, 3))
    return data


def _imu_ms() -> float:
    return cost.IMU_BITS / cost.I2C_HZ * 1e3


def worst_ms(instructions: float, board: Board) -> float:
    """A frame of `instructions` at the board's clock and the cycle model's worst CPI, plus the
    IMU burst the main loop polls for."""
    return instructions * CPI_RANGE[1] / board.clock_hz * 1e3 + _imu_ms()


def ahead_ms(scenario: dict, board: Board, slots: int = AHEAD_SLOTS,
             cpi: float | None = None) -> float:
    """The shortest frame period (ms) the main loop with `slots` snapshots holds on one
    scenario's frames (each: its measured work plus the polled IMU burst), at `cpi` (default:
    the cycle model's worst case)."""
    scale = 1.0 if cpi is None else cpi / CPI_RANGE[1]
    ms = [worst_ms(c * scale, board) for c in scenario["per_frame"]]
    return ahead_period(ms, slots)


def _worst_lines(cfg: Config, worst: dict, board: Board) -> list[str]:
    name, w = worst_frame(worst)
    ahead = {k: ahead_ms(worst[k], board) for k in SCENARIOS}
    slow = max(SCENARIOS, key=lambda k: ahead[k])
    budget = 1000.0 / cfg.render.fps
    frames = w["frames"]
    lines = [f"## Worst case over five scenarios at {board.clock_hz / 1e6:g} MHz", "",
             f"**Worst frame: {worst_ms(w['total'], board):.2f} ms, set by `{name}`** (frame "
             f"{w['frame']}, {w['steps']} steps; budget {budget:.1f} ms). Each scenario runs "
             f"{frames} frames under QEMU (`-icount`: instructions, frame by frame: the frame "
             "rule's steps, the LED frame, the WS2812 hand-off; `make bench "
             f"EXTRA_CFLAGS=-DFW_WORST_FRAMES={frames}`), at {CPI_RANGE[1]} cycles per "
             "instruction plus the polled IMU burst. `ahead`: the shortest frame period at "
             f"which the main loop, running ahead into its {AHEAD_SLOTS} LED snapshots "
             "(app/main.c), shows every frame of the scenario on time: a costly frame borrows "
             "the time the cheap ones around it leave.", "",
             f"**With the solver running ahead: {ahead[slow]:.2f} ms a frame, set by `{slow}`.**",
             ""]
    art = cost.calibration().get("cpi_art")
    if art:
        a_art = max(ahead_ms(worst[k], board, cpi=art) for k in SCENARIOS)
        lines += [f"At the cycle model's ART case ({art} cycles per instruction: the worst case "
                  "with the flash wait states paid only where a branch target misses the ART "
                  "accelerator's instruction cache, `cpi.py`): worst frame "
                  f"{worst_ms(w['total'] * art / CPI_RANGE[1], board):.2f} ms, running ahead "
                  f"{a_art:.2f} ms. Without the polled IMU burst (an interrupt-driven read): "
                  f"{_imu_ms():.2f} ms less in every figure.", ""]
    a, b = pair_cost(worst, len(initial_positions(cfg)))
    lines += [f"A step costs about {a:.0f} instructions per pair within h and {b:.0f} per "
              "particle (least squares over the scenarios' steps within twice the median pairs; "
              "denser steps cost more a pair: their pairs overflow the pool and are computed "
              "twice).", ""]
    lines += ["| scenario | worst frame | steps | solver | LED frame | hand-off | ms | costliest "
              "step | ahead (ms) | most pairs a particle |",
              "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    what = {"start": "the config's start", "packed": "4 x rest density, one block",
            "shake": "3 g sideways shake at 3 Hz", "tilt": "tilt sweep through 360 degrees",
            "corner": "at rest in a corner"}
    for k in SCENARIOS:
        r = worst[k]
        ms = worst_ms(r["total"], board)
        lines.append(f"| {k} ({what[k]}) | {r['frame']} | {r['steps']} | {r['solver']:,} | "
                     f"{r['led']:,} | {r['wire']:,} | {'**' if k == name else ''}{ms:.2f}"
                     f"{'**' if k == name else ''} | {r['step_max']:,} | {ahead[k]:.2f} | "
                     f"{r['pairs_max']} |")
    return lines + [""]


def report_text(cfg: Config, figures: dict, board: Board | None = None) -> str:
    board = board or BOARDS[cfg.firmware.board]
    n = len(initial_positions(cfg))
    spf = 1.0 / (cfg.render.fps * cfg.sim.dt)
    data = report_data(cfg, board, figures)
    lines = [f"# Firmware report: {cfg.name} on {board.name}", "",
             f"{board.summary}.", "",
             f"{n} particles, {cfg.sim.iterations} iterations, dt {cfg.sim.dt:g} s, "
             f"{cfg.render.fps:g} fps ({spf:.4g} steps a frame, at most "
             f"{cost.frame_steps_max(cfg.render.fps, cfg.sim.dt)}), "
             f"{cfg.leds.width} x {cfg.leds.height} LEDs ({cfg.leds.mode}).", ""]
    if not figures or "missing" in figures:
        why = ("written with `--no-measure`" if not figures else
               ", ".join(figures["missing"]) + " not found (Debian: `apt-get install "
               "gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm build-essential`)")
        model = cost.frame_ms(cfg, board.name)
        lines += [f"Not measured: {why}. `make`, `make size`, `make emulate` and "
                  "`make board-test` here measure; `taichi-pbf firmware` without "
                  "`--no-measure` writes the figures here.", "",
                  f"The cost model (`taichi_pbf.firmware.cost`, calibrated in QEMU) gives "
                  f"{model['worst_ms']:.2f} ms for the worst frame and {model['mean_ms']:.2f} ms "
                  f"on average at {board.clock_hz / 1e6:g} MHz (budget "
                  f"{model['budget_ms']:.1f} ms).", ""]
        lines += _max_lines(data)
        return "\n".join(lines)
    row = figures["bench"]
    fr = frame_figures(cfg, board, row)
    e = figures["emulate"]
    flash_ok = data["flash_bytes"] <= board.flash_bytes
    ram_ok = data["ram_bytes"] <= board.ram_bytes
    lines += [
        "## Memory (`make size`: arm-none-eabi-gcc -O3 -funroll-loops, Cortex-M4F hard float)", "",
        "| | flash | RAM |", "| --- | --- | --- |",
        f"| board image `fluid.elf` (main loop, drivers, solver, LEDs; RAM with the 4 KiB stack)"
        f" | {data['flash_bytes']:,} B of {board.flash_bytes // 1024} KiB"
        f"{'' if flash_ok else ' (DOES NOT FIT)'} | {data['ram_bytes']:,} B of "
        f"{board.ram_bytes // 1024} KiB{'' if ram_ok else ' (DOES NOT FIT)'} |",
        f"| solver + LED stage (pbf.o + led.o) | {figures['flash']:,} B | {figures['ram']:,} B |",
        f"| golden test image (newlib, semihosting, golden.h) | {figures['image_flash']:,} B | "
        f"{figures['image_ram']:,} B |", "",
        "## Cost (QEMU netduinoplus2, `-icount shift=0`, SysTick calibrated on a loop of known "
        "length)", "",
        f"- instructions per particle per step: {data['instructions_per_particle_step']:,} "
        f"({fr['step']:,.0f} a step; `make bench`: the config's particles at rest density on "
        "the floor, under its down, steps 3-6)",
        f"- LED frame: {row['led']:,} instructions (single precision); WS2812 hand-off "
        f"(encoding, DMA start): {row.get('wire', 0):,}",
        f"- the golden test's run (`make emulate`: pulled sideways, flowing): {e['step']:,} "
        f"instructions a step, {e['led']:,} a LED frame",
        f"- worst frame ({fr['worst_steps']} steps + LED frame + hand-off + IMU read): "
        f"**{fr['worst_ms']:.2f} ms** at {board.clock_hz / 1e6:g} MHz; mean "
        f"{fr['mean_ms']:.2f} ms; budget {1000 / cfg.render.fps:.1f} ms",
        f"- `make board-test`: {figures['board_test']['line']}", "",
        *_start_lines(figures["board_test"]["line"]),
        f"Cycles per instruction: {fr['cpi']} (the worst case of the Cortex-M4 cycle model over "
        f"the golden test's instruction mix, `python -m taichi_pbf.firmware.cpi DIR`; its best "
        f"case is {CPI_RANGE[0]}). The IMU read is the 6-byte burst's {fr['imu_ms']:.2f} ms on "
        "the 400 kHz bus (the driver polls).", "",
    ]
    lines += _emulator_lines(figures.get("emulator"))
    if figures.get("worst"):
        lines += _worst_lines(cfg, figures["worst"], board)
    lines += _table_lines(cfg, figures["table"], spf, board)
    lines += _boards_lines(cfg, figures)
    lines += _max_lines(data)
    lines += ["## Not measured", "",
              "No hardware was tested: these are emulator counts and a modelled cycle count, "
              "not timings on a board. QEMU models no RCC, GPIO, I2C or DMA: `make board-test` "
              "runs the clock start-up's and the IMU's timeout paths for real and mirrors the "
              "wire bytes to USART1; the DMA transfer, the SPI bit timing on the pin, the "
              "MPU-6050 and the clock tree are checked against register fakes on the host "
              "(`make test`) and, for the F401 and F411, on the chip model above "
              "(`taichi-pbf firmware emulate`, docs/emulator.md).", ""]
    return "\n".join(lines)


def _emulator_lines(em: dict | None) -> list[str]:
    """The board image on the chip model (docs/emulator.md): its own frame cycles."""
    if not em:
        return []
    if "missing" in em:
        return ["## On the chip model", "", f"Not run: {em['missing']}.", ""]
    cpi, hz = CPI_RANGE[1], em["sysclk_hz"]
    return ["## On the chip model", "",
            f"`taichi-pbf firmware emulate` ran the image as linked for {em['frames']} frames of "
            f"the config's own start and gravity on the project's model of the chip (unicorn, "
            f"registers from ST's SVD, behaviour from the reference manual): "
            f"{em['violations']} rule violations, {em['host_identical']} of {em['decoded']} "
            f"decoded frames equal to the host C build ({em['wall_s']:g} s). The image's own "
            f"SysTick counts its frames there, one cycle an instruction: worst "
            f"{em['worst_cycles']:,} cycles, mean {em['mean_cycles']:,.0f}; at the cycle "
            f"model's worst {cpi} cycles an instruction and {hz / 1e6:g} MHz, "
            f"**{em['worst_cycles'] * cpi / hz * 1e3:.2f} ms** worst and "
            f"{em['mean_cycles'] * cpi / hz * 1e3:.2f} ms mean, derived again from the "
            "emulator to set beside QEMU's (the mean frame above, the `start` scenario below; "
            "a frame there includes the IMU read on the modelled bus).", ""]


def _start_lines(line: str) -> list[str]:
    """What the board test's worst and mean frame say about the config's start."""
    import re

    m = re.search(r"worst frame (\d+) cycles, mean (\d+)", line)
    if not m or int(m[2]) == 0:
        return []
    ratio = int(m[1]) / int(m[2])
    return [f"The board test runs the config's own scene for its first 12 frames; its worst "
            f"frame is {ratio:.1f} x its mean (QEMU's cycles). The figures above are for a "
            "fluid at rest density: a start denser than that (the patch's block is 4 x) has "
            "more pairs a particle until it has spread, so its first frames cost more and may "
            "overrun (counted, never skipped).", ""]


def _table_lines(cfg: Config, table: dict, spf: float, board: Board) -> list[str]:
    n0 = len(initial_positions(cfg))
    worst = cost.frame_steps_max(cfg.render.fps, cfg.sim.dt)
    head = "| N | " + " | ".join(f"{it} iteration{'s' if it > 1 else ''}"
                                 for it in TABLE_ITERATIONS) + " | LED frame | RAM | flash |"
    lines = [f"## Worst frame (ms) at {board.clock_hz / 1e6:g} MHz over N and iterations", "",
             f"{worst} steps + one LED frame + hand-off + IMU read, at {CPI_RANGE[1]} cycles per "
             f"instruction; **bold** where it holds {FPS_TARGET:g} fps. Scene: the config's "
             f"fluid area at rest density (N particles, mass x {n0}/N, h x sqrt({n0}/N): every "
             "particle keeps its neighbours). RAM and flash: the board image.", "",
             head, "| --- " * (len(TABLE_ITERATIONS) + 4) + "|"]
    for n in TABLE_N:
        row = table[n]
        cells = []
        for it in TABLE_ITERATIONS:
            ms = (worst * row[str(it)] + row["led"] + row.get("wire", 0)) * CPI_RANGE[1] \
                / board.clock_hz * 1e3 + cost.IMU_BITS / cost.I2C_HZ * 1e3
            text = f"{ms:.1f}"
            cells.append(f"**{text}**" if ms <= 1000 / FPS_TARGET else text)
        mem = (f"{row['ram']:,} B | {row['flash']:,} B" if row.get("fits") else
               f"does not fit {board.ram_bytes // 1024} KiB (solver + LEDs alone: "
               f"{row['solver_ram']:,} B) | —")
        lines.append(f"| {n} | " + " | ".join(cells) + f" | {row['led']:,} | {mem} |")
    lines += ["", "Instructions per step (`make bench`):", "",
              "| N | " + " | ".join(str(it) for it in TABLE_ITERATIONS) + " |",
              "| --- " * (len(TABLE_ITERATIONS) + 1) + "|"]
    for n in TABLE_N:
        lines.append(f"| {n} | " + " | ".join(f"{table[n][str(it)]:,}"
                                              for it in TABLE_ITERATIONS) + " |")
    return lines + [""]


def _boards_lines(cfg: Config, figures: dict) -> list[str]:
    row = figures["bench"]
    lines = ["## Every board", "",
             "The instruction counts above at each board's clock and the same cycles per "
             "instruction (the F401's 2 flash wait states; the F411's 3 and the F405's 5 cost "
             "more on a cache miss, and the F411's WS2812 encoding at 7 SPI bits per LED bit "
             "about twice the hand-off): flash and RAM of the image built for each.", "",
             "| board | clock | worst frame | mean frame | flash | RAM |",
             "| --- | --- | --- | --- | --- | --- |"]
    for b in BOARDS.values():
        fr = frame_figures(cfg, b, row)
        size = figures.get("boards", {}).get(b.name)
        mem = (f"{size['board_flash']:,} B of {b.flash_bytes // 1024} KiB | "
               f"{size['board_ram']:,} B of {b.ram_bytes // 1024} KiB") if size else \
            f"— of {b.flash_bytes // 1024} KiB | — of {b.ram_bytes // 1024} KiB"
        lines.append(f"| {b.name} | {b.clock_hz / 1e6:g} MHz | {fr['worst_ms']:.2f} ms | "
                     f"{fr['mean_ms']:.2f} ms | {mem} |")
    return lines + [""]


def _max_lines(data: dict) -> list[str]:
    m = data["max_particles_60fps"]
    return ["## Largest N at 60 fps", "",
            "The cost model (`taichi_pbf.firmware.cost`: the calibration measured in QEMU, at "
            "the config's neighbours per particle), worst frame within 16.7 ms, capped by the "
            "board's RAM where the table measured it:", "",
            "| iterations | " + " | ".join(m) + " |", "| --- " * (len(m) + 1) + "|",
            "| N | " + " | ".join(str(v) for v in m.values()) + " |", ""]


def write_reports(cfg: Config, board: Board, out, figures: dict) -> dict:
    """report.md and report.json in `out`; returns report.json's data."""
    data = report_data(cfg, board, figures)
    write_text(Path(out) / "report.md", report_text(cfg, figures, board))
    write_json(Path(out) / "report.json", data)
    return data
