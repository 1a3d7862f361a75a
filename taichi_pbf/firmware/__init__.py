"""`taichi-pbf firmware`: a complete C99 firmware folder for one config and one board.

The C (solver, LED stage, drivers, boards, tests) is kept under ``c/`` next to this file; a run
of the generator copies it and adds what is specific to the config and the board. The Python
side has one job per module:

- `boards`: the boards, declared once (memory map, clock tree, pins); no Taichi;
- `cost`: the frame-time model of a config on a board (`frame_ms`), from measured constants
  (``calibration.json``); no Taichi;
- `headers`: ``fluid_config.h`` and ``board.h``, every constant as the C reads it;
- `golden`: ``golden.h``, a Taichi run for the C golden test;
- `measure`: builds and QEMU runs (sizes, instructions under ``-icount``), the calibration;
- `report`: ``report.md`` and ``report.json``;
- `folder`: writing the folder;
- `cpi`: cycles per instruction from QEMU's execution log and the Cortex-M4 tables.

Names are imported on first use, so `boards` and `cost` work without Taichi.
"""

from __future__ import annotations

from ..lazy import lazy_getattr

_LAZY = {
    "BOARDS": "boards", "DEFAULT_BOARD": "boards", "Board": "boards",
    "frame_ms": "cost",
    "check_supported": "headers", "config_header": "headers", "f32": "headers", "f64": "headers",
    "wire_cells": "headers", "led_stage": "headers",
    "GOLDEN_STEPS": "golden", "gentle_start": "golden", "frame_steps": "golden",
    "golden_vectors": "golden", "golden_header": "golden", "level_lipschitz": "golden",
    "channel_slope": "golden",
    "SOURCES": "folder", "source_dir": "folder", "write_folder": "folder",
    "TABLE_N": "measure", "TABLE_ITERATIONS": "measure", "missing_tools": "measure",
    "parse_sizes": "measure", "parse_emulate": "measure", "bench_config": "measure",
    "measure_table": "measure", "measure_folder": "measure",
    "ms_range": "report", "report_text": "report", "CPI_RANGE": "report", "MCU_HZ": "report",
}

__all__ = sorted(_LAZY)

__getattr__ = lazy_getattr(__name__, _LAZY)
