"""Off-screen renderer: arrays in, RGB images and animations out. Knows nothing of Taichi."""

from .compose import contact_sheet, side_by_side
from .field import field_shape, field_view
from .leds import layout_view, led_view
from .palette import (
    light_to_srgb8,
    linear_to_srgb,
    speed_colors,
    srgb_to_linear,
    water_colors,
)
from .writers import (
    AnimationWriter,
    BackgroundWriter,
    GifWriter,
    Mp4Writer,
    gif_delays_cs,
    write_gif,
    write_mp4,
    write_png,
)

__all__ = [
    "AnimationWriter",
    "BackgroundWriter",
    "GifWriter",
    "Mp4Writer",
    "contact_sheet",
    "field_shape",
    "field_view",
    "gif_delays_cs",
    "layout_view",
    "led_view",
    "light_to_srgb8",
    "linear_to_srgb",
    "side_by_side",
    "speed_colors",
    "srgb_to_linear",
    "water_colors",
    "write_gif",
    "write_mp4",
    "write_png",
]
