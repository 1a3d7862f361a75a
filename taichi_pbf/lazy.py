"""Package attributes imported on first use: a package whose modules import Taichi (about
0.3 s) can still be imported, and its light parts used, without it."""

from __future__ import annotations

import importlib
from collections.abc import Callable


def lazy_getattr(package: str, table: dict[str, str]) -> Callable[[str], object]:
    """A module `__getattr__` for `package` that imports `.{table[name]}` when `name` is first
    read from it."""

    def __getattr__(name: str):
        if name in table:
            return getattr(importlib.import_module(f".{table[name]}", package), name)
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    return __getattr__
