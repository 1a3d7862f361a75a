"""Colour maps and sRGB <-> linear-light conversion.

Colour maps are 256-entry uint8 lookup tables: indexing a table with a uint8 array is the fastest
way numpy has to colour a 512x512 image.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "WATER",
    "SPEED",
    "srgb_to_linear",
    "linear_to_srgb",
    "light_to_srgb8",
    "water_colors",
    "speed_colors",
]


def srgb_to_linear(x):
    """sRGB-encoded values in [0, 1] -> linear light in [0, 1] (IEC 61966-2-1)."""
    x = np.clip(np.asarray(x, dtype=np.float64), 0.0, 1.0)
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(x):
    """Linear light in [0, 1] -> sRGB-encoded values in [0, 1] (IEC 61966-2-1)."""
    x = np.clip(np.asarray(x, dtype=np.float64), 0.0, 1.0)
    return np.where(x <= 0.0031308, x * 12.92, 1.055 * x ** (1.0 / 2.4) - 0.055)


# An LED's PWM duty is proportional to emitted light, so a screen must sRGB-encode it to look as
# bright as the LED does to the eye; 256 entries cover every possible byte.
_LIGHT_TO_SRGB8 = np.round(linear_to_srgb(np.arange(256) / 255.0) * 255.0).astype(np.uint8)


def light_to_srgb8(values):
    """uint8 linear-light values (e.g. PWM duties) -> uint8 sRGB values for display."""
    return _LIGHT_TO_SRGB8[np.asarray(values, dtype=np.uint8)]


def _ramp(stops):
    """256-entry uint8 table interpolating (position, (r, g, b)) stops in linear light.

    Interpolating in linear light keeps the mid-tones from going muddy between saturated stops.
    """
    pos = np.array([p for p, _ in stops], dtype=np.float64)
    lin = srgb_to_linear(np.array([c for _, c in stops], dtype=np.float64) / 255.0)
    t = np.linspace(0.0, 1.0, 256)
    out = np.stack([np.interp(t, pos, lin[:, k]) for k in range(3)], axis=1)
    return np.round(linear_to_srgb(out) * 255.0).astype(np.uint8)


# t = 0 is the thin fluid at the free surface, t = 1 dense (deep or compressed) water.
WATER = _ramp(
    [
        (0.00, (170, 236, 255)),
        (0.30, (70, 180, 240)),
        (0.65, (24, 110, 205)),
        (1.00, (8, 40, 120)),
    ]
)

# t = 0 at rest, t = 1 fast: calm blue through cyan and yellow to white foam.
SPEED = _ramp(
    [
        (0.00, (20, 50, 160)),
        (0.30, (0, 160, 230)),
        (0.60, (120, 230, 170)),
        (0.85, (255, 225, 90)),
        (1.00, (255, 255, 245)),
    ]
)


def _lookup(table, t):
    idx = np.clip(np.asarray(t, dtype=np.float32) * 255.0 + 0.5, 0.0, 255.0).astype(np.uint8)
    return table[idx]


def water_colors(t):
    """Water colour for t in [0, 1] (0 = surface/light cyan, 1 = deep blue): uint8 (..., 3)."""
    return _lookup(WATER, t)


def speed_colors(t):
    """Speed colour for t in [0, 1] (0 = at rest, 1 = fastest shown): uint8 (..., 3)."""
    return _lookup(SPEED, t)
