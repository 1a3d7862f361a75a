"""Physics validation at reduced size (validation/, taichi_pbf/validate/).

Tolerances, stated once here:
- dam break at R = 10 particles across the column: mean |dZ|/Z <= 10 % on 0.4 <= T <= 3.0 against
  Martin & Moyce (1952) with the gate shift (the simulation at T - 0.175 against the experiment at
  T); the full-size run (`taichi-pbf validate`, R = 80) is reported in runs/validation/report.md;
- hydrostatic tank of 40 x 20 particles: interior mean |rho/rho0 - 1| < 1 %, max < 5 %
  (docs/validation.md), centre-of-mass speed below 1e-3 sqrt(g D) after 1 s of settling.
"""

import math
import time

import numpy as np
import pytest
import yaml

from taichi_pbf import cli
from taichi_pbf.errors import ConfigError
from taichi_pbf.validate import cases as cf
from taichi_pbf.validate import convergence_levels, measure
from taichi_pbf.validate import dam_break as db
from taichi_pbf.validate import hydrostatic as hs

DESIGN_T = [0.41, 0.84, 1.19, 1.43, 1.63, 1.83, 1.98, 2.20, 2.32, 2.51, 2.65, 2.83, 2.98, 3.11,
            3.33]
DESIGN_Z = [1.11, 1.22, 1.44, 1.67, 1.89, 2.11, 2.33, 2.56, 2.78, 3.00, 3.22, 3.44, 3.67, 3.89,
            4.11]


def test_reference_csv_is_the_martin_moyce_table_with_its_provenance():
    T, Z = cf.load_reference()
    np.testing.assert_array_equal(T, DESIGN_T)
    np.testing.assert_array_equal(Z, DESIGN_Z)
    text = (cf.validation_dir() / "dam_break" / "reference.csv").read_text()
    assert "10.1098/rsta.1952.0006" in text and "2.25 in" in text and "Tables 2 and 6" in text


def test_every_case_file_validates_and_unknown_keys_name_their_path(tmp_path):
    for name in cf.CASE_SECTIONS:
        case, solver = cf.load_case(name)
        assert solver.iterations >= 1
    root = tmp_path / "validation"
    (root / "dam_break").mkdir(parents=True)
    src = cf.validation_dir() / "dam_break"
    (root / "dam_break" / "reference.csv").write_text((src / "reference.csv").read_text())
    raw = yaml.safe_load((src / "case.yaml").read_text())
    raw["dam_break"]["resolutoin"] = 10
    (root / "dam_break" / "case.yaml").write_text(yaml.safe_dump(raw))
    with pytest.raises(ConfigError, match=r"dam_break\.resolutoin: unknown key.*'resolution'"):
        cf.load_case("dam_break", root)


def test_reference_densities_separate_splashes_from_the_surge():
    ref = measure.reference_densities(1.8)
    case, _ = cf.load_case("dam_break")
    assert ref["lone"] < ref["pair"] < case.front_density < ref["line3"] < ref["surface"]
    assert abs(ref["bulk"] - 1.0) < 2e-3  # the square lattice is at rest density at h = 1.8 dx


def test_front_ignores_lone_particles_pairs_and_detached_blobs():
    dx, h = 0.1, 0.18
    iy, ix = np.mgrid[0:5, 0:20]
    body = np.stack([ix.ravel() * dx, iy.ravel() * dx], axis=1)  # x up to 1.9
    lone = np.array([[3.0, 0.0]])
    blob = np.array([[2.6, 0.0], [2.7, 0.0], [2.8, 0.0], [2.7, 0.1]])  # a gap of 0.7 > h
    p = np.concatenate([body, lone, blob])
    rho = np.concatenate([np.full(len(body), 0.9), [0.39], np.full(len(blob), 0.7)])
    assert measure.front_position(p, rho, h, 0.6) == pytest.approx(1.9)
    # A blob within h of the body is part of it.
    near = blob - [0.6, 0.0]
    p2 = np.concatenate([body, near])
    rho2 = np.concatenate([np.full(len(body), 0.9), np.full(len(near), 0.7)])
    assert measure.front_position(p2, rho2, h, 0.6) == pytest.approx(2.2)


def test_the_shift_compares_the_experiment_with_the_earlier_simulated_time():
    T_ref, Z_ref = np.array(DESIGN_T), np.array(DESIGN_Z)
    # A simulation that is exactly the experiment 0.175 earlier (no gate delay).
    T = np.union1d(np.linspace(0.0, 3.4, 341), T_ref - 0.175)
    Z = np.interp(T + 0.175, T_ref, Z_ref)
    shifted = measure.front_errors(T, Z, T_ref, Z_ref, (0.4, 3.0), shift=0.175)
    plain = measure.front_errors(T, Z, T_ref, Z_ref, (0.4, 3.0))
    assert shifted["n"] == 13 and shifted["max"] < 1e-12
    assert plain["mean"] > 0.05


def test_local_top_matches_brute_force():
    rng = np.random.default_rng(1)
    p = rng.uniform(0, 1, size=(300, 2))
    got = measure.local_top(p, 0.07)
    want = [p[np.abs(p[:, 0] - x) <= 0.07, 1].max() for x in p[:, 0]]
    np.testing.assert_allclose(got, want)


def test_convergence_levels_halve_from_the_finest():
    assert convergence_levels(80, 4, 8) == [10, 20, 40, 80]
    assert convergence_levels(40, 4, 8) == [10, 20, 40]
    with pytest.raises(ConfigError, match="--resolution"):
        convergence_levels(12, 4, 8)


def test_reduced_dam_break_follows_martin_and_moyce_within_10_percent():
    case, solver = cf.load_case("dam_break")
    T_ref, Z_ref = cf.load_reference()
    t0 = time.perf_counter()
    run = db.score(db.simulate(case, solver, 10, log=lambda msg: None), case, T_ref, Z_ref)
    elapsed = time.perf_counter() - t0
    assert elapsed < 40.0
    assert abs(run.height - case.height_ratio) <= 0.6 / 10  # matched to about half a row
    assert run.Z[0] == pytest.approx(1.0, abs=0.02)  # released from the gate
    assert np.all(np.diff(run.T) > 0) and run.T[-1] >= case.T_end - 1e-9
    assert run.errors["shift"]["n"] == 13
    assert run.errors["shift"]["mean"] <= 0.10, run.errors
    # Without the shift the front runs ahead of the experiment, never behind by much.
    assert run.errors["noshift"]["mean"] <= 0.15, run.errors


def test_reduced_hydrostatic_tank_holds_rest_density_without_drift():
    case, solver = cf.load_case("hydrostatic")
    run = hs.simulate(case, solver, columns=40, rows=20, spacing=0.005)
    assert run.interior > 0.5 * run.particles
    assert run.interior_mean < 0.01, run
    assert run.interior_max < 0.05, run
    assert run.drift_ratio < 1e-3, run
    # Density with depth: near rest density below the surface row, a little compression deep.
    deep = [m for lo, hi, m, s, n, pk in run.profile if lo >= 2 and hi <= run.depth / run.dx - 2]
    assert deep and all(abs(m - 1.0) < 0.01 for m in deep)
    assert math.isfinite(run.v_rms) and run.v_rms < 0.05


def test_validate_command_writes_report_and_figures(tmp_path, capsys):
    out = tmp_path / "val"
    rc = cli.main(["validate", "dam_break", "--resolution", "10", "--out", str(out), "--quiet"])
    assert rc == 0
    report = (out / "report.md").read_text()
    assert "Martin & Moyce" in report and "R = 10" in report and "with shift mean" in report
    for png in ("dam_break_front.png", "dam_break_snapshots.png", "dam_break_study.png"):
        data = (out / png).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
    assert (out / "results.json").is_file()
    assert capsys.readouterr().err == ""  # --quiet


def test_validate_rejects_unknown_cases_and_resolutions(tmp_path, capsys):
    assert cli.main(["validate", "dam_brake", "--out", str(tmp_path)]) == 2
    assert "did you mean 'dam_break'" in capsys.readouterr().err
    assert cli.main(["validate", "dam_break", "--resolution", "2", "--out", str(tmp_path)]) == 2
    assert "--resolution" in capsys.readouterr().err
