"""Atomic file output for taichi_pbf: every file a run, sweep or validation writes goes through
these helpers. The rule itself (a hidden temp file beside the target, fsync, rename) is
`render.atomic.AtomicFile`, shared with the renderer's writers so there is one of it."""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Iterator
from pathlib import Path

from render.atomic import AtomicFile


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


UMASK = _umask()  # what finished files get: 0666 & ~UMASK (read once: os.umask is process-wide)


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside `path`, with the same suffix; it replaces `path` if the
    block succeeds (for writers that want a file name, such as numpy or matplotlib)."""
    f = AtomicFile(path)
    f.file.close()
    try:
        yield f.tmp
        f.commit()
    except BaseException:
        f.abort()
        raise


@contextlib.contextmanager
def atomic_open(path: str | Path, mode: str = "wb", encoding: str | None = None):
    """An open file beside `path` that replaces it when the block succeeds."""
    with atomic_path(path) as tmp, open(tmp, mode, encoding=encoding,
                                        newline=None if "b" in mode else "") as f:
        yield f


def write_bytes(path: str | Path, data: bytes) -> None:
    with atomic_open(path, "wb") as f:
        f.write(data)


def write_text(path: str | Path, text: str) -> None:
    """UTF-8 text, newlines written as given."""
    with atomic_open(path, "w", encoding="utf-8") as f:
        f.write(text)


def write_json(path: str | Path, obj) -> None:
    write_text(path, json.dumps(obj, indent=1, allow_nan=False) + "\n")
