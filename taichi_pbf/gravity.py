"""Gravity over time: where 'down' is for the fluid, sim units/s^2, y-up.

On the patch the MPU-6050 accelerometer sets gravity every frame; here a `GravitySource` gives it
for any simulation times, from the `gravity` section of a config:

    source = gravity_source(cfg)
    t = step_times(sim.steps, n, cfg.sim.dt)     # the times of the next n steps
    sim.step(n, gravity=source.at(t))            # (n, 2) float32

Sources (`gravity.source`):
  constant   `angle` + `magnitude`
  keyframes  (t, angle[, magnitude]) list, linear or smooth (smoothstep in time) interpolation of
             the angle itself (so -90 -> 90 turns through 0: gravity points right half-way; write
             -90 -> -270 to turn through the left), held before the first and after the last
  rotate     a full turn every `period` seconds (negative = clockwise), starting at `angle`
  shake      `magnitude` along `angle` plus `shake_amplitude` sin(2 pi shake_frequency t) along
             the perpendicular (the base direction turned 90 degrees counter-clockwise)
  trace      a CSV accelerometer recording (docs/gravity.md): gravity = -acceleration, 1 g ->
             `magnitude`, IMU axes mapped by `trace_x`/`trace_y`, resampled by linear
             interpolation, optionally low-passed (zero-phase) and looped
  recorded   the exact gravity of every step, as a live session applied it (`step,gx,gy` in sim
             units, float32 values written exactly): replays a recording bit for bit

Angles are degrees counter-clockwise from +x, naming the direction gravity points (-90 = down).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import ConfigError
from .inputs import MAX_TRACE_BYTES, read_text, torn_last_line, warn

STANDARD_G = 9.80665  # m/s^2 per g
TRACE_COLUMNS = ("t", "ax", "ay", "az")
AXES = {"X": 0, "Y": 1, "Z": 2}


def step_times(first_step: int, n: int, dt: float) -> np.ndarray:
    """Start times of steps first_step .. first_step + n - 1 (step k covers [k dt, (k+1) dt]; the
    solver applies that step's gravity in its prediction at k dt, as it does the pushes)."""
    return (first_step + np.arange(n, dtype=np.float64)) * float(dt)


def direction(angle_deg) -> np.ndarray:
    """Unit vectors (..., 2) pointing at `angle_deg` (counter-clockwise from +x)."""
    a = np.radians(np.asarray(angle_deg, np.float64))
    d = np.stack([np.cos(a), np.sin(a)], axis=-1)
    # cos(-90 deg) is 6e-17, not 0: snap it, so 'down' has no sideways part at all (the fluid
    # is chaotic enough to turn 6e-15 units/s^2 into a different splash within a second).
    d[np.abs(d) < 1e-12] = 0.0
    return d


def _times(t) -> np.ndarray:
    return np.asarray(t, np.float64).reshape(-1)


class GravitySource:
    """Gravity at simulation times: `at(t)` -> (len(t), 2) float32, sim units/s^2, y-up."""

    kind = "base"

    def at(self, t) -> np.ndarray:
        t = _times(t)
        return np.array(self._at(t), dtype=np.float32).reshape(len(t), 2)  # a fresh array

    def _at(self, t: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def steps(self, first_step: int, n: int, dt: float) -> np.ndarray:
        """Gravity for the next n steps of a simulation that has done `first_step` steps."""
        return self.at(step_times(first_step, n, dt))


class ConstantGravity(GravitySource):
    kind = "constant"

    def __init__(self, angle: float = -90.0, magnitude: float = 100.0):
        self.angle, self.magnitude = float(angle), float(magnitude)
        self._g = direction(self.angle) * self.magnitude

    def _at(self, t):
        return np.broadcast_to(self._g, (len(t), 2))

    def __repr__(self):
        return f"ConstantGravity(angle={self.angle:g}, magnitude={self.magnitude:g})"


class KeyframeGravity(GravitySource):
    """Piecewise interpolation of angle and magnitude between (t, angle, magnitude) keys."""

    kind = "keyframes"

    def __init__(self, times, angles, magnitudes, interpolation: str = "smooth"):
        self.times = np.asarray(times, np.float64).reshape(-1)
        self.angles = np.asarray(angles, np.float64).reshape(-1)
        self.magnitudes = np.asarray(magnitudes, np.float64).reshape(-1)
        if not (len(self.times) == len(self.angles) == len(self.magnitudes) >= 1):
            raise ConfigError("gravity.keyframes: need at least one keyframe")
        if np.any(np.diff(self.times) < 0):
            raise ConfigError(f"gravity.keyframes: times {self.times.tolist()} are not in "
                              "increasing order")
        if interpolation not in ("linear", "smooth"):
            raise ConfigError(f"gravity.interpolation: {interpolation!r} is not one of linear, "
                              "smooth")
        self.interpolation = interpolation

    def angle_magnitude(self, t) -> tuple[np.ndarray, np.ndarray]:
        """Interpolated (angle in degrees, magnitude) at times t."""
        t = _times(t)
        k = self.times
        if len(k) == 1:
            return np.full(len(t), self.angles[0]), np.full(len(t), self.magnitudes[0])
        # Segment i spans [k[i], k[i+1]]; equal times make a jump (the later key wins).
        i = np.clip(np.searchsorted(k, t, side="right") - 1, 0, len(k) - 2)
        span = k[i + 1] - k[i]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = np.where(span > 0, (t - k[i]) / np.where(span > 0, span, 1.0), 1.0)
        u = np.clip(u, 0.0, 1.0)
        if self.interpolation == "smooth":
            u = u * u * (3.0 - 2.0 * u)
        angle = self.angles[i] + (self.angles[i + 1] - self.angles[i]) * u
        mag = self.magnitudes[i] + (self.magnitudes[i + 1] - self.magnitudes[i]) * u
        return angle, mag

    def _at(self, t):
        angle, mag = self.angle_magnitude(t)
        return direction(angle) * mag[:, None]

    def __repr__(self):
        keys = ", ".join(f"({t:g}, {a:g}, {m:g})" for t, a, m in
                         zip(self.times, self.angles, self.magnitudes, strict=True))
        return f"KeyframeGravity([{keys}], {self.interpolation})"


class RotateGravity(GravitySource):
    """A full turn every `period` seconds (negative = clockwise), starting at `angle`."""

    kind = "rotate"

    def __init__(self, angle: float = -90.0, magnitude: float = 100.0, period: float = 4.0):
        if period == 0:
            raise ConfigError("gravity.period: 0 is not allowed for source rotate")
        self.angle, self.magnitude, self.period = float(angle), float(magnitude), float(period)

    def _at(self, t):
        return direction(self.angle + 360.0 * t / self.period) * self.magnitude

    def __repr__(self):
        return (f"RotateGravity(angle={self.angle:g}, magnitude={self.magnitude:g}, "
                f"period={self.period:g})")


class ShakeGravity(GravitySource):
    """A walking wearer: `magnitude` along `angle` plus a lateral sinusoid of `amplitude` at
    `frequency`, perpendicular to the base direction (turned 90 degrees counter-clockwise)."""

    kind = "shake"

    def __init__(self, angle: float = -90.0, magnitude: float = 100.0, amplitude: float = 30.0,
                 frequency: float = 2.0):
        self.angle, self.magnitude = float(angle), float(magnitude)
        self.amplitude, self.frequency = float(amplitude), float(frequency)
        self._base = direction(self.angle) * self.magnitude
        self._lateral = direction(self.angle + 90.0)

    def _at(self, t):
        s = self.amplitude * np.sin(2.0 * math.pi * self.frequency * t)
        return self._base + s[:, None] * self._lateral

    def __repr__(self):
        return (f"ShakeGravity(angle={self.angle:g}, magnitude={self.magnitude:g}, "
                f"amplitude={self.amplitude:g}, frequency={self.frequency:g})")


# --- traces ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Trace:
    """A parsed accelerometer recording: times (s, increasing) and (N, 3) accelerations in the
    file's units, IMU axes X, Y, Z."""

    path: str
    t: np.ndarray
    acc: np.ndarray

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])


def read_trace(path: str | Path, shown: str | None = None) -> Trace:
    """Parse a trace CSV (header `t,ax,ay,az`, `#` comments, blank lines allowed; extra columns
    such as gyro readings are ignored). Errors are one-line ConfigErrors `file:line: ...`. A
    last line without a line end that is no complete row (the file is still being written, or
    was cut off) is ignored with a one-line warning naming the file and line; a complete one is
    kept (a hand-written file may lack its last line end). A bad line anywhere else is an
    error."""
    path = Path(path)
    name = shown or str(path)
    text = read_text(path, "trace file", max_bytes=MAX_TRACE_BYTES, allow_empty=True,
                     shown=name)
    header: list[str] | None = None
    header_line = 0
    cols: list[int] = []
    rows: list[tuple[float, float, float, float]] = []
    last_t = -math.inf
    lines = text.splitlines()
    torn = torn_last_line(text)
    for lineno, raw in enumerate(lines, start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        fields = [f.strip() for f in line.split(",")]
        if header is None:
            header, header_line = [f.lower() for f in fields], lineno
            if _all_numbers(fields):
                raise ConfigError(f"{name}:{lineno}: expected the header line "
                                  f"{','.join(TRACE_COLUMNS)} before the data, got {_clip(line)}")
            missing = [c for c in TRACE_COLUMNS if c not in header]
            if missing:
                raise ConfigError(f"{name}:{lineno}: header {_clip(line)} lacks column"
                                  f"{'s' if len(missing) > 1 else ''} {', '.join(missing)} "
                                  f"(expected {','.join(TRACE_COLUMNS)})")
            dup = sorted({c for c in header if c in TRACE_COLUMNS and header.count(c) > 1})
            if dup:
                raise ConfigError(f"{name}:{lineno}: header names column {dup[0]} twice")
            cols = [header.index(c) for c in TRACE_COLUMNS]
            continue
        try:
            values = _trace_row(name, lineno, fields, header, cols, last_t)
        except ConfigError as err:
            if not (torn and lineno == len(lines)):
                raise
            warn(f"{name}:{lineno}: ignored the torn last line {_clip(line)} (no line end: the "
                 f"file is still being written, or was cut off; {_why(err, name, lineno)})")
            break
        last_t = values[0]
        rows.append(values)
    if header is None:
        raise ConfigError(f"{name}: empty trace: expected a header line {','.join(TRACE_COLUMNS)} "
                          "and data rows")
    if not rows:
        raise ConfigError(f"{name}: no data rows after the header (line {header_line})")
    data = np.asarray(rows, np.float64)
    return Trace(name, data[:, 0].copy(), data[:, 1:].copy())


def _trace_row(name: str, lineno: int, fields: list[str], header: list[str], cols: list[int],
               last_t: float) -> tuple[float, float, float, float]:
    """(t, ax, ay, az) of one data line, or a one-line ConfigError `file:line: ...`."""
    if len(fields) != len(header):
        raise ConfigError(f"{name}:{lineno}: expected {len(header)} columns "
                          f"({','.join(header)}), got {len(fields)}")
    values = []
    for c, col in zip(TRACE_COLUMNS, cols, strict=True):
        text_value = fields[col]
        try:
            v = float(text_value)
        except ValueError:
            raise ConfigError(f"{name}:{lineno}: column {col + 1} ({c}): "
                              f"{_clip(text_value)} is not a number") from None
        if not math.isfinite(v):
            raise ConfigError(f"{name}:{lineno}: column {col + 1} ({c}): "
                              f"{_clip(text_value)} is not a finite number")
        values.append(v)
    if values[0] <= last_t:
        raise ConfigError(f"{name}:{lineno}: column {cols[0] + 1} (t): {fields[cols[0]]} is "
                          f"not after the previous row's {last_t:g} (t must increase)")
    return tuple(values)


def _why(err: ConfigError, name: str, lineno: int) -> str:
    """An error's text without its `file:line: ` (a warning names them once)."""
    return str(err).removeprefix(f"{name}:{lineno}: ")


def _all_numbers(fields) -> bool:
    try:
        [float(f) for f in fields]
    except ValueError:
        return False
    return True


def _clip(text: str, n: int = 40) -> str:
    return repr(text if len(text) <= n else text[:n - 3] + "...")


def axis_matrix(trace_x: str, trace_y: str) -> np.ndarray:
    """(2, 3) matrix taking IMU (X, Y, Z) to sim (x, y): row r has the sign at the named axis."""
    m = np.zeros((2, 3))
    for r, (key, spec) in enumerate((("trace_x", trace_x), ("trace_y", trace_y))):
        if len(spec) != 2 or spec[0] not in "+-" or spec[1] not in AXES:
            raise ConfigError(f"gravity.{key}: {spec!r} is not one of +X, -X, +Y, -Y, +Z, -Z")
        m[r, AXES[spec[1]]] = 1.0 if spec[0] == "+" else -1.0
    if trace_x[1] == trace_y[1]:
        raise ConfigError(f"gravity.trace_y: {trace_y} is the IMU axis of gravity.trace_x "
                          f"({trace_x}); sim x and y need two different axes")
    return m


def units_per_g(units: str, lsb_per_g: float = 16384.0) -> float:
    """How many of the trace's units make one g."""
    if units == "g":
        return 1.0
    if units == "m/s2":
        return STANDARD_G
    if units == "raw":
        return float(lsb_per_g)
    raise ConfigError(f"gravity.trace_units: {units!r} is not one of g, m/s2, raw")


def lowpass(t: np.ndarray, x: np.ndarray, cutoff: float) -> np.ndarray:
    """Zero-phase low-pass of samples x (N, ...) at times t: a first-order filter run forward
    then backward, with per-sample coefficients (uneven sampling is fine). The pair's gain is
    1/(1 + (f/fc')^2) with fc' = cutoff / sqrt(sqrt(2) - 1), so the amplitude is 1/sqrt(2) (-3 dB)
    at `cutoff`, like a single first-order filter's, and falls 40 dB per decade beyond; there is
    no delay. Each pass starts from the edge value, so the ends are not pulled towards zero."""
    x = np.asarray(x, np.float64)
    if cutoff <= 0 or len(x) < 2:
        return x.copy()
    dts = np.diff(np.asarray(t, np.float64))
    fc = cutoff / math.sqrt(math.sqrt(2.0) - 1.0)
    alpha = (1.0 - np.exp(-2.0 * math.pi * fc * dts)).tolist()
    flat = x.reshape(len(x), -1)
    out = np.empty_like(flat)
    for c in range(flat.shape[1]):  # plain floats: ~10x faster than numpy rows in this loop
        y = flat[:, c].tolist()
        for i in range(1, len(y)):
            y[i] = y[i - 1] + alpha[i - 1] * (y[i] - y[i - 1])
        for i in range(len(y) - 2, -1, -1):
            y[i] = y[i + 1] + alpha[i] * (y[i] - y[i + 1])
        out[:, c] = y
    return out.reshape(x.shape)


class TraceGravity(GravitySource):
    """Gravity from an accelerometer trace: g_sim = -magnitude * M (acc / units_per_g), where M
    picks the IMU axes of sim x and y; low-passed on the trace's own samples, then linearly
    interpolated at the requested times. Sim time 0 is the trace's first sample. Looping, the
    trace repeats with a period one sample interval (the median) longer than its duration: the
    seam goes from the last sample back to the first over that interval."""

    kind = "trace"

    def __init__(self, trace: Trace, *, magnitude: float = 100.0, units: str = "g",
                 lsb_per_g: float = 16384.0, trace_x: str = "+X", trace_y: str = "+Z",
                 cutoff: float = 0.0, loop: bool = True):
        self.trace = trace
        self.magnitude, self.units, self.cutoff, self.loop = magnitude, units, cutoff, loop
        self.mapping = axis_matrix(trace_x, trace_y)
        scale = -float(magnitude) / units_per_g(units, lsb_per_g)
        g = (trace.acc @ self.mapping.T) * scale  # (N, 2), sim units
        t = trace.t - trace.t[0]
        self.step = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
        self.period = float(t[-1]) + self.step  # the loop runs from the last back to the first
        self.samples = lowpass(t, g, cutoff)
        self.sample_times = t
        if loop:  # one more sample: the wrap interpolates from the last to the first
            self._t = np.append(t, self.period)
            self._g = np.vstack([self.samples, self.samples[:1]])
        else:
            self._t, self._g = t, self.samples

    @property
    def duration(self) -> float:
        """Seconds of recording (the loop period is one sample interval longer)."""
        return float(self.sample_times[-1])

    def _at(self, t):
        if self.loop:
            t = np.mod(t, self.period)
        return np.stack([np.interp(t, self._t, self._g[:, 0]),
                         np.interp(t, self._t, self._g[:, 1])], axis=1)

    def __repr__(self):
        return (f"TraceGravity({self.trace.path!r}, {len(self.sample_times)} samples over "
                f"{self.duration:g} s, units={self.units}, lowpass={self.cutoff:g} Hz, "
                f"loop={self.loop})")


class CausalTraceGravity(GravitySource):
    """A trace as the firmware sees it (`gravity.trace_filter: causal`): the patch reads its IMU
    once a frame, at t = f / fps, and filters the reading causally, y_f = y_(f-1) + alpha
    (x_f - y_(f-1)) with alpha = 1 - exp(-1 / (fps tau)) (the first reading starts the filter),
    in float32 as the C does; the steps that lead to frame f (taichi-pbf's frame rule: frame f
    follows step round(f / fps / dt)) all use y_f. `trace` is the unfiltered trace source."""

    kind = "trace"

    def __init__(self, trace: GravitySource, fps: float, dt: float, tau: float):
        self.trace, self.fps, self.dt, self.tau = trace, float(fps), float(dt), float(tau)
        self.alpha = causal_alpha(fps, tau)
        self._y = np.zeros((0, 2), np.float32)  # y_f, computed as far as asked

    def filtered(self, frames: int) -> np.ndarray:
        """(frames, 2) float32: y_0 .. y_(frames-1)."""
        if frames > len(self._y):
            n0 = len(self._y)
            n1 = max(frames, 2 * n0, 64)
            x = self.trace.at(np.arange(n0, n1, dtype=np.float64) / self.fps)
            y = np.empty((n1, 2), np.float32)
            y[:n0] = self._y
            a = np.float32(self.alpha)
            prev = x[0] if n0 == 0 else self._y[-1]
            for k in range(n0, n1):
                prev = x[0] if k == 0 else prev + a * (x[k - n0] - prev)
                y[k] = prev
            self._y = y
        return self._y[:frames]

    def frame_of_step(self, k: np.ndarray) -> np.ndarray:
        """The frame whose steps include step k: the first f with round(f / fps / dt) > k."""
        k = np.asarray(k, np.int64)

        def steps_before(f):
            return np.rint(f / self.fps / self.dt)  # numpy rounds half to even, like round()

        f = np.maximum(np.floor(k * self.dt * self.fps).astype(np.int64), 0)
        while np.any(up := steps_before(f) <= k):
            f = f + up
        while np.any(down := (f > 0) & (steps_before(f - 1) > k)):
            f = f - down
        return f

    def _at(self, t):
        k = np.rint(np.asarray(t, np.float64) / self.dt).astype(np.int64)
        f = self.frame_of_step(k)
        return self.filtered(int(f.max()) + 1 if len(f) else 1)[f]

    def __repr__(self):
        return f"CausalTraceGravity({self.trace!r}, tau={self.tau:g} s, {self.fps:g} fps)"


def causal_alpha(fps: float, tau: float) -> float:
    """The gain of the firmware's once-a-frame first-order low-pass (1: no filtering)."""
    return 1.0 if tau <= 0 else 1.0 - math.exp(-1.0 / (float(fps) * float(tau)))


# --- recorded per-step gravity ------------------------------------------------------------------

RECORDED_COLUMNS = ("step", "gx", "gy")


def write_recorded(path: str | Path, gravity: np.ndarray) -> None:
    """Write the (n, 2) gravity of steps 0 .. n-1 as `step,gx,gy` (atomically). Each value is
    the float32 the solver used, written as the shortest decimal of its exact float64 widening,
    so reading it back gives the same float32 bits (a trace in g would not: its conversion to
    sim units rounds)."""
    from .atomic import write_text

    g = np.asarray(gravity, np.float32).reshape(-1, 2)
    rows = [f"{k},{float(gx)!r},{float(gy)!r}" for k, (gx, gy) in enumerate(g.tolist())]
    write_text(path, "# gravity of every step, sim units/s^2, y-up (taichi-pbf live)\n"
               + ",".join(RECORDED_COLUMNS) + "\n" + "".join(r + "\n" for r in rows))


def read_recorded(path: str | Path, shown: str | None = None) -> np.ndarray:
    """(n, 2) float32 gravity of steps 0 .. n-1 from a `step,gx,gy` file. One-line
    ConfigErrors `file:line: ...` for anything else."""
    path = Path(path)
    name = shown or str(path)
    if not path.is_file():
        raise ConfigError(f"{name}: no such recorded gravity file")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as err:
        raise ConfigError(f"{name}: not a UTF-8 text file (byte {err.start})") from None
    lines = text.splitlines()
    torn = torn_last_line(text)
    header_seen = False
    values: list[tuple[float, float]] = []
    for lineno, raw in enumerate(lines, start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        if header_seen and torn and lineno == len(lines):
            # The recorder ends every row with a line end: a last line without one is a row
            # caught mid-write (or cut off), whose digits may be cut too ("-86.60" of
            # "-86.6025390625") even where it parses. It is no step of the take.
            warn(f"{name}:{lineno}: ignored the torn last line {_clip(line)} (no line end: the "
                 "file is still being written, or was cut off)")
            break
        fields = [f.strip() for f in line.split(",")]
        if not header_seen:
            if [f.lower() for f in fields] != list(RECORDED_COLUMNS):
                raise ConfigError(f"{name}:{lineno}: expected the header "
                                  f"{','.join(RECORDED_COLUMNS)}, got {_clip(line)}")
            header_seen = True
            continue
        if len(fields) != 3:
            raise ConfigError(f"{name}:{lineno}: expected 3 columns (step,gx,gy), "
                              f"got {len(fields)}")
        if fields[0] != str(len(values)):
            raise ConfigError(f"{name}:{lineno}: column 1 (step): {_clip(fields[0])} is not "
                              f"{len(values)} (steps are numbered 0, 1, 2, ... without gaps)")
        try:
            gx, gy = float(fields[1]), float(fields[2])
        except ValueError:
            raise ConfigError(f"{name}:{lineno}: {_clip(line)}: gx and gy must be numbers") \
                from None
        if not (math.isfinite(gx) and math.isfinite(gy)):
            raise ConfigError(f"{name}:{lineno}: {_clip(line)}: gx and gy must be finite")
        values.append((gx, gy))
    if not values:
        raise ConfigError(f"{name}: no steps: expected a header {','.join(RECORDED_COLUMNS)} "
                          "and one row per step")
    return np.asarray(values, np.float64).astype(np.float32)


class RecordedGravity(GravitySource):
    """Step k's gravity is row k of the recording (its start time k dt picks the row); after the
    last row the last value holds."""

    kind = "recorded"

    def __init__(self, gravity: np.ndarray, dt: float, path: str = ""):
        self.gravity = np.asarray(gravity, np.float32).reshape(-1, 2)
        self.dt, self.path = float(dt), path

    def _at(self, t):
        k = np.clip(np.rint(t / self.dt), 0, len(self.gravity) - 1).astype(np.int64)
        return self.gravity[k]

    def __repr__(self):
        return f"RecordedGravity({self.path!r}, {len(self.gravity)} steps of {self.dt:g} s)"


def gravity_source(cfg) -> GravitySource:
    """The GravitySource of a `taichi_pbf.config.Config` (its `gravity` section)."""
    g = cfg.gravity
    if g.source == "constant":
        return ConstantGravity(g.angle, g.magnitude)
    if g.source == "keyframes":
        if not g.keyframes:
            raise ConfigError("gravity.keyframes: source is keyframes but no keyframes are given")
        mags = [g.magnitude if k.magnitude is None else k.magnitude for k in g.keyframes]
        return KeyframeGravity([k.t for k in g.keyframes], [k.angle for k in g.keyframes], mags,
                               g.interpolation)
    if g.source == "rotate":
        return RotateGravity(g.angle, g.magnitude, g.period)
    if g.source == "shake":
        return ShakeGravity(g.angle, g.magnitude, g.shake_amplitude, g.shake_frequency)
    if g.source == "trace":
        if not g.trace:
            raise ConfigError("gravity.trace: source is trace but no trace file is given")
        trace = read_trace(cfg.resolve_path(g.trace))
        causal = g.trace_filter == "causal"
        source = TraceGravity(trace, magnitude=g.magnitude, units=g.trace_units,
                              lsb_per_g=g.trace_lsb_per_g, trace_x=g.trace_x, trace_y=g.trace_y,
                              cutoff=0.0 if causal else g.trace_lowpass, loop=g.trace_loop)
        if causal:
            return CausalTraceGravity(source, cfg.render.fps, cfg.sim.dt, g.imu_tau)
        return source
    if g.source == "recorded":
        if not g.recorded:
            raise ConfigError("gravity.recorded: source is recorded but no gravity file is given")
        return RecordedGravity(read_recorded(cfg.resolve_path(g.recorded)), cfg.sim.dt,
                               g.recorded)
    raise ConfigError(f"gravity.source: {g.source!r} is not one of constant, keyframes, rotate, "
                      "shake, trace, recorded")


def batch_at(sources, t) -> np.ndarray:
    """(len(t), B, 2) gravity for a batch of simulations (one source each), for
    `Simulation.step(n, gravity=...)` with B configs."""
    return np.stack([s.at(t) for s in sources], axis=1)
