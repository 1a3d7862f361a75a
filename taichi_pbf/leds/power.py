"""LED current model, current limiting and battery runtime.

Linear WS2812B model (docs/leds.md): every LED present draws ``idle_ma`` (about 1 mA)
plus ``ma_per_channel`` (about 20 mA) times channel/255 for each of R, G and B, so full white
is about 61 mA.

Current limiting follows FastLED's ``calculate_max_brightness_for_power_mW`` (FastLED 3.10,
which keeps the LEDs' dark current out of the part a brightness scale can reduce) and WLED's
automatic brightness limiter (which likewise subtracts 1 mA standby per LED from the budget
before scaling): when a frame would draw more than ``max_ma``, every channel of every LED is
scaled by ``(max_ma - idle_total) / (requested - idle_total)``.  Differences from those
libraries: the scale is continuous rather than one of 256 brightness steps, each channel is
rounded down after scaling so the limited frame never exceeds the budget, and no
microcontroller current is added (pass it in ``idle_ma`` terms or lower ``max_ma``).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["current_ma", "limit_scale", "limit_current", "runtime_hours", "power_mw"]


def _present(rgb: np.ndarray, mask) -> np.ndarray:
    if mask is None:
        return np.ones(rgb.shape[:-1], dtype=bool)
    mask = np.asarray(mask, dtype=bool)
    if mask.shape != rgb.shape[:-1]:
        raise ValueError(f"mask shape {mask.shape} does not match LED shape {rgb.shape[:-1]}")
    return mask


def current_ma(rgb, mask=None, *, ma_per_channel: float = 20.0, idle_ma: float = 1.0) -> float:
    """Total current (mA) of the LEDs in ``rgb`` (..., 3), counting only those in ``mask``."""
    rgb = np.asarray(rgb)
    present = _present(rgb, mask)
    channel_sum = float(rgb[present].sum(dtype=np.float64))
    return float(idle_ma) * int(present.sum()) + float(ma_per_channel) * channel_sum / 255.0


def limit_scale(requested_ma: float, idle_total_ma: float, max_ma: float) -> float:
    """Scale for the controllable (non-idle) current so the total fits in ``max_ma``.

    1.0 when ``max_ma <= 0`` (no limit) or the request already fits; 0.0 when even the idle
    current exceeds the budget (FastLED answers brightness 0 there too).
    """
    if max_ma <= 0 or requested_ma <= max_ma:
        return 1.0
    controllable = requested_ma - idle_total_ma
    headroom = max_ma - idle_total_ma
    if controllable <= 0 or headroom <= 0:
        return 0.0
    return min(1.0, headroom / controllable)


def limit_current(rgb, max_ma: float, mask=None, *, ma_per_channel: float = 20.0,
                  idle_ma: float = 1.0):
    """Scale a uint8 frame down to the current budget.

    Returns ``(rgb_out uint8, current_ma, scale)``.  A frame within budget (or ``max_ma`` = 0)
    is returned unchanged with scale 1.0.
    """
    rgb = np.asarray(rgb)
    present = _present(rgb, mask)
    requested = current_ma(rgb, present, ma_per_channel=ma_per_channel, idle_ma=idle_ma)
    idle_total = float(idle_ma) * int(present.sum())
    scale = limit_scale(requested, idle_total, float(max_ma))
    if scale >= 1.0:
        return rgb, requested, 1.0
    # Round down (with a hair of slack against float rounding) so the budget holds exactly.
    scaled = np.floor(rgb.astype(np.float64) * (scale * (1.0 - 1e-12)))
    out = scaled.astype(np.uint8)
    return out, current_ma(out, present, ma_per_channel=ma_per_channel, idle_ma=idle_ma), scale


def runtime_hours(mean_ma: float, battery_mah: float) -> float:
    """Battery runtime in hours at a mean current; ``inf`` for zero current."""
    if battery_mah < 0:
        raise ValueError(f"battery_mah must be >= 0, got {battery_mah}")
    if mean_ma <= 0:
        return math.inf
    return float(battery_mah) / float(mean_ma)


def power_mw(current: float, voltage: float) -> float:
    """Power in mW for a current in mA at ``voltage`` volts."""
    return float(current) * float(voltage)
