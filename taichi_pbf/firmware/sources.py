"""The C sources a firmware folder gets, and the files generated for its config and board.
Written for `taichi-pbf firmware` (folder.py) and for the scratch folders the measurements
build (measure.py)."""

from __future__ import annotations

from pathlib import Path

from ..atomic import write_text
from ..config import Config
from .boards import Board
from .golden import board_expect_header, board_expect_vectors, golden_header, golden_vectors
from .headers import board_header, board_makefile, config_header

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


def write_sources(cfg: Config, out: Path, b: Board, *, golden: dict | None = None,
                  expect: dict | None = None) -> None:
    """The C tree for board `b` and the generated headers of `cfg` (golden vectors from a
    Taichi run unless given) into the existing folder `out`."""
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
