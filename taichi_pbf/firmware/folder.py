"""Writing the firmware folder for a config."""

from __future__ import annotations

from pathlib import Path

from ..atomic import write_text
from ..config import Config
from ..errors import ConfigError
from .golden import golden_header, golden_vectors
from .headers import check_supported, config_header

# Files copied into every folder, as they are in the package.
SOURCES = ("pbf.c", "pbf.h", "led.c", "led.h", "clock.h", "clock_host.c",
           "startup_stm32f405.c", "stm32f405.ld", "golden_test.c", "bench.c", "Makefile")


def source_dir() -> Path:
    """The folder holding the C sources (inside the installed package)."""
    return Path(__file__).resolve().parent



def write_folder(cfg: Config, out: Path, *, measure: bool = True,
                 golden: dict | None = None) -> dict:
    """Write the firmware folder for `cfg` into `out`; return the measured figures (empty
    without `measure` or without the tools)."""
    check_supported(cfg)
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--out: {out}: {exc.strerror or exc}; allowed: a folder that can be "
                          "created or written") from None
    src = source_dir()
    for name in SOURCES:
        write_text(out / name, (src / name).read_text())
    write_text(out / "fluid_config.h", config_header(cfg))
    write_text(out / "golden.h", golden_header(cfg, golden or golden_vectors(cfg)))
    from .measure import measure_folder
    from .report import report_text

    figures = measure_folder(cfg, out) if measure else {}
    write_text(out / "report.md", report_text(cfg, figures))
    return figures
