"""ST's register descriptions (CMSIS-SVD) of the STM32F401 and STM32F411: where they come from,
their pinned hashes, and a small ElementTree reader.

The files are ST's own SVDs as shipped in the source distribution of the PyPI package
``cmsis-svd==0.4`` (``cmsis_svd/data/STMicro/``). They are not kept in git: `fetch` runs
``pip download --no-deps --no-binary :all: cmsis-svd==0.4`` once, extracts the two files,
checks their sha256 against `PINNED` and caches them in `cache_dir()` (``$TAICHI_PBF_SVD_DIR``
or ``<sys.prefix>/share/taichi-pbf/svd``, i.e. inside the virtual environment).

What the emulator reads from them: every peripheral's base address (``derivedFrom`` resolved),
each register's offset, size, access and reset value, and its fields; the bits no field
covers are reserved (RM0368 / RM0383 §1.2: "reserved bits must be kept at reset value")."""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import tarfile
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

SDIST = "cmsis-svd==0.4"
SDIST_MEMBER = "cmsis-svd-0.4/cmsis_svd/data/STMicro/"
# chip -> (file name, sha256 of the file); the hashes of the files in cmsis-svd 0.4's sdist
# (cmsis-svd-0.4.tar.gz, sha256 b5f439fc6bbc43c9b56dd822f1f764359d503c685a42f913a1cfc2a3c6c42b2c).
PINNED = {
    "STM32F401": ("STM32F401x.svd",
                  "543caeb4e6949ef2a1ed4b28ef3b8adc469829806de3b876cc8e86c1fc0712e7"),
    "STM32F411": ("STM32F411xx.svd",
                  "400171fd40317e3e7c33b5565753e8c788166c058982500d4ed71cae997db257"),
}


class SvdMissing(RuntimeError):
    """The SVD files are not cached and could not be fetched."""


def cache_dir() -> Path:
    env = os.environ.get("TAICHI_PBF_SVD_DIR")
    return Path(env) if env else Path(sys.prefix) / "share" / "taichi-pbf" / "svd"


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def cached(chip: str) -> Path | None:
    """The verified cached file for `chip`, or None."""
    name, digest = PINNED[chip]
    p = cache_dir() / name
    return p if p.is_file() and _sha256(p) == digest else None


def fetch(quiet: bool = True) -> Path:
    """Make sure both pinned SVDs are in the cache (downloading the sdist once); the folder."""
    if all(cached(c) for c in PINNED):
        return cache_dir()
    out = cache_dir()
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "pip", "download", "--no-deps", "--no-binary", ":all:",
               SDIST, "-d", tmp]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        archives = list(Path(tmp).glob("cmsis-svd-0.4.tar.gz"))
        if proc.returncode != 0 or not archives:
            raise SvdMissing(f"{' '.join(cmd[2:])} failed: "
                             f"{(proc.stderr or proc.stdout).strip().splitlines()[-1:]}")
        with tarfile.open(archives[0]) as tar:
            for name, digest in PINNED.values():
                member = tar.extractfile(SDIST_MEMBER + name)
                if member is None:
                    raise SvdMissing(f"{SDIST}: {name} not in the sdist")
                tmp_file = out / (name + ".part")
                with open(tmp_file, "wb") as f:
                    shutil.copyfileobj(member, f)
                if _sha256(tmp_file) != digest:
                    tmp_file.unlink()
                    raise SvdMissing(f"{SDIST}: {name} has sha256 {_sha256(tmp_file)}, "
                                     f"pinned {digest}")
                os.replace(tmp_file, out / name)
    return out


def svd_path(chip: str, download: bool = False) -> Path:
    """The verified SVD of `chip` ('STM32F401' or 'STM32F411'); SvdMissing if absent."""
    p = cached(chip)
    if p is None and download:
        fetch()
        p = cached(chip)
    if p is None:
        raise SvdMissing(f"{PINNED[chip][0]} (sha256 {PINNED[chip][1][:12]}...) is not in "
                         f"{cache_dir()}: run `python -m taichi_pbf.firmware.emulate.svd` "
                         f"(pip download {SDIST}) with network access")
    return p


@dataclass(frozen=True)
class Field:
    name: str
    offset: int
    width: int
    access: str

    @property
    def mask(self) -> int:
        return ((1 << self.width) - 1) << self.offset


@dataclass(frozen=True)
class Register:
    peripheral: str
    name: str
    address: int
    size: int  # bits
    access: str  # read-write, read-only, write-only
    reset: int
    fields: tuple[Field, ...] = field(default_factory=tuple)

    @property
    def reserved(self) -> int:
        """Bits no field covers (within the register's size)."""
        used = 0
        for f in self.fields:
            used |= f.mask
        return ((1 << self.size) - 1) & ~used if self.fields else 0

    def field(self, name: str) -> Field:
        for f in self.fields:
            if f.name == name:
                return f
        raise KeyError(f"{self.peripheral}.{self.name}.{name}")


@dataclass(frozen=True)
class Peripheral:
    name: str
    base: int
    size: int
    registers: dict  # offset -> Register


def _int(text: str | None, default: int = 0) -> int:
    if text is None:
        return default
    t = text.strip().lower()
    if t.startswith("0x"):
        return int(t, 16)
    if t.startswith("#"):
        return int(t[1:], 2)
    return int(t, 0) if t[:1].isdigit() and not t.startswith("0") or t == "0" else int(t, 16)


@lru_cache(maxsize=4)
def load(chip: str) -> dict:
    """{peripheral name: Peripheral} of `chip`'s SVD."""
    root = ET.parse(svd_path(chip)).getroot()
    dev_size = _int(root.findtext("size"), 32)
    dev_access = root.findtext("access") or "read-write"
    raw = {p.findtext("name"): p for p in root.find("peripherals")}
    out = {}
    for name, p in raw.items():
        base = _int(p.findtext("baseAddress"))
        src = raw[p.get("derivedFrom")] if p.get("derivedFrom") else p
        block = src.find("addressBlock")
        size = _int(block.findtext("size"), 0x400) if block is not None else 0x400
        regs = {}
        for r in src.findall("registers/register"):
            off = _int(r.findtext("addressOffset"))
            access = r.findtext("access") or dev_access
            fields = tuple(Field(f.findtext("name"), _int(f.findtext("bitOffset")),
                                 _int(f.findtext("bitWidth"), 1),
                                 f.findtext("access") or access)
                           for f in r.findall("fields/field"))
            if access == "read-write" and r.findtext("access") is None and fields:
                kinds = {f.access for f in fields}
                access = kinds.pop() if len(kinds) == 1 else "read-write"
            regs[off] = Register(name, r.findtext("name"), base + off,
                                 _int(r.findtext("size"), dev_size), access,
                                 _int(r.findtext("resetValue")), fields)
        out[name] = Peripheral(name, base, size, regs)
    return out


def register(chip: str, peripheral: str, name: str) -> Register:
    for r in load(chip)[peripheral].registers.values():
        if r.name == name:
            return r
    raise KeyError(f"{chip} {peripheral}.{name}")


if __name__ == "__main__":  # python -m taichi_pbf.firmware.emulate.svd: fetch and verify
    try:
        where = fetch()
    except SvdMissing as exc:
        print(f"taichi-pbf: svd: {exc}", file=sys.stderr)
        raise SystemExit(1) from None
    for chip, (name, digest) in PINNED.items():
        print(f"{chip}: {where / name} sha256 {digest}")
