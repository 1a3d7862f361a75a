"""Writing the firmware folder for a config and a board."""

from __future__ import annotations

from pathlib import Path

from ..atomic import write_text
from ..config import Config
from ..errors import ConfigError
from .boards import BOARDS
from .boards import board as get_board
from .golden import board_expect_header, board_expect_vectors, golden_header, golden_vectors
from .headers import board_header, board_makefile, check_supported, config_header

# The C, under c/ in the package: the parts every folder gets (the boards' folders are added
# per board: the chosen one, and the emulator's, whose memory map the test images use).
PARTS = ("solver", "led", "drivers", "app", "test", "boards/common")
EMULATOR_BOARD = "qemu-f405"


def source_dir() -> Path:
    """The folder holding the C sources (inside the installed package)."""
    return Path(__file__).resolve().parent / "c"


def source_files(board_name: str) -> list[str]:
    """The C files a folder for `board_name` gets, relative to c/ (and to the folder)."""
    src = source_dir()
    parts = list(PARTS) + sorted({f"boards/{board_name}", f"boards/{EMULATOR_BOARD}"})
    names = ["Makefile"]
    for part in parts:
        names += sorted(str(p.relative_to(src)) for p in (src / part).iterdir() if p.is_file())
    return names


# What every folder holds (for the default board), for tests and docs.
SOURCES = tuple(source_files("blackpill-f401"))
GENERATED = ("fluid_config.h", "board.h", "board.mk", "golden.h", "board_expect.h")


def write_folder(cfg: Config, out: Path, *, board: str | None = None, measure: bool = True,
                 golden: dict | None = None, expect: dict | None = None) -> dict:
    """Write the firmware folder for `cfg` on `board` (default: firmware.board) into `out`;
    return the measured figures (empty without `measure` or without the tools)."""
    check_supported(cfg)
    b = get_board(board or cfg.firmware.board)
    if b.name != cfg.firmware.board:  # --board: the folder, its bench and its report are b's
        cfg = cfg.replace({"firmware.board": b.name})
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--out: {out}: {exc.strerror or exc}; allowed: a folder that can be "
                          "created or written") from None
    src = source_dir()
    for name in source_files(b.name):
        (out / name).parent.mkdir(parents=True, exist_ok=True)
        write_text(out / name, (src / name).read_text())
    write_text(out / "fluid_config.h", config_header(cfg))
    write_text(out / "board.h", board_header(cfg, b))
    write_text(out / "board.mk", board_makefile(b))
    write_text(out / "golden.h", golden_header(cfg, golden or golden_vectors(cfg)))
    write_text(out / "board_expect.h", board_expect_header(cfg, expect or
                                                           board_expect_vectors(cfg)))
    from .measure import measure_folder
    from .report import write_reports

    figures = measure_folder(cfg, out, b) if measure else {}
    write_reports(cfg, b, out, figures)
    return figures


__all__ = ["BOARDS", "SOURCES", "GENERATED", "source_dir", "source_files", "write_folder"]
