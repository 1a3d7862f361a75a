"""The `taichi-pbf tune` command: a tune (`tune SPEC`), its report again (`tune report DIR`),
or a tuned config checked on fresh starts (`tune check CONFIG --against BASE`)."""

from __future__ import annotations

from ..errors import ConfigError
from .check import main as check_main
from .study import report_folder, run_tune

CHECK_OPTIONS = ("against", "tune", "draws", "seed", "jitter", "need")  # tune check's own


def main(args) -> int:
    """`taichi-pbf tune SPEC [--out DIR] [--trials N] [--storage URL] [--executor E]
    [--workers N] [--scheduler ADDR] [--quiet]`, `taichi-pbf tune report DIR` and
    `taichi-pbf tune check CONFIG --against BASE ...` (tune/check.py)."""
    quiet = getattr(args, "quiet", False)
    more = list(getattr(args, "more", None) or [])
    if args.spec == "check":
        return check_main(args)
    given = [f"--{k}" for k in CHECK_OPTIONS if getattr(args, k, None) is not None]
    if given:
        raise ConfigError(f"{given[0]}: only for taichi-pbf tune check")
    if args.spec == "report":
        if len(more) != 1:
            raise ConfigError("tune report: give one tune folder (taichi-pbf tune report DIR)")
        result = report_folder(more[0], log=None if quiet else print)
        return 0 if result.counts()["complete"] else 1
    if more:
        raise ConfigError(f"tune: unexpected {more[0]!r} after the spec (taichi-pbf tune SPEC, "
                          "tune report DIR, tune check CONFIG)")
    result = run_tune(args.spec, getattr(args, "out", None), trials=getattr(args, "trials", None),
                      storage=getattr(args, "storage", None),
                      executor=getattr(args, "executor", None) or "local",
                      workers=getattr(args, "workers", None),
                      scheduler=getattr(args, "scheduler", None), progress=not quiet,
                      log=None if quiet else print)
    if not quiet:
        print(result.line())
    return 0 if result.counts()["complete"] else 1
