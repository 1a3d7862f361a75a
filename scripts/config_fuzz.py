"""Try bad values for every declared config parameter through the command line and print a
Markdown table: key -> what is allowed -> each bad value tried -> exit code -> the error printed.
docs/config_fuzz.md holds its latest output, and tests/test_config_fuzz.py runs the same cases
(and checks that file is current).

    python scripts/config_fuzz.py > docs/config_fuzz.md      # about 10 s on 2 cores

Each case is `taichi-pbf run patch.yaml --set KEY=VALUE` (a file that keeps the defaults, the
patch's), run in this process through
`taichi_pbf.cli.main` (a fresh process per case would take minutes). The values are YAML, as
`--set` reads them: out of range on both sides, NaN, +-inf, +-1e308, a huge integer, the wrong
type, a non-integer for integers, negative where the range starts at or above 0. A parameter of
a list of records (scene.blocks[], scene.fills[], ...) is tried in the list's first entry,
which the case creates with the entry's defaults when the list is empty by default.
"""

from __future__ import annotations

import contextlib
import functools
import io
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # run as a script from a checkout
    sys.path.insert(0, str(ROOT))

from taichi_pbf.config import SECTIONS  # noqa: E402
from taichi_pbf.params import Param, _fmt  # noqa: E402

NUMBER_KINDS = ("float", "int", "vec2", "ivec2")
# Values no number parameter takes, whatever its range (YAML, as --set reads it).
NOT_FINITE = [".nan", ".inf", "-.inf", "1e308", "-1e308"]
WRONG_TYPE = ["abc", "true", "{a: 1}"]


@dataclass(frozen=True)
class Key:
    """One declared parameter, as `--set` names it, with the overrides that make its path exist."""

    key: str  # scene.fills.0.n
    shown: str  # scene.fills[0].n: how error messages write the path
    param: Param
    setup: tuple[str, ...] = ()  # e.g. ("scene.fills=[{}]",)


def keys() -> list[Key]:
    """Every declared parameter of a run config, records' fields included, in declaration order."""
    out = []
    for s in SECTIONS:
        for p in s.params:
            key = f"{s.name}.{p.name}"
            out.append(Key(key, key, p))
            if p.kind == "records":
                setup = () if p.default else (f"{key}=[{{}}]",)
                for q in p.item.params:
                    out.append(Key(f"{key}.0.{q.name}", f"{key}[0].{q.name}", q, setup))
    return out


def _num(x: float, integer: bool) -> str:
    if integer:
        return str(int(x))
    return repr(float(x))


def _below_above(p: Param) -> list[str]:
    """Just outside the range on each side; and a negative value where the range starts >= 0."""
    integer = p.kind in ("int", "ivec2")
    out = []
    if p.lo is not None:
        if integer:
            out.append(_num(p.lo - 1, True))
        elif p.lo > 0:
            out.append(_num(p.lo / 10, False))
        else:
            out.append(_num(p.lo - max(abs(p.lo), 1.0), False))
        if p.lo >= 0 and out[-1] != "-1" and out[-1] != "-1.0":
            out.append("-1")
    if p.hi is not None:
        out.append(_num(p.hi + 1 if integer else p.hi + max(abs(p.hi), 1.0), integer))
    return out


def bad_values(p: Param) -> list[tuple[str, str]]:
    """The bad values tried for parameter `p`: (the YAML given, the bad part of it, which the
    error must name: for [x, y] values the component that is bad)."""
    k = p.kind
    if k in ("float", "int"):
        values = _below_above(p) + NOT_FINITE + ["1" + "0" * 400] + WRONG_TYPE + ["[1, 2]"]
        if k == "int":
            values.append("2.5")
        return [(v, v) for v in values]
    if k in ("vec2", "ivec2"):
        other = _num(p.default[1], k == "ivec2")
        first = _below_above(p) + NOT_FINITE + (["2.5"] if k == "ivec2" else [])
        cases = [(f"[{v}, {other}]", v) for v in first]
        cases += [(f"[{other}, {v}]", v) for v in _below_above(p)[-1:] + [".nan"]]
        return cases + [(v, v) for v in ("[1]", "[1, 2, 3]", "5", "abc")]
    whole = {
        "bool": ["maybe", "2", "[true]"],
        "str": ["5", "[a, b]", "{a: 1}"],
        "path": ["5", "[a, b]", "{a: 1}"],
        "choice": ["no-such-choice", "[1]"],
        "rgb": ["[0, 300, 0]", "[-1, 0, 0]", "[0, 0]", "[0.5, 0, 0]", "red"],
        "rgb_list": ["[]", "red"],
        "records": ["5", "{a: 1}"],
    }[k]
    cases = [(v, v) for v in whole]
    if k == "rgb_list":  # a bad colour in the list: the error names that entry
        cases += [("[[0, 0]]", "[0, 0]"), ("[[0, 0, 256]]", "[0, 0, 256]")]
    if k == "records":
        cases.append(("[5]", "5"))
    return cases


def allowed_texts(p: Param) -> list[str]:
    """What an error about `p` may name as allowed: its own rule, or, for an entry of a list,
    the entry's."""
    if p.kind == "records":
        return [p.allowed(), "keys " + ", ".join(q.name for q in p.item.params)]
    if p.kind == "rgb_list":
        return [p.allowed(), "[r, g, b] with integers 0..255"]
    return [p.allowed()]


@dataclass(frozen=True)
class Outcome:
    code: int
    err: str  # what the command printed on stderr


def run_case(key: Key, value: str, scratch: Path) -> Outcome:
    """`taichi-pbf run patch.yaml --set KEY=VALUE` in this process; its exit code and stderr.
    The case's own --set comes last so that it wins; a case that were accepted would run one
    frame into a folder that cannot be made (and so fail the check, not hang)."""
    from taichi_pbf.cli import main

    config = scratch / "patch.yaml"
    if not config.exists():
        # The defaults are the patch (configs/patch.yaml only restates them); a small file
        # keeps the pure-Python YAML parse out of the thousand cases' time.
        config.write_text("output:\n  frames: 1\nrender:\n  gif: false\n")
    argv = ["run", str(config), "--quiet", "--out", str(scratch / "never" / "made")]
    for s in key.setup:
        argv += ["--set", s]
    argv += ["--set", f"{key.key}={value}"]
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            code = main(argv)
        except SystemExit as exit_:  # argparse
            code = exit_.code if isinstance(exit_.code, int) else 1
    return Outcome(code, err.getvalue())


def expected_values(value: str) -> list[str]:
    """How an error message may write `value` (YAML text, as --set parses it)."""
    from taichi_pbf.config import parse_override

    _, parsed = parse_override(f"x={value}")
    shown = [_fmt(parsed)]
    if isinstance(parsed, str):  # YAML 1.1 reads 1e308 (no dot) as a string; so does --set
        try:
            parsed = float(parsed)
        except ValueError:
            return shown
    if isinstance(parsed, (int, float)) and not isinstance(parsed, bool):
        shown.append(_fmt(parsed))
        try:
            shown.append(_fmt(float(parsed)))
        except OverflowError:
            pass
    return shown


def problems(key: Key, bad: str, outcome: Outcome) -> list[str]:
    """What is wrong with an outcome: not exit 2, not one line, a traceback, or a line that
    does not name the key, the value and what is allowed."""
    err = outcome.err
    line = err.strip()
    found = []
    if outcome.code != 2:
        found.append(f"exit code {outcome.code}")
    if err.count("\n") != 1 or "\n" in line:
        found.append(f"{err.count(chr(10))} lines")
    if "Traceback" in err:
        found.append("a traceback")
    if not line.startswith(f"taichi-pbf: error: {key.shown}"):
        found.append("the key is not named first")
    if not any(f": {v} " in line or line.endswith(f", got {v}")
               for v in expected_values(bad)):
        found.append("the value is not named")
    if not any(a in line for a in allowed_texts(key.param)):
        found.append(f"the allowed range ({key.param.allowed()}) is not named")
    return found


def table(rows) -> str:
    lines = [
        "# Config fuzz: every parameter, the bad values tried, the error given",
        "",
        "Generated by `python scripts/config_fuzz.py > docs/config_fuzz.md`; "
        "tests/test_config_fuzz.py runs the same cases and checks this file is current. Each "
        "row is `taichi-pbf run patch.yaml --set KEY=VALUE` on the default config (the patch; "
        "VALUE read as YAML, as "
        "`--set` reads it; a record's field is tried in the list's first entry). Every case "
        "must exit with code 2 and print exactly one line naming the key, the value and what "
        "is allowed, with no traceback; the last column says `ok` when it did.",
        "",
        f"{len({r[0].key for r in rows})} parameters, {len(rows)} cases, "
        f"{sum(1 for r in rows if not r[3])} ok.",
        "",
        "| key | allowed | value tried | exit | error printed | check |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for key, value, outcome, found in rows:
        text = outcome.err.strip().replace("|", "\\|").replace("\n", " / ")
        text = text.removeprefix("taichi-pbf: error: ")
        check = "ok" if not found else "**" + "; ".join(found) + "**"
        v = value.replace("|", "\\|")
        if len(v) > 24:
            v = v[:10] + f"...({len(v)} chars)"
        lines.append(f"| `{key.shown}` | {key.param.allowed()} | `{v}` | {outcome.code} | "
                     f"{text} | {check} |")
    return "\n".join(lines) + "\n"


def run_all() -> list[tuple[Key, str, Outcome, list[str]]]:
    """Every case: (key, the value tried, its outcome, what is wrong with it)."""
    from taichi_pbf import cli

    rows = []
    built = cli.parser  # argparse takes most of a case's time: build the parser once
    cli.parser = functools.cache(built)
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for key in keys():
                for value, bad in bad_values(key.param):
                    outcome = run_case(key, value, Path(tmp))
                    rows.append((key, value, outcome, problems(key, bad, outcome)))
    finally:
        cli.parser = built
    return rows


def main() -> int:
    rows = run_all()
    sys.stdout.write(table(rows))
    return 0 if all(not r[3] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
