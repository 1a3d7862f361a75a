"""Writing the firmware folder for a config and a board: its sources (sources.py), then the
measured figures (measure.py) and the reports (report.py)."""

from __future__ import annotations

from pathlib import Path

from ..config import Config
from ..outputs import make_folder
from .boards import BOARDS
from .boards import board as get_board
from .headers import check_supported
from .measure import measure_folder
from .report import write_reports
from .sources import GENERATED, SOURCES, source_dir, source_files, write_sources


def write_folder(cfg: Config, out: Path, *, board: str | None = None, measure: bool = True,
                 golden: dict | None = None, expect: dict | None = None) -> dict:
    """Write the firmware folder for `cfg` on `board` (default: firmware.board) into `out`;
    return the measured figures (empty without `measure` or without the tools)."""
    check_supported(cfg)
    b = get_board(board or cfg.firmware.board)
    if b.name != cfg.firmware.board:  # --board: the folder, its bench and its report are b's
        cfg = cfg.replace({"firmware.board": b.name})
    out = make_folder(out)
    write_sources(cfg, out, b, golden=golden, expect=expect)
    figures = measure_folder(cfg, out, b) if measure else {}
    write_reports(cfg, b, out, figures)
    return figures


__all__ = ["BOARDS", "SOURCES", "GENERATED", "source_dir", "source_files", "write_folder"]
