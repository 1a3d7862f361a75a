"""`taichi-pbf tune`: a study killed and resumed asks the same trials as an unkilled one, best.yaml
runs (and reproduces its trial's figures), the outputs, spec errors in one line, and a Dask
LocalCluster with two workers sharing one study without running a trial twice; every trial in
K realisations with common seeds as one batched simulation, scored by its statistics, the
pruner, duplicates, `tune report DIR` and `tune check` (the machinery; the shipped patch's own
10-draw check is `taichi-pbf tune check`, too slow for the suite)."""

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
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
    "seed": 3, "trials": 12, "batch_size": 4, "realisations": {"count": 2},
    "front": {"count": 2, "height": 32}, "contact": {"size": 32, "frames": 3},
    "check": {"replicas": 2},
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

    def dies_in_the_second_batch(self, cfgs, varying=(), trials=None, prune=None):
        calls.append(len(cfgs))
        if len(calls) == 2:
            raise KeyboardInterrupt  # as Ctrl-C or a kill would, with batch 2 asked
        return real(self, cfgs, varying, trials, prune)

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
    trials = {t.number: t for t in unkilled.trials}
    # The check: each shown trial (front.count = 2) in 2 fresh realisations, seeds the
    # search never saw; best.yaml the shown trial that held in all of them, if any.
    check = json.loads((out / "check.json").read_text())
    assert check["replicas"] == 2 and check["seed"] == 1000
    shown = [int(n) for n in check["trials"]]
    assert len(shown) == 2 and unkilled.chosen in shown and set(shown) <= set(unkilled.front)
    for n in shown:
        assert (out / "best" / f"trial-{n:04d}.yaml").is_file()
        assert (out / "front" / f"trial-{n:04d}" / "field.gif").is_file()
    held_all = [n for n in shown if check["trials"][str(n)]["held"] == 2]
    if held_all:
        assert unkilled.chosen in held_all
    mine = check["trials"][str(unkilled.chosen)]
    assert mine["of"] == 2 and mine["seeds"] == [1001, 1002] and 0 <= mine["held"] <= 2
    chosen = trials[unkilled.chosen]
    for o, st in zip(unkilled.spec.objectives, mine["objectives"], strict=True):
        assert len(st["trial"]) == 2 and len(st["values"]) == 2
        assert np.mean(st["trial"]) == pytest.approx(chosen.values[
            unkilled.spec.objectives.index(o)])  # the trial's figure: its realisations' mean
    noise = mine["objectives"][1]["trial"] + mine["objectives"][1]["values"]
    assert len(set(noise)) == 4, noise  # surface_noise: another draw, another figure
    report = (out / "report.md").read_text()
    assert f"`best.yaml` is trial {unkilled.chosen}" in report
    assert "## Checked in fresh realisations" in report
    assert "Every trial ran in 2 realisations" in report
    for png in ("history.png", "importances.png", "pareto.png", "front/contact.png"):
        assert (out / png).stat().st_size > 1000, png
    best = yaml.safe_load((out / "best.yaml").read_text())
    for key, v in chosen.params.items():
        section, name = key.split(".")
        assert best[section][name] == v
    run_dir = tmp_path / "run"
    assert cli_main(["run", str(out / "best.yaml"), "--out", str(run_dir), "--quiet"]) == 0
    summary = json.loads((run_dir / "metrics.json").read_text())["summary"]
    # best.yaml is the trial's config: its run is the trial's realisation 0, figure for figure.
    own = chosen.user_attrs["realisations"][0]
    assert own["seed"] is None and own["status"] == "done"
    assert [summary["splash_rate"], summary["surface_noise"]] == own["objectives"]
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
    ("check:\n  replicas: -1\n",
     "spec.yaml:3: check.replicas: -1 is out of range: allowed is an integer in [0, 64]"),
    ("realisations:\n  count: 0\n",
     "spec.yaml:3: realisations.count: 0 is out of range: allowed is an integer in [1, 64]"),
    ("constraints:\n  - {metric: squish, max: 0.03, quantile: 0}\n",
     "spec.yaml:3: constraints[0].quantile: 0.0 is out of range: allowed is a number in "
     "[0.01, 1]"),
    ("objectives:\n  - {metric: splash_rate, goal: max, stat: best}\n",
     "spec.yaml:3: objectives[0].stat: 'best' is not one of mean, median, worst"),
    ("check: {replicas: 4, seed: 0}\nrealisations: {count: 4, seed: 2}\n",
     "spec.yaml:2: check.seed: 0 makes the check's seeds 1..4 overlap the trials' 3..5"),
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
    assert spec.sampler_name == "tpe" and len(spec.space) == 8
    # Every trial in at least 4 realisations, each constraint in every one of them, the
    # check on seeds the search never saw.
    assert spec.realisations["count"] >= 4
    assert all(c["quantile"] == 1.0 for c in spec.constraints)
    trial_seeds = {x for x in spec.seeds() if x is not None}
    check_seeds = {spec.check["seed"] + r for r in range(1, spec.check["replicas"] + 1)}
    assert spec.check["replicas"] >= 4 and not trial_seeds & check_seeds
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
    broke = dict(mine, held=1, of=2, broken=["surface_noise"])
    text = "\n".join(_check_md(unkilled.spec, [chosen], chosen, {chosen.number: broke}))
    assert f"| {chosen.number} ★ |" in text and "1 of 2 (broke surface_noise)" in text
    assert (f"**Flag:** the chosen trial {chosen.number} breaks surface_noise in 1 of its 2 "
            "fresh realisations") in text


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
    assert realisation(cfg, 2, 1e-4, seed=1000).scene.seed == 1002  # the check's seeds
    np.testing.assert_array_equal(initial_positions(realisation(cfg, 2, 1e-4, seed=-1 + 1)),
                                  p2)


# --- realisations, statistics, the pruner, duplicates --------------------------------------


def test_a_trials_realisations_run_as_one_batched_simulation_with_common_seeds(tmp_path,
                                                                              monkeypatch):
    """K realisations a trial, all the batch's trials and realisations in one Simulation; the
    same K starts for every trial; the trial's figure is their mean, a constraint at quantile
    1 is the worst realisation's."""
    from taichi_pbf.solver import simulation

    made = []
    real_init = simulation.Simulation.__init__

    def counting(self, configs, **kw):
        made.append([c.scene.seed for c in configs])
        real_init(self, configs, **kw)

    monkeypatch.setattr(simulation.Simulation, "__init__", counting)
    spec = load_tune_spec(dict(SPEC, set={"output.frames": 12, "render.gif": False},
                               objectives=[{"metric": "splash_rate", "goal": "max"}],
                               constraints=[{"metric": "lit_mean", "min": 1.0}],
                               realisations={"count": 3, "seed": 20}, trials=2, batch_size=2,
                               sampler="tpe"), name="k")
    result = run_tune(spec, tmp_path / "k", progress=False, report=False)
    assert made == [[0, 21, 22, 0, 21, 22]]  # one launch: 2 trials x 3 realisations
    assert result.timings["simulations"] == 6
    for t in result.trials:
        reals = t.user_attrs["realisations"]
        assert [r["seed"] for r in reals] == [None, 21, 22]  # common random numbers
        assert t.values[0] == pytest.approx(np.mean([r["objectives"][0] for r in reals]))
        assert t.user_attrs["constraints"] == [max(r["constraints"][0] for r in reals)]
        assert t.user_attrs["metrics"]["lit_mean"] == pytest.approx(
            np.mean([r["summary"]["lit_mean"] for r in reals]))


def test_held_at_a_quantile_counts_whole_realisations():
    from taichi_pbf.tune.study import held_at, needed, statistic

    v = [-3.0, 1.0, -2.0, -0.5]  # holds in 3 of 4
    assert held_at(v, 1.0) == 1.0  # every realisation: broken
    assert held_at(v, 0.75) == -0.5 and held_at(v, 0.5) == -2.0  # 3 of 4, 2 of 4: holds
    assert needed(0.75, 4) == 3 and needed(0.7, 4) == 3 and needed(0.01, 4) == 1
    assert statistic([1.0, 5.0, 3.0], {"stat": "mean", "goal": "max"}) == 3.0
    assert statistic([1.0, 5.0, 3.0], {"stat": "worst", "goal": "max"}) == 1.0
    assert statistic([1.0, 5.0, 3.0], {"stat": "worst", "goal": "min"}) == 5.0
    assert statistic([1.0, 5.0, 2.0], {"stat": "median", "goal": "min"}) == 2.0


def test_a_margin_needs_the_realisations_mean_that_many_sd_inside_the_bound():
    from taichi_pbf.tune.study import held_at

    # surface_noise <= 8 measured 6, 7, 6, 7 (constraint values metric - bound): every one
    # holds, mean 6.5, sd 0.577; 2 sd inside the bound (7.65 <= 8) holds, 3 sd (8.23) not.
    v = [-2.0, -1.0, -2.0, -1.0]
    assert held_at(v, 1.0) == -1.0
    assert held_at(v, 1.0, 2.0) == pytest.approx(-1.5 + 2 * np.std(v, ddof=1))
    assert held_at(v, 1.0, 2.0) < 0 < held_at(v, 1.0, 3.0)
    # A realisation that breaks the bound still breaks it, whatever the margin.
    assert held_at([-5.0, -5.0, -5.0, 0.5], 1.0, 0.1) == 0.5
    spec = load_tune_spec({**SPEC, "constraints": [
        {"metric": "surface_noise", "max": 8.0, "margin_sd": 2.5}]})
    assert spec.constraints[0]["margin_sd"] == 2.5
    with pytest.raises(ConfigError, match=r"constraints\[0\]\.margin_sd: -1"):
        load_tune_spec({**SPEC, "constraints": [
            {"metric": "surface_noise", "max": 8.0, "margin_sd": -1}]})


def test_a_front_of_one_is_filled_from_the_next_fronts_for_the_check():
    from types import SimpleNamespace

    from taichi_pbf.tune.report import _layers

    spec = load_tune_spec({**SPEC, "objectives": [
        {"metric": "splash_rate", "goal": "max"}, {"metric": "led_splash", "goal": "max"}]})
    done = SimpleNamespace(name="COMPLETE")
    pts = {0: (5, 0.3), 1: (4, 0.2), 2: (3, 0.25), 3: (2, 0.1), 4: (1, 0.05)}
    trials = [SimpleNamespace(number=n, values=list(v), state=done, user_attrs={})
              for n, v in pts.items()]
    # Trial 0 dominates all: the front is [0]; then [1, 2], then [3], then [4].
    assert [t.number for t in _layers(spec, trials, 1)] == [0]
    assert [t.number for t in _layers(spec, trials, 3)] == [0, 1, 2]
    assert [t.number for t in _layers(spec, trials, 4)] == [0, 1, 2, 3]


class _FakeExecutor:
    """Records what a batch hands the executor; each realisation k of a call measures
    splash_rate k and surface_noise 5 + k."""

    def __init__(self):
        self.calls = []

    def map(self, cfgs, varying=(), trials=None, prune=None):
        self.calls.append({"seeds": [c.scene.seed for c in cfgs], "trials": trials,
                           "prune": prune})
        return [{"status": "done", "error": None, "worker": "fake", "clock": {"total": 0.0},
                 "summary": {"splash_rate": float(k), "surface_noise": 5.0 + k,
                             "regime": "liquid"}} for k in range(len(cfgs))]


def test_duplicates_are_not_run_again_and_over_budget_trials_not_at_all(tmp_path):
    import optuna

    from taichi_pbf.tune.study import _run_batch, distributions, open_study, prune_rules

    spec = load_tune_spec(dict(SPEC, realisations={"count": 3}, constraints=[
        {"metric": "surface_noise", "max": 6.5},
        {"metric": "frame_ms", "board": "blackpill-f401", "max": 10.0}]), name="dup")
    study = open_study(spec, f"sqlite:///{tmp_path / 'dup.db'}")
    dists = distributions(spec)
    a = {"sim.tensile_k": 0.01, "sim.iterations": 2, "sim.restitution": 0.5}
    over = dict(a, **{"sim.iterations": 3})  # 12.8 ms a frame on the F401: over 10
    asked = []
    for params in (a, a, over):
        study.enqueue_trial(params)
        t = study.ask(dists)
        asked.append((t.number, dict(t.params)))
    ex, timing = _FakeExecutor(), {"evaluate_s": 0.0, "ask_tell_s": 0.0, "simulations": 0,
                                   "duplicates": 0, "not_run": 0}
    rules = prune_rules(spec)
    assert [r["name"] for r in rules] == ["surface_noise"] and rules[0]["allowed"] == 0
    _run_batch(spec, study, ex, dists, rules, asked, timing)
    assert len(ex.calls) == 1 and ex.calls[0]["seeds"] == [0, 1, 2]  # trial 0 alone, 3 starts
    assert ex.calls[0]["trials"] == [[0, 1, 2]] and ex.calls[0]["prune"] == rules
    t0, t1, t2 = (study._storage.get_trial(study._storage.get_trial_id_from_study_id_trial_number(
        study._study_id, n)) for n, _ in asked)
    assert t0.state.name == "COMPLETE"
    assert t0.values == [1.0, 6.0]  # means of splash 0, 1, 2 and surface noise 5, 6, 7
    # surface_noise 5, 6, 7 against max 6.5 in every realisation: broken by 0.5
    assert t0.user_attrs["constraints"][0] == pytest.approx(0.5)
    assert t1.state.name == "COMPLETE" and t1.values == t0.values
    assert t1.user_attrs["duplicate_of"] == t0.number
    assert t2.state.name == "PRUNED" and "not run: breaks frame_ms" in t2.user_attrs["pruned"]
    assert t2.user_attrs["constraints"][1] > 0 and t2.constraints["1"] > 0  # what TPE ranks by
    assert timing["simulations"] == 3 and timing["duplicates"] == 1 and timing["not_run"] == 1
    # A later batch asking trial 0's parameters again runs nothing.
    study.enqueue_trial(a)
    t = study.ask(dists)
    _run_batch(spec, study, ex, dists, rules, [(t.number, dict(t.params))], timing)
    assert len(ex.calls) == 1
    again = study.trials[t.number]
    assert again.state == optuna.trial.TrialState.COMPLETE and again.values == t0.values


def test_the_pruner_stops_a_trial_only_when_a_realisation_cannot_meet_a_constraint():
    """Pruned at quantile 1: every realisation stopped once one of them cannot meet the
    constraint, the violation it reports no more than the violation its full run ends with;
    with a bound no realisation breaks, nothing is pruned and the figures are the run's."""
    from taichi_pbf.config import load_config
    from taichi_pbf.tune.spec import realisation
    from taichi_pbf.tune.study import evaluate

    base = load_config(PATCH, ["output.frames=45", "render.gif=false"])
    cfgs = [base, realisation(base, 1, 1e-4)]
    full = evaluate(cfgs, trials=[[0, 1]])
    noise = [o["summary"]["surface_noise"] for o in full]
    bound = 0.3 * min(noise)
    rule = {"name": "surface_noise", "metric": "surface_noise", "min": None, "max": bound,
            "equals": None, "allowed": 0}
    pruned = evaluate(cfgs, trials=[[0, 1]], prune=[rule])
    assert [o["status"] for o in pruned] == ["pruned", "pruned"]
    frame = int(pruned[0]["error"].split("frame ")[1].split(" ")[0])
    assert frame < 44 and "surface_noise cannot hold" in pruned[0]["error"]
    for o, v in zip(pruned, noise, strict=True):
        if o["violation"]:
            assert 0 < o["violation"][1] <= v - bound + 1e-12
    loose = dict(rule, max=10 * max(noise))
    kept = evaluate(cfgs, trials=[[0, 1]], prune=[loose])
    assert [o["status"] for o in kept] == ["done", "done"]
    assert [o["summary"]["surface_noise"] for o in kept] == noise


def test_tune_report_dir_writes_the_report_again_from_the_folder(unkilled, tmp_path):
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(unkilled.out, copy)
    for name in ("history.png", "importances.png", "pareto.png", "report.md", "best.yaml"):
        (copy / name).unlink()
    shutil.rmtree(copy / "front")
    assert cli_main(["tune", "report", str(copy), "--quiet"]) == 0
    for name in ("history.png", "importances.png", "pareto.png", "front/contact.png",
                 "best.yaml", "check.json"):
        assert (copy / name).stat().st_size > 100, name
    assert f"`best.yaml` is trial {unkilled.chosen}" in (copy / "report.md").read_text()
    assert cli_main(["tune", "report", str(tmp_path / "none"), "--quiet"]) == 2


def test_tune_check_compares_a_config_with_its_base_on_fresh_starts(tmp_path, capsys):
    from taichi_pbf.config import load_config

    base = load_config(PATCH, ["output.frames=45", "render.gif=false"])
    tuned = base.replace({"sim.tensile_k": 0.03})
    paths = {}
    for name, c in (("base", base), ("tuned", tuned)):
        paths[name] = tmp_path / f"{name}.yaml"
        paths[name].write_text(yaml.safe_dump(c.to_dict()))
    spec = tmp_path / "spec.yaml"
    spec.write_text(yaml.safe_dump(dict(SPEC, constraints=SPEC["constraints"] + [
        {"metric": "surface_noise", "max": 1000.0}])))
    out = tmp_path / "check"
    rc = cli_main(["tune", "check", str(paths["tuned"]), "--against", str(paths["base"]),
                   "--tune", str(spec), "--draws", "2", "--seed", "9000", "--out", str(out),
                   "--quiet"])
    res = json.loads((out / "check.json").read_text())
    assert rc == (0 if res["passed"] else 1)
    assert res["seeds"] == [9001, 9002] and len(res["rows"]) == 2 and res["need"] == 2
    rows = res["rows"]
    for k in ("splash_rate", "led_splash"):
        assert res["counts"]["splashier_" + k] == sum(r[k] > r["base_" + k] for r in rows)
    assert res["counts"]["liquid"] == sum(r["regime"] == "liquid" for r in rows)
    assert set(res["counts"]["held"]) == {"regime", "surface_noise"}
    assert res["budget_constraints"] == {"frame_ms@blackpill-f401": True}
    assert rows[0]["surface_noise"] != rows[1]["surface_noise"]  # two draws, two figures
    assert "| 1 | 9001 |" in (out / "check.md").read_text()
    assert cli_main(["tune", "check", str(paths["tuned"])]) == 2
    assert "--against BASE is required" in capsys.readouterr().err
