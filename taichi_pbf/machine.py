"""What this machine has for a run: its memory in all and free now (MemTotal/MemAvailable, a
cgroup's limit, the user's --max-memory) and the free disk under a folder. Read by the
resource checks (resources.py), which decide what fits."""

from __future__ import annotations

import contextlib
import functools
import math
import os
import shutil
from collections.abc import Iterator
from pathlib import Path

from .inputs import parse_size

MEMORY_ENV = "TAICHI_PBF_MAX_MEMORY"  # --max-memory, inherited by worker processes


def _meminfo() -> dict[str, int]:
    out = {}
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                key, _, rest = line.partition(":")
                parts = rest.split()
                if parts and parts[0].isdigit():
                    out[key] = int(parts[0]) * 1024
    except OSError:
        pass
    return out


def _read_int(path: str) -> int | None:
    try:
        with open(path) as f:
            text = f.read().strip()
    except OSError:
        return None
    return int(text) if text.isdigit() else None


def _cgroup() -> tuple[int | None, int | None]:
    """(limit, usage) of this process's memory cgroup, v2 or v1; None where there is none."""
    for limit_file, usage_file in (("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current"),
                                   ("/sys/fs/cgroup/memory/memory.limit_in_bytes",
                                    "/sys/fs/cgroup/memory/memory.usage_in_bytes")):
        limit = _read_int(limit_file)
        if limit is not None and limit < 1 << 60:  # v1 writes "no limit" as a huge number
            return limit, _read_int(usage_file)
    return None, None


@functools.lru_cache(maxsize=1)  # every Config asks; the machine's total does not change
def machine_memory() -> tuple[float, str]:
    """(bytes, where from) of the memory this machine (or its cgroup) has in all."""
    total = _meminfo().get("MemTotal")
    if total is None:
        try:
            total = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (ValueError, OSError, AttributeError):
            return math.inf, "this machine has"
    limit, _ = _cgroup()
    if limit is not None and limit < total:
        return float(limit), "of this machine's cgroup limit"
    return float(total), "this machine has in all"


def free_memory() -> tuple[float, str]:
    """(bytes, where from) of the memory a run may use now: MemAvailable, a cgroup's headroom
    or the user's limit (TAICHI_PBF_MAX_MEMORY, set by --max-memory), whichever is least."""
    options = []
    avail = _meminfo().get("MemAvailable")
    if avail is not None:
        options.append((float(avail), "free on this machine (MemAvailable)"))
    limit, usage = _cgroup()
    if limit is not None:
        options.append((float(limit - (usage or 0)), "free under this machine's cgroup limit"))
    user = os.environ.get(MEMORY_ENV)
    if user:
        options.append((float(parse_size(user, "--max-memory")), "allowed by --max-memory"))
    return min(options, default=(math.inf, "free"))


@contextlib.contextmanager
def memory_limit(size: str | None) -> Iterator[None]:
    """Within the block, runs refuse estimates above `size` (--max-memory); worker processes
    started meanwhile inherit it through the environment."""
    if size is None:
        yield
        return
    value = parse_size(size, "--max-memory")
    previous = os.environ.get(MEMORY_ENV)
    os.environ[MEMORY_ENV] = str(value)
    try:
        yield
    finally:
        if previous is None:
            os.environ.pop(MEMORY_ENV, None)
        else:
            os.environ[MEMORY_ENV] = previous


def free_disk(path: Path) -> float:
    """Free bytes on the file system that will hold `path` (its nearest existing folder)."""
    p = Path(os.path.abspath(path))
    while not p.exists() and p != p.parent:
        p = p.parent
    try:
        return float(shutil.disk_usage(p).free)
    except OSError:
        return math.inf
