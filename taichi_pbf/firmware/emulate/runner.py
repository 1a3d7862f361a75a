"""`taichi-pbf firmware emulate DIR`: build the folder's board image, run it on the models,
decode the strip, and judge it: the rules (rules.py), the host C build replayed from the
bus (replay.c), the LED stage on the emulated RAM's positions, the first frames against a
Taichi run; `report` writes emulate.md / emulate.json into DIR."""

from __future__ import annotations

import json
import re
import struct
import subprocess
import time
from pathlib import Path

import numpy as np

from ...atomic import write_json, write_text
from ...errors import ConfigError
from ..boards import BOARDS
from .cpu import Elf, Stop
from .machine import FAULTS, Machine

CHIP = {"blackpill-f401": "STM32F401", "blackpill-f411": "STM32F411"}
HANG_S = 0.5  # no new frame for this long (emulated): the image hangs
AHEAD_MAX = 4  # the main loop computes up to this many frames ahead of the one shown
FW_STATUS = ("frames", "overruns", "imu_faults", "led_late", "worst_cycles", "last_cycles")


def board_of(folder: Path):
    mk = folder / "board.mk"
    if not mk.is_file():
        raise ConfigError(f"firmware emulate: {folder}: no board.mk; allowed: a folder written by "
                          "`taichi-pbf firmware CONFIG --out DIR`")
    name = re.search(r"^BOARD = (\S+)", mk.read_text(), re.M).group(1)
    if name not in CHIP:
        raise ConfigError(f"firmware emulate: board {name!r} has no model; allowed: "
                          + ", ".join(CHIP))
    return BOARDS[name]


def _hex_define(text: str, name: str) -> float:
    v = re.search(rf"#define {name} (\S+?)f?\s", text).group(1)
    return float.fromhex(v) if "x" in v else float(v)


def accel_source(folder: Path, cfg=None):
    """t -> MPU-6050 counts (x, y, z): the config's gravity (its trace, keyframes, ...) seen
    through the firmware's axis mapping (gravity = -scale * sign * acceleration), or the
    board's default down without a config."""
    fc = (folder / "fluid_config.h").read_text()
    ax = {"x": int(_hex_define(fc, "PBF_IMU_X_AXIS")), "y": int(_hex_define(fc, "PBF_IMU_Y_AXIS"))}
    sign = {"x": -1.0 if "PBF_IMU_X_SIGN (-1)" in fc else 1.0,
            "y": -1.0 if "PBF_IMU_Y_SIGN (-1)" in fc else 1.0}
    scale = _hex_define(fc, "PBF_GRAVITY_SCALE")
    if cfg is None:
        bh = (folder / "board.h").read_text()
        down = (_hex_define(bh, "FW_GRAVITY_DEFAULT_X"), _hex_define(bh, "FW_GRAVITY_DEFAULT_Y"))
        src = None
    else:
        from ...gravity import gravity_source
        src = gravity_source(cfg)
    cache: dict = {}

    def accel(t: float):
        if t not in cache:
            g = src.at([t])[0] if src is not None else down
            a = [0.0, 0.0, 0.0]
            a[ax["x"]] += -float(g[0]) / (scale * sign["x"])
            a[ax["y"]] += -float(g[1]) / (scale * sign["y"])
            cache[t] = tuple(int(round(v * 16384.0)) for v in a)
        return cache[t]
    return accel


def _make(folder: Path, target: str) -> None:
    proc = subprocess.run(["make", "-s", "-C", str(folder), target], capture_output=True,
                          text=True, timeout=300)
    if proc.returncode != 0:
        raise RuntimeError(f"make {target} in {folder} failed:\n{proc.stdout}{proc.stderr}")


def emulate(folder, frames: int = 60, fault: str = "", cfg=None, build: bool = True,
            until: str = "", hang_s: float = HANG_S) -> dict:
    """Run the folder's image for `frames` frames (with `fault`); the run's record. `until`: stop
    as soon as that rule is broken (the mutation tests); `hang_s`: no new frame for this long
    (emulated seconds) is a hang."""
    folder = Path(folder)
    if fault and fault not in FAULTS:
        raise ConfigError(f"--fault: {fault!r} is not a fault; allowed: {', '.join(FAULTS)}")
    b = board_of(folder)
    if build:
        _make(folder, "fluid.elf")
    elf = Elf(folder / "fluid.elf")
    fc = (folder / "fluid_config.h").read_text()
    leds = int(re.search(r"#define LED_COUNT (\d+)", fc).group(1))
    n = int(re.search(r"#define PBF_N (\d+)", fc).group(1))
    fps = _hex_define(fc, "PBF_FPS")
    accel = accel_source(folder, cfg)
    unplug_s = 0.06 + frames / fps / 2.0  # imu-unplugged: about half way through the run
    m = Machine(elf, CHIP[b.name], b.clock.hse_hz, leds, accel, fault, unplug_s)
    st_addr, st_size = elf.symbol("fw_status")
    pos_addr, _ = elf.symbol("pos")  # the solver's positions (solver/pbf.c)
    prev_addr, _ = elf.symbol("prev")  # and the previous ones (velocity = (pos - prev) / dt)
    # the frame the image is computing: fw_status.frames (frames finished) at that moment
    m.frame_now = lambda: struct.unpack("<I", bytes(m.uc.mem_read(st_addr, 4)))[0]
    starts: list[dict] = []  # each computed frame: when, and the positions it shows

    def snapshot():
        # fw_status.frames changed in the last chunk: the LED frame is built from `pos`, which
        # only the end of the next step rewrites (far more than a chunk later)
        def read(addr):
            return np.frombuffer(bytes(m.uc.mem_read(addr, 8 * n)), np.float32).reshape(n, 2)
        starts.append({"t": m.time_s(), "pos": read(pos_addr).copy(),
                       "prev": read(prev_addr).copy()})
    enable_times: list[float] = []
    orig_enable = m.dma._enable

    def enable(s, cr):
        enable_times.append(m.time_s())
        orig_enable(s, cr)
    m.dma._enable = enable

    def status() -> dict:
        raw = bytes(m.uc.mem_read(st_addr, st_size))
        v = struct.unpack_from("<6I", raw)
        out = dict(zip(FW_STATUS, v, strict=True))
        out["total_cycles"] = struct.unpack_from("<Q", raw, 24)[0]
        out["sysclk_hz"], = struct.unpack_from("<I", raw, 32)
        out["clock_source"], out["clock_fault"] = raw[36], raw[37]
        return out

    t_wall = time.perf_counter()
    reason = "frames done"
    last_frames, last_change = 0, 0.0
    limit_s = 0.5 + frames * 6.0 / fps
    try:
        k = 0
        while True:
            m.step()
            k += 1
            done = struct.unpack("<I", bytes(m.uc.mem_read(st_addr, 4)))[0]
            if done != last_frames:
                for _ in range(done - last_frames):
                    snapshot()
                last_frames, last_change = done, m.time_s()
            if until and until in m.log.counts:
                reason = f"rule {until}"
                break
            if k % 64:
                continue
            now = m.time_s()
            # the frames decoded on the strip, or (nothing reaching it) computed, a few ahead
            if len(m.strip.frames) >= frames or done >= frames + AHEAD_MAX:
                break
            if now - last_change > hang_s:
                m.log.flag("fw.hang", f"no frame for {now - last_change:.2f} s after "
                           f"{done} frames")
                reason = "hang"
                break
            if now > limit_s:
                reason = "time limit"
                break
    except Stop as exc:
        reason = str(exc)
    m.i2c.update()
    m.dma.update()
    m.strip.finish(m.time_s() + 1e-3)
    if reason == "frames done":
        m.i2c.check_last_read()
    wall = time.perf_counter() - t_wall
    st = status()
    return {"board": b.name, "chip": CHIP[b.name], "fault": fault, "frames_asked": frames,
            "stop": reason, "time_s": m.time_s(), "wall_s": wall,
            "instructions": m.instructions, "status": st, "leds": leds, "n": n,
            "violations": dict(m.log.counts), "violation_lines": [v.line() for v in m.log.items],
            "decoded": [f[1] for f in m.strip.frames], "latch_t": [f[0] for f in m.strip.frames],
            "starts": starts, "enables": enable_times, "i2c": m.i2c.log,
            "ws_worst": m.strip.worst, "pulses": m.strip.pulses,
            "clock": {"sysclk": m.rcc.sysclk(), "pclk1": m.rcc.pclk1(), "pclk2": m.rcc.pclk2(),
                      "spi_hz": 1.0 / m.spi.bit_time(), "latency": m.flash.reg("ACR") & 0xF,
                      "vos": m.pwr.vos(), "i2c_scl_hz": 1.0 / m.i2c.period(),
                      "trise": m.i2c.reg("TRISE"), "pllcfgr": m.rcc.reg("PLLCFGR")}}


# --- what the bus carried, frame by frame, for the host replay --------------------------------

def imu_outcomes(run: dict) -> list[tuple]:
    """Per frame: (frame, setup_ok, read_ok, six bytes) from the transactions on the bus."""
    per: dict[int, list] = {}
    for tx in run["i2c"]:  # the frame the image was computing when it went on the bus
        per.setdefault(tx["frame"], []).append(tx)
    out = []
    for f in range(len(run["starts"])):
        ops = _ops(per.get(f, []))
        setup = [o for o in ops if o[0] == "R" and o[1] == 0x75]
        setup_ok = bool(setup) and setup[-1][3] and setup[-1][2] == [0x68] and all(
            any(o[0] == "W" and o[1] == reg and o[3] for o in ops) for reg in (0x6B, 0x1C, 0x1A))
        reads = [o for o in ops if o[0] == "R" and o[1] == 0x3B]
        read_ok = bool(reads) and reads[-1][3] and len(reads[-1][2]) == 6
        data = reads[-1][2] if read_ok else [0] * 6
        out.append((f, int(setup_ok), int(read_ok), *data))
    return out


def _ops(txs: list) -> list:
    """Register reads and writes from address-level transactions."""
    ops, k = [], 0
    while k < len(txs):
        tx = txs[k]
        if tx["addr"] != 0x68:
            k += 1
            continue
        if not tx["read"] and tx.get("repeated") and k + 1 < len(txs) and txs[k + 1]["read"]:
            rd = txs[k + 1]
            ok = tx["acked"] and rd["acked"] and bool(tx["data"])
            ops.append(("R", tx["data"][0] if tx["data"] else -1, rd["data"], ok))
            k += 2
            continue
        if not tx["read"]:
            ok = tx["acked"] and len(tx["data"]) >= 2
            ops.append(("W", tx["data"][0] if tx["data"] else -1, tx["data"][1:], ok))
        k += 1
    return ops


def host_replay(folder: Path, outcomes: list[tuple], leds: int) -> tuple[list[bytes], np.ndarray]:
    """The host C build fed the same bus outcomes: each frame's wire bytes and gravity."""
    folder = Path(folder)
    exe = folder / "build" / "emulate_replay"
    exe.parent.mkdir(parents=True, exist_ok=True)
    src = Path(__file__).with_name("replay.c")
    inc = [f"-I{folder / d}" for d in ("", "solver", "led", "app", "drivers")]
    cmd = ["cc", "-std=c99", "-O2", "-ffp-contract=off", "-fno-math-errno", *inc, "-o",
           str(exe), str(src), str(folder / "solver/pbf.c"), str(folder / "led/led.c"),
           str(folder / "app/frame.c"), "-lm"]
    inputs = [src, *(folder / d for d in ("solver/pbf.c", "led/led.c", "app/frame.c",
                                          "fluid_config.h", "board.h"))]
    if not exe.is_file() or exe.stat().st_mtime < max(p.stat().st_mtime for p in inputs):
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode:
            raise RuntimeError(f"host replay build failed: {proc.stderr}")
    text = "".join(" ".join(str(v) for v in o) + "\n" for o in outcomes)
    out = subprocess.run([str(exe)], input=text.encode(), capture_output=True, timeout=300).stdout
    rec = leds * 3 + 8
    wires, grav = [], []
    for k in range(len(out) // rec):
        chunk = out[k * rec:(k + 1) * rec]
        wires.append(chunk[:leds * 3])
        grav.append(struct.unpack("<2f", chunk[leds * 3:]))
    return wires, np.array(grav, np.float32).reshape(-1, 2)


def judge(folder: Path, run: dict, cfg=None, first_frames: int = 4, taichi: bool = True) -> dict:
    """The comparisons: host build, the LED stage on the RAM positions, the Taichi run."""
    res: dict = {}
    decoded = run["decoded"]
    outcomes = imu_outcomes(run)
    if run["starts"]:
        wires, grav = host_replay(folder, outcomes, run["leds"])
        k = min(len(wires), len(decoded))
        res["host_frames"] = k
        res["host_mismatch"] = [f for f in range(k) if wires[f] != decoded[f]]
        res["gravity"] = grav
    if cfg is not None and decoded:
        from ...run import led_stage
        stage = led_stage(cfg)
        bad, edges = [], []
        k = min(len(run["starts"]), len(decoded))
        for f in range(k):
            p = run["starts"][f]["pos"]
            before = stage.fork()  # hysteresis and smoothing carry state
            w = bytes(stage.frame(p, np.zeros_like(p)).wire)
            if w != decoded[f]:
                if _on_rounding_edge(before, p, w, decoded[f]):
                    edges.append(f)
                else:
                    bad.append(f)
        res["stage_frames"] = k
        res["stage_mismatch"] = bad
        res["stage_edge_frames"] = edges
    res["imu_ok_frames"] = sum(o[2] for o in outcomes)
    if cfg is not None and taichi and "gravity" in res and len(res["gravity"]):
        from ..golden import first_frames_check
        steps, res["taichi_tol"] = first_frames_check(cfg, res["gravity"][0])
        res["taichi_dx"] = taichi_first_frames(cfg, run, res["gravity"], first_frames, steps)
        res["taichi_steps"] = steps
        if len(res["gravity"]) >= LOOK_MIN_FRAMES and run["stop"] == "frames done":
            frames = min(len(run["starts"]), len(res["gravity"]))
            res["look"] = look_spread(look_of_board(cfg, run, res["gravity"]),
                                      look_of_pc(cfg, frames, gravity=res["gravity"]),
                                      fps=float(cfg.render.fps))
    return res


def _on_rounding_edge(stage, pos: np.ndarray, ours: bytes, board: bytes) -> bool:
    """Whether every byte in which the Python LED stage (float64) and the board's (float32)
    differ is one that the stage itself gives the board's way when the positions move by one
    float32 ulp: a value on a rounding edge, where the two precisions may round either way,
    not a different computation."""
    a, b = np.frombuffer(ours, np.uint8), np.frombuffer(board, np.uint8)
    diff = a != b
    nudged = []
    for direction in (np.inf, -np.inf):
        s = stage.fork()
        q = np.nextafter(pos, np.float32(direction)).astype(np.float32)
        nudged.append(np.frombuffer(bytes(s.frame(q, np.zeros_like(q)).wire), np.uint8))
    return bool(np.all(np.any([n[diff] == b[diff] for n in nudged], axis=0)))


def taichi_first_frames(cfg, run: dict, gravity: np.ndarray, frames: int = 4,
                        max_steps: int | None = None) -> float:
    """Max |x_board - x_taichi| over the first frames whose steps are at most `max_steps`
    (default BE_POS_STEPS; golden.first_frames_check), the Taichi run given the gravity the
    firmware's filter produced."""
    from ...solver import Simulation
    from ..golden import BE_POS_STEPS

    max_steps = BE_POS_STEPS if max_steps is None else max_steps

    sim = Simulation(cfg)
    worst = 0.0
    for f in range(min(frames, len(run["starts"]), len(gravity))):
        s = int(round(f / cfg.render.fps / cfg.sim.dt))
        if s > max_steps:
            break
        k = s - sim.steps
        if k > 0:
            sim.step(k, gravity=np.tile(gravity[f], (k, 1)))
        worst = max(worst, float(np.abs(sim.positions() - run["starts"][f]["pos"]).max()))
    return worst


# The look over a whole run: the board's against this many PC realisations of the config.
LOOK_REALISATIONS = 32  # 16 understated the splash metrics' heavy tail (docs/emulator.md)
LOOK_MIN_FRAMES = 120  # 2 s: fewer frames hold too few splashes and sloshes to compare
LOOK_SD = 3.0  # "inside the spread": within the realisations' mean +- this many sd


def look_of_board(cfg, run: dict, gravity: np.ndarray) -> dict:
    """The look metrics (look.py) of the board's own frames: the emulated RAM's positions and
    velocities, the gravity its filter produced, the lit LEDs of the LED stage on them (equal
    to the decoded frames: judge checks that)."""
    from ...look import LookMeter
    from ...run import led_stage

    meter, stage = LookMeter.for_config(cfg, run["n"]), led_stage(cfg)
    dt, fps = float(cfg.sim.dt), float(cfg.render.fps)
    for f in range(min(len(run["starts"]), len(gravity))):
        p = run["starts"][f]["pos"]
        v = (p - run["starts"][f]["prev"]) / np.float32(dt)
        lit = stage.frame(p, v).rgb.any(axis=2)
        meter.add(f / fps, p, v, gravity[f], lit=lit)
    return meter.summary()


def look_of_pc(cfg, frames: int, realisations: int = LOOK_REALISATIONS,
               jitter: float = 1e-4, gravity: np.ndarray | None = None) -> list[dict]:
    """The same metrics of `taichi-pbf run` over `frames` frames, in realisations 0..K-1 (the
    config, then starts jittered by `jitter` of the spacing, seeds scene.seed + r; one batched
    simulation): the spread the board's run is judged against. `gravity`: (frames, 2), the
    gravity each frame's steps get (the board's, as its filter produced it) instead of the
    config's own source."""
    import tempfile

    from ...gravity import write_recorded
    from ...run import Record, led_stage, record_frames
    from ...scene import realisation
    from ...solver import Simulation

    base = cfg.replace({"output.frames": frames})
    with tempfile.TemporaryDirectory() as tmp:
        if gravity is not None:
            # frame f shows the state after round(f / fps / dt) steps; the steps that lead
            # to it get frame f's gravity (as taichi_first_frames steps them)
            to = [round(f / float(cfg.render.fps) / float(cfg.sim.dt)) for f in range(frames)]
            per_step = np.repeat(np.asarray(gravity[:frames], np.float32),
                                 np.diff([0, *to]), axis=0)
            per_step = np.concatenate([per_step, np.repeat(per_step[-1:], 8, axis=0)])
            write_recorded(Path(tmp) / "gravity.csv", per_step)
            base = base.replace({"gravity.source": "recorded",
                                 "gravity.recorded": str(Path(tmp) / "gravity.csv")})
        cfgs = [realisation(base, r, jitter) for r in range(realisations)]
        records = [Record(c, led_stage(c), None, False, look=True) for c in cfgs]
        clock = dict.fromkeys(("simulate", "readback", "leds"), 0.0)
        record_frames(cfgs, Simulation(cfgs), records, clock)
    return [r.look.summary() for r in records]


def look_spread(board: dict, pc: list[dict], sd: float = LOOK_SD, fps: float = 60.0) -> dict:
    """Per numeric metric: the board's value, the PC realisations' mean, sd, min and max, and
    whether the board's value is inside mean +- sd x sd, give or take the metric's own step
    (a frame for a duration, one for a count: sloshing_s is the same in every PC run when
    the gravity is); the regime must be one the PC gave."""
    from ...look import NUMERIC

    step = {"sloshing_s": 1.0 / fps, "splash_count": 1.0}
    rows = {}
    for key in NUMERIC:
        vals = np.array([r[key] for r in pc if r.get(key) is not None], np.float64)
        v = board.get(key)
        if v is None or not len(vals):
            continue
        mean, dev = float(vals.mean()), float(vals.std(ddof=1)) if len(vals) > 1 else 0.0
        rows[key] = {"board": float(v), "mean": mean, "sd": dev, "min": float(vals.min()),
                     "max": float(vals.max()),
                     "inside": abs(v - mean) <= sd * dev + step.get(key, 0.0) + 1e-12}
    regimes = sorted({r["regime"] for r in pc})
    return {"metrics": rows, "regime": board.get("regime"), "pc_regimes": regimes,
            "regime_inside": board.get("regime") in regimes, "realisations": len(pc),
            "sd": sd, "inside": all(r["inside"] for r in rows.values())
            and board.get("regime") in regimes}


def summary(run: dict, res: dict) -> str:
    st = run["status"]
    v = sum(run["violations"].values())
    c = run["clock"]
    w = run["ws_worst"]
    parts = [f"emulate {run['board']}{' fault ' + run['fault'] if run['fault'] else ''}: "
             f"{st['frames']} frames ({len(run['decoded'])} decoded), {v} rule violations",
             f"SYSCLK {c['sysclk'] / 1e6:g} MHz (latency {c['latency']}, VOS {c['vos']}), "
             f"APB1 {c['pclk1'] / 1e6:g}, APB2 {c['pclk2'] / 1e6:g}, SPI {c['spi_hz'] / 1e6:.4g} "
             f"MHz, I2C {c['i2c_scl_hz'] / 1e3:.1f} kHz TRISE {c['trise']}",
             f"T0H {w['t0h'][0] * 1e9:.0f}-{w['t0h'][1] * 1e9:.0f} ns, T1H "
             f"{w['t1h'][0] * 1e9:.0f}-{w['t1h'][1] * 1e9:.0f} ns",
             f"fw_status: overruns {st['overruns']}, imu_faults {st['imu_faults']}, led_late "
             f"{st['led_late']}, worst {st['worst_cycles']} cycles, mean "
             f"{st['total_cycles'] // max(st['frames'], 1)}, clock source {st['clock_source']} "
             f"fault {st['clock_fault']}"]
    if "host_frames" in res:
        parts.append(f"host C build: {res['host_frames'] - len(res['host_mismatch'])}/"
                     f"{res['host_frames']} frames identical")
    if "stage_frames" in res:
        same = res["stage_frames"] - len(res["stage_mismatch"]) - len(res["stage_edge_frames"])
        parts.append(f"LED stage on RAM positions: {same}/{res['stage_frames']} identical"
                     + (f", {len(res['stage_edge_frames'])} on a float rounding edge (a byte the "
                        f"stage gives the board's way one ulp off)"
                        if res["stage_edge_frames"] else "")
                     + (f", {len(res['stage_mismatch'])} DIFFERENT" if res["stage_mismatch"]
                        else ""))
    if "taichi_dx" in res:
        parts.append(f"first frames (to step {res.get('taichi_steps', 5)}) vs taichi-pbf run: "
                     f"max dx {res['taichi_dx']:.2e} (tolerance "
                     f"{res['taichi_tol']:g})")
    if "look" in res:
        lk = res["look"]
        out = [k for k, r in lk["metrics"].items() if not r["inside"]]
        parts.append(f"look over the run vs {lk['realisations']} PC realisations: "
                     + ("inside the spread" if lk["inside"] else
                        "OUTSIDE the spread: " + ", ".join(out or ["regime"]))
                     + f" (regime {lk['regime']})")
    parts.append(f"{run['time_s']:.3f} s emulated in {run['wall_s']:.1f} s")
    return "; ".join(parts)


def report(folder: Path, runs: list[tuple[dict, dict]]) -> None:
    """emulate.md and emulate.json in the folder."""
    rows = []
    for run, res in runs:
        st = run["status"]
        rows.append({"board": run["board"], "fault": run["fault"] or "none",
                     "frames": st["frames"], "decoded": len(run["decoded"]),
                     "violations": run["violations"], "status": st,
                     "clock": run["clock"], "ws2812": run["ws_worst"],
                     "host_identical": (res.get("host_frames", 0)
                                        - len(res.get("host_mismatch", [])))
                     if "host_frames" in res else None,
                     "stage_identical": (res.get("stage_frames", 0)
                                         - len(res.get("stage_mismatch", []))
                                         - len(res.get("stage_edge_frames", [])))
                     if "stage_frames" in res else None,
                     "stage_edge_frames": res.get("stage_edge_frames"),
                     "taichi_dx": res.get("taichi_dx"), "look": res.get("look"),
                     "worst_frame_cycles": st["worst_cycles"],
                     "mean_frame_cycles": st["total_cycles"] / max(st["frames"], 1),
                     "emulated_s": run["time_s"], "wall_s": run["wall_s"],
                     "lines": run["violation_lines"]})
    write_json(folder / "emulate.json", rows)
    md = ["# The board image on the emulator", "",
          "`taichi-pbf firmware emulate` (docs/emulator.md): the ELF run by unicorn on models",
          "of the chip from ST's SVD and RM0368/RM0383. Cycles are emulated instructions (one",
          "cycle each, as QEMU's -icount): the frame cycles come from the image's own fw_status",
          "(SysTick), timed by the emulator, not QEMU.", "",
          "| board | fault | frames | decoded | violations | worst frame cycles | mean |",
          "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        md.append(f"| {r['board']} | {r['fault']} | {r['frames']} | {r['decoded']} | "
                  f"{sum(r['violations'].values())} | {r['worst_frame_cycles']:,} | "
                  f"{r['mean_frame_cycles']:,.0f} |")
    for r in rows:
        for line in r["lines"]:
            md.append(f"- {r['board']} {r['fault']}: {line}")
    for r in rows:
        if r["look"]:
            lk = r["look"]
            md += ["", f"**The look over the run** ({r['board']}): the board's frames against "
                   f"{lk['realisations']} realisations of `taichi-pbf run` (inside: within the "
                   f"mean +- {lk['sd']:g} sd); regime {lk['regime']} (PC: "
                   f"{', '.join(lk['pc_regimes'])})", "",
                   "| metric | board | PC mean | sd | min | max | inside |",
                   "| --- | --- | --- | --- | --- | --- | --- |"]
            md += [f"| {k} | {m['board']:.4g} | {m['mean']:.4g} | {m['sd']:.3g} | "
                   f"{m['min']:.4g} | {m['max']:.4g} | {'yes' if m['inside'] else 'no'} |"
                   for k, m in lk["metrics"].items()]
    write_text(folder / "emulate.md", "\n".join(md) + "\n")


def to_json(run: dict) -> str:
    return json.dumps({k: v for k, v in run.items() if k not in ("decoded", "starts", "i2c")},
                      default=str)
