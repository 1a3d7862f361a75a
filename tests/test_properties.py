"""Property-based: configs made by mutating every declared parameter (walking
taichi_pbf.config.SECTIONS, records included) with wrong types, NaN/inf, negative and huge
numbers, wrong nested shapes and unknown keys either validate or raise one clean ConfigError
naming a key path; a config that validates has a finite resource estimate and round-trips.
Fixed seed (derandomize) and a small example budget: these tests take a few seconds."""

import math
import time
from pathlib import Path

import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from taichi_pbf import resources
from taichi_pbf.cli import main
from taichi_pbf.config import SECTIONS, Config
from taichi_pbf.errors import ConfigError
from taichi_pbf.params import Param

ROOT = Path(__file__).resolve().parents[1]
PATCH = str(ROOT / "configs" / "patch.yaml")
SECTION_NAMES = [s.name for s in SECTIONS]
SECONDS = 1.0  # the time bound of one validation, however odd the input

FAST = settings(derandomize=True, max_examples=300, deadline=None,
                suppress_health_check=[HealthCheck.too_slow])
MANY = settings(FAST, max_examples=800)


def declared() -> list[tuple[str, Param, Param | None]]:
    """(key path, param, record field) for every declared parameter and record field."""
    out = []
    for s in SECTIONS:
        for p in s.params:
            out.append((f"{s.name}.{p.name}", p, None))
            if p.kind == "records":
                out += [(f"{s.name}.{p.name}[0].{q.name}", p, q) for q in p.item.params]
    return out


PATHS = declared()

numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, -1, -1e-300, 1e-300, 1e300, -1e300, 2**31, 2**63, 2**64, 10**30,
                     -(10**30), 10**400]),
    st.integers(min_value=-(2**70), max_value=2**70),
)
scalars = st.one_of(numbers, st.booleans(), st.none(), st.text(max_size=12),
                    st.sampled_from(["nan", "inf", "-inf", "1e999", "0x10", "", "  ", "[1, 2]"]))
shapes = st.recursive(scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=6), inner, max_size=3)),
    max_leaves=8)


def _raw_for(path: str, param: Param, field: Param | None, value) -> dict:
    section, name = path.split(".")[0], param.name
    if field is None:
        return {section: {name: value}}
    return {section: {name: [{**param.item.defaults(), field.name: value}]}}


def _check_error(err: ConfigError) -> str:
    """One line that starts with a key path (an unknown section is named as given)."""
    message = str(err)
    assert "\n" not in message and 0 < len(message) < 600, message
    head = message.split(": ")[0]
    known = head.split(".")[0].split("[")[0] in SECTION_NAMES + ["config"]
    assert known or ": unknown section" in message, message
    return message


def _validate(raw):
    """Config(raw): the Config, or the clean error message; never anything else, never slow."""
    t0 = time.perf_counter()
    try:
        cfg = Config(raw)
    except ConfigError as err:
        result = _check_error(err)
    else:
        est = resources.estimate(cfg)
        assert math.isfinite(est.memory_bytes) and math.isfinite(est.disk_bytes)
        assert Config(cfg.to_dict()) == cfg  # what validates round-trips
        result = cfg
    assert time.perf_counter() - t0 < SECONDS
    return result


def _wrong_type(kind: str, value) -> bool:
    """Values no parameter of this kind accepts whatever its range: the error must name it."""
    if kind in ("float", "int"):
        return isinstance(value, (bool, list, dict)) or value is None
    if kind == "bool":
        return not isinstance(value, bool)
    if kind in ("str", "path"):
        return not isinstance(value, str)
    if kind in ("vec2", "ivec2", "rgb", "rgb_list", "records"):
        return not isinstance(value, list)
    return False


@MANY
@given(target=st.sampled_from(PATHS), value=shapes)
def test_one_mutated_parameter_validates_or_is_one_clean_line(target, value):
    path, param, field = target
    result = _validate(_raw_for(path, param, field, value))
    declared_param = field or param
    if isinstance(result, str) and _wrong_type(declared_param.kind, value) \
            and not (value is None and declared_param.nullable):
        # A record given as a wrong shape is named at the record, a field at the field.
        assert path in result or path.replace("[0]", "") in result, (path, value, result)


@FAST
@given(picks=st.lists(st.tuples(st.sampled_from(PATHS), numbers), min_size=2, max_size=6))
def test_several_extreme_numbers_at_once_validate_or_are_one_clean_line(picks):
    raw: dict = {}
    for (path, param, field), value in picks:
        section = raw.setdefault(path.split(".")[0], {})
        if field is None:
            section[param.name] = value
        else:
            records = section.get(param.name)
            if not (isinstance(records, list) and records and isinstance(records[0], dict)):
                records = section[param.name] = [param.item.defaults()]
            records[0][field.name] = value
    _validate(raw)


names = st.text(alphabet=st.characters(min_codepoint=33, max_codepoint=0x2FF), min_size=1,
                max_size=10)


@FAST
@given(where=st.sampled_from(["top", *SECTION_NAMES, "scene.blocks[0]", "gravity.keyframes[0]"]),
       key=names)
def test_unknown_keys_are_named_with_their_path(where, key):
    if where == "top":
        raw, expected = {key: {}}, key
        known = SECTION_NAMES
    elif "[" in where:
        section, rest = where.split(".")
        param = next(s for s in SECTIONS if s.name == section).param(rest[:-3])
        raw = {section: {param.name: [{**param.item.defaults(), key: 1}]}}
        expected, known = f"{where}.{key}", [p.name for p in param.item.params]
    else:
        raw, expected = {where: {key: 1}}, f"{where}.{key}"
        known = [p.name for p in next(s for s in SECTIONS if s.name == where).params]
    if key in known:
        return
    message = _validate(raw)
    assert isinstance(message, str) and message.startswith(f"{expected}: unknown"), message


@FAST
@given(section=st.sampled_from(SECTION_NAMES), value=shapes)
def test_a_section_of_the_wrong_shape_is_named(section, value):
    if isinstance(value, dict) or value is None:
        return  # a mapping (or nothing) is the right shape; its keys are tested above
    message = _validate({section: value})
    assert message.startswith(f"{section}: expected a mapping"), message


@settings(derandomize=True, max_examples=30, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(target=st.sampled_from(PATHS), value=shapes)
def test_the_cli_gives_exit_2_and_one_line(capsys, target, value):
    path, param, field = target
    if field is not None:
        path = path.replace("[0]", ".0")
    text = yaml.safe_dump(value, default_flow_style=True, width=10**6).strip()
    if text.endswith("..."):  # PyYAML's end-of-document mark after a bare scalar
        text = text[:-3].strip()
    # An --out under /proc can never be made: even a valid mutation ends at exit 2, unrun.
    code = main(["run", PATCH, "--quiet", "--out", "/proc/taichi-pbf-never", "--set",
                 f"{path}={text}"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and err.startswith("taichi-pbf: error: "), err
