"""Off-screen renderer: arrays in, RGB images and animations out. Knows nothing of Taichi."""

from .compose import contact_sheet, side_by_side
from .field import field_colors, field_shape, field_view
from .leds import layout_view, led_colors, led_view
from .palette import (
    light_to_srgb8,
    linear_to_srgb,
    speed_colors,
    srgb_to_linear,
    water_colors,
)
from .text import caption_colors
from .writers import (
    AnimationWriter,
    GifWriter,
    Mp4Writer,
    fixed_palette,
    gif_delays_cs,
    write_gif,
    write_mp4,
    write_png,
)

__all__ = [
    "AnimationWriter",
    "GifWriter",
    "Mp4Writer",
    "contact_sheet",
    "field_shape",
    "field_view",
    "field_colors",
    "fixed_palette",
    "gif_delays_cs",
    "layout_view",
    "led_view",
    "led_colors",
    "caption_colors",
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
