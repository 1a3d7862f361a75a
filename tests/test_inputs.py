"""Every file a user hands in (config, sweep spec and its base, trace CSV, ledmap, validation
case and reference table) and every `--set` value: whatever is wrong with it ends in exit 2 and
one line naming the file, before a simulation is built."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from taichi_pbf import inputs
from taichi_pbf.cli import main
from taichi_pbf.config import Config
from taichi_pbf.errors import ConfigError
from taichi_pbf.gravity import gravity_source
from taichi_pbf.run import led_stage
from taichi_pbf.validate.cases import load_case, load_reference

ROOT = Path(__file__).resolve().parents[1]
PATCH = str(ROOT / "configs" / "patch.yaml")


def _binary(p: Path, limit: int):
    p.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR")


def _latin1(p: Path, limit: int):
    p.write_bytes("# Gr\u00f6\u00dfe\nsim: {h: 1}\n".encode("latin-1"))


def _empty(p: Path, limit: int):
    p.write_text("")


def _folder(p: Path, limit: int):
    p.mkdir()


def _loop(p: Path, limit: int):
    other = p.with_name(p.name + ".other")
    os.symlink(other, p)
    os.symlink(p, other)


def _dangling(p: Path, limit: int):
    os.symlink(p.with_name("nowhere"), p)


def _huge(p: Path, limit: int):
    with open(p, "wb") as f:  # sparse: no disk is used, and nothing may read it
        f.truncate(limit + 1)


def _fifo(p: Path, limit: int):
    os.mkfifo(p)  # reading it would block forever


BAD = {  # how to spoil a file -> what the one line must say
    "binary": (_binary, "a binary file (NUL byte at offset 8)"),
    "latin1": (_latin1, "not a UTF-8 text file (byte 4 is 0xf6)"),
    "empty": (_empty, "is empty"),
    "folder": (_folder, "is a folder, not a"),
    "symlink loop": (_loop, "symlink loop"),
    "dangling symlink": (_dangling, "a symlink to nothing"),
    "absurdly large": (_huge, "is too large for a"),
    "fifo": (_fifo, "not a regular file"),
}


def _one_line(err: str) -> str:
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert err.startswith("taichi-pbf: error: "), err
    return err


def _config_cli(path, tmp_path, capsys):
    code = main(["run", str(path), "--out", str(tmp_path / "o"), "--quiet"])
    return code, _one_line(capsys.readouterr().err)


def _spec_cli(path, tmp_path, capsys):
    code = main(["sweep", str(path), "--out", str(tmp_path / "o"), "--quiet"])
    return code, _one_line(capsys.readouterr().err)


def _base_cli(path, tmp_path, capsys):
    spec = tmp_path / "spec.yaml"
    spec.write_text(f"base: {path}\ngrid:\n  sim.iterations: [2, 3]\n")
    code = main(["sweep", str(spec), "--out", str(tmp_path / "o"), "--quiet"])
    return code, _one_line(capsys.readouterr().err)


def _trace_api(path, tmp_path, capsys):
    cfg = Config({"gravity": {"source": "trace", "trace": str(path)}})
    with pytest.raises(ConfigError) as info:
        gravity_source(cfg)
    return 2, f"taichi-pbf: error: {info.value}\n"


def _ledmap_api(path, tmp_path, capsys):
    cfg = Config({"leds": {"ledmap": str(path)}})
    with pytest.raises(ConfigError) as info:
        led_stage(cfg)
    assert str(info.value).startswith("leds.ledmap: ")
    return 2, f"taichi-pbf: error: {info.value}\n"


def _case_api(path, tmp_path, capsys):
    with pytest.raises(ConfigError) as info:
        load_case("dam_break", path.parents[1])
    return 2, f"taichi-pbf: error: {info.value}\n"


KINDS = {  # input -> (where the file goes, its size limit, how it is read)
    "config": ("c.yaml", inputs.MAX_CONFIG_BYTES, _config_cli),
    "sweep spec": ("s.yaml", inputs.MAX_CONFIG_BYTES, _spec_cli),
    "sweep base": ("b.yaml", inputs.MAX_CONFIG_BYTES, _base_cli),
    "trace": ("t.csv", inputs.MAX_TRACE_BYTES, _trace_api),
    "ledmap": ("m.json", inputs.MAX_LEDMAP_BYTES, _ledmap_api),
    "validation case": ("v/dam_break/case.yaml", inputs.MAX_CONFIG_BYTES, _case_api),
}


# An empty trace has a message of its own (below, and in test_gravity).
@pytest.mark.parametrize("kind,bad", [(k, b) for k in KINDS for b in BAD
                                      if (k, b) != ("trace", "empty")])
def test_a_spoilt_file_is_one_line_naming_it(tmp_path, capsys, kind, bad):
    name, limit, read = KINDS[kind]
    spoil, message = BAD[bad]
    path = tmp_path / name
    path.parent.mkdir(parents=True, exist_ok=True)
    spoil(path, limit)
    code, err = read(path, tmp_path, capsys)
    assert code == 2
    assert str(path) in err and message in err, err
    assert not (tmp_path / "o").exists(), "an output folder was made for bad input"


def test_an_empty_trace_keeps_its_own_message(tmp_path):
    (tmp_path / "t.csv").write_text("")
    with pytest.raises(ConfigError, match="empty trace: expected a header line"):
        gravity_source(Config({"gravity": {"source": "trace", "trace": "t.csv"}},
                              base_dir=tmp_path))


def test_comments_only_config_and_spec_are_errors_and_braces_give_the_defaults(tmp_path,
                                                                             capsys):
    (tmp_path / "c.yaml").write_text("# nothing here yet\n")
    code, err = _config_cli(tmp_path / "c.yaml", tmp_path, capsys)
    assert code == 2 and "holds only comments (write {} for all defaults)" in err
    (tmp_path / "s.yaml").write_text("# nothing\n")
    code, err = _spec_cli(tmp_path / "s.yaml", tmp_path, capsys)
    assert code == 2 and "s.yaml: the sweep spec holds only comments" in err
    from taichi_pbf.config import load_config

    (tmp_path / "d.yaml").write_text("{}\n")
    assert load_config(tmp_path / "d.yaml") == Config()


def test_an_empty_validation_case_is_an_error_but_a_missing_one_means_defaults(tmp_path):
    (tmp_path / "dam_break").mkdir()
    case, solver = load_case("dam_break", tmp_path)  # no case.yaml: the declared defaults
    assert case.to_dict() == load_case("dam_break", tmp_path / "elsewhere")[0].to_dict()
    (tmp_path / "dam_break" / "case.yaml").write_text("\n")
    with pytest.raises(ConfigError, match="case.yaml: the validation case is empty"):
        load_case("dam_break", tmp_path)


@pytest.mark.parametrize("body,message", [
    ("T,Z\n0,1\n0.5,x\n", "expected rows of two finite numbers T,Z"),
    ("T,Z\n0,1,2\n", "expected rows of two finite numbers T,Z"),
    ("T,Z\n0,nan\n", "expected rows of two finite numbers T,Z"),
    ("\x00", "a binary file"),
])
def test_a_broken_reference_table_is_one_line(tmp_path, body, message):
    (tmp_path / "dam_break").mkdir()
    (tmp_path / "dam_break" / "reference.csv").write_text(body)
    with pytest.raises(ConfigError, match=message) as info:
        load_reference(tmp_path)
    assert "reference.csv" in str(info.value) and "\n" not in str(info.value)


def test_nested_aliases_and_deep_nesting_are_refused_quickly(tmp_path, capsys):
    lines = ["a0: &a0 [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]"]
    for i in range(1, 10):  # 10^10 values once expanded
        lines.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]")
    (tmp_path / "lol.yaml").write_text("\n".join(lines) + "\n")
    code, err = _config_cli(tmp_path / "lol.yaml", tmp_path, capsys)
    assert code == 2 and "values once its aliases are expanded" in err
    (tmp_path / "deep.yaml").write_text("[" * 50000 + "]" * 50000 + "\n")
    code, err = _config_cli(tmp_path / "deep.yaml", tmp_path, capsys)
    assert code == 2 and "nested too deeply" in err
    spec = tmp_path / "spec.yaml"
    spec.write_text("\n".join(lines) + "\n")
    code, err = _spec_cli(spec, tmp_path, capsys)
    assert code == 2 and "values once its aliases are expanded" in err


def test_set_values_that_are_not_text_or_not_sane_are_one_line(tmp_path, capsys):
    bomb = "&a [1,1,1,1,1,1,1,1,1,1]"
    out = str(tmp_path / "o")
    cases = [
        (["--set", "sim.h"], "--set sim.h: expected key=value"),
        (["--set", "sim.h=[[[[[[[[[[1]]]]]]]]]]"], "sim.h: [[[[...]]]] is not a number"),
        (["--set", "sim.h=" + "9" * 400], "sim.h: an integer of about 400 digits is out of"),
        (["--set", "sim.h=" + bomb], "sim.h: "),
        (["--set", "sim.h=" + "x" * 1_000_000], "sim.h: 'xxxxxxxx"),
        (["--set", "=1"], "a key path is section.key"),
    ]
    for extra, message in cases:
        code = main(["run", PATCH, "--out", out, "--quiet", *extra])
        err = _one_line(capsys.readouterr().err)
        assert code == 2 and message in err and len(err) < 400, (extra, err)
    assert not Path(out).exists()


def test_set_values_with_bytes_that_are_not_utf8_end_in_one_line(tmp_path):
    # argv bytes that are not UTF-8 reach Python as lone surrogates; printing them must not
    # raise a UnicodeEncodeError of its own.
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    for arg in (b"sim.arch=\xff", b"gravity.trace=\xff.csv", b"\xff.h=1"):
        extra = [b"--set", b"gravity.source=trace"] if b"trace" in arg else []
        proc = subprocess.run([sys.executable.encode(), b"-m", b"taichi_pbf", b"run",
                               PATCH.encode(), b"--quiet", b"--out", str(tmp_path).encode(),
                               *extra, b"--set", arg], capture_output=True, cwd=ROOT, env=env,
                              timeout=120)
        err = proc.stderr.decode("utf-8", "replace")
        assert proc.returncode == 2, err
        assert err.count("\n") == 1 and "Traceback" not in err, err


def test_an_unreadable_config_is_one_line(tmp_path):
    path = tmp_path / "secret.yaml"
    path.write_text("sim: {h: 1}\n")
    path.chmod(0)
    cmd = [sys.executable, "-m", "taichi_pbf", "run", str(path), "--quiet"]
    if os.geteuid() == 0:
        # root reads any file: drop the capabilities that let it, as an ordinary user is.
        capsh = shutil.which("capsh")
        if capsh is None:
            pytest.skip("running as root without capsh: no way to make a file unreadable")
        cmd = [capsh, "--drop=cap_dac_override,cap_dac_read_search", "--", "-c",
               " ".join(f"'{c}'" for c in cmd)]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=120,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr == f"taichi-pbf: error: {path}: cannot read it: permission denied\n"
