"""One reader for every file a user hands in (config, sweep spec, trace CSV, ledmap, validation
case): whatever is wrong with the file itself ends in a one-line ConfigError naming it.

The checks run in the order a user would want them reported: missing, symlink loop, a folder or
a device instead of a file, too big to be what it claims, unreadable, binary, not UTF-8, empty.
A FIFO or a device is refused before it is opened (reading /dev/zero or a pipe never ends).
"""

from __future__ import annotations

import errno
import os
import re
import stat
import sys
from pathlib import Path

import yaml

from .errors import ConfigError

MiB = 1 << 20
# Far above any real file of each kind (the largest shipped config is about 2 KB; a 1024 x 1024
# ledmap is about 6 MB), low enough that a mistaken path (a video, a disk image) is refused
# before it is read into memory.
MAX_CONFIG_BYTES = 16 * MiB
MAX_LEDMAP_BYTES = 64 * MiB
# One hour of a 1 kHz IMU log at ~60 bytes a line is ~220 MB.
MAX_TRACE_BYTES = 512 * MiB
# YAML nodes in one document: a billion-laughs document of a few KB expands to far more.
MAX_YAML_NODES = 1_000_000


def size_text(n: float) -> str:
    """Bytes in binary units, as `free -h` and `du -h` show them: 512 bytes, 3.2 MiB."""
    if n < 1024:
        return f"{n:.0f} bytes"
    for unit in ("KiB", "MiB", "GiB", "TiB", "PiB", "EiB"):
        n /= 1024
        if n < 1024 or unit == "EiB":
            return f"{n:.3g} {unit}"
    raise AssertionError


SIZE_UNITS = {"": 1, "b": 1, "k": 1 << 10, "kb": 1000, "kib": 1 << 10, "m": 1 << 20,
              "mb": 1000**2, "mib": 1 << 20, "g": 1 << 30, "gb": 1000**3, "gib": 1 << 30,
              "t": 1 << 40, "tb": 1000**4, "tib": 1 << 40}


def parse_size(text: str, where: str) -> int:
    """`512M`, `8G`, `1.5GiB`, `2e9` -> bytes (K/M/G/T alone are binary, as in `free -h`)."""
    m = re.fullmatch(r"\s*([0-9]+(?:\.[0-9]*)?(?:[eE][+-]?[0-9]+)?)\s*([A-Za-z]*)\s*", str(text))
    if m and m.group(2).lower() in SIZE_UNITS:
        value = float(m.group(1)) * SIZE_UNITS[m.group(2).lower()]
        if 0 < value < 1 << 62:
            return int(value)
    raise ConfigError(f"{where}: {str(text)[:40]!r} is not a size: allowed is a positive number "
                      "of bytes with an optional unit K, M, G, T (e.g. 512M, 8G)")


def _reason(err: OSError) -> str:
    if err.errno == errno.ELOOP:
        return "symlink loop (too many levels of symbolic links)"
    if err.errno in (errno.EACCES, errno.EPERM):
        return "cannot read it: permission denied"
    if err.errno == errno.ENAMETOOLONG:
        return "the file name is too long"
    return f"cannot read it: {err.strerror or err}"


def read_bytes(path: str | Path, what: str, *, max_bytes: int = MAX_CONFIG_BYTES,
               shown: str | None = None) -> bytes:
    """The bytes of a regular file, or a ConfigError `<file>: <why>` (one line)."""
    name = shown or str(path)
    try:
        st = os.stat(path)  # follows symlinks: a loop or a dangling link fails here
    except FileNotFoundError:
        if os.path.islink(path):
            raise ConfigError(f"{name}: a symlink to nothing (no such {what})") from None
        raise ConfigError(f"{name}: no such {what}") from None
    except NotADirectoryError:
        raise ConfigError(f"{name}: no such {what} (a part of the path is a file)") from None
    except OSError as err:
        raise ConfigError(f"{name}: {_reason(err)}") from None
    except ValueError:  # an embedded NUL byte in the path
        raise ConfigError(f"{name!r}: not a valid file name") from None
    if stat.S_ISDIR(st.st_mode):
        raise ConfigError(f"{name}: is a folder, not a {what}")
    if not stat.S_ISREG(st.st_mode):
        raise ConfigError(f"{name}: not a regular file (a device, socket or pipe), not a {what}")
    if st.st_size > max_bytes:
        raise ConfigError(f"{name}: {size_text(st.st_size)} is too large for a {what} "
                          f"(at most {size_text(max_bytes)})")
    try:
        with open(path, "rb") as f:
            # /proc and some FUSE files report size 0 and then stream: read one byte past the cap.
            data = f.read(max_bytes + 1)
    except IsADirectoryError:
        raise ConfigError(f"{name}: is a folder, not a {what}") from None
    except OSError as err:
        raise ConfigError(f"{name}: {_reason(err)}") from None
    if len(data) > max_bytes:
        raise ConfigError(f"{name}: more than {size_text(max_bytes)}, too large for a {what}")
    return data


def read_text(path: str | Path, what: str, *, max_bytes: int = MAX_CONFIG_BYTES,
              allow_empty: bool = False, shown: str | None = None) -> str:
    """UTF-8 text of a file (a leading BOM dropped), or a one-line ConfigError naming it."""
    name = shown or str(path)
    data = read_bytes(path, what, max_bytes=max_bytes, shown=name)
    nul = data.find(b"\0")
    if nul >= 0:
        raise ConfigError(f"{name}: a binary file (NUL byte at offset {nul}), not a UTF-8 text "
                          f"{what}")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        raise ConfigError(f"{name}: not a UTF-8 text file (byte {err.start} is "
                          f"0x{data[err.start]:02x})") from None
    if not allow_empty and not text.strip():
        raise ConfigError(f"{name}: the {what} is empty")
    return text


def torn_last_line(text: str) -> bool:
    """Whether the last line of `text` has no line end: a CSV still being written (an append
    caught between two writes) or cut off ends in one; a complete file written by this package
    never does."""
    return bool(text) and not text.endswith(("\n", "\r"))


def warn(message: str) -> None:
    """One line on stderr about input that was used with a caveat (a torn last line ignored)."""
    print(f"taichi-pbf: warning: {message}", file=sys.stderr, flush=True)


class _CountingLoader(yaml.SafeLoader):
    """A safe loader that refuses a document whose aliases expand past MAX_YAML_NODES nodes:
    a few KB of nested aliases ("billion laughs") load as shared objects, but every later walk
    over them (validation, error messages, copies) would take exponential time."""

    def get_single_node(self):
        try:
            node = super().get_single_node()
        except RecursionError:
            raise yaml.YAMLError("nested too deeply") from None
        if node is not None:
            _check_expansion(node)
        return node

    def construct_yaml_int(self, node):
        try:
            return super().construct_yaml_int(node)
        except ValueError:  # Python refuses to parse integers of more than 4300 digits
            raise yaml.constructor.ConstructorError(
                None, None, f"an integer of {len(node.value)} digits", node.start_mark) from None


_CountingLoader.add_constructor("tag:yaml.org,2002:int", _CountingLoader.construct_yaml_int)


def _check_expansion(root) -> None:
    sizes: dict[int, int] = {}
    open_nodes: set[int] = set()

    def size(node) -> int:
        key = id(node)
        if key in sizes:
            return sizes[key]
        if key in open_nodes:
            raise yaml.YAMLError(f"a recursive alias (line {node.start_mark.line + 1})")
        open_nodes.add(key)
        total = 1
        if isinstance(node, yaml.SequenceNode):
            total += sum(size(v) for v in node.value)
        elif isinstance(node, yaml.MappingNode):
            total += sum(size(k) + size(v) for k, v in node.value)
        open_nodes.discard(key)
        if total > MAX_YAML_NODES:
            raise yaml.YAMLError(f"more than {MAX_YAML_NODES} values once its aliases are "
                                 f"expanded (line {node.start_mark.line + 1})")
        sizes[key] = total
        return total

    try:
        size(root)
    except RecursionError:
        raise yaml.YAMLError("nested too deeply") from None


def yaml_loader(text: str) -> yaml.SafeLoader:
    """A safe YAML loader for `text` with the node budget (for callers that want the node
    tree, such as the sweep spec's line numbers)."""
    return _CountingLoader(text)


def parse_yaml(text: str, name: str):
    """Parse one YAML document; a malformed one is a ConfigError `<name>: line L, column C:`."""
    loader = _CountingLoader(text)
    try:
        return loader.get_single_data()
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" line {mark.line + 1}, column {mark.column + 1}:" if mark else ""
        problem = getattr(err, "problem", None) or str(err).splitlines()[0]
        raise ConfigError(f"{name}:{where} malformed YAML: {problem}") from None
    except RecursionError:  # the constructor's recursion, on a document the composer took
        raise ConfigError(f"{name}: malformed YAML: nested too deeply") from None
    finally:
        loader.dispose()


def read_yaml_file(path: str | Path, what: str, *, shown: str | None = None,
                   allow_empty: bool = False):
    """Read and parse a YAML file: the document (None only when `allow_empty`)."""
    name = shown or str(path)
    text = read_text(path, what, allow_empty=allow_empty, shown=name)
    data = parse_yaml(text, name)
    if data is None and not allow_empty:
        raise ConfigError(f"{name}: the {what} holds only comments (write {{}} for all defaults)")
    return data


# --- YAML with line numbers (specs report errors at their line) --------------------------------


class LineTable:
    """Line numbers of spec keys and list items, by key path tuple."""

    def __init__(self, source: str, table: dict):
        self.source, self.table = source, table

    def of(self, path: tuple) -> int | None:
        path = tuple(path)
        while path:
            if path in self.table:
                return self.table[path]
            path = path[:-1]
        return self.table.get((), None)

    def error(self, path: tuple, message: str) -> ConfigError:
        line = self.of(path)
        where = f"{self.source}:{line}" if line else self.source
        return ConfigError(f"{where}: {message}")


def read_yaml_lines(path: Path, what: str) -> tuple[object, LineTable]:
    """A YAML file (`what` names it in errors: "sweep spec") and the line of each key path."""
    loader = yaml_loader(read_text(path, what, shown=str(path)))
    try:
        node = loader.get_single_node()
        data = loader.construct_document(node) if node is not None else None
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f"{path.name}:{mark.line + 1}" if mark else path.name
        problem = getattr(err, "problem", None) or str(err).splitlines()[0]
        raise ConfigError(f"{where}: malformed YAML: {problem}") from None
    finally:
        loader.dispose()
    if node is None:
        raise ConfigError(f"{path}: the {what} holds only comments")
    table: dict = {}

    def walk(n, prefix):
        table.setdefault(prefix, n.start_mark.line + 1)
        if isinstance(n, yaml.MappingNode):
            for k, v in n.value:
                key = k.value if isinstance(k, yaml.ScalarNode) else None
                if key is None:
                    continue
                table[prefix + (key,)] = k.start_mark.line + 1
                walk(v, prefix + (key,))
        elif isinstance(n, yaml.SequenceNode):
            for i, v in enumerate(n.value):
                table[prefix + (i,)] = v.start_mark.line + 1
                walk(v, prefix + (i,))

    if node is not None:
        walk(node, ())
    return data, LineTable(path.name, table)
