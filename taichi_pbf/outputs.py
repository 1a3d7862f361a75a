"""Output folders: made (or refused in one line) before a run starts, held by one process at a
time, and what a failed write or a termination signal turns into.

- `prepare_dir`: an --out that cannot be made (under /proc, a file in its path, a read-only
  file system or folder) is a ConfigError (exit 2) naming it, found by really writing a probe
  file: permission bits say nothing about read-only mounts or root.
- `claim`: a lock per output folder. A second taichi-pbf writing into the same folder at the
  same time refuses. The lock is `fcntl.flock` on `.taichi-pbf.lock`, which the kernel drops
  when its holder dies, so a crash never leaves the folder stuck; the pid inside the file is
  only for the message.
- `describe_os_error`: a write that fails partway (disk full, a file size limit) becomes one
  line. The writers (taichi_pbf/atomic.py, render/writers.py) write to hidden temporary files
  and rename them at the end, so such a failure leaves no truncated file under a final name.
- `terminate_as_interrupt`: SIGTERM is raised as `Terminated`, a KeyboardInterrupt, so every
  clean-up path that handles Ctrl-C (partial GIFs aborted, temporary files removed, a sweep's
  summary written) handles it too; the CLI exits 143 for it.
"""

from __future__ import annotations

import contextlib
import errno
import os
import signal
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path

from .errors import ConfigError

LOCK_NAME = ".taichi-pbf.lock"


def _why(err: OSError) -> str:
    if err.errno in (errno.EACCES, errno.EPERM):
        return "permission denied"
    if err.errno == errno.EROFS:
        return "the file system is read-only"
    if err.errno in (errno.ENOSPC, errno.EDQUOT):
        return "the disk is full"
    return err.strerror or str(err)


def as_path(value, what: str = "--out") -> Path:
    """A folder given through the Python API as str or PathLike; ConfigError for anything else."""
    if isinstance(value, (str, os.PathLike)) and str(value) != "":
        if "\0" in str(value):
            raise ConfigError(f"{what}: {str(value)!r} is not a valid path (a NUL byte)")
        return Path(value)
    raise ConfigError(f"{what}: {value!r} is not a folder path")


def prepare_dir(path: str | Path, what: str = "--out") -> Path:
    """Make the folder `path` (and its parents) and prove it can take files; ConfigError if not."""
    path = Path(path)
    _make_dir(path, what)
    return path


def make_folder(path, what: str = "--out") -> Path:
    """Make the folder `path` (and its parents) and check it can be written into: one-line
    ConfigErrors naming `what` and the folder in the way, as a run's --out has."""
    path = Path(path)
    _make_dir(path, what)
    return path


def _make_dir(path: Path, what: str) -> Path | None:
    """Make `path`; return the topmost folder this made (None if it was there)."""
    top = None
    for parent in [path, *path.parents]:  # the nearest existing ancestor says what is wrong
        if not os.path.lexists(parent):
            top = parent
            continue
        if not parent.is_dir():
            kind = "a file" if parent.is_file() or parent.is_symlink() else "not a folder"
            where = "" if parent == path else f" (in the way of {path})"
            raise ConfigError(f"{what} {path}: {parent} is {kind}, not a folder{where}")
        break
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ConfigError(f"{what} {path}: cannot create this folder: {_why(err)}") from None
    try:
        fd, probe = tempfile.mkstemp(prefix=".taichi-pbf-probe.", dir=path)
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        _remove_made(path, top)
        raise ConfigError(f"{what} {path}: cannot write into this folder: {_why(err)}") from None
    return top


def _remove_made(path: Path, top: Path | None) -> None:
    """Remove the empty folders from `path` up to `top`, the ones a refused run made."""
    if top is None:
        return
    for folder in [path, *path.parents]:  # noqa: B007 - stops at top
        try:
            folder.rmdir()
        except OSError:
            return
        if folder == top:
            return


class Claim:
    """An exclusive hold on output folders (see `claim`)."""

    def __init__(self):
        self._held: list[tuple[Path, int]] = []

    def take(self, folder: Path, what: str) -> None:
        import fcntl

        lock = folder / LOCK_NAME
        while True:
            try:
                fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as err:
                raise ConfigError(f"{what} {folder}: cannot lock this folder: {_why(err)}"
                                  ) from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = _read_pid(fd)
                os.close(fd)
                who = f" (pid {holder})" if holder else ""
                raise ConfigError(f"{what} {folder}: another taichi-pbf{who} is writing into "
                                  "this folder now; wait for it to finish or choose another "
                                  "folder") from None
            except OSError:  # a file system without flock: run unlocked rather than not at all
                os.close(fd)
                return
            # The holder before us may have removed the file between our open and our lock:
            # then we hold a lock on a file nobody else can see, and must take the new one.
            try:
                same = os.stat(lock).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self._held.append((lock, fd))

    def release(self) -> None:
        while self._held:
            lock, fd = self._held.pop()
            with contextlib.suppress(OSError):
                os.unlink(lock)  # while still locked, so nobody locks the file being removed
            os.close(fd)


def _read_pid(fd: int) -> int | None:
    try:
        text = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
    except OSError:
        return None
    return int(text) if text.isdigit() else None


@contextlib.contextmanager
def claim(folders, what: str = "--out") -> Iterator[list[Path]]:
    """Make and lock each folder for the duration of the block; ConfigError if one cannot be
    made or another process holds it."""
    held, made = Claim(), []
    try:
        paths = []
        for folder in folders:
            path = Path(folder)
            made.append((path, _make_dir(path, what)))
            held.take(path, what)
            paths.append(path)
        yield paths
    except ConfigError:
        held.release()
        for path, top in made:  # refused before it wrote anything: leave no empty folder
            if path.is_dir() and not any(path.iterdir()):
                _remove_made(path, top)
        raise
    finally:
        held.release()


DISK_FULL = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)


def disk_full(err: BaseException) -> bool:
    """A write refused for want of space (or a file size limit): retrying cannot help."""
    return isinstance(err, OSError) and err.errno in DISK_FULL


def describe_os_error(err: OSError) -> str:
    """One line for a write that failed partway through."""
    if disk_full(err):
        why = {errno.EFBIG: "a file grew past the file size limit (ulimit -f)"}.get(
            err.errno, "the disk is full")
        where = f" {err.filename}" if err.filename else " the outputs"
        return (f"writing{where} failed: {why} ({err.strerror}); files already finished are "
                "complete and nothing truncated was left under a final name")
    where = f": {err.filename}" if err.filename else ""
    return f"{err.strerror or err}{where}"


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where Ctrl-C would be."""


@contextlib.contextmanager
def terminate_as_interrupt() -> Iterator[None]:
    """Within the block (main thread only), SIGTERM raises `Terminated`; a second SIGTERM
    while cleaning up is ignored so the clean-up finishes."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def on_term(signum, frame):
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        raise Terminated()

    previous = signal.signal(signal.SIGTERM, on_term)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
