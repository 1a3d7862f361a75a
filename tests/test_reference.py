"""The default solver against the reference firmware's rules, replayed by a numpy oracle
(tests/reference_oracle.py: brute-force neighbours in every pass, float32)."""

import numpy as np
import pytest
import reference_oracle as oracle

from taichi_pbf.config import Config
from taichi_pbf.solver import Simulation

DRIVERS = ("per_sim", "team", "parallel")
DOWN = np.array([0.0, -100.0], np.float32)


def gravity_script(steps: int, angles) -> np.ndarray:
    """Gravity of magnitude 100 per step; angles = [(first step, degrees), ...]."""
    a = np.empty(steps)
    for first, deg in angles:
        a[first:] = np.radians(deg)
    return (100.0 * np.stack([np.cos(a), np.sin(a)], axis=1)).astype(np.float32)


# Held down for 1.5 s, then tilted left, then right: the replay of the patch.
TILT = gravity_script(400, [(0, -90), (150, -135), (275, -45)])


def stepped(sim, gravity, record):
    """Positions of simulation 0 (or every simulation) after the listed steps."""
    out, done = {}, 0
    for s in sorted(record):
        sim.step(s - done, gravity=gravity[done:s])
        done = s
        out[s] = [sim.positions(b) for b in range(sim.nsim)]
    return out


@pytest.mark.parametrize("driver", DRIVERS)
def test_a_rest_lattice_follows_the_reference_step_by_step(driver):
    x0 = oracle.block((0.25, 0.25), (16, 8), 0.5)  # 128 particles at rest density
    g = np.tile(DOWN, (10, 1))
    want = oracle.run(x0, g, record=(5, 10))
    sim = Simulation(Config(), driver=driver)
    sim.set_state(x0)
    got = stepped(sim, g, (5, 10))
    assert np.abs(got[5][0] - want[5]).max() < 1e-4
    assert np.abs(got[10][0] - want[10]).max() < 1e-3


def test_after_400_steps_the_pool_matches_the_reference():
    # Float rounding grows chaotically, so compare the bulk: pool height and mean density.
    x0 = oracle.block((0.25, 0.25), (16, 8), 0.5)
    g = np.tile(DOWN, (400, 1))
    want = oracle.run(x0, g, record=(400,))[400]
    sim = Simulation(Config())
    sim.set_state(x0)
    sim.step(400, gravity=g)
    got = sim.positions()
    for pos in (got, want):
        assert np.isfinite(pos).all()
    height = [np.percentile(p[:, 1], 95) for p in (got, want)]
    density = [oracle.densities(p).mean() for p in (got, want)]
    assert abs(height[0] - height[1]) < 0.1, height
    assert abs(density[0] - density[1]) < 0.02, density


def collapsed(runs: list[dict]) -> list[float]:
    """Mean rho/rho0 over steps 300-400 of each run ({step: positions})."""
    return [float(np.mean([oracle.densities(p).mean() for p in run.values()])) for run in runs]


def test_explosive_starts_under_a_tilt_never_collapse_where_the_reference_stays_liquid():
    # The settings that clumped before the per-pass neighbour rule: iterations 3 with k = 0,
    # and k = 0.05 / 0.1 at 2 and 3 iterations; the reference's 16 x 8 block at spacing 0.25
    # (four times rest density), perturbed by +-1e-3.
    cases = [(0.0, 3), (0.05, 2), (0.05, 3), (0.1, 2), (0.1, 3)]
    seeds = (0, 1)
    record = range(300, 401, 20)
    starts, rules, cfgs = [], [], []
    for k, iters in cases:
        for seed in seeds:
            jitter = np.random.default_rng(seed).uniform(-1e-3, 1e-3, (128, 2))
            starts.append(oracle.block() + jitter.astype(np.float32))
            rules.append(oracle.Rules(tensile_k=k, iterations=iters))
            cfgs.append(Config().replace({"sim.tensile_k": k, "sim.iterations": iters}))
    sim = Simulation(cfgs)
    for b, x0 in enumerate(starts):
        sim.set_state(x0, sim=b)
    ours = stepped(sim, TILT, record)
    ours = collapsed([{s: ours[s][b] for s in record} for b in range(len(cfgs))])
    # The oracle costs ~1 s a run: replay one seed per case.
    theirs = collapsed([oracle.run(starts[i], TILT, rules[i], record=record)
                        for i in range(0, len(cfgs), len(seeds))])
    print("mean rho/rho0, taichi-pbf:", np.round(ours, 3), "reference:", np.round(theirs, 3))
    assert sum(d > 1.2 for d in theirs) == 0
    assert sum(d > 1.2 for d in ours) == 0
    assert min(ours) > 0.5  # liquid and a little expanded, as the reference


def test_coincident_particles_separate_along_x():
    # Two particles clamped into the same corner: the gradient is zero, so only the coincident
    # rule can part them; the lower index moves +x.
    cfg = Config({"sim": {"tensile_k": 0.0}, "scene": {"blocks": [
        {"origin": [0.0, 0.0], "count": [2, 1], "spacing": 1e-6}]}})
    sim = Simulation(cfg)
    sim.set_state(np.zeros((2, 2), np.float32))
    want = oracle.run(np.zeros((2, 2), np.float32), np.zeros((1, 2), np.float32),
                      oracle.Rules(tensile_k=0.0), record=(1,))[1]
    sim.step(1, gravity=np.zeros((1, 2), np.float32))
    got = sim.positions()
    assert got[0, 0] > 0.0 and got[1, 0] == 0.0
    np.testing.assert_allclose(got, want, atol=1e-6)


def test_corner_reflects_both_components_and_viscosity_decays():
    # A lone particle driven into the corner: per axis, both outward components reflect with
    # restitution 0.4, then the Reynolds decay (1 - dt/200) applies.
    cfg = Config({"scene": {"blocks": [{"origin": [0.5, 0.5], "count": [1, 1]}]}})
    sim = Simulation(cfg)
    sim.set_state(np.array([[0.05, 0.05]], np.float32), np.array([[-10.0, -20.0]], np.float32))
    sim.step(1, gravity=np.zeros((1, 2), np.float32))
    x0, xp0 = np.array([[0.05, 0.05]], np.float32), np.array([[0.15, 0.25]], np.float32)
    want_x, want_prev = oracle.tick(x0, xp0, np.zeros(2, np.float32))
    np.testing.assert_allclose(sim.positions(), want_x, atol=1e-6)
    v_want = (want_x - want_prev) / np.float32(0.01)
    np.testing.assert_allclose(sim.velocities(), v_want, rtol=1e-4)
    np.testing.assert_allclose(v_want[0], [0.4 * 0.05 / 0.01 * 0.99995, 0.4 * 0.05 / 0.01
                                           * 0.99995], rtol=1e-4)


def test_the_list_with_a_skin_sees_exactly_the_pairs_within_h_in_every_pass():
    # skin 0.2 reuses the list across passes; skin 0 rebuilds before every pass. From a rest
    # lattice both must follow the reference equally closely, while a pool that has settled
    # needs far fewer rebuilds with the skin.
    x0 = oracle.block((0.25, 0.25), (16, 8), 0.5)
    g = np.tile(DOWN, (300, 1))
    want = oracle.run(x0, g, record=(10,))[10]
    rebuilds = {}
    for skin in (0.0, 0.2):
        sim = Simulation(Config().replace({"sim.skin": skin}))
        sim.set_state(x0)
        sim.step(10, gravity=g[:10])
        assert np.abs(sim.positions() - want).max() < 1e-4
        sim.step(200, gravity=g[10:210])
        before = sim.list_rebuilds()
        sim.step(90, gravity=g[210:])
        rebuilds[skin] = sim.list_rebuilds() - before
    assert rebuilds[0.0] == 180  # before each of the 2 passes of 90 steps
    assert rebuilds[0.2] < 0.25 * rebuilds[0.0], rebuilds
