"""`taichi-pbf tune`: a study killed and resumed asks the same trials as an unkilled one, best.yaml
runs (and reproduces its trial's figures), the outputs, spec errors in one line, and a Dask
LocalCluster with two workers sharing one study without running a trial twice."""

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import yaml

from taichi_pbf.cli import main as cli_main
from taichi_pbf.errors import ConfigError
from taichi_pbf.tune import load_tune_spec, run_tune
from taichi_pbf.tune import study as study_mod

ROOT = Path(__file__).resolve().parents[1]
PATCH = ROOT / "configs" / "patch.yaml"

# 45 frames (0.75 s): the look metrics have steady frames from 0.5 s on.
SPEC = {
    "base": str(PATCH),
    "set": {"output.frames": 45, "render.gif": False},
    "params": {"sim.tensile_k": {"range": [0.0, 0.05]}, "sim.iterations": {"range": [1, 3]},
               "sim.restitution": {"range": [0.2, 0.8]}},
    "objectives": [{"metric": "splash_rate", "goal": "max"},
                   {"metric": "surface_noise", "goal": "min"}],
    "constraints": [{"metric": "regime", "equals": "liquid"},
                    {"metric": "frame_ms", "board": "blackpill-f401", "max": 30.0}],
    "seed": 3, "trials": 12, "batch_size": 4,
    "front": {"count": 2, "height": 32}, "contact": {"size": 32, "frames": 3},
}


def trials_of(result):
    return [(t.number, t.state.name, dict(t.params), t.values) for t in
            sorted(result.trials, key=lambda t: t.number)]


@pytest.fixture(scope="module")
def unkilled(tmp_path_factory):
    out = tmp_path_factory.mktemp("tune") / "a"
    return run_tune(load_tune_spec(SPEC, name="t"), out, progress=False)


def test_a_killed_tune_resumes_with_the_trials_of_an_unkilled_one(unkilled, tmp_path,
                                                                  monkeypatch):
    spec = load_tune_spec(SPEC, name="t")
    real = study_mod._Local.map
    calls = []

    def dies_in_the_second_batch(self, cfgs, varying=()):
        calls.append(len(cfgs))
        if len(calls) == 2:
            raise KeyboardInterrupt  # as Ctrl-C or a kill would, with batch 2 asked
        return real(self, cfgs, varying)

    monkeypatch.setattr(study_mod._Local, "map", dies_in_the_second_batch)
    with pytest.raises(KeyboardInterrupt):
        run_tune(spec, tmp_path / "b", progress=False, report=False)
    monkeypatch.setattr(study_mod._Local, "map", real)
    resumed = run_tune(spec, tmp_path / "b", progress=False, report=False)
    assert resumed.adopted == 4 and resumed.ran == 8  # batch 2 redone, batch 3 asked: 4 + 4
    assert trials_of(resumed) == trials_of(unkilled)
    assert all(t.state.name == "COMPLETE" for t in resumed.trials)
    again = run_tune(spec, tmp_path / "b", progress=False, report=False)
    assert again.ran == 0 and trials_of(again) == trials_of(unkilled)  # nothing redone


def test_outputs_and_best_yaml_runs_with_its_trials_figures(unkilled, tmp_path):
    out = unkilled.out
    for name in ("study.db", "trials.csv", "trials.json", "pareto.png", "report.md",
                 "best.yaml", "front/contact.png", "front/contact.gif"):
        assert (out / name).is_file(), name
    assert unkilled.chosen in unkilled.front
    rows = json.loads((out / "trials.json").read_text())["trials"]
    assert [r["trial"] for r in rows] == list(range(12))
    assert {r["trial"] for r in rows if r["front"]} == set(unkilled.front)
    # Shown (front.count = 2): the chosen trial, then the front's best other by the first
    # objective.
    trials = {t.number: t for t in unkilled.trials}
    sign = -1 if unkilled.spec.objectives[0]["goal"] == "max" else 1
    others = sorted((n for n in unkilled.front if n != unkilled.chosen),
                    key=lambda n: (sign * trials[n].values[0], n))
    for n in [unkilled.chosen, *others][:2]:
        assert (out / "best" / f"trial-{n:04d}.yaml").is_file()
        assert (out / "front" / f"trial-{n:04d}" / "field.gif").is_file()
    report = (out / "report.md").read_text()
    assert f"`best.yaml` is trial {unkilled.chosen}" in report
    # The check: each shown trial in 4 realisations, the trial's own figures first.
    check = json.loads((out / "check.json").read_text())
    assert check["replicas"] == 4 and set(check["trials"]) == {str(n) for n in
                                                                [unkilled.chosen, *others][:2]}
    mine = check["trials"][str(unkilled.chosen)]
    assert mine["of"] == 4 and 0 <= mine["held"] <= 4
    assert [o["values"][0] for o in mine["objectives"]] == trials[unkilled.chosen].values
    noise = mine["objectives"][1]["values"]  # surface_noise: another draw, another figure
    assert len(set(noise)) > 1, noise
    assert "## Checked in other realisations" in report
    best = yaml.safe_load((out / "best.yaml").read_text())
    chosen = next(t for t in unkilled.trials if t.number == unkilled.chosen)
    for key, v in chosen.params.items():
        section, name = key.split(".")
        assert best[section][name] == v
    run_dir = tmp_path / "run"
    assert cli_main(["run", str(out / "best.yaml"), "--out", str(run_dir), "--quiet"]) == 0
    summary = json.loads((run_dir / "metrics.json").read_text())["summary"]
    assert [summary["splash_rate"], summary["surface_noise"]] == chosen.values
    assert summary["regime"] == "liquid"
    assert cli_main(["firmware", str(out / "best.yaml"), "--out", str(tmp_path / "fw"),
                     "--no-measure"]) == 0
    assert (tmp_path / "fw" / "fluid_config.h").is_file()


BAD = [
    ("objectivs: []\n", "spec.yaml:2: objectivs: unknown tune key (did you mean 'objectives'?)"),
    ("params:\n  sim.tensil_k: {range: [0, 1]}\n",
     "spec.yaml:3: params.sim.tensil_k: unknown key (did you mean 'tensile_k'?)"),
    ("params:\n  sim.iterations: {range: [0, 3]}\n",
     "spec.yaml:3: params.sim.iterations: 0 is out of range: allowed is an integer in [1, 100]"),
    ("params:\n  leds.mode: {range: [0, 3]}\n",
     "spec.yaml:3: params.leds.mode.range: leds.mode is one of"),
    ("objectives:\n  - {metric: splash, goal: max}\n",
     "spec.yaml:3: objectives[0].metric: 'splash' is not one of"),
    ("constraints:\n  - {metric: regime, min: 1}\n",
     "spec.yaml:3: constraints[0]: regime is a word: give equals: one of liquid, spray, clumped"),
    ("constraints:\n  - {metric: frame_ms, board: blackpil-f401, max: 13}\n",
     "spec.yaml:3: constraints[0].board: 'blackpil-f401' is not a board (did you mean "
     "'blackpill-f401'?)"),
    ("batch_size: 0\n", "spec.yaml:2: batch_size: 0 is out of range"),
    ("check:\n  replicas: 0\n",
     "spec.yaml:3: check.replicas: 0 is out of range: allowed is an integer in [1, 64]"),
]


@pytest.mark.parametrize("extra,message", BAD)
def test_spec_errors_are_one_line_naming_file_line_and_key(tmp_path, capsys, extra, message):
    good = {"base": str(PATCH), "params": {"sim.tensile_k": {"range": [0.0, 0.05]}},
            "objectives": [{"metric": "splash_rate", "goal": "max"}]}
    head = extra.split(":", 1)[0]
    text = f"base: {PATCH}\n" + extra + "".join(
        yaml.safe_dump({k: good[k]}, default_flow_style=None) for k in ("params", "objectives")
        if k != head)
    spec = tmp_path / "spec.yaml"
    spec.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_tune_spec(spec)
    assert str(err.value).startswith(message), (str(err.value), text)
    assert "\n" not in str(err.value)
    assert cli_main(["tune", str(spec), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0] == f"taichi-pbf: error: {err.value}"


def test_loading_a_tune_spec_imports_neither_taichi_nor_optuna(tmp_path):
    p = tmp_path / "spec.yaml"
    p.write_text(yaml.safe_dump(SPEC))
    code = textwrap.dedent(f"""
        import sys
        from taichi_pbf.tune import load_tune_spec
        load_tune_spec({str(p)!r})
        print("taichi" in sys.modules, "optuna" in sys.modules)
    """)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert res.stdout.split() == ["False", "False"]


def test_dask_two_workers_share_one_study_without_duplicate_trials(tmp_path):
    spec = load_tune_spec(dict(SPEC, trials=8, batch_size=8), name="d")
    url = f"sqlite:///{tmp_path / 'shared.db'}"  # any SQLAlchemy URL: here another file
    result = run_tune(spec, tmp_path / "d", executor="dask", workers=2, progress=False,
                      report=False, storage=url)
    assert result.storage == url and (tmp_path / "shared.db").is_file()
    done = [t for t in result.trials if t.state.name == "COMPLETE"]
    assert len(result.trials) == 8 == len(done)
    assert sorted(t.number for t in done) == list(range(8))
    params = [tuple(sorted(t.params.items())) for t in done]
    assert len(set(params)) == len(params)  # no trial asked twice
    workers = [t.user_attrs["metrics"]["worker"] for t in done]
    assert len(set(workers)) == 2  # both workers ran trials, each trial once


def test_a_tune_killed_with_sigkill_resumes_with_the_same_trials(unkilled, tmp_path):
    """The real thing: a `taichi-pbf tune` process killed (SIGKILL) while its second batch
    runs; the trials its dead process left RUNNING are finished by the next tune."""
    import os
    import signal
    import sqlite3
    import time

    spec = tmp_path / "t.yaml"  # the study is named after the file, as the fixture's is "t"
    spec.write_text(yaml.safe_dump(SPEC))
    out = tmp_path / "k"
    proc = subprocess.Popen([sys.executable, "-m", "taichi_pbf", "tune", str(spec), "--out",
                             str(out), "--quiet"], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    db, state = out / "study.db", {}
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if db.exists():
                try:
                    with sqlite3.connect(db, timeout=1) as c:
                        state = dict(c.execute("select state, count(*) from trials "
                                               "group by state").fetchall())
                        asked = c.execute("select count(*) from trial_params p join trials t "
                                          "on p.trial_id = t.trial_id where t.state = "
                                          "'RUNNING'").fetchone()[0]
                except sqlite3.Error:
                    state, asked = {}, 0
                # Batch 2 wholly asked (all its parameters stored) and running: kill it.
                if state.get("COMPLETE") == 4 and state.get("RUNNING") == 4 and asked == 12:
                    os.kill(proc.pid, signal.SIGKILL)
                    break
            time.sleep(0.01)
    finally:
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL, state
    resumed = run_tune(load_tune_spec(spec), out, progress=False, report=False)
    assert resumed.adopted == 4
    assert trials_of(resumed) == trials_of(unkilled)


def test_the_samplers_see_each_trials_constraints_and_nsga2_generations_advance(unkilled):
    """What Optuna's samplers read is what the tune stored: each complete trial's constraints
    (FrozenTrial.constraints, which TPE and NSGA-II rank infeasible trials by) and, although a
    fresh NSGA-II sampler is made for every batch, one generation per batch (not generation 0
    again and again: the generation lives in the trials)."""
    done = [t for t in unkilled.trials if t.state.name == "COMPLETE"]
    assert len(done) == 12
    for t in done:
        assert list(t.constraints.values()) == t.user_attrs["constraints"]
        assert t.user_attrs["constraints"][0] in (0.0, 1.0)  # regime: holds / does not
    assert unkilled.spec.sampler_name == "nsga2"
    gens = [t.system_attrs["NSGAIISampler:generation"] for t in sorted(done, key=lambda t:
                                                                      t.number)]
    assert gens == [n // 4 for n in range(12)]  # batches of 4: generations 0, 1, 2


def test_the_shipped_tune_spec_judges_the_whole_script_at_the_patchs_step():
    from taichi_pbf.config import load_config
    from taichi_pbf.firmware.cost import frame_ms

    spec = load_tune_spec(ROOT / "configs" / "tune_splash.yaml")
    assert spec.sampler_name == "tpe" and spec.batch_size == 64 and len(spec.space) == 9
    assert {c["metric"] for c in spec.constraints} >= {"regime", "frame_ms", "surface_noise",
                                                       "squish"}
    budget = next(c for c in spec.constraints if c["metric"] == "frame_ms")
    assert budget["board"] == "blackpill-f401" and budget["max"] == pytest.approx(16.7 * 0.8,
                                                                                  abs=0.1)
    # A trial runs the patch's whole tilt script (the window the maker watches) at its dt.
    patch = load_config(PATCH)
    trial = spec.config({s.key: s.lo if s.how != "choices" else s.values[0]
                         for s in spec.space})
    assert trial.output.frames == patch.output.frames == 420
    assert trial.sim.dt == patch.sim.dt
    # And the default patch itself is within the budget that the spec asks for.
    assert frame_ms(patch)["worst_ms"] <= budget["max"]


def test_the_report_flags_a_choice_that_breaks_a_constraint_in_another_realisation(unkilled):
    from taichi_pbf.tune.report import _check_md

    trials = {t.number: t for t in unkilled.trials}
    chosen = trials[unkilled.chosen]
    mine = unkilled.checked[unkilled.chosen]
    assert "**Flag:**" not in "\n".join(_check_md(unkilled.spec, [chosen], chosen,
                                                  {chosen.number: dict(mine, held=4,
                                                                       broken=[])}))
    broke = dict(mine, held=3, broken=["surface_noise"])
    text = "\n".join(_check_md(unkilled.spec, [chosen], chosen, {chosen.number: broke}))
    assert f"| {chosen.number} ★ |" in text and "3 of 4 (broke surface_noise)" in text
    assert (f"**Flag:** the chosen trial {chosen.number} breaks surface_noise in 1 of its 4 "
            "realisations") in text


def test_a_realisation_moves_only_the_starting_particles_and_by_the_jitter():
    import numpy as np

    from taichi_pbf.config import load_config
    from taichi_pbf.scene import initial_positions
    from taichi_pbf.tune.spec import realisation

    cfg = load_config(PATCH)
    assert realisation(cfg, 0, 1e-4) is cfg
    a, b = realisation(cfg, 1, 1e-4), realisation(cfg, 2, 1e-4)
    strip = ("scene",)
    for c in (a, b):
        assert {k: v for k, v in c.to_dict().items() if k not in strip} == \
            {k: v for k, v in cfg.to_dict().items() if k not in strip}
    p0, p1, p2 = (initial_positions(c) for c in (cfg, a, b))
    spacing = cfg.scene.blocks[0].spacing
    for p in (p1, p2):
        moved = np.abs(p - p0).max()
        assert 0 < moved <= 1e-4 * spacing
    assert not np.array_equal(p1, p2)  # another seed, another realisation
