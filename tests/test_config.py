"""Parameter declarations: defaults, validation messages, overrides, schema, README sync."""

import json
from pathlib import Path

import pytest

from taichi_pbf.config import (
    SECTIONS,
    Config,
    json_schema,
    load_config,
    parse_override,
    readme_with_table,
)
from taichi_pbf.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]


def test_defaults_are_the_reference_firmware():
    s = Config().sim
    assert (s.box, s.h, s.mass, s.rest_density, s.dt, s.iterations) == ([8.0, 8.0], 1.0, 0.25,
                                                                         1.0, 0.01, 2)
    assert (s.clamp, s.eps, s.tensile_k, s.tensile_n, s.tensile_dq, s.restitution) == (
        -0.005, 1e-6, 0.01, 4, 0.3, 0.4)
    b = Config().scene.blocks
    assert len(b) == 1 and b[0].origin == [1.0, 1.0] and b[0].count == [16, 8]
    assert b[0].spacing == 0.25
    assert Config().gravity.magnitude == 100.0


def test_patch_config_is_the_reference_solver():
    cfg = load_config(ROOT / "configs" / "patch.yaml")
    assert cfg.sim == Config().sim
    assert cfg.scene == Config().scene


@pytest.mark.parametrize("raw, message", [
    ({"leds": {"start": "top-centre"}},
     "leds.start: 'top-centre' is not one of top-left, top-right, bottom-left, bottom-right"),
    ({"sim": {"hh": 1}}, "sim.hh: unknown key (did you mean 'h'?)"),
    ({"simm": {}}, "simm: unknown section (did you mean 'sim'?)"),
    ({"sim": {"dt": -1}}, "sim.dt: -1.0 is out of range: allowed is a number in [1e-06, 1]"),
    ({"sim": {"iterations": "many"}}, "sim.iterations: 'many' is not an integer in [1, 100]"),
    ({"sim": {"iterations": 2.5}}, "sim.iterations: 2.5 is not an integer"),
    ({"sim": {"box": [8]}}, "sim.box: [8] is not [x, y] numbers"),
    ({"leds": {"serpentine": "yes"}}, "leds.serpentine: 'yes' is not true or false"),
    ({"leds": {"color": [0, 300, 0]}}, "leds.color: [0, 300, 0] is not [r, g, b]"),
    ({"scene": {"blocks": [{"origin": [1, 1], "cuont": [2, 2]}]}},
     "scene.blocks[0].cuont: unknown key (did you mean 'count'?)"),
    ({"scene": {"blocks": [{"count": [100, 100]}]}}, "outside the 8 x 8 box"),
    ({"scene": {"blocks": [], "fills": [{"n": 100000}]}},
     "scene.fills[0].n: 100000 particles do not fit the region at rest density"),
    ({"scene": {"blocks": [{"origin": [0, 0], "count": [32, 32], "spacing": 0.2}]}},
     "scene: 1024 particles do not fit the 8 x 8 box at rest density (at most 256)"),
    ({"gravity": {"source": "keyframes"}}, "gravity.keyframes: source is keyframes but no"),
    ({"leds": {"on_level": 0.1, "off_level": 0.3}}, "leds.off_level: 0.3 is above"),
])
def test_bad_values_name_the_key_path_and_what_is_allowed(raw, message):
    with pytest.raises(ConfigError) as err:
        Config(raw)
    text = str(err.value)
    assert message in text
    assert "\n" not in text


def test_overrides_use_key_paths_and_yaml_values(tmp_path):
    cfg = load_config(ROOT / "configs" / "patch.yaml",
                      ["sim.iterations=4", "leds.color=[255, 0, 0]", "scene.blocks.0.jitter=0.1",
                       "render.dots=true"])
    assert cfg.sim.iterations == 4 and cfg.leds.color == [255, 0, 0]
    assert cfg.scene.blocks[0].jitter == 0.1 and cfg.render.dots is True
    assert parse_override("leds.colors=[[1, 2, 3]]") == ("leds.colors", [[1, 2, 3]])
    assert load_config(ROOT / "configs" / "patch.yaml", ["sim.eps=1e-4"]).sim.eps == 1e-4
    with pytest.raises(ConfigError, match="sim.hh: unknown key"):
        load_config(ROOT / "configs" / "patch.yaml", ["sim.hh=1"])
    with pytest.raises(ConfigError, match="not an index"):
        load_config(ROOT / "configs" / "patch.yaml", ["scene.blocks.3.jitter=0.1"])
    with pytest.raises(ConfigError, match="expected key=value"):
        load_config(ROOT / "configs" / "patch.yaml", ["sim.h"])


def test_malformed_yaml_names_the_line(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("sim:\n  h: 1.0\n  box: [8, 8\nleds:\n  width: 8\n")
    with pytest.raises(ConfigError, match=r"bad.yaml: line \d+, column \d+: malformed YAML"):
        load_config(bad)
    with pytest.raises(ConfigError, match="no such config file"):
        load_config(tmp_path / "missing.yaml")


def test_resolved_config_round_trips():
    cfg = Config({"sim": {"iterations": 3}, "gravity": {"source": "keyframes", "keyframes": [
        {"t": 0, "angle": -90}, {"t": 1, "angle": 0, "magnitude": 50}]}})
    again = Config(json.loads(json.dumps(cfg.to_dict())))
    assert again == cfg


def test_json_schema_covers_every_parameter():
    schema = json_schema()
    for s in SECTIONS:
        props = schema["properties"][s.name]["properties"]
        assert set(props) == {p.name for p in s.params}
    assert schema["properties"]["leds"]["properties"]["start"]["enum"][0] == "top-left"
    assert schema["properties"]["sim"]["properties"]["dt"]["maximum"] == 1.0
    json.dumps(schema)


def test_readme_parameter_reference_is_in_sync():
    text = (ROOT / "README.md").read_text()
    assert readme_with_table(text) == text, "run: taichi-pbf params --update README.md"


def test_config_errors_carry_the_key_path_apart_from_the_message():
    import pickle

    with pytest.raises(ConfigError) as err:
        Config({"scene": {"blocks": [{"count": [16, 0]}]}})
    e = err.value
    assert e.path == "scene.blocks[0].count[1]"
    assert str(e) == f"{e.path}: {e.detail}" and e.detail.startswith("0 is out of range")
    back = pickle.loads(pickle.dumps(e))  # as a worker process sends it back
    assert (back.path, back.detail, str(back)) == (e.path, e.detail, str(e))
    with pytest.raises(ConfigError) as err:  # a rule between parameters names its key too
        Config({"leds": {"on_level": 0.1, "off_level": 0.3}})
    assert err.value.path == "leds.off_level"
    assert ConfigError("no such file").path is None


def test_resolve_walks_declarations_and_copies_default_lists_before_a_write():
    from taichi_pbf.config import SCENE
    from taichi_pbf.params import resolve

    before = json.dumps(SCENE.param("blocks").default)
    assert resolve(SECTIONS, "scene.blocks[0].spacing").param.unit == "units"
    assert resolve(SECTIONS, "scene.blocks.0").param is None  # a whole record
    raw: dict = {}
    resolve(SECTIONS, "scene.blocks.0.spacing", raw).set(0.3)
    assert raw["scene"]["blocks"][0]["spacing"] == 0.3
    assert json.dumps(SCENE.param("blocks").default) == before  # the declaration is untouched
    for key, message in (("sim", "section.key"), ("simm.h", "unknown section 'simm'"),
                         ("sim.box.0", "sim.box is not a list of records"),
                         ("scene.blocks.x.spacing", "'x' is not an index")):
        with pytest.raises(ConfigError, match=message) as err:
            resolve(SECTIONS, key, {})
        assert err.value.path == key
