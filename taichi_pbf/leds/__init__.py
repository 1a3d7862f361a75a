"""LED stage: particles -> levels -> colour -> gamma -> brightness -> current limit -> layout
-> colour order -> wire bytes, plus exports (npz, C header, ledmap.json, power CSV). Pure
numpy; no Taichi. Sending the frames to a real matrix is `taichi_pbf.netout`'s job.

Typical use::

    stage = LedStage(cfg.leds, box=(8, 8), h=1.0, mass=0.25, rest_density=1.0)
    frame = stage.frame(positions, velocities)   # LedFrame: rgb, wire, current_ma, lit, ...
"""

from .export import write_header, write_ledmap, write_leds_npz, write_power_csv
from .layout import apply_mask, orient, read_ledmap, round_mask, unorient, wire_index
from .pipeline import LedFrame, LedStage
from .power import current_ma, limit_current, runtime_hours

__all__ = [
    "LedFrame",
    "LedStage",
    "wire_index",
    "orient",
    "unorient",
    "round_mask",
    "apply_mask",
    "read_ledmap",
    "current_ma",
    "limit_current",
    "runtime_hours",
    "write_leds_npz",
    "write_header",
    "write_ledmap",
    "write_power_csv",
]
