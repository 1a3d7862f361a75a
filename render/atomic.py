"""The project's one rule for writing a file atomically; `render/` and `taichi_pbf` both use it.

A file is written under a hidden temporary name beside its final name and renamed onto it only
once it is complete and flushed to disk (os.replace is atomic within one file system), so a
killed process never leaves a truncated file under a final name, at worst a stale hidden
".<name>.<pid>.<token>.tmp<suffix>" file.

It lives here, not in taichi_pbf, because render/ must stay usable without taichi_pbf (and so
without Taichi): taichi_pbf/atomic.py builds its helpers on this class, never the reverse.
"""

from __future__ import annotations

import os
import secrets
from pathlib import Path

__all__ = ["AtomicFile"]


class AtomicFile:
    """A temporary file beside `path`, open for binary writing as `.file`, that becomes `path`
    on commit() and vanishes on abort(). Writers that want a file name (ffmpeg, numpy,
    matplotlib) may close `.file` and write to `.tmp` themselves before commit()."""

    def __init__(self, path):
        self.path = Path(path)
        parent = self.path.parent
        if not parent.is_dir():
            raise FileNotFoundError(f"directory does not exist: {parent}")
        # The real suffix last, so tools that choose a format by extension work on the temp.
        name = f".{self.path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp{self.path.suffix}"
        self.tmp = parent / name
        # A plain exclusive open (not mkstemp, which makes 0600): the final file gets the usual
        # permissions, 0666 less the umask.
        self.file = open(self.tmp, "xb")  # noqa: SIM115 - closed in commit/abort

    def commit(self) -> Path:
        if not self.file.closed:
            self.file.flush()
            os.fsync(self.file.fileno())
            self.file.close()
        else:  # written through the name: make it durable before it takes the final name
            with open(self.tmp, "rb+") as f:
                os.fsync(f.fileno())
        os.replace(self.tmp, self.path)
        return self.path

    def abort(self) -> None:
        if not self.file.closed:
            try:
                self.file.close()
            except OSError:  # flushing the last buffer on a full disk: the file goes anyway
                pass
        try:
            os.unlink(self.tmp)
        except FileNotFoundError:
            pass

    def __enter__(self) -> AtomicFile:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.commit()
        else:
            self.abort()
