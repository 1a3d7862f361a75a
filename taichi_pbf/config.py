"""Every parameter of a run, declared once, and the `Config` built from YAML + `--set` overrides.

The defaults are the reference firmware's (macmv/fluid-sim, docs/physics.md) on an 8 x 8 serpentine
matrix, so `Config()` is the wearable patch.
"""

from __future__ import annotations

import math
from pathlib import Path

import yaml

from . import resources
from .errors import ConfigError
from .firmware.boards import BOARD_NAMES, DEFAULT_BOARD
from .inputs import yaml_loader
from .leds.layout import MAJORS, ROTATIONS, STARTS
from .leds.pipeline import MODES, PALETTES, SHAPES, SPLATS
from .params import (
    INT_LIMIT,
    Node,
    Param,
    Section,
    check_keys,
    json_schema_of,
    markdown_rows,
    resolve,
    validate_section,
)
from .runtime import ARCHS

# Every number has a range on both sides (tests/test_config_fuzz.py checks each one). The ranges
# are wide, physical ones: what a tank, a time or an acceleration in simulation units can
# sensibly be, and small enough that the solver's float32 arithmetic and the derived
# quantities (h^8 in poly6's coefficient, x + amplitude, t * frequency) stay finite. Validation
# compares against them before any arithmetic: after ti.init an overflowing float operation
# gives nan instead of inf, so a too-large value must be refused, never computed with.
# Beyond them, what Taichi or the machine cannot hold is refused by resources.check_config.
BOX_MAX = 1e5  # units: a tank, a position, an obstacle's reach
TIME_MAX = 1e9  # s: keyframe and push times, periods, time constants (about 30 years)
ANGLE_MAX = 36000.0  # deg: a hundred turns either way (keyframe angles are not wrapped)
ACCELERATION_MAX = 1e6  # units/s^2: gravity, shakes and pushes (the patch's 1 g: 100)
FREQUENCY_MAX = 1000.0  # Hz: oscillations and filters (the frame rate is 60)
SPEED_MAX = 1e6  # units/s

# Blocks and fills place particles on a lattice; both may jitter them the same way.
JITTER = Param("jitter", "float", 0.0, "Uniform random offset, as a fraction of the spacing "
               "(seeded)", "", lo=0.0, hi=0.49)

BLOCK = Section("block", "A rectangular block of particles on a square lattice.", (
    Param("origin", "vec2", [1.0, 1.0], "Lower-left particle position", "units", lo=0.0,
          hi=BOX_MAX),
    Param("count", "ivec2", [16, 8], "Particles along x and y", "", lo=1, hi=100_000),
    Param("spacing", "float", 0.25, "Lattice spacing", "units", lo=1e-6, hi=BOX_MAX),
    JITTER,
))

FILL = Section("fill", "N particles placed row by row from the region's lower-left corner at the "
               "rest-density spacing sqrt(mass / rest_density).", (
    Param("lower", "vec2", [0.0, 0.0], "Lower-left corner of the region", "units", lo=0.0,
          hi=BOX_MAX),
    Param("upper", "vec2", [8.0, 8.0], "Upper-right corner of the region", "units", lo=0.0,
          hi=BOX_MAX),
    Param("n", "int", 128, "Number of particles", "", lo=1, hi=10**9),
    JITTER,
))

OBSTACLE = Section("obstacle", "An axis-aligned solid box inside the tank, optionally oscillating "
                   "as centre + amplitude * sin(2 pi frequency t).", (
    Param("lower", "vec2", [3.0, 0.0], "Lower-left corner at t = 0", "units", lo=-BOX_MAX,
          hi=BOX_MAX),
    Param("upper", "vec2", [5.0, 2.0], "Upper-right corner at t = 0", "units", lo=-BOX_MAX,
          hi=BOX_MAX),
    Param("amplitude", "vec2", [0.0, 0.0], "Oscillation amplitude along x and y", "units",
          lo=-BOX_MAX, hi=BOX_MAX),
    Param("frequency", "float", 0.0, "Oscillation frequency (0 = fixed)", "Hz", lo=0.0,
          hi=FREQUENCY_MAX),
))

KEYFRAME = Section("keyframe", "Gravity direction (and optionally magnitude) at a time.", (
    Param("t", "float", 0.0, "Time of the keyframe", "s", lo=0.0, hi=TIME_MAX),
    Param("angle", "float", -90.0, "Direction gravity points, counter-clockwise from +x", "deg",
          lo=-ANGLE_MAX, hi=ANGLE_MAX),
    Param("magnitude", "float", None, "Magnitude; null = gravity.magnitude", "units/s^2",
          lo=0.0, hi=ACCELERATION_MAX, nullable=True),
))

PUSH = Section("push", "A radial push like the post's mouse: particles within radius of centre "
               "are accelerated outward (negative strength pulls) while t0 <= t < t1.", (
    Param("t0", "float", 0.0, "Start time", "s", lo=0.0, hi=TIME_MAX),
    Param("t1", "float", 0.5, "End time", "s", lo=0.0, hi=TIME_MAX),
    Param("center", "vec2", [4.0, 2.0], "Centre of the push", "units", lo=-BOX_MAX, hi=BOX_MAX),
    Param("radius", "float", 1.5, "Radius of influence", "units", lo=1e-6, hi=BOX_MAX),
    Param("strength", "float", 400.0, "Acceleration at the centre, falling linearly to 0 at the "
          "radius", "units/s^2", lo=-ACCELERATION_MAX, hi=ACCELERATION_MAX),
))

SIM = Section("sim", "Solver: Position Based Fluids (Macklin & Mueller 2013) in a box.", (
    Param("arch", "choice", "cpu", "Taichi backend; never auto-detected", choices=ARCHS),
    Param("box", "vec2", [8.0, 8.0], "Tank width and height; the tank spans [0, w] x [0, h]",
          "units", lo=1e-3, hi=BOX_MAX),
    Param("h", "float", 1.0, "Kernel radius (also the binning cell size)", "units", lo=1e-4,
          hi=1000.0),
    Param("mass", "float", 0.25, "Particle mass", "", lo=1e-9, hi=1e12),
    Param("rest_density", "float", 1.0, "Rest density rho0", "mass/units^2", lo=1e-9, hi=1e12),
    Param("dt", "float", 0.01, "Time step", "s", lo=1e-6, hi=1.0),
    Param("iterations", "int", 2, "Jacobi constraint iterations per step", "", lo=1, hi=100),
    Param("clamp", "float", -0.005, "Lower clamp of the density constraint C = rho/rho0 - 1 "
          "(negative C would pull particles together)", "", lo=-1.0, hi=0.0),
    Param("eps", "float", 1e-6, "Relaxation added to the lambda denominator", "", lo=0.0,
          hi=1e6),
    Param("tensile_k", "float", 0.01, "Tensile (artificial pressure) strength k; 0 = off", "",
          lo=0.0, hi=10.0),
    Param("tensile_n", "int", 4, "Tensile exponent n", "", lo=1, hi=8),
    Param("tensile_dq", "float", 0.3, "Tensile reference distance, as a fraction of h", "",
          lo=0.0, hi=0.99),
    Param("restitution", "float", 0.4, "Wall restitution: normal speed kept after a wall hit",
          "", lo=0.0, hi=1.0),
    Param("xsph", "float", 0.0, "XSPH viscosity c (about 0.01); 0 = off", "", lo=0.0, hi=1.0),
    Param("vorticity", "float", 0.0, "Vorticity confinement strength epsilon; 0 = off",
          "units^2/s^2", lo=0.0, hi=1000.0),
    Param("wall_density", "bool", False, "Walls lend density, as fluid at rest density beyond "
          "them (false: the reference firmware's plain clamp, where particles pile onto the "
          "wall line)"),
    Param("max_speed", "float", 0.0, "Velocity clamp (0 = none); a stability guard for "
          "aggressive motion", "units/s", lo=0.0,
          hi=SPEED_MAX),
    Param("reynolds", "float", 200.0, "Reynolds number of the viscous decay: velocities are "
          "scaled by clamp(1 - dt / reynolds, 0, 1) each step (the reference: 200; 0 = off)",
          "", lo=0.0, hi=1e9),
    Param("skin", "float", 0.2, "Neighbour-list skin, as a fraction of h: the list holds "
          "pairs within h (1 + skin) and is rebuilt once a particle has moved skin h / 2, so "
          "every pass sees exactly the pairs within h (0 = rebuild before every pass). Speed "
          "only, not physics", "", lo=0.0, hi=2.0),
    Param("skin_adapt", "bool", True, "Halve the list skin while the narrower list rebuilds "
          "at most 1.25 times as often as the full skin did, or once in a hundred passes "
          "more: each simulation decides from its own rebuild counts, tries after a 256-step "
          "epoch at the full skin, widens again within steps when over, and tries less often "
          "after each failure; the cells keep the full skin. Speed only, not physics (with "
          "XSPH or vorticity, whose sums follow the list, the last bits of a run depend on it)"),
    Param("constants", "choice", "folded", "Values every simulation of a run shares (h, mass, "
          "the tensile terms) compiled into the kernels (folded: faster) or read from the "
          "parameter table (table: what live mode runs, so that a slider never recompiles; its "
          "takes record it, so that `taichi-pbf run` replays a take with the same kernels, "
          "hence the same bits; docs/reproducibility.md)", choices=("folded", "table")),
))

SCENE = Section("scene", "Initial particles and solid obstacles.", (
    Param("blocks", "records", [BLOCK.defaults()], "Blocks of particles", item=BLOCK),
    Param("fills", "records", [], "Regions filled with N particles at rest density", item=FILL),
    Param("obstacles", "records", [], "Solid boxes inside the tank", item=OBSTACLE),
    Param("seed", "int", 0, "Seed of the jitter random numbers", "", lo=0, hi=INT_LIMIT),
))

GRAVITY = Section("gravity", "Where 'down' is, over time (the IMU drives it on the patch; "
                  "docs/gravity.md).", (
    Param("source", "choice", "constant", "How gravity is given",
          choices=("constant", "keyframes", "rotate", "shake", "trace", "recorded")),
    Param("magnitude", "float", 100.0, "Gravity magnitude (also what 1 g of a trace maps to)",
          "units/s^2", lo=0.0, hi=ACCELERATION_MAX),
    Param("angle", "float", -90.0, "Direction gravity points, counter-clockwise from +x "
          "(-90 = down); start angle of 'rotate', base direction of 'shake'", "deg",
          lo=-ANGLE_MAX, hi=ANGLE_MAX),
    Param("keyframes", "records", [], "source=keyframes: (t, angle[, magnitude]) list; the angle "
          "itself is interpolated (-90 to 90 turns through 0, -90 to -270 through -180); held "
          "before the first and after the last", item=KEYFRAME),
    Param("interpolation", "choice", "smooth", "Between keyframes: linear or smooth (smoothstep "
          "in time)", choices=("linear", "smooth")),
    Param("period", "float", 4.0, "source=rotate: seconds per full turn (negative = clockwise)",
          "s", lo=-TIME_MAX, hi=TIME_MAX),
    Param("shake_amplitude", "float", 30.0, "source=shake: amplitude of the lateral acceleration "
          "(perpendicular to angle, turned 90 deg counter-clockwise)", "units/s^2", lo=0.0,
          hi=ACCELERATION_MAX),
    Param("shake_frequency", "float", 2.0, "source=shake: frequency of the lateral motion "
          "(walking: about 2)", "Hz", lo=0.0,
          hi=FREQUENCY_MAX),
    Param("trace", "path", "", "source=trace: CSV with header t,ax,ay,az (docs/gravity.md), "
          "relative to the config file; sim t = 0 is its first sample"),
    Param("trace_units", "choice", "g", "Units of the trace's accelerations",
          choices=("g", "m/s2", "raw")),
    Param("trace_lsb_per_g", "float", 16384.0, "trace_units=raw: counts per g (MPU-6050 +-2 g "
          "range: 16384)", "LSB/g", lo=1e-9, hi=1e9),
    Param("trace_x", "choice", "+X", "IMU axis (with sign) that is simulation +x (the post: +X)",
          choices=("+X", "-X", "+Y", "-Y", "+Z", "-Z")),
    Param("trace_y", "choice", "+Z", "IMU axis (with sign) that is simulation +y (the post: +Z "
          "up the strips); gravity = -acceleration", choices=("+X", "-X", "+Y", "-Y", "+Z", "-Z")),
    Param("trace_lowpass", "float", 0.0, "Zero-phase (forward-backward first-order) low-pass of "
          "the trace, -3 dB at this frequency (0 = off)", "Hz", lo=0.0, hi=FREQUENCY_MAX),
    Param("imu_tau", "float", 0.05, "Time constant of the causal first-order low-pass the "
          "firmware applies to the IMU once a frame (0 = off); trace_filter=causal replays it",
          "s", lo=0.0, hi=TIME_MAX),
    Param("trace_filter", "choice", "zero-phase", "zero-phase: trace_lowpass forward-backward; "
          "causal: the firmware's filter (sampled once a frame, imu_tau, held for the frame's "
          "steps)", choices=("zero-phase", "causal")),
    Param("trace_loop", "bool", True, "Repeat the trace when the run is longer than it (false: "
          "hold its last sample)"),
    Param("recorded", "path", "", "source=recorded: CSV step,gx,gy of the exact gravity of every "
          "step (sim units/s^2), as `taichi-pbf live --record` writes it; relative to the config "
          "file; held after its last step"),
))

INTERACTION = Section("interaction", "Scripted interaction during the run.", (
    Param("pushes", "records", [], "Radial pushes", item=PUSH),
))

LEDS = Section("leds", "The LED matrix: sampling, colour, power and wiring (docs/leds.md).", (
    Param("width", "int", 8, "LEDs per row", "", lo=1, hi=1024),
    Param("height", "int", 8, "LEDs per column", "", lo=1, hi=1024),
    Param("start", "choice", "top-left", "Corner of LED 0 (the data input)",
          choices=STARTS),
    Param("major", "choice", "rows", "Whether the wire runs along rows or columns",
          choices=MAJORS),
    Param("serpentine", "bool", True, "Every other line runs backwards (zig-zag wiring)"),
    Param("ledmap", "path", "", "WLED ledmap.json overriding the rule (-1 = no LED)"),
    Param("shape", "choice", "rect", "rect, or round (LEDs outside the inscribed ellipse absent)",
          choices=SHAPES),
    Param("rotate", "choice", 0, "Mounting rotation of the picture", "deg",
          choices=ROTATIONS),
    Param("flip_x", "bool", False, "Mirror the picture left-right before layout"),
    Param("flip_y", "bool", False, "Mirror the picture top-bottom before layout"),
    Param("margin", "float", 0.0, "Box border left outside the LED grid", "units", lo=0.0,
          hi=BOX_MAX),
    Param("mode", "choice", "density", "How particles light an LED",
          choices=MODES),
    Param("splat", "choice", "kernel", "mode=density: kernel density at the LED centre, or a "
          "bilinear 2x2 splat", choices=SPLATS),
    Param("on_level", "float", 0.5, "mode=hysteresis: on above this fraction of rest density", "",
          lo=0.0, hi=100.0),
    Param("off_level", "float", 0.2, "mode=hysteresis: off below this fraction of rest density",
          "", lo=0.0, hi=100.0),
    Param("count_full", "int", 2, "mode=count: particles in a cell for full level", "", lo=1,
          hi=10**6),
    Param("smoothing", "float", 0.0, "Temporal smoothing of levels (0 = none, 0.9 = slow)", "",
          lo=0.0, hi=0.99),
    Param("palette", "choice", "solid", "solid colour, colours by level, or by speed",
          choices=PALETTES),
    Param("color", "rgb", [0, 90, 255], "palette=solid: colour at full level"),
    Param("colors", "rgb_list", [[0, 0, 80], [0, 120, 255], [180, 240, 255]],
          "palette=level/speed: colours from low to high"),
    Param("speed_max", "float", 10.0, "palette=speed: speed of the last colour", "units/s",
          lo=1e-9, hi=SPEED_MAX),
    Param("gamma", "float", 2.6, "Gamma correction exponent (1 = off)", "", lo=0.1, hi=5.0),
    Param("brightness", "int", 255, "Global brightness", "", lo=0, hi=255),
    Param("color_order", "choice", "GRB", "Byte order on the wire (WS2812B: GRB)",
          choices=("RGB", "RBG", "GRB", "GBR", "BRG", "BGR")),
    Param("ma_per_channel", "float", 20.0, "Current of one colour channel at 255", "mA", lo=0.0,
          hi=1000.0),
    Param("idle_ma", "float", 1.0, "Current of one LED when dark", "mA", lo=0.0, hi=1000.0),
    Param("max_ma", "float", 0.0, "Current budget; frames above it are scaled down (0 = none)",
          "mA", lo=0.0, hi=1e9),
    Param("voltage", "float", 5.0, "Supply voltage (for the power figure)", "V", lo=0.0,
          hi=1000.0),
    Param("battery_mah", "float", 1000.0, "Battery capacity (3 AAA cells: about 1000)", "mAh",
          lo=0.0, hi=1e9),
))

RENDER = Section("render", "Previews: field view, LED view, side by side.", (
    Param("fps", "float", 60.0, "Frames per second of simulated time", "1/s", lo=0.1, hi=1000.0),
    Param("height", "int", 320, "Pixel height of the field view (the LED view matches it)", "px",
          lo=16, hi=4096),
    Param("threshold", "float", 0.5, "Free surface at this fraction of rest density", "",
          lo=0.01, hi=10.0),
    Param("dots", "bool", False, "Draw the particles as dots on the field view"),
    Param("color_by_speed", "bool", False, "Colour the fluid by speed instead of density"),
    Param("led_dot", "float", 0.7, "LED dot diameter as a fraction of the pitch", "", lo=0.1,
          hi=1.0),
    Param("led_glow", "float", 0.35, "Glow around lit LEDs (0 = none)", "", lo=0.0, hi=1.0),
    Param("led_as_light", "bool", True, "Show LED values as emitted light (false: raw values)"),
    Param("wiring", "bool", False, "Overlay wire indices and the serpentine path on leds.gif"),
    Param("stride", "int", 2, "Render every n-th frame into the GIFs (browsers play GIFs above "
          "50 fps slowly: 60 fps / 2 = 30 fps)", "", lo=1,
          hi=10**6),
    Param("gif", "bool", True, "Write field.gif, leds.gif and side_by_side.gif"),
    Param("mp4", "bool", False, "Also write side_by_side.mp4 (needs imageio-ffmpeg)"),
))

OUTPUT = Section("output", "What a run writes.", (
    Param("frames", "int", 240, "Frames to simulate (duration = frames / render.fps)", "", lo=1,
          hi=10**12),
    Param("dir", "path", "", "Run folder; empty = runs/<config file name>"),
    Param("particles", "bool", False, "Write particles.npz (positions per frame)"),
    Param("leds", "bool", True, "Write leds.npz, leds.h, ledmap.json, power.csv, layout.png"),
    Param("look", "bool", True, "Measure the look metrics every frame (squish, surface noise, "
          "splash, regime: docs/metrics.md); a sweep turns them off unless its metrics or "
          "objective name one"),
))

FIRMWARE = Section("firmware", "`taichi-pbf firmware`: the board and its wiring "
                   "(docs/firmware.md).", (
    Param("board", "choice", DEFAULT_BOARD, "Board to build for (--board overrides)",
          choices=BOARD_NAMES),
    Param("i2c_scl", "str", "", "MPU-6050 SCL pin (empty: the board's, PB6; or PB8)"),
    Param("i2c_sda", "str", "", "MPU-6050 SDA pin (empty: the board's, PB7; or PB9)"),
    Param("led_pin", "str", "", "WS2812 data pin, SPI1 MOSI (empty: the board's, PA7; or PB5)"),
    Param("imu_dlpf", "int", 3, "MPU-6050 digital low-pass setting (CONFIG register, 3 = 44 Hz)",
          "", lo=0, hi=6),
    Param("imu_timeout_us", "int", 1000, "Longest wait on one I2C flag before a fault", "us",
          lo=10, hi=100000),
    Param("imu_retry_max", "int", 64, "After IMU faults, retry after 1, 2, 4, ... frames, at "
          "most this many apart", "frames", lo=1, hi=100000),
))

SECTIONS: tuple[Section, ...] = (SIM, SCENE, GRAVITY, INTERACTION, LEDS, RENDER, OUTPUT,
                                 FIRMWARE)


class Config:
    """A validated run configuration: `cfg.sim.h`, `cfg.leds.width`, ... (read-only)."""

    def __init__(self, raw: dict | None = None, *, name: str = "run", base_dir: Path | None = None):
        raw = {} if raw is None else raw
        if not isinstance(raw, dict):
            raise ConfigError(f"config: expected a mapping of sections, got {type(raw).__name__}")
        check_keys(raw, [s.name for s in SECTIONS], "", what="section")
        self.name = name
        self.base_dir = Path(base_dir) if base_dir is not None else Path.cwd()
        for s in SECTIONS:
            setattr(self, s.name, validate_section(s, raw.get(s.name), s.name))
        _check_combinations(self)
        resources.check_config(self)  # what Taichi or this machine could never hold

    sim: Node
    scene: Node
    gravity: Node
    interaction: Node
    leds: Node
    render: Node
    output: Node
    firmware: Node

    def to_dict(self) -> dict:
        return {s.name: getattr(self, s.name).to_dict() for s in SECTIONS}

    def replace(self, overrides: dict[str, object]) -> Config:
        """A new config with `{"sim.h": 1.1, ...}` applied (the same rules as `--set`)."""
        raw = self.to_dict()
        for key, value in overrides.items():
            resolve(SECTIONS, key, raw).set(value)
        return Config(raw, name=self.name, base_dir=self.base_dir)

    def resolve_path(self, value: str) -> Path:
        p = Path(value)
        return p if p.is_absolute() else self.base_dir / p

    def __eq__(self, other):
        return isinstance(other, Config) and self.to_dict() == other.to_dict()


def parse_override(text: str) -> tuple[str, object]:
    """`sim.h=1.1` -> ("sim.h", 1.1); the value is read as YAML (so [1, 2], true, null work)."""
    if "=" not in text:
        raise ConfigError(f"--set {text}: expected key=value (e.g. sim.h=1.1)")
    key, _, value = text.partition("=")
    try:
        parsed = yaml_loader(value).get_single_data() if value.strip() else ""
    except yaml.YAMLError:
        parsed = value
    return key.strip(), parsed


def load_config(path: str | Path, overrides: list[str] | tuple = ()) -> Config:
    """Read a YAML config, apply `key=value` overrides, validate. Raises ConfigError."""
    path = Path(path)
    raw = read_yaml(path)
    for text in overrides:
        key, value = parse_override(text)
        resolve(SECTIONS, key, raw).set(value)
    return Config(raw, name=path.stem, base_dir=path.parent)


def read_yaml(path: Path) -> dict:
    from .inputs import read_yaml_file

    raw = read_yaml_file(path, "config file")
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: expected a mapping of sections at the top level")
    return raw


def _check_combinations(cfg: Config) -> None:
    """Rules between parameters that no single range can express."""
    w, h = cfg.sim.box
    spacing = math.sqrt(cfg.sim.mass / cfg.sim.rest_density)
    n = 0
    for i, b in enumerate(cfg.scene.blocks):
        path = f"scene.blocks[{i}]"
        nx, ny = b.count
        x1 = b.origin[0] + (nx - 1) * b.spacing
        y1 = b.origin[1] + (ny - 1) * b.spacing
        if b.origin[0] < 0 or b.origin[1] < 0 or x1 > w or y1 > h:
            raise ConfigError(f"block spans ({b.origin[0]:g}, {b.origin[1]:g})-({x1:g}, {y1:g}), "
                              f"outside the {w:g} x {h:g} box", path)
        n += nx * ny
    for i, f in enumerate(cfg.scene.fills):
        path = f"scene.fills[{i}]"
        (x0, y0), (x1, y1) = f.lower, f.upper
        if not (0 <= x0 < x1 <= w and 0 <= y0 < y1 <= h):
            raise ConfigError(f"region ({x0:g}, {y0:g})-({x1:g}, {y1:g}) is not a non-empty "
                              f"part of the {w:g} x {h:g} box", path)
        cols = int((x1 - x0) / spacing + 1e-6)
        rows = int((y1 - y0) / spacing + 1e-6)
        if cols * rows < f.n:
            raise ConfigError(f"{f.n} particles do not fit the region at rest density "
                              f"(spacing {spacing:.4g}: at most {cols * rows})", f"{path}.n")
        n += f.n
    if n == 0:
        raise ConfigError("no particles: give at least one of scene.blocks, scene.fills", "scene")
    capacity = w * h / spacing**2
    if n > capacity * 1.0001:
        raise ConfigError(f"{n} particles do not fit the {w:g} x {h:g} box at rest density "
                          f"(at most {int(capacity)})", "scene")
    for i, o in enumerate(cfg.scene.obstacles):
        if not (o.lower[0] < o.upper[0] and o.lower[1] < o.upper[1]):
            raise ConfigError(f"lower {o.lower} must be below-left of upper {o.upper}",
                              f"scene.obstacles[{i}]")
    for i, p in enumerate(cfg.interaction.pushes):
        if p.t1 < p.t0:
            raise ConfigError(f"{p.t1:g} is before t0 = {p.t0:g}", f"interaction.pushes[{i}].t1")
    g = cfg.gravity
    if g.source == "keyframes" and not g.keyframes:
        raise ConfigError("source is keyframes but no keyframes are given", "gravity.keyframes")
    times = [k.t for k in g.keyframes]
    if times != sorted(times):
        raise ConfigError(f"times {times} are not in increasing order", "gravity.keyframes")
    if g.source == "trace" and not g.trace:
        raise ConfigError("source is trace but no trace file is given", "gravity.trace")
    if g.source == "recorded" and not g.recorded:
        raise ConfigError("source is recorded but no gravity file is given", "gravity.recorded")
    if g.source == "rotate" and g.period == 0:
        raise ConfigError("0 is not allowed for source rotate (seconds per turn)",
                          "gravity.period")
    if cfg.leds.off_level > cfg.leds.on_level:
        raise ConfigError(f"{cfg.leds.off_level:g} is above leds.on_level = "
                          f"{cfg.leds.on_level:g}", "leds.off_level")
    from .firmware.boards import BOARDS, resolve_pins

    fw = cfg.firmware
    resolve_pins(BOARDS[fw.board], fw.i2c_scl, fw.i2c_sda, fw.led_pin)
    if 2 * cfg.leds.margin >= min(w, h):
        raise ConfigError(f"{cfg.leds.margin:g} leaves no box for the LED grid", "leds.margin")


def json_schema() -> dict:
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "taichi-pbf run configuration",
        "type": "object",
        "properties": {s.name: json_schema_of(s) for s in SECTIONS},
        "additionalProperties": False,
    }


def parameter_table() -> str:
    """The README's parameter reference, generated from the declarations."""
    lines = []
    for s in SECTIONS:
        lines += [f"### `{s.name}` — {s.doc}", "",
                  "| key | default | unit | allowed | description |",
                  "| --- | --- | --- | --- | --- |", *markdown_rows(s, s.name), ""]
    return "\n".join(lines).rstrip() + "\n"


README_BEGIN, README_END = "<!-- params:begin -->", "<!-- params:end -->"


def readme_with_table(text: str) -> str:
    """`text` with the parameter reference between the README markers replaced."""
    if README_BEGIN not in text or README_END not in text:
        raise ConfigError(f"README: markers {README_BEGIN} ... {README_END} not found")
    head, rest = text.split(README_BEGIN, 1)
    _, tail = rest.split(README_END, 1)
    return f"{head}{README_BEGIN}\n{parameter_table()}{README_END}{tail}"


def update_readme(path: Path) -> None:
    from .atomic import write_text

    write_text(path, readme_with_table(path.read_text()))
