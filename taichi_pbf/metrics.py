"""A run's figures: per-frame metrics, the summary of metrics.json, versions, and the summary
line the CLI prints. `SUMMARY_METRICS` names the summary's metrics; the sweep spec checks its
`metrics:` and `objective:` against them, so this module imports neither the solver nor Taichi
(a sweep spec is validated without them)."""

from __future__ import annotations

import math
import platform

import numpy as np

from . import __version__, look

SUMMARY_METRICS = ("compression_mean", "compression_max", "kinetic_energy_mean", "lit_mean",
                   "flicker", "mean_ma", "peak_ma", "mean_mw", "runtime_h", "steps_per_s",
                   "steps", "sim_time_s", "led_count") + look.SUMMARY  # look: docs/metrics.md
TEXT_METRICS = look.TEXT  # summary values that are words (the regime): filter, not rank


def frame_metrics(diag, led) -> dict:
    """One frame's row of metrics.json "frames" (besides frame and t)."""
    return {
        "compression_mean": round(diag.compression_mean, 6),
        "compression_max": round(diag.compression_max, 6),
        "density_mean": round(diag.density_mean, 6),
        "kinetic_energy": round(diag.kinetic_energy, 6),
        "on_wall": diag.on_wall,
        "lit": int(led.lit),
        "current_ma": round(float(led.current_ma), 3),
    }


def flicker_of(led_frames) -> float:
    """Mean fraction of LEDs that switch on or off from one frame to the next."""
    if len(led_frames) < 2:
        return 0.0
    on = np.array([fr.rgb.reshape(-1, 3).any(axis=1) for fr in led_frames])
    return float((on[1:] != on[:-1]).mean())


def summary(frames: list[dict], current_ma: np.ndarray, stage, sim, clock: dict,
            flicker: float) -> dict:
    """Run summary (keys: SUMMARY_METRICS and the power figures). The solver's figures leave
    out frame 0, the scene as placed (a start block may be far from rest density)."""
    if not frames:
        return {"steps": sim.steps}
    solved = frames[1:] or frames

    def col(key, rows=solved):
        return np.array([f[key] for f in rows], np.float64)

    power = {k: (v if not isinstance(v, float) or math.isfinite(v) else None)  # JSON has no inf
             for k, v in stage.power_summary(current_ma).items()}
    lit = col("lit", frames)
    return {
        "steps": sim.steps,
        "sim_time_s": sim.time,
        "steps_per_s": round(sim.steps / max(clock["simulate"], 1e-9), 1),
        "compression_mean": float(col("compression_mean").mean()),
        "compression_max": float(col("compression_max").max()),
        "kinetic_energy_mean": float(col("kinetic_energy").mean()),
        "lit_mean": float(lit.mean()),
        "led_count": int(stage.count),
        "flicker": flicker,
        **power,
    }


def versions() -> dict:
    import taichi

    return {"taichi_pbf": __version__, "taichi": ".".join(map(str, taichi.__version__)),
            "numpy": np.__version__, "python": platform.python_version()}


def summary_line(result) -> str:
    """The line `taichi-pbf run` prints for a finished RunResult."""
    s, wall = result.metrics["summary"], result.metrics["wall_time_s"]["total"]
    runtime = f", {s['runtime_h']:.1f} h on battery" if s.get("runtime_h") else ""
    return (f"{result.frames} frames ({s['sim_time_s']:.2f} s simulated, {s['steps']} steps) in "
            f"{wall:.1f} s; LEDs {s.get('mean_ma', 0):.0f} mA mean, "
            f"{s.get('peak_ma', 0):.0f} mA peak{runtime} -> {result.out_dir}")
