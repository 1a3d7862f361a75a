"""Sweeps: expansion, validation naming the spec line, batched == alone, resume after a kill,
failed runs recorded, Dask and worker processes end to end, the contact sheet."""

import json
import math
import os
import textwrap
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from taichi_pbf.cli import main as cli_main
from taichi_pbf.config import SCENE, Config
from taichi_pbf.errors import ConfigError
from taichi_pbf.run import run
from taichi_pbf.sweep import execute, load_spec, run_sweep

ROOT = Path(__file__).resolve().parents[1]
PATCH = ROOT / "configs" / "patch.yaml"

# Short, cheap runs: 12 frames, no per-run GIFs unless a test asks, two metrics to plot.
QUICK = {"output.frames": 12, "render.height": 32, "render.gif": False}


def spec_file(tmp_path, text, name="spec.yaml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text).lstrip("\n").replace("BASE", str(PATCH)))
    return p


def quick_spec(**sections):
    spec = {"base": str(PATCH), "set": dict(QUICK), "metrics": ["flicker", "mean_ma"],
            "contact": {"size": 32, "frames": 3}}
    spec.update(sections)
    return load_spec(spec, name="t")


# --- expansion -------------------------------------------------------------------------------


def test_grid_is_the_cartesian_product_in_spec_order():
    sw = load_spec({"base": str(PATCH), "grid": {"sim.tensile_k": [0, 0.05, 0.1],
                                                 "sim.iterations": [2, 4]}})
    assert len(sw.runs) == 6 and sw.swept == ["sim.tensile_k", "sim.iterations"]
    assert [tuple(r.params.values()) for r in sw.runs] == [
        (0.0, 2), (0.0, 4), (0.05, 2), (0.05, 4), (0.1, 2), (0.1, 4)]
    r = sw.runs[3]
    assert r.config.sim.tensile_k == 0.05 and r.config.sim.iterations == 4
    assert r.config.sim.box == [8.0, 8.0]  # the base patch
    assert r.label == "tensile_k=0.05,iterations=4"
    assert r.run_id == f"{r.label}-{r.digest[:8]}" and len({x.run_id for x in sw.runs}) == 6
    assert isinstance(sw.runs[0].params["sim.tensile_k"], float)  # 0 normalised to the kind


def test_zip_walks_lists_together_and_combines_with_grid_and_repeats():
    sw = load_spec({"base": str(PATCH),
                    "grid": {"leds.mode": ["density", "occupancy"]},
                    "zip": {"sim.h": [1.0, 1.2, 1.4], "sim.tensile_dq": [0.3, 0.2, 0.1]},
                    "repeats": [3, 7]})
    assert len(sw.runs) == 2 * 3 * 2
    pairs = {(r.params["sim.h"], r.params["sim.tensile_dq"]) for r in sw.runs}
    assert pairs == {(1.0, 0.3), (1.2, 0.2), (1.4, 0.1)}
    assert {r.config.scene.seed for r in sw.runs} == {3, 7}
    assert sw.runs[0].label == "mode=density,h=1,tensile_dq=0.3,seed=3"
    assert sw.axes == [2, 3, 2]


def test_random_is_seeded_and_follows_the_declared_kind():
    spec = {"base": str(PATCH), "random": {"n": 20, "seed": 5, "params": {
        "sim.tensile_k": {"range": [0.0, 0.1]},
        "sim.xsph": {"log_range": [0.001, 0.1]},
        "sim.iterations": {"range": [2, 5]},
        "leds.palette": {"choices": ["solid", "level"]}}}}
    a, b = load_spec(spec), load_spec(spec)
    assert [r.params for r in a.runs] == [r.params for r in b.runs]  # reproducible
    assert [r.digest for r in a.runs] == [r.digest for r in b.runs]
    spec["random"]["seed"] = 6
    assert [r.params for r in load_spec(spec).runs] != [r.params for r in a.runs]
    its = [r.params["sim.iterations"] for r in a.runs]
    assert all(type(i) is int and 2 <= i <= 5 for i in its) and len(set(its)) > 1
    ks = [r.params["sim.tensile_k"] for r in a.runs]
    assert all(type(k) is float and 0 <= k <= 0.1 for k in ks)
    xs = [r.params["sim.xsph"] for r in a.runs]
    assert all(0.001 <= x <= 0.1 for x in xs) and min(xs) < 0.01 < max(xs)
    assert {r.params["leds.palette"] for r in a.runs} == {"solid", "level"}
    assert all(r.config.sim.iterations == r.params["sim.iterations"] for r in a.runs)


def test_repeats_count_sets_seeds_and_duplicates_are_dropped():
    sw = load_spec({"base": str(PATCH), "repeats": 3})
    assert [r.config.scene.seed for r in sw.runs] == [0, 1, 2]
    sw = load_spec({"base": str(PATCH), "grid": {"sim.iterations": [2, 2.0, 3]}})
    assert len(sw.runs) == 2 and sw.duplicates == 1


def test_list_index_paths_and_the_declared_default_stays_untouched():
    before = json.dumps(SCENE.param("blocks").default)
    sw = load_spec({"grid": {"scene.blocks[0].spacing": [0.25, 0.3]}})  # no base: defaults
    assert [r.config.scene.blocks[0].spacing for r in sw.runs] == [0.25, 0.3]
    assert json.dumps(SCENE.param("blocks").default) == before
    assert Config().scene.blocks[0].spacing == 0.25


def test_the_hash_ignores_output_dir_and_names_the_resolved_config():
    a = load_spec({"base": str(PATCH), "set": {"output.dir": "somewhere"},
                   "grid": {"sim.iterations": [3]}})
    b = load_spec({"base": str(PATCH), "grid": {"sim.iterations": [3]}})
    assert a.runs[0].digest == b.runs[0].digest
    assert a.runs[0].config.output.dir == ""
    c = load_spec({"base": str(PATCH), "set": {"sim.xsph": 0.01}, "grid": {"sim.iterations": [3]}})
    assert c.runs[0].digest != b.runs[0].digest


# --- validation names the spec line ----------------------------------------------------------


@pytest.mark.parametrize("body, message", [
    ("""
     base: BASE
     set:
       output.frames: 20
     grid:
       sim.iterations: [2, 3]
       sim.tensil_k: [0, 0.1]
     """, "spec.yaml:6: grid.sim.tensil_k: unknown key (did you mean 'tensile_k'?)"),
    ("""
     base: BASE
     grid:
       sim.iterations:
         - 2
         - 0
     """, "spec.yaml:5: grid.sim.iterations: 0 is out of range: allowed is an integer in [1, 100]"),
    ("""
     base: BASE
     gird:
       sim.h: [1]
     """, "spec.yaml:2: gird: unknown sweep key (did you mean 'grid'?)"),
    ("""
     base: BASE
     set:
       leds.mode: dens
     """, "spec.yaml:3: set.leds.mode: 'dens' is not one of occupancy, count, density, "
          "hysteresis (did you mean 'density'?)"),
    ("""
     base: BASE
     zip:
       sim.h: [1.0, 1.1]
       sim.mass: [0.25]
     """, "spec.yaml:4: zip.sim.mass: 1 values, but zip.sim.h has 2"),
    ("""
     base: BASE
     random:
       n: 4
       params:
         leds.mode: {range: [0, 1]}
     """, "spec.yaml:5: random.params.leds.mode.range: leds.mode is one of occupancy"),
    ("""
     base: BASE
     grid:
       sim.box: [[8, 8], [2, 2]]
     """, "spec.yaml:3: grid.sim.box: 2x2: scene.blocks[0]: block spans"),
    ("""
     base: BASE
     grid: {sim.h: [1]}
     metrics: [flicker, flikker]
     """, "spec.yaml:3: metrics[1]: unknown metric 'flikker'"),
    ("""
     base: BASE
     grid: {sim.h: [1]}
     objective: {metric: flicker, goal: lowest}
     """, "spec.yaml:3: objective.goal: 'lowest' is not one of min, max"),
    ("""
     base: nowhere.yaml
     """, "spec.yaml:1: base: "),
    ("""
     base: BASE
     grid: {scene.seed: [1, 2]}
     repeats: 2
     """, "spec.yaml:3: repeats: scene.seed is already swept at line 2"),
])
def test_spec_errors_name_the_line(tmp_path, body, message):
    with pytest.raises(ConfigError) as err:
        load_spec(spec_file(tmp_path, body))
    assert str(err.value).startswith(message), str(err.value)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("body, message", [
    ("""
     base: BASE
     random:
       seed: 1
       params: {sim.h: {range: [1, 2]}}
     """, "spec.yaml:2: random.n: missing: give an integer >= 1"),
    ("""
     base: BASE
     grid: {sim.h: [1]}
     contact:
       frames: 3
       size: 8
     """, "spec.yaml:5: contact.size: 8 is out of range: allowed is an integer >= 16"),
    ("""
     base: BASE
     grid: {sim.h: [1]}
     objective: flikker
     """, "spec.yaml:3: objective.metric: 'flikker' is not one of"),
])
def test_the_spec_sections_are_checked_by_their_declarations(tmp_path, body, message):
    with pytest.raises(ConfigError) as err:
        load_spec(spec_file(tmp_path, body))
    assert str(err.value).startswith(message), str(err.value)


def test_cli_prints_one_line_and_exits_2_on_a_bad_spec(tmp_path, capsys):
    p = spec_file(tmp_path, """
        base: BASE
        grid:
          sim.tensil_k: [0, 0.1]
        """)
    assert cli_main(["sweep", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("taichi-pbf: error: spec.yaml:3: grid.sim.tensil_k: unknown key")
    assert not (tmp_path / "o").exists()  # nothing started


# --- running ---------------------------------------------------------------------------------


def test_a_run_inside_a_batch_equals_the_same_config_alone(tmp_path):
    sw = quick_spec(grid={"sim.tensile_k": [0.0, 0.02, 0.05], "sim.iterations": [2, 3]})
    res = run_sweep(sw, tmp_path / "sweep", executor="batched", progress=False)
    assert res.counts == {"done": 6, "failed": 0, "pending": 0, "total": 6}
    assert all(r["batch_size"] == 6 for r in res.rows)
    pick = sw.runs[3]
    alone = run(pick.config, tmp_path / "alone", progress=False)
    batched = json.loads((tmp_path / "sweep" / pick.run_id / "metrics.json").read_text())
    assert batched["batch_size"] == 6 and alone.metrics["batch_size"] == 1
    drop = {"steps_per_s"}
    assert ({k: v for k, v in batched["summary"].items() if k not in drop}
            == {k: v for k, v in alone.metrics["summary"].items() if k not in drop})
    assert batched["frames"] == alone.metrics["frames"]
    a = np.load(tmp_path / "sweep" / pick.run_id / "leds.npz")
    b = np.load(tmp_path / "alone" / "leds.npz")
    np.testing.assert_array_equal(a["rgb"], b["rgb"])
    np.testing.assert_array_equal(a["wire"], b["wire"])


def test_every_run_of_a_sequential_sweep_runs_the_same_kernel(tmp_path):
    # One run at a time, each run's swept value would be a constant of its own kernel
    # (solver/tables.py COMPILED_IN); the sweep keeps its swept keys varying instead.
    from taichi_pbf.solver import drivers

    compiled = drivers.advance_alone._primal.compiled_kernels
    sw = quick_spec(grid={"sim.tensile_k": [0.0123, 0.0234, 0.0345]})
    run_sweep(quick_spec(grid={"sim.tensile_k": [0.0456]}), tmp_path / "first",
              executor="sequential", progress=False)
    seen = len(compiled)
    res = run_sweep(sw, tmp_path / "sweep", executor="sequential", progress=False)
    assert res.counts["done"] == 3 and all(r["batch_size"] == 1 for r in res.rows)
    assert len(compiled) == seen


def test_outputs_of_a_sweep(tmp_path):
    sw = quick_spec(set=dict(QUICK, **{"render.gif": True}),
                    grid={"sim.tensile_k": [0.0, 0.05], "sim.iterations": [2, 3, 4]},
                    contact={"size": 48, "frames": 3})
    res = run_sweep(sw, tmp_path / "s", progress=False)
    out = res.out
    assert res.executor == "batched"
    for name in ("summary.csv", "summary.json", "ranking.md", "contact.png", "contact.gif",
                 "plots/flicker_vs_tensile_k.png", "plots/mean_ma_vs_iterations.png"):
        assert (out / name).stat().st_size > 0, name
    assert not [p for p in out.rglob(".*")], "temporary files left behind"
    doc = json.loads((out / "summary.json").read_text())
    assert doc["counts"]["done"] == 6 and len(doc["runs"]) == 6
    ranked = sorted(doc["runs"], key=lambda r: r["rank"])
    flick = [r["metrics"]["flicker"] for r in ranked]
    assert flick == sorted(flick)
    lines = (out / "summary.csv").read_text().splitlines()
    assert lines[0].startswith("index,run,status,rank,sim.tensile_k,sim.iterations,flicker,")
    assert len(lines) == 7
    md = (out / "ranking.md").read_text()
    assert md.count("| done |") == 6 and f"[{ranked[0]['run']}]" in md.split("\n| 2 |")[0]

    # The contact sheet: a header, then 2 rows x 3 columns (the inner grid loop) of labelled
    # cells, each with the field view and the LED view.
    img = np.asarray(Image.open(out / "contact.png").convert("RGB")).astype(int)
    cols, rows, gap = 3, 2, 8
    cw = (img.shape[1] - (cols - 1) * gap) / cols
    assert cw == int(cw) and cw > 2 * 48  # field + LEDs side by side
    # the title takes 1-3 lines of 18 px; the cells below are 48 px + their label
    header = next(h for h in (26, 44, 62) if (img.shape[0] - h - gap) % rows == 0
                  and img[h:h + 48, :].max() > 100)
    cw, ch = int(cw), (img.shape[0] - header - (rows - 1) * gap) // rows
    for i in range(6):
        r, c = divmod(i, cols)
        y, x = header + r * (ch + gap), c * (cw + gap)
        picture = img[y:y + 48, x:x + cw]
        label = img[y + 48:y + ch, x:x + cw]
        assert (picture.sum(axis=2) > 150).mean() > 0.05, f"cell {i} picture empty"
        # the two halves: fluid (field view) on the left, lit LEDs on the right
        assert (picture[:, : cw // 2, 2] > 100).any() and (picture[:, cw // 2:, 2] > 100).any()
        assert ((label > 150).all(axis=2)).sum() > 30, f"cell {i} has no label"
    with Image.open(out / "contact.gif") as gif:
        assert gif.n_frames == 3 and gif.size == (img.shape[1], img.shape[0])


def test_resume_after_a_kill_redoes_only_unfinished_runs(tmp_path, monkeypatch):
    sw = quick_spec(grid={"sim.tensile_k": [0.0, 0.01, 0.02, 0.05, 0.1]}, batch_size=1)
    ids = [r.run_id for r in sw.runs]
    out = tmp_path / "s"
    calls = []
    real = execute.run_batch

    def counting(cfgs, outs, **kw):
        if kill_at is not None and len(calls) == kill_at:
            raise KeyboardInterrupt  # Ctrl-C during this batch
        calls.append(cfgs[0].name)
        return real(cfgs, outs, **kw)

    monkeypatch.setattr(execute, "run_batch", counting)
    kill_at = 3
    with pytest.raises(KeyboardInterrupt):
        run_sweep(sw, out, progress=False)
    doc = json.loads((out / "summary.json").read_text())
    assert doc["counts"] == {"done": 3, "failed": 0, "pending": 2, "total": 5}
    assert [r["status"] for r in sorted(doc["runs"], key=lambda r: r["index"])] == [
        "done", "done", "done", "pending", "pending"]

    # A SIGKILL's debris too: one finished run lost its metrics.json, another's is corrupt.
    (out / ids[0] / "metrics.json").unlink()
    (out / ids[1] / "metrics.json").write_text('{"status": "do')
    kept = (out / ids[2] / "metrics.json").stat().st_mtime_ns
    calls.clear()
    kill_at = None
    res = run_sweep(sw, out, progress=False)
    assert calls == [ids[0], ids[1], ids[3], ids[4]]  # run 2 is not redone
    assert res.skipped == 1 and res.ran == 4 and res.counts["done"] == 5
    assert (out / ids[2] / "metrics.json").stat().st_mtime_ns == kept

    # A folder whose config.yaml is not the run's config is not that run's result.
    mtimes = {i: (out / i / "metrics.json").stat().st_mtime_ns for i in ids}
    (out / ids[3] / "config.yaml").write_text("sim: {h: 2.0}\n")
    calls.clear()
    res = run_sweep(sw, out, progress=False)
    assert calls == [ids[3]] and res.skipped == 4
    assert all((out / i / "metrics.json").stat().st_mtime_ns == mtimes[i]
               for i in ids if i != ids[3])
    doc = json.loads((out / "summary.json").read_text())
    assert [r["status"] for r in doc["runs"]] == ["done"] * 5


NAN_SPEC = """
    # Four particles at one point in float32 (40 + 1e-6 rounds to 40) and no relaxation:
    # lambda = -C / 0 -> NaN in the first step. With eps = 1e-6 the same scene is harmless.
    base: BASE
    set:
      output.frames: 8
      render.gif: false
      sim.box: [64.0, 64.0]
      scene.blocks: [{origin: [40.0, 40.0], count: [2, 2], spacing: 1.0e-6}]
    grid:
      sim.eps: [1.0e-6, 0.0]
    metrics: [flicker]
    contact: {size: 32, frames: 2}
    """


def test_a_diverging_run_is_recorded_and_the_sweep_goes_on(tmp_path, capsys):
    p = spec_file(tmp_path, NAN_SPEC)
    out = tmp_path / "s"
    assert cli_main(["sweep", str(p), "--out", str(out), "--quiet"]) == 0
    doc = json.loads((out / "summary.json").read_text())
    by_eps = {r["params"]["sim.eps"]: r for r in doc["runs"]}
    assert by_eps[1e-6]["status"] == "done" and by_eps[1e-6]["rank"] == 1
    bad = by_eps[0.0]
    assert bad["status"] == "failed" and "NaN" in bad["error"] and bad["rank"] is None
    assert "NaN" in (out / bad["run"] / "error.txt").read_text()
    assert "## Failed runs" in (out / "ranking.md").read_text()
    assert (out / "contact.png").is_file()
    # Rerun: the failed run is finished too (delete its folder to retry it).
    assert cli_main(["sweep", str(p), "--out", str(out), "--quiet"]) == 0
    # Only failures: exit status 1.
    only_bad = spec_file(tmp_path, NAN_SPEC.replace("[1.0e-6, 0.0]", "[0.0]"), "bad.yaml")
    assert cli_main(["sweep", str(only_bad), "--out", str(tmp_path / "b"), "--quiet"]) == 1
    assert "every run of the sweep failed" in capsys.readouterr().err


def test_a_run_that_raises_fails_alone(tmp_path, monkeypatch):
    sw = quick_spec(grid={"sim.tensile_k": [0.0, 0.01, 0.02]})
    bad = sw.runs[1].run_id
    real = execute.run_batch

    def flaky(cfgs, outs, **kw):
        if any(c.name == bad for c in cfgs):
            raise RuntimeError("disk on fire")
        return real(cfgs, outs, **kw)

    monkeypatch.setattr(execute, "run_batch", flaky)
    res = run_sweep(sw, tmp_path / "s", progress=False)
    status = {r["run"]: (r["status"], r["error"]) for r in res.rows}
    assert status[bad] == ("failed", "RuntimeError: disk on fire")
    assert sum(s == "done" for s, _ in status.values()) == 2
    assert "disk on fire" in (tmp_path / "s" / bad / "error.txt").read_text()


def test_dask_local_cluster_end_to_end(tmp_path):
    distributed = pytest.importorskip("dask.distributed")
    sw = quick_spec(grid={"sim.tensile_k": [0.0, 0.05]}, contact={"size": 32, "gif": False})
    with distributed.LocalCluster(n_workers=1, processes=True, threads_per_worker=1,
                                  dashboard_address=None) as cluster:
        res = run_sweep(sw, tmp_path / "dask", executor="dask",
                        scheduler=cluster.scheduler_address, progress=False)
    assert res.counts["done"] == 2 and res.executor == "dask"
    run_sweep(sw, tmp_path / "here", executor="batched", progress=False)
    for r in sw.runs:  # another process, the same bits
        a = np.load(tmp_path / "dask" / r.run_id / "leds.npz")["rgb"]
        b = np.load(tmp_path / "here" / r.run_id / "leds.npz")["rgb"]
        np.testing.assert_array_equal(a, b)
        m = json.loads((tmp_path / "dask" / r.run_id / "metrics.json").read_text())
        assert m["status"] == "done" and m["batch_size"] == 1
    assert (tmp_path / "dask" / "contact.png").is_file()


@pytest.mark.skipif(os.environ.get("TAICHI_PBF_SKIP_PROCESSES") == "1", reason="asked")
def test_processes_executor(tmp_path):
    sw = quick_spec(grid={"sim.tensile_k": [0.0, 0.05]}, contact={"size": 32, "gif": False})
    res = run_sweep(sw, tmp_path / "p", executor="processes", workers=1, progress=False)
    assert res.counts["done"] == 2 and res.executor == "processes"


def test_dask_missing_is_a_clear_error(tmp_path, monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_dask(name, *a, **kw):
        if name.startswith("dask"):
            raise ImportError(name)
        return real_import(name, *a, **kw)

    monkeypatch.setattr(builtins, "__import__", no_dask)
    sw = quick_spec(grid={"sim.tensile_k": [0.0]})
    with pytest.raises(ConfigError, match=r"pip install 'taichi-pbf\[dask\]'"):
        run_sweep(sw, tmp_path / "s", executor="dask", progress=False)
    assert not (tmp_path / "s").exists()  # refused before anything was written


def test_executor_choice():
    sw = quick_spec(grid={"sim.tensile_k": [0.0]})
    assert execute.choose_executor(sw, None, None, None) == "batched"
    assert execute.choose_executor(sw, None, 2, None) == "processes"
    assert execute.choose_executor(sw, None, None, "tcp://x:8786") == "dask"
    big = quick_spec(set=dict(QUICK, **{"sim.box": [64.0, 64.0]}),
                     grid={"scene.blocks.0.count": [[80, 60]]})
    assert execute.choose_executor(big, None, None, None) == "processes"
    with pytest.raises(ConfigError, match="--workers"):
        execute.choose_executor(sw, "batched", 2, None)
    assert math.isclose(sw.runs[0].config.sim.tensile_k, 0.0)


def test_the_shipped_tensile_sweep_expands_validates_and_runs_shortened(tmp_path):
    import yaml

    path = ROOT / "configs" / "sweep_tensile.yaml"
    full = load_spec(path)
    assert len(full.runs) == 18  # 6 tensile_k x 3 iterations, every one a valid Config
    spec = yaml.safe_load(path.read_text())
    spec["base"] = str(PATCH)
    spec["set"].update({"output.frames": 6, "render.gif": False})
    spec["grid"] = {k: v[:2] for k, v in spec["grid"].items()}
    res = run_sweep(load_spec(spec, name="sweep_tensile"), tmp_path / "s", progress=False)
    assert res.counts["done"] == 4
    assert (res.out / "contact.png").stat().st_size > 0


# --- no solver to check a spec ---------------------------------------------------------------


def test_loading_a_sweep_spec_does_not_import_taichi():
    import subprocess
    import sys

    code = ("import sys\n"
            "from taichi_pbf.sweep.spec import load_spec\n"
            f"sweep = load_spec({str(ROOT / 'configs' / 'sweep_tensile.yaml')!r})\n"
            "assert len(sweep.runs) == 18, len(sweep.runs)\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'taichi'))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=ROOT, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]", out.stdout


def test_summary_metric_names_are_the_ones_a_run_writes():
    from taichi_pbf import metrics
    from taichi_pbf import run as run_module

    assert run_module.SUMMARY_METRICS == metrics.SUMMARY_METRICS


def test_a_sweep_measures_the_look_metrics_only_when_it_names_one(tmp_path):
    """The look metrics cost more a frame than the LED stage: a sweep that neither collects
    nor ranks by one runs without them; one that names one (or sets output.look) keeps them."""
    grid = {"sim.tensile_k": [0.0, 0.01]}
    plain = load_spec({"base": str(PATCH), "grid": grid})
    assert all(not r.config.output.look for r in plain.runs)
    named = load_spec({"base": str(PATCH), "grid": grid, "metrics": ["flicker", "squish"]})
    assert all(r.config.output.look for r in named.runs)
    ranked = load_spec({"base": str(PATCH), "grid": grid, "objective": "splash_rate"})
    assert all(r.config.output.look for r in ranked.runs)
    asked = load_spec({"base": str(PATCH), "grid": grid, "set": {"output.look": True}})
    assert all(r.config.output.look for r in asked.runs)
    short = {"output.frames": 4, "render.gif": False}
    on = run(Config().replace(short), tmp_path / "on", progress=False)
    off = run(Config().replace({**short, "output.look": False}), tmp_path / "off",
              progress=False)
    assert "squish" in on.metrics["summary"] and "squish" in on.metrics["frames"][0]
    assert "squish" not in off.metrics["summary"] and "squish" not in off.metrics["frames"][0]
    # Everything else a run measures is the same with or without them.
    keep = {k: v for k, v in on.metrics["summary"].items()
            if k in off.metrics["summary"] and k != "steps_per_s"}
    assert keep == {k: off.metrics["summary"][k] for k in keep}
