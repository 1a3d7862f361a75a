"""golden.h: a Taichi run of the config for the C golden test (`make test`)."""

from __future__ import annotations

import math

import numpy as np

from ..config import Config
from ..run import led_stage
from ..sampler import grid_geometry
from ..scene import initial_positions
from .headers import _define, _int_list, _vec_list, f32, f64

GOLDEN_STEPS = 12
WIRE_TOL = 1e-5  # positions this close must give the same wire bytes (bar rounding edges)
# Allowed max |x_C - x_Taichi|, from the measured error on configs/patch.yaml (2.4e-6 after 5
# steps, 8.4e-6 after 12; 2.8e-5 for the test variant count_walls_xsph, the largest); the C
# without the viscous decay is 7e-5 off after 5 steps and 3.4e-4 after 12, without the
# coincident-pair rule 0.1 after one.
TOL_5, TOL_12 = 2e-5, 5e-5
# A config more sensitive to rounding than the patch gets more: DRIFT_FACTOR times the Taichi
# run's own one-ulp start drift (the same run from the start moved by one ulp per coordinate)
# at that step. configs/patch_256.yaml after 12 steps: C 5.2e-5 (strict math 6.3e-5) off the
# Taichi run, whose one-ulp drift is 5.7e-5 (4.9e-5): the two solvers are as close as rounding
# lets one solver be to itself, and a fixed 5e-5 failed on one CPU and not another. The patch:
# 1.1e-5 off, drift 2.9e-5 (ratio 0.4; patch_256's 0.9-1.3, so 3 leaves a margin of 2.3).
# The C without the viscous decay is 3.4e-4 off after 12 steps: still caught.
DRIFT_FACTOR = 3.0
# The golden run pulls the fluid down and to the left (the config's gravity.magnitude at this
# angle), so it flows from the first step on and the viscous decay moves it measurably.
GOLDEN_ANGLE = -120.0


def golden_tolerance(step: int, drift: float = 0.0) -> float:
    """Allowed max |x_C - x_Taichi| after `step` steps, for a run whose one-ulp start drift
    at that step is `drift` (golden_vectors measures it)."""
    return max(TOL_5 if step <= 5 else TOL_12, DRIFT_FACTOR * drift)


def one_ulp_drift(cfg: Config, start: np.ndarray, velocity: np.ndarray,
                  gravity: np.ndarray) -> np.ndarray:
    """Max |x - x'| after each step 1..len(gravity) (one row of gravity a step) between the
    Taichi run of `cfg` from `start` and the same run with every start coordinate moved by one
    float32 ulp: how far rounding alone moves this run."""
    from ..solver import Simulation

    start = np.asarray(start, np.float32)
    ref, nudged = Simulation(cfg), Simulation(cfg)
    ref.set_state(start, velocity)
    nudged.set_state(np.nextafter(start, np.float32(np.inf)), velocity)
    out = []
    for g in np.asarray(gravity, np.float32).reshape(-1, 1, 2):
        ref.step(1, gravity=g)
        nudged.step(1, gravity=g)
        out.append(float(np.abs(ref.positions() - nudged.positions()).max()))
    return np.array(out)


RULE_FRAMES = 300


def rule_pairs(cfg: Config) -> list[tuple[float, float]]:
    """(fps, dt) pairs whose frame rule the driver test checks: the config's and six more (40 fps
    at dt 0.01 puts odd frames on a half step: round half to even)."""
    return [(float(cfg.render.fps), float(cfg.sim.dt)), (30.0, 0.01), (60.0, 1.0 / 60.0),
            (50.0, 0.004), (24.0, 0.0125), (144.0, 0.005), (40.0, 0.01)]


def run_frame_steps(fps: float, dt: float, frames: int) -> list[int]:
    """The steps `taichi-pbf run` has taken at frames 0 .. frames-1 (run.frames: it steps to
    int(round(f / fps / dt)) before frame f)."""
    return [int(round(f / fps / dt)) for f in range(frames)]


def golden_start(cfg: Config) -> np.ndarray:
    """The gentle start with two coincident pairs (a particle moved onto its neighbour's
    position, away from the walls): the rule for pairs at distance 0 (the lower index pushed
    along +x) runs from the first step."""
    start = gentle_start(cfg)
    n = len(start)
    for i in sorted({n // 3, (2 * n) // 3}):
        if i + 1 < n:
            start[i] = start[i + 1]
    return start


def golden_gravity(cfg: Config, steps: int) -> np.ndarray:
    from ..gravity import direction

    g = (direction(GOLDEN_ANGLE) * float(cfg.gravity.magnitude)).astype(np.float32)
    return np.tile(g, (steps, 1))


def gentle_start(cfg: Config) -> np.ndarray:
    """The config's particle count at rest density, row by row on the floor of the box, each
    particle centred in its lattice cell (the scene's `fills` rule) and none inside an
    obstacle: no initial compression, so the first steps are smooth and two float32 solvers
    stay comparable."""
    n = len(initial_positions(cfg))
    spacing = math.sqrt(cfg.sim.mass / cfg.sim.rest_density)
    w, h = cfg.sim.box
    cols = max(1, int(w / spacing + 1e-6))
    boxes = [(o.lower, o.upper) for o in cfg.scene.obstacles]
    xy, k = [], 0
    while len(xy) < n:
        p = ((k % cols + 0.5) * spacing, (k // cols + 0.5) * spacing)
        k += 1
        if p[1] < h and any(lo[0] <= p[0] <= hi[0] and lo[1] <= p[1] <= hi[1]
                            for lo, hi in boxes):
            continue
        xy.append(p)
    out = np.array(xy, np.float64)
    out[:, 0] = np.clip(out[:, 0], 0.0, w)
    out[:, 1] = np.clip(out[:, 1], 0.0, h)
    return out.astype(np.float32)


def frame_steps(cfg: Config, steps: int) -> list[int]:
    """Steps at which frames 0, 1, ... are taken (as taichi_pbf.run does), up to `steps`."""
    out, f = [], 0
    while (s := int(round(f / cfg.render.fps / cfg.sim.dt))) <= steps:
        out.append(s)
        f += 1
    return out


def golden_vectors(cfg: Config, steps: int = GOLDEN_STEPS, start: np.ndarray | None = None,
                   gravity: np.ndarray | None = None) -> dict:
    """A Taichi run of `cfg` from the gentle start (or `start`, at rest) under the config's
    gravity (or `gravity`, one row per step): positions at the checked steps and the wire bytes
    of the frames taken on the way."""
    from ..solver import Simulation

    start = golden_start(cfg) if start is None else np.asarray(start, np.float32)
    sim = Simulation(cfg)
    sim.set_state(start, np.zeros_like(start))
    if gravity is None:
        gravity = golden_gravity(cfg, steps)
    gravity = np.asarray(gravity, np.float32).reshape(steps, 2)
    fsteps = frame_steps(cfg, steps)
    checks = sorted({1, 5, 10, steps} & set(range(1, steps + 1)) | {s for s in fsteps if s > 0})
    stage = led_stage(cfg)
    drift = one_ulp_drift(cfg, start, np.zeros_like(start), gravity)
    xy, wire = [], []
    for s in range(steps + 1):
        if s > 0:
            sim.step(1, gravity=gravity[s - 1:s])
        if s in checks:
            xy.append(sim.positions())
        if s in fsteps:
            wire.append(stage.frame(sim.positions(), sim.velocities()).wire.copy())
    return {"start": start, "gravity": gravity, "check_steps": checks,
            "positions": np.stack(xy), "frame_steps": fsteps, "wire": np.stack(wire),
            "tolerance": [golden_tolerance(c, float(drift[c - 1])) for c in checks]}


def level_lipschitz(cfg: Config) -> float:
    """A bound on how much the raw LED level (rho/rho0 at a cell) changes when every particle
    moves by at most 1 unit (to first order): the particles in reach of a cell, taken as 4x a
    fluid at rest density, times the steepest slope of one particle's weight."""
    s, led = cfg.sim, cfg.leds
    stage = led_stage(cfg)
    _gx0, _gy1, cw, ch, _r, _c = grid_geometry(stage.box, stage.sample_shape, led.margin)
    per_area = 4.0 * s.rest_density / s.mass  # particles per unit area, compressed 4x
    if led.splat == "bilinear":
        n = per_area * 4.0 * cw * ch  # the 2 x 2 cells around a centre
        return n * s.mass / (s.rest_density * cw * ch) * (1.0 / cw + 1.0 / ch)
    h = s.h
    poly6 = 4.0 / (math.pi * h**8)
    steepest = 6.0 * poly6 * (h / math.sqrt(5.0)) * (0.8 * h * h) ** 2  # max |dW/dr|
    return per_area * math.pi * h * h * s.mass / s.rest_density * steepest


def channel_slope(cfg: Config) -> float:
    """The steepest change of a channel value (0-255) per unit of level."""
    led = cfg.leds
    if led.palette == "solid":
        return float(max(led.color))
    cols = np.asarray(led.colors, np.float64).reshape(-1, 3)
    if len(cols) == 1:
        return 0.0
    return float(np.abs(np.diff(cols, axis=0)).max() * (len(cols) - 1))


def golden_header(cfg: Config, golden: dict) -> str:
    checks, fsteps = golden["check_steps"], golden["frame_steps"]
    frame_check = [checks.index(s) if s in checks else -1 for s in fsteps]
    n = golden["start"].shape[0]
    count = golden["wire"].shape[1] // 3
    lines = [
        "/* Generated by `taichi-pbf firmware`: a Taichi run of the config from a gentle start",
        "   (the particles at rest density on the floor of the box, two pairs of them at one",
        "   point), pulled down and to the left, for golden_test.c. */",
        "#ifndef GOLDEN_H", "#define GOLDEN_H", "", '#include "pbf.h"', "",
        _define("GOLDEN_STEPS", len(golden["gravity"])),
        _define("GOLDEN_CHECKS", len(checks)), _define("GOLDEN_FRAMES", len(fsteps)),
        _define("GOLDEN_WIRE_TOL", f64(WIRE_TOL)),
        "/* How far a move of GOLDEN_WIRE_TOL can shift a channel value before rounding, and a",
        "   raw density, at most (see level_lipschitz in taichi_pbf/firmware). */",
        _define("GOLDEN_EDGE", f64(channel_slope(cfg) * level_lipschitz(cfg) * WIRE_TOL)),
        _define("GOLDEN_EDGE_RATIO", f64(level_lipschitz(cfg) * WIRE_TOL)),
        _define("GOLDEN_STEPS_PER_FRAME", f64(1.0 / (cfg.render.fps * cfg.sim.dt))),
        "",
        f"static const pbf_vec2 GOLDEN_INIT_XY[{n}] = {_vec_list(golden['start'])};",
        "/* Gravity of each step (sim units/s^2). */",
        f"static const pbf_vec2 GOLDEN_GRAVITY[GOLDEN_STEPS] = {_vec_list(golden['gravity'])};",
        f"static const int GOLDEN_CHECK_STEP[GOLDEN_CHECKS] = {_int_list(checks)};",
        "/* Allowed max |x_C - x_Taichi| at each check. */",
        "static const double GOLDEN_CHECK_TOL[GOLDEN_CHECKS] = {"
        + ", ".join(f64(t) for t in golden.get("tolerance")
                    or [golden_tolerance(c) for c in checks]) + "};",
        f"static const pbf_vec2 GOLDEN_XY[GOLDEN_CHECKS][{n}] = {{",
        ",\n".join(_vec_list(p) for p in golden["positions"]),
        "};",
        f"static const int GOLDEN_FRAME_STEP[GOLDEN_FRAMES] = {_int_list(fsteps)};",
        "/* taichi-pbf run's frame rule (taichi_pbf/run.py: frame f after round(f / fps / dt)",
        "   steps) for the config's fps and dt and other pairs: {fps, dt}, then the steps of",
        "   frames 0 .. GOLDEN_RULE_FRAMES - 1 of each. */",
        _define("GOLDEN_RULE_PAIRS", len(rule_pairs(cfg))),
        _define("GOLDEN_RULE_FRAMES", RULE_FRAMES),
        "static const double GOLDEN_RULE_FPS_DT[GOLDEN_RULE_PAIRS][2] = {"
        + ", ".join(f"{{{f64(fps)}, {f64(dt)}}}" for fps, dt in rule_pairs(cfg)) + "};",
        "static const uint32_t GOLDEN_RULE_STEPS[GOLDEN_RULE_PAIRS][GOLDEN_RULE_FRAMES] = {",
        ",\n".join(_int_list(run_frame_steps(fps, dt, RULE_FRAMES))
                   for fps, dt in rule_pairs(cfg)),
        "};",
        "/* Index into GOLDEN_XY of each frame's positions (-1: the start). */",
        f"static const int GOLDEN_FRAME_CHECK[GOLDEN_FRAMES] = {_int_list(frame_check)};",
        f"static const uint8_t GOLDEN_WIRE[GOLDEN_FRAMES][{count * 3}] = {{",
        ",\n".join(_int_list(w) for w in golden["wire"]),
        "};", "", "#endif", "",
    ]
    return "\n".join(lines)


# --- board_expect.h: what `make board-test` compares the emulated board with ---------------

BE_POS_STEPS, BE_POS_TOL, BE_COMPARE_TOL = 5, 5e-3, 3e-4


def first_frames_check(cfg: Config, down: np.ndarray | None = None) -> tuple[int, float]:
    """(steps, tolerance): the first frames of a board (or its C anywhere) are judged against
    the Taichi run while their steps are at most `steps`, within `tolerance`. How far the
    Taichi run itself moves when its start moves by one ulp per coordinate (under `down`,
    default the config's constant down) sets both: at each step k <= BE_POS_STEPS the
    tolerance is BE_POS_TOL or DRIFT_FACTOR times that drift, whichever is more, and the
    frames are judged up to the last step where that is still within a tenth of h (beyond,
    rounding alone moves the run further: a comparison of chaos). The patch drifts 3.2e-3 by
    step 5 (judged to step 5 within 9.7e-3); configs/patch_splash.yaml's start is explosive
    (5.2e-4 by step 3, 4.4e-2 by step 5: judged to step 4)."""
    from ..gravity import direction
    from ..solver import Simulation

    if down is None:
        down = direction(cfg.gravity.angle) * float(cfg.gravity.magnitude)
    start = Simulation(cfg)
    drift = one_ulp_drift(cfg, start.positions(), start.velocities(),
                          np.tile(np.asarray(down, np.float32).reshape(1, 2), (BE_POS_STEPS, 1)))
    steps, tol = 1, BE_POS_TOL
    for k in range(1, BE_POS_STEPS + 1):
        allowed = max(BE_POS_TOL, DRIFT_FACTOR * float(drift[k - 1]))
        if k > 1 and allowed > 0.1 * float(cfg.sim.h):
            break
        steps, tol = k, allowed
    return steps, tol


def board_expect_vectors(cfg: Config, frames: int | None = None) -> dict:
    """A Taichi run as `taichi-pbf run` makes it (the config's scene, frames by its rule) under
    the constant gravity the board falls back to without an IMU (gravity.angle and
    gravity.magnitude): positions and wire bytes of the first frames."""
    from ..gravity import direction
    from ..solver import Simulation
    from .headers import BOARD_TEST_FRAMES

    frames = BOARD_TEST_FRAMES if frames is None else frames
    down = (direction(cfg.gravity.angle) * float(cfg.gravity.magnitude)).astype(np.float32)
    sim = Simulation(cfg)
    stage = led_stage(cfg)
    fsteps = [int(round(f / cfg.render.fps / cfg.sim.dt)) for f in range(frames)]
    xy, wire = [], []
    for s in fsteps:
        n = s - sim.steps
        if n > 0:
            sim.step(n, gravity=np.tile(down, (n, 1)))
        xy.append(sim.positions())
        wire.append(stage.frame(sim.positions(), sim.velocities()).wire.copy())
    return {"frame_steps": fsteps, "positions": np.stack(xy), "wire": np.stack(wire),
            "gravity": down, "pos_check": first_frames_check(cfg, down)}


def board_expect_header(cfg: Config, expect: dict) -> str:
    fsteps = expect["frame_steps"]
    n = expect["positions"].shape[1]
    count = expect["wire"].shape[1] // 3
    lines = [
        "/* Generated by `taichi-pbf firmware`: the first frames of a taichi-pbf run of the",
        "   config under its constant gravity, for test/board_compare.c (make board-test). */",
        "#ifndef BOARD_EXPECT_H", "#define BOARD_EXPECT_H", "", '#include "pbf.h"', "",
        _define("BE_FRAMES", len(fsteps)),
        "/* The config's scene is no gentle start (the patch's block is 4x compressed): float32",
        "   rounding in another order moves the C 2.7e-5 from the Taichi run after one step,",
        "   1e-4 after 2, 1.7e-3 after 5, 0.06 after 8 (the seed's C alike). So the positions",
        "   are judged while the steps are at most BE_POS_STEPS, within BE_POS_TOL (a step too",
        "   many or too few, or another gravity, is 1e-2 off at the first frame already); the",
        "   wire bytes of the frames within BE_COMPARE_TOL, a differing byte excused where its",
        "   channel is within BE_EDGE_PER_UNIT x the position difference of a rounding edge. */",
        "/* At most 5 steps and at least 5e-3: what the run's own one-ulp start drift allows",
        "   (first_frames_check in taichi_pbf/firmware/golden.py). */",
        _define("BE_POS_STEPS", expect.get("pos_check", (BE_POS_STEPS, BE_POS_TOL))[0]),
        _define("BE_POS_TOL", f64(expect.get("pos_check", (BE_POS_STEPS, BE_POS_TOL))[1])),
        _define("BE_COMPARE_TOL", f64(BE_COMPARE_TOL)),
        _define("BE_EDGE_PER_UNIT", f64(channel_slope(cfg) * level_lipschitz(cfg))),
        _define("BE_GRAVITY_X", f32(expect["gravity"][0])),
        _define("BE_GRAVITY_Y", f32(expect["gravity"][1])),
        f"static const int BE_FRAME_STEP[BE_FRAMES] = {_int_list(fsteps)};",
        f"static const pbf_vec2 BE_XY[BE_FRAMES][{n}] = {{",
        ",\n".join(_vec_list(p) for p in expect["positions"]),
        "};",
        f"static const uint8_t BE_WIRE[BE_FRAMES][{count * 3}] = {{",
        ",\n".join(_int_list(w) for w in expect["wire"]),
        "};", "", "#endif", "",
    ]
    return "\n".join(lines)
