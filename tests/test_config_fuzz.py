"""Every number of the config schema has a range on both sides, declared once, and every bad
value of every key is refused through the command line with exit code 2 and one line naming
the key, the value and the range (scripts/config_fuzz.py; its table is docs/config_fuzz.md)."""

import importlib.util
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from taichi_pbf.config import json_schema, load_config, parameter_table
from taichi_pbf.params import check_value

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("config_fuzz", ROOT / "scripts" / "config_fuzz.py")
fuzz = importlib.util.module_from_spec(_spec)
sys.modules["config_fuzz"] = fuzz  # dataclasses look their module up there
_spec.loader.exec_module(fuzz)


@pytest.fixture(scope="module")
def rows():
    return fuzz.run_all()


def test_every_number_has_a_range_on_both_sides_that_holds_its_default():
    numbers = [k for k in fuzz.keys() if k.param.kind in fuzz.NUMBER_KINDS]
    assert len(numbers) > 60  # the walk reaches the records' fields too
    schema = json_schema()["properties"]
    for k in numbers:
        p = k.param
        assert p.lo is not None and p.hi is not None, k.key
        assert math.isfinite(p.lo) and math.isfinite(p.hi) and p.lo <= p.hi, k.key
        if p.default is not None:  # the default itself passes the range (defaults unchanged)
            assert check_value(p, p.default, k.key) == p.default, k.key
        # the JSON schema carries the same bounds, for the top-level keys
        section, _, name = k.key.partition(".")
        if "." not in name:
            s = schema[section]["properties"][name]
            s = s.get("anyOf", [s])[0]
            s = s.get("items", s)
            assert (s["minimum"], s["maximum"]) == (p.lo, p.hi), k.key
        # and the README table says it (the table is generated from the same declaration)
        assert f"| {p.allowed()} |" in parameter_table(), k.key


def test_every_bad_value_of_every_key_is_exit_2_and_one_line_naming_key_value_range(rows):
    bad = [(k.key, v, o.code, o.err, found) for k, v, o, found in rows if found]
    assert not bad, bad[:5]
    tried = {}
    for k, v, _, _ in rows:
        tried.setdefault(k.key, []).append(v)
    assert set(tried) == {k.key for k in fuzz.keys()}  # every declared key
    for k in fuzz.keys():
        if k.param.kind in ("float", "int"):  # both sides, non-finite, huge, wrong type
            for v in (".nan", ".inf", "-.inf", "1e308", "-1e308", "abc", "[1, 2]"):
                assert v in tried[k.key], (k.key, v)
            assert len(fuzz._below_above(k.param)) >= 2, k.key
            assert all(v in tried[k.key] for v in fuzz._below_above(k.param)), k.key


def test_the_fuzz_table_in_docs_is_current(rows):
    text = (ROOT / "docs" / "config_fuzz.md").read_text()
    assert text == fuzz.table(rows), "run: python scripts/config_fuzz.py > docs/config_fuzz.md"


def test_the_reported_overflow_is_one_line_from_a_real_process():
    # The case: this was accepted, overflowed in float32 and "diverged at step 1".
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    for value in ("1e308",):
        r = subprocess.run([sys.executable, "-m", "taichi_pbf", "run",
                            str(ROOT / "configs" / "patch.yaml"), "--quiet",
                            "--set", f"sim.vorticity={value}"],
                           capture_output=True, text=True, timeout=120, cwd=ROOT, env=env)
        assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
        assert "Traceback" not in r.stderr and "Warning" not in r.stderr
        assert r.stderr.startswith("taichi-pbf: error: sim.vorticity: ")
        assert "a number in [0, 1000]" in r.stderr


def test_every_shipped_config_spec_and_tune_still_validates():
    from taichi_pbf.sweep.spec import load_spec
    from taichi_pbf.tune.spec import load_tune_spec

    seen = 0
    for path in sorted((ROOT / "configs").glob("*.yaml")):
        head = path.read_text()
        if "\nbase:" in "\n" + head and "\nobjectives:" in "\n" + head:
            load_tune_spec(path)
        elif "\nbase:" in "\n" + head:
            load_spec(path)
        else:
            load_config(path)
        seen += 1
    assert seen >= 10


def test_values_on_the_bounds_are_accepted():
    # The ranges are closed: each bound itself validates (no off-by-one refusals).
    for k in fuzz.keys():
        p = k.param
        if p.kind not in fuzz.NUMBER_KINDS:
            continue
        for bound in (p.lo, p.hi):
            value = bound if p.kind in ("float", "int") else [bound, bound]
            assert check_value(p, value, k.key) is not None, (k.key, bound)
