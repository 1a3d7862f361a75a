"""Physics of the solver: kernels, neighbour search, conservation, settling, boundaries."""

import math

import numpy as np
import pytest
import taichi as ti
from agreement import FAST_HORIZON, assert_agree, horizon, start_drift, strict

from taichi_pbf.config import Config
from taichi_pbf.errors import SimulationError
from taichi_pbf.solver import Simulation, drivers, sph, tables

DRIVERS = ("per_sim", "team", "parallel")


def evaluate(offsets: np.ndarray, h: float):
    d = ti.ndarray(sph.vec2, len(offsets))
    d.from_numpy(offsets.astype(np.float32))
    w = ti.ndarray(ti.f32, len(offsets))
    g = ti.ndarray(sph.vec2, len(offsets))
    sph.evaluate(d, h, w, g)
    return w.to_numpy().astype(np.float64), g.to_numpy().astype(np.float64)


def lattice(h: float, spacing: float) -> np.ndarray:
    k = np.arange(-math.ceil(h / spacing), math.ceil(h / spacing) + 1) * spacing
    xx, yy = np.meshgrid(k, k)
    return np.stack([xx.ravel(), yy.ravel()], axis=1)


@pytest.mark.parametrize("h", [1.0, 0.37, 2.5])
def test_poly6_integrates_to_one_over_the_disc(h):
    spacing = h / 200
    w, _ = evaluate(lattice(h, spacing), h)
    assert abs(w.sum() * spacing**2 - 1.0) < 2e-3


def test_kernel_values_match_the_analytic_formulas():
    h = 1.3
    r = np.array([0.0, 0.2, 0.65, 1.0, 1.299, 1.3, 2.0])
    offsets = np.stack([r * math.cos(0.7), r * math.sin(0.7)], axis=1)
    w, g = evaluate(offsets, h)
    w_ref = np.where(r < h, 4 / (math.pi * h**8) * (h * h - r * r) ** 3, 0.0)
    np.testing.assert_allclose(w, w_ref, rtol=1e-5, atol=1e-7)
    mag = np.where((r > 0) & (r < h), -30 / (math.pi * h**5) * (h - r) ** 2, 0.0)
    g_ref = mag[:, None] * np.stack([np.full_like(r, math.cos(0.7)),
                                     np.full_like(r, math.sin(0.7))], axis=1)
    np.testing.assert_allclose(g, g_ref, rtol=1e-5, atol=1e-6)


def test_spiky_gradient_is_odd_and_sums_to_zero_on_a_symmetric_lattice():
    h = 1.0
    offsets = lattice(h, 0.13)
    _, g = evaluate(offsets, h)
    _, g_neg = evaluate(-offsets, h)
    np.testing.assert_allclose(g, -g_neg, atol=1e-6)
    assert np.abs(g.sum(axis=0)).max() < 1e-3
    # ...and its magnitude integrates to the analytic value, 2 pi int_0^h |W'(r)| r dr = 5/h.
    spacing = h / 300
    _, g_fine = evaluate(lattice(h, spacing), h)
    assert abs(np.linalg.norm(g_fine, axis=1).sum() * spacing**2 - 5.0 / h) < 5e-3


def squared_distances(pos: np.ndarray) -> np.ndarray:
    p = pos.astype(np.float32)
    d = p[:, None, :] - p[None, :, :]
    return d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]


def brute_force_neighbours(pos: np.ndarray, h: float) -> list[np.ndarray]:
    r2 = squared_distances(pos)
    near = r2 < np.float32(h) * np.float32(h)
    np.fill_diagonal(near, False)
    return [np.flatnonzero(row) for row in near]


def scene_with(positions: np.ndarray, box, h: float, driver=None, **sim) -> Simulation:
    cfg = Config({"sim": {"box": list(box), "h": h, **sim},
                  "scene": {"blocks": [{"origin": [0, 0], "count": [len(positions), 1],
                                        "spacing": 1e-6}]}})
    s = Simulation(cfg, driver=driver)
    s.set_state(positions)
    return s


@pytest.mark.parametrize("n, driver", [(300, "per_sim"), (2500, "per_sim"), (2500, "team"),
                                       (2500, "parallel")])
def test_neighbour_search_equals_brute_force(n, driver):
    rng = np.random.default_rng(n)
    box, h = (9.0, 7.0), 1.0
    pos = rng.uniform([0, 0], box, size=(n, 2))
    # Hard cases: on cell edges, in cell 0, on the far walls and in the far corner.
    special = np.array([[0, 0], [0, 3], [1, 1], [2, 0], [9, 7], [9, 0], [0, 7], [8.0, 6.0],
                        [4.0, 3.5], [5.0, 3.5], [4.5, 4.0], [9, 3.2], [2.0, 7.0], [1e-7, 1e-7]])
    pos[: len(special)] = special
    sim = scene_with(pos.astype(np.float32), box, h, driver=driver, mass=0.01)
    got = sim.neighbour_lists()
    want = brute_force_neighbours(pos, h)
    assert len(got) == n
    for i in range(n):
        np.testing.assert_array_equal(got[i], want[i], err_msg=f"particle {i} at {pos[i]}")
    assert sum(len(w) for w in want) > 5 * n  # the test really exercises the search


@pytest.mark.parametrize("driver", DRIVERS)
def test_every_list_holds_exactly_the_pairs_within_the_list_radius(driver):
    # The table itself, against brute force at the build positions: each particle's count, and
    # for every list that fits its width the very entries, in slot order. At the box's rest
    # density the lists' spread overflows the rest-density width, so the width becomes the
    # longest list, which then fills its row exactly (lists that overflow: the next test).
    from taichi_pbf.solver.lists import LIST_MARGIN
    from taichi_pbf.solver.tables import IDS, INT, PARAM, STATE

    rng = np.random.default_rng(5)
    box, n = (9.0, 7.0), 2500
    sim = scene_with(rng.uniform([0, 0], box, size=(n, 2)).astype(np.float32), box, 1.0,
                     driver=driver, mass=0.025)
    st, ids = sim._st.to_numpy(), sim._ids.to_numpy()
    width, stride = int(sim._simi.to_numpy()[0, INT.width]), sim._width
    table = sim._nbr.to_numpy().reshape(n, stride)
    lx = np.stack([st[STATE.lx], st[STATE.ly]], axis=1)
    rl = np.float32(sim._simf.to_numpy()[0, PARAM.cell]) * np.float32(LIST_MARGIN)
    within = brute_force_neighbours(lx, rl)
    borderline = np.abs(squared_distances(lx) - rl * rl) < 1e-5 * rl * rl  # either way there
    count = ids[IDS.count]
    assert (count == width).any()
    for k in range(n):
        want = within[k]
        if borderline[k].any():
            assert abs(count[k] - len(want)) <= borderline[k].sum()
            continue
        assert count[k] == len(want), f"slot {k}"
        if count[k] <= width:
            np.testing.assert_array_equal(table[k, :count[k]], want, err_msg=f"slot {k}")


# A start whose coincident pair the first pass pushes apart by several list skins (the firmware's
# golden start), with XSPH reading the list at the step's final positions; constants of a
# splashy tune trial (h 0.715 at rest spacing 0.5).
FAR_MOVER = {"sim.h": 0.715, "sim.xsph": 0.0226, "sim.tensile_k": 0.016, "sim.tensile_n": 6,
             "sim.tensile_dq": 0.303, "sim.max_speed": 22.9, "sim.skin_adapt": False}


def far_mover(cfgs, driver=None) -> Simulation:
    from taichi_pbf.firmware.golden import golden_gravity, golden_start

    cfgs = cfgs if isinstance(cfgs, list) else [cfgs]
    sim = Simulation(cfgs, driver=driver)
    start = golden_start(cfgs[0])
    for b in range(len(cfgs)):
        sim.set_state(start, np.zeros_like(start), sim=b)
    sim.set_gravity(*(float(g) for g in golden_gravity(cfgs[0], 1)[0]))
    return sim


@pytest.mark.parametrize("driver", DRIVERS)
def test_the_finish_sees_every_pair_within_h_after_a_pass_that_moved_far(driver):
    # The list radius must not change a step: pairs beyond h weigh exactly nothing. Before the
    # finish was a listed pass of its own, its XSPH read the list the last pass had outrun, and
    # at the skin 0.2 the run was 4.8e-4 off the skin-1 run after three steps (the C, which bins
    # again, agreed with the latter), where a one-ulp start drifts 3.3e-6.
    cfg = Config().replace(FAR_MOVER)
    narrow = far_mover(cfg.replace({"sim.skin": 0.2}), driver)
    moved = 0.0
    for _ in range(FAST_HORIZON):
        before = narrow.positions()
        narrow.step(1)
        moved = max(moved, float(np.linalg.norm(narrow.positions() - before, axis=1).max()))
    assert moved > 0.2 * cfg.sim.h  # a step moved a particle past the list's skin h / 2
    wide = far_mover(cfg.replace({"sim.skin": 1.0}), driver)
    wide.step(FAST_HORIZON)
    drift = start_drift(lambda: far_mover(cfg.replace({"sim.skin": 0.2}), driver), FAST_HORIZON)
    assert np.abs(narrow.positions() - wide.positions()).max() <= drift
    # Beside a simulation with one more pass, the finish's rebuild is made once, in whichever
    # pass the two-pass simulation copies its positions through: the same bits and counts (the
    # same kernel: the members differ in iterations only, which no kernel compiles in).
    batch = far_mover([cfg.replace({"sim.skin": 0.2}),
                       cfg.replace({"sim.skin": 0.2, "sim.iterations": 3})], driver)
    batch.step(FAST_HORIZON)
    assert batch.list_rebuilds(0) == narrow.list_rebuilds()
    np.testing.assert_array_equal(batch.positions(0), narrow.positions())


def test_free_cluster_conserves_momentum():
    # A compressed cluster far from every wall, no gravity: the pairwise position deltas are
    # equal and opposite, so the centre of mass stays put while particles move a lot.
    rng = np.random.default_rng(3)
    pos = (rng.uniform(-3.0, 3.0, size=(400, 2)) + 20.0).astype(np.float32)
    sim = scene_with(pos, (40.0, 40.0), 1.0, iterations=4)
    sim.set_gravity(0.0, 0.0)
    sim.step(3)
    after = sim.positions()
    assert np.abs(after - 20.0).max() < 10.0  # no wall was touched
    moved = np.abs(after - pos).sum(axis=0)
    drift = np.abs((after - pos).sum(axis=0))
    assert moved.min() > 10.0
    assert (drift / moved).max() < 1e-4


def tank_config(**sim):
    return Config({
        "sim": {"box": [40.0, 14.0], "iterations": 10, "dt": 0.005, "xsph": 0.01, **sim},
        "scene": {"blocks": [], "fills": [{"lower": [0, 0], "upper": [40, 14], "n": 1920}]},
    })


def interior(pos, box, h, depth_margin):
    top = np.percentile(pos[:, 1], 99)
    x, y = pos[:, 0], pos[:, 1]
    return (x > h) & (x < box[0] - h) & (y > h) & (y < top - depth_margin)


def test_settled_tank_holds_rest_density_without_drift():
    sim = Simulation(tank_config())
    sim.step(600)
    com = []
    for _ in range(10):  # two seconds of a settled tank: it sloshes a little but must not drift
        sim.step(40)
        com.append(sim.diagnostics().center_of_mass)
    com = np.array(com)
    d = sim.diagnostics()
    pos, rho = sim.positions(), sim.densities()
    inner = interior(pos, (40.0, 14.0), 1.0, depth_margin=1.0)
    err = np.abs(rho[inner] / 1.0 - 1.0)
    print(f"settled tank: {inner.sum()} interior particles, mean |rho/rho0-1| = {err.mean():.4f},"
          f" max = {err.max():.4f}; centre of mass x {com[:, 0].min():.3f}..{com[:, 0].max():.3f}"
          f" y {com[:, 1].min():.4f}..{com[:, 1].max():.4f}")
    assert inner.sum() > 800
    assert err.mean() < 0.01
    assert err.max() < 0.05
    assert np.abs(com[:, 0] - 20.0).max() < 0.1  # 0.25% of the tank width
    assert np.ptp(com[:, 1]) < 0.01
    assert d.kinetic_energy / len(pos) < 0.05


def test_reference_firmware_config_settles_into_a_pool():
    sim = Simulation(Config())
    assert sim.n == 128
    sim.step(800)
    d = sim.diagnostics()
    pos = sim.positions()
    height = np.percentile(pos[:, 1], 98)
    print(f"reference pool: height {height:.2f}, mean rho/rho0 {d.density_mean:.3f}, "
          f"compression mean {d.compression_mean:.4f} max {d.compression_max:.4f}")
    assert pos[:, 0].min() < 0.3 and pos[:, 0].max() > 7.7  # spread over the whole floor
    assert 2.0 < height < 4.5  # 128 x 0.25 mass over 8 wide at ~rest density: about 3-4 deep
    assert abs(d.center_of_mass[0] - 4.0) < 0.2
    assert 0.9 < d.density_mean < 1.1
    assert d.kinetic_energy / 128 < 0.5


def test_gravity_swinging_never_lets_a_particle_escape_or_enter_an_obstacle():
    cfg = Config({
        "sim": {"iterations": 3},
        "scene": {"obstacles": [{"lower": [3.0, 3.0], "upper": [5.0, 4.0]},
                                {"lower": [0.0, 6.0], "upper": [1.5, 8.0]}],
                  "blocks": [{"origin": [0.5, 0.5], "count": [14, 9], "spacing": 0.18}]},
    })
    sim = Simulation(cfg)
    for k in range(16):
        angle = math.radians(-90 + 90 * k + (180 if k % 3 == 0 else 0))
        for _ in range(25):
            sim.step(1, gravity=np.array([[100 * math.cos(angle), 100 * math.sin(angle)]]))
            p = sim.positions()
            assert (p >= 0).all() and (p[:, 0] <= 8).all() and (p[:, 1] <= 8).all()
            for lo, hi in (((3.0, 3.0), (5.0, 4.0)), ((0.0, 6.0), (1.5, 8.0))):
                inside = ((p[:, 0] > lo[0] + 1e-5) & (p[:, 0] < hi[0] - 1e-5)
                          & (p[:, 1] > lo[1] + 1e-5) & (p[:, 1] < hi[1] - 1e-5))
                assert not inside.any(), f"step {sim.steps}: particle inside an obstacle"


@pytest.mark.parametrize("driver", DRIVERS)
def test_two_runs_are_bit_identical(driver):
    # The parallel driver too: atomics in the binning, threads racing, and still the same bits.
    blocks = [{"origin": [1 + 0.05 * i, 1], "count": [50, 50], "spacing": 0.2, "jitter": 0.3}
              for i in range(2)]
    cfg = Config({"sim": {"box": [24.0, 14.0], "mass": 0.05},
                  "scene": {"blocks": blocks, "seed": 7}})
    runs = []
    for _ in range(2):
        sim = Simulation(cfg, driver=driver)
        sim.step(60)
        runs.append((sim.positions(), sim.velocities()))
    assert runs[0][0].tobytes() == runs[1][0].tobytes()
    assert runs[0][1].tobytes() == runs[1][1].tobytes()


@pytest.mark.bits
def test_batched_simulations_match_the_same_runs_alone():
    # A batch keeps the keys its members differ in out of the kernel's constants, alone they
    # are compiled in: two kernels, so the same bits under strict math (tests/agreement.py).
    cfgs = [Config().replace({"sim.tensile_k": k, "gravity.angle": a})
            for k, a in ((0.0, -90), (0.05, -60), (0.01, -120))]
    steps = horizon(120)
    batch = Simulation(cfgs)
    batch.step(steps)
    for b, cfg in enumerate(cfgs):
        alone = Simulation(cfg)
        alone.step(steps)
        assert_agree(batch, alone, start_drift(lambda c=cfg: Simulation(c), steps),
                     f"member {b}", sim_a=b)


def test_divergence_raises_naming_the_step():
    # Coincident particles with no relaxation: lambda = -C / 0 = -inf, times a zero gradient.
    pos = np.array([[4.0, 4.0], [4.0, 4.0], [4.0, 4.0]], np.float32)
    sim = scene_with(pos, (8.0, 8.0), 1.0, mass=0.25, eps=0.0)
    with pytest.raises(SimulationError, match=r"step 1 \(t = 0.01 s\).*NaN"):
        sim.step(3)


def test_memory_per_particle_is_small():
    sim = Simulation(tank_config())
    assert sim.memory_bytes() / sim.n < 200


def moving_cluster(velocity_of, **sim):
    """A free cluster at rest density, far from the walls, with initial velocities."""
    g = np.arange(-8, 8) * 0.5 + 0.25
    xx, yy = np.meshgrid(g, g)
    rel = np.stack([xx.ravel(), yy.ravel()], axis=1)
    pos = (rel + 20.0).astype(np.float32)
    s = scene_with(pos, (40.0, 40.0), 1.0, tensile_k=0.0, reynolds=0.0, **sim)
    s.set_state(pos, velocity_of(rel).astype(np.float32))
    s.set_gravity(0.0, 0.0)
    return s


def roughness(sim) -> float:
    v = sim.velocities()
    nbrs = sim.neighbour_lists()
    return float(np.mean([np.linalg.norm(v[i] - v[n].mean(axis=0))
                          for i, n in enumerate(nbrs) if len(n)]))


def test_xsph_smooths_velocities_and_keeps_momentum():
    rng = np.random.default_rng(5)
    noise = rng.normal(0.0, 2.0, size=(256, 2))
    runs = {}
    for c in (0.0, 0.2):
        s = moving_cluster(lambda rel, noise=noise: noise + np.array([3.0, 0.0]), xsph=c)
        p0 = s.velocities().sum(axis=0)
        s.step(10)
        runs[c] = (roughness(s), s.velocities().sum(axis=0), p0)
    assert runs[0.2][0] < 0.7 * runs[0.0][0]  # viscosity evens out neighbouring velocities
    np.testing.assert_allclose(runs[0.2][1], runs[0.2][2], rtol=2e-3)  # momentum kept


def test_vorticity_confinement_feeds_the_swirl():
    def swirl(rel):
        return 3.0 * np.stack([-rel[:, 1], rel[:, 0]], axis=1) / 4.0

    energy = {}
    for eps in (0.0, 40.0):
        s = moving_cluster(swirl, vorticity=eps, xsph=0.05)
        s.step(20)
        energy[eps] = s.diagnostics().kinetic_energy
    assert energy[40.0] > 1.05 * energy[0.0]


def test_an_unavailable_arch_is_a_clear_error():
    import os
    import subprocess
    import sys

    # No CUDA device on the CI machine. (Vulkan is not asserted: installing a browser brings
    # Mesa's software Vulkan driver, and then Taichi really does start on it.)
    code = ("from taichi_pbf import runtime\n"
            "from taichi_pbf.errors import ConfigError\n"
            "try:\n    runtime.init('cuda')\n"
            "except ConfigError as e:\n    print('ERR', e)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=120)
    assert "ERR sim.arch: 'cuda' is not available on this machine" in r.stdout
    # Vulkan with no driver to load (the loader pointed at none): one line naming the packages.
    vk = code.replace("'cuda'", "'vulkan'")
    env = {**os.environ, "VK_ICD_FILENAMES": "/nonexistent.json",
           "VK_DRIVER_FILES": "/nonexistent.json"}
    r = subprocess.run([sys.executable, "-c", vk], capture_output=True, text=True, timeout=120,
                       env=env)
    line = [ln for ln in r.stdout.splitlines() if ln.startswith("ERR")]
    assert line and "mesa-vulkan-drivers libvulkan1" in line[0], r.stdout + r.stderr
    with pytest.raises(Exception, match="already runs Taichi on 'cpu'"):
        from taichi_pbf import runtime
        runtime.init("vulkan")


def test_walls_with_density_hold_the_nominal_depth():
    # 1920 particles at rest spacing 0.5 in rows of 80: nominal depth 12, centre of mass 6.
    # With the plain clamp, particles pile onto the wall lines until their cut-off kernels reach
    # rest density, so the tank comes out short; walls that lend half-plane density fix that.
    found = {}
    for wd in (False, True):
        sim = Simulation(tank_config(wall_density=wd))
        sim.step(600)
        pos, d = sim.positions(), sim.diagnostics()
        found[wd] = (d.center_of_mass[1], int((pos[:, 1] < 1e-4).sum()))
        inner = interior(pos, (40.0, 14.0), 1.0, depth_margin=1.0)
        assert np.abs(sim.densities()[inner] - 1.0).mean() < 0.01
    assert found[False][1] > 50  # a row on the floor line
    assert found[True][1] == 0  # nobody on it: the wall's density holds them off
    assert abs(found[True][0] - 6.0) < 0.1 < abs(found[False][0] - 6.0)


@pytest.mark.bits
def test_every_driver_computes_the_same_steps():
    cfgs = [Config().replace({"sim.tensile_k": k}) for k in (0.0, 0.01, 0.05)]
    cfgs.append(Config().replace({"sim.xsph": 0.05, "sim.vorticity": 0.05}))  # float sums
    steps = horizon(40)
    per_sim, *others = (Simulation(cfgs, driver=d) for d in DRIVERS)
    for s in (per_sim, *others):
        s.step(steps)
    drift = [start_drift(lambda: Simulation(cfgs, driver="per_sim"), steps, b)
             for b in range(len(cfgs))]
    for other in others:
        for b in range(len(cfgs)):  # same operations in the same order (strict: same bits)
            assert_agree(per_sim, other, drift[b], f"member {b}", sim_a=b, sim_b=b)
        assert other.steps == steps


def test_set_state_replaces_positions_and_velocities_of_one_simulation():
    cfgs = [Config(), Config().replace({"sim.tensile_k": 0.0})]
    sim = Simulation(cfgs)
    sim.step(30)  # particles are now stored in cell order, not scene order
    rng = np.random.default_rng(2)
    pos = rng.uniform([0.5, 0.5], [7.5, 7.5], size=(128, 2)).astype(np.float32)
    vel = rng.normal(0, 1, size=(128, 2)).astype(np.float32)
    other = sim.positions(0)
    sim.set_state(pos, vel, sim=1)
    np.testing.assert_array_equal(sim.positions(1), pos)
    np.testing.assert_allclose(sim.velocities(1), vel, atol=1e-4)
    np.testing.assert_array_equal(sim.positions(0), other)
    sim.step(1)
    # One step later the particles of simulation 1 moved from there by about v dt.
    assert np.abs(sim.positions(1) - (pos + vel * 0.01)).mean() < 0.05
    with pytest.raises(ValueError, match="must be \\(128, 2\\)"):
        sim.set_state(pos[:5], sim=0)
    with pytest.raises(ValueError, match="in the 8 x 8 box"):
        sim.set_state(pos + 8.0, sim=0)


def test_the_list_table_shrinks_after_the_start_and_how_steps_are_called_changes_no_bit():
    # The patch starts at four times rest density: the lists are long at first, then the
    # table narrows again at the first width epoch (256 steps). Widths change only there, so a
    # run's bits depend neither on the driver (two kernels: strict math, tests/agreement.py)
    # nor on how its steps are split into calls (one kernel: any math).
    whole = Simulation(Config())
    whole.step(1)
    start = whole.memory_bytes()
    whole.step(299)
    assert whole.memory_bytes() < start - 20 * 4 * whole.n  # at least 20 entries a particle
    one_by_one = Simulation(Config())
    for _ in range(30):
        one_by_one.step(10)
    others = [one_by_one]
    if strict():  # under fast math test_every_driver_computes_the_same_steps compares drivers
        team = Simulation(Config(), driver="team")
        for _ in range(3):
            team.step(100)
        parallel = Simulation(Config(), driver="parallel")
        parallel.step(300)
        others += [team, parallel]
    for other in others:
        assert_agree(other, whole, None, "split calls" if other is one_by_one else "driver")


def test_a_lone_simulation_runs_a_call_in_one_launch_past_epochs_where_nothing_changes():
    # A launch costs about 0.15 ms of Taichi's argument handling, so a lone simulation on one
    # thread steps a whole call in one launch, stopping early only at a width epoch where its
    # width changes (the start's, at step 256, above) or it failed: the same bits as calls that
    # end at every epoch or in between. Which later epochs change a width follows the
    # trajectory, which follows the CPU's rounding (docs/reproducibility.md): the rule is
    # checked, not a count.
    from taichi_pbf.solver.tables import WIDTH_EPOCH

    sim = Simulation(Config())
    launches = []
    advance = sim._advance

    def counted(*args):
        failed, resize, reached = advance(*args)
        launches.append((int(args[1]), int(args[2]), int(reached), bool(resize)))
        return failed, resize, reached

    sim._advance = counted
    sim.step(1300)  # epochs 256 (the table narrows: a second launch), 512, 768, 1024, 1280
    assert launches[0][:2] == (0, 1300) and launches[1][0] == 256
    for (_, target, reached, resize), nxt in zip(launches, launches[1:] + [None], strict=True):
        assert target == 1300  # one launch for the whole call...
        if reached < 1300:  # ...ended early only where a width changed, at an epoch
            assert resize and reached % WIDTH_EPOCH == 0 and nxt[0] == reached
    assert launches[-1][2] == 1300 and not launches[-1][3]
    assert sim.steps == 1300
    pieces = Simulation(Config())
    for n in (7, 249, 256, 300, 488):  # calls ending before, at and past epochs
        pieces.step(n)
    assert pieces.positions().tobytes() == sim.positions().tobytes()
    assert pieces.velocities().tobytes() == sim.velocities().tobytes()


@pytest.mark.bits
def test_the_table_and_the_cell_scan_give_the_same_bits():
    # The pass's neighbour sums are exact (fixed point), so a particle whose list outgrew its
    # simulation's width and scans its cells instead gets the very bits the table gives. Here
    # one run's width is cut to 2 entries from the start: nearly every particle scans until
    # the width epoch at step 256.
    from taichi_pbf.solver import drivers
    from taichi_pbf.solver.tables import INT

    # The scan is scalar code, the table loop a vector body: the same bits under strict math,
    # within rounding under fast math (tests/agreement.py).
    cfg = Config()  # xsph and vorticity off: every neighbour sum of a step is a pass's
    steps = horizon(200)
    listed, scanned = Simulation(cfg), Simulation(cfg)
    simi = scanned._simi.to_numpy()
    simi[:, INT.width] = 2
    scanned._simi.from_numpy(simi)
    drivers.relist(scanned._width, *scanned._arrays())
    for sim in (listed, scanned):
        sim.step(steps)
    status = scanned._simi.to_numpy()[0]
    assert status[INT.width] == 2 and status[INT.overflow] > 0.9 * scanned.n  # it did scan
    assert listed._simi.to_numpy()[0, INT.overflow] < 0.1 * listed.n
    assert_agree(scanned, listed, start_drift(lambda: Simulation(cfg), steps), "scan vs table")


def test_the_driver_follows_the_size_and_a_team_that_cannot_meet_stalls_instead_of_hanging():
    import taichi as ti

    from taichi_pbf.solver import drivers
    from taichi_pbf.solver.team import TEAM_WORDS

    assert Simulation(Config()).driver == "per_sim"  # 128 particles: one thread
    pos = np.stack(np.meshgrid(np.arange(40) * 0.5 + 0.5, np.arange(30) * 0.5 + 0.5), -1)
    big = scene_with(pos.reshape(-1, 2).astype(np.float32), (24.0, 24.0), 1.0)
    threads = int(ti.lang.impl.current_cfg().cpu_max_num_threads)
    if threads < 2:
        pytest.skip("a one-thread Taichi pool runs no team")
    assert big.n == 1200 and big.driver == "team"
    cells = ti.ndarray(ti.i32, (TEAM_WORDS,))
    assert drivers.team_probe(threads, cells) == 0
    # One member more than the pool has threads: the last cannot start while the others wait
    # for it, so their barrier times out (in about 50 ms) and says so.
    assert drivers.team_probe(threads + 1, cells) == 1


@pytest.mark.bits
def test_switching_drivers_between_launches_changes_no_bit(monkeypatch):
    # Every driver computes the same bits, so the default choice may switch between launches
    # (simulation.DriverChoice): here it tries the other driver from the start and often.
    from taichi_pbf.solver import simulation

    monkeypatch.setattr(simulation.DriverChoice, "TRY_AFTER", 0.0)
    monkeypatch.setattr(simulation.DriverChoice, "TRY_STEPS", 1)
    monkeypatch.setattr(simulation.DriverChoice, "RETRY", 2)
    pos = np.stack(np.meshgrid(np.arange(40) * 0.5 + 4.0, np.arange(30) * 0.5 + 0.5), -1)
    pos = pos.reshape(-1, 2).astype(np.float32)
    mixed = scene_with(pos, (30.0, 30.0), 1.0)
    if mixed.drivers != ("team", "per_sim"):
        pytest.skip("no team on this machine: one driver to choose from")
    alone = scene_with(pos, (30.0, 30.0), 1.0, driver="per_sim")
    for _ in range(12):
        for sim in (mixed, alone):
            sim.step(20)
    assert min(mixed._choice._launches.values()) >= 3  # both drivers ran several launches
    # Two kernels: the same bits under strict math; under fast math as close as a one-ulp
    # start gets over the same 240 steps (this calm lattice drifts little).
    drift = None if strict() else start_drift(
        lambda: scene_with(pos, (30.0, 30.0), 1.0, driver="per_sim"), 240)
    assert_agree(mixed, alone, drift, "mixed drivers")


# --- the batch's constants (solver/tables.py: COMPILED_IN) --------------------------------------

ALL_COMPILED_KEYS = tuple(sorted({f"sim.{k}" for keys in (*tables.COMPILED_IN.values(),
                                                          *tables.COMPILED_IN_INT.values())
                                  for k in keys}))


def compiled(kernel) -> int:
    """How many instances of a kernel this process compiled (or loaded) so far."""
    return len(kernel._primal.compiled_kernels)


@pytest.mark.parametrize("key, value", [
    ("sim.h", 1.2), ("sim.mass", 0.3), ("sim.rest_density", 1.1), ("sim.tensile_k", 0.02),
    ("sim.tensile_n", 3), ("sim.tensile_dq", 0.2), ("sim.dt", 0.005), ("sim.eps", 1e-5),
    ("sim.clamp", -0.01), ("sim.restitution", 0.7), ("sim.box", [10.0, 6.0]),
    ("sim.reynolds", 50.0), ("sim.xsph", 0.1), ("sim.vorticity", 0.1), ("sim.max_speed", 20.0),
    ("sim.skin", 0.3)])
def test_each_compiled_column_derives_from_the_keys_it_declares(key, value):
    # A key outside a column's declared sources must not change it: else a batch that varies
    # that key alone, or a caller that marks it varying, would keep a stale constant.
    base, other = Config(), Config().replace({key: value})
    rows = lambda c: (tables.param_row(c.sim), tables.int_row(  # noqa: E731
        c.sim, n=1, offset=0, cell_offset=0, obstacles=(0, 0), pushes=(0, 0), base_width=2))
    (f0, i0), (f1, i1) = rows(base), rows(other)
    name = key.removeprefix("sim.")
    for cols, declared, a, b in ((tables.PARAM, tables.COMPILED_IN, f0, f1),
                                 (tables.INT, tables.COMPILED_IN_INT, i0, i1)):
        for col, keys in declared.items():
            i = cols.names.index(col)
            if name not in keys:
                assert a[i] == b[i], f"{col} changed with {key} but does not declare it"
    # Marking the key varying keeps exactly the columns derived from it out.
    together = tables.constants([f0, f1], [i0, i1])
    apart = tables.constants([f0], [i0], varying=(name,))
    for t, cols, declared in ((0, tables.PARAM, tables.COMPILED_IN),
                              (1, tables.INT, tables.COMPILED_IN_INT)):
        for col, keys in declared.items():
            i = cols.names.index(col)
            assert apart[t][i] == (None if name in keys else together[t][i])


@pytest.mark.bits
def test_constants_are_what_a_batch_shares_and_change_no_bit():
    # The patch alone has every COMPILED_IN column as a constant (XSPH and vorticity as off:
    # their loops left out); the same runs with none of them (every key varying) give the
    # same bits, on every driver, with and without XSPH,
    # vorticity, viscous decay, a speed limit, obstacles and walls with density.
    cfgs = [Config(), Config().replace({
        "sim.h": 0.8, "sim.mass": 0.16, "sim.rest_density": 1.3, "sim.tensile_dq": 0.2,
        "sim.tensile_k": 0.03, "sim.tensile_n": 3, "sim.xsph": 0.05, "sim.vorticity": 0.05,
        "sim.wall_density": True, "sim.reynolds": 200.0, "sim.max_speed": 8.0,
        "scene.obstacles": [{"lower": [3.0, 0.0], "upper": [4.0, 2.0]}]})]
    alone = Simulation(cfgs[0])
    assert set(alone.constants) == set(tables.COMPILED_IN) | set(tables.COMPILED_IN_INT)
    assert alone.constants["h"] == 1.0 and alone.constants["scorr_exp"] == -4
    swept = Simulation([cfgs[0], cfgs[0].replace({"sim.tensile_k": 0.05})])
    assert "tensile_k" not in swept.constants and "scorr_exp" not in swept.constants
    assert swept.constants["poly6"] == alone.constants["poly6"]
    assert Simulation(cfgs[0], varying=ALL_COMPILED_KEYS).constants == {}
    assert "tensile_n" not in Simulation(cfgs[1]).constants  # n = 3: tables.ONLY_WHERE
    # XSPH and vorticity are compiled in only as off (their neighbour loops then left out).
    assert alone.constants["xsph"] == 0.0 and alone.constants["vorticity"] == 0.0
    assert not {"xsph", "vorticity"} & set(Simulation(cfgs[1]).constants)
    # Constants folded in let fast math reassociate around them: the same bits under strict
    # math, within rounding under fast math (tests/agreement.py).
    steps = horizon(60)
    for cfg in cfgs:
        drift = start_drift(lambda c=cfg: Simulation(c), steps)
        for driver in DRIVERS:
            runs = [Simulation(cfg, driver=driver, varying=v) for v in ((), ALL_COMPILED_KEYS)]
            for sim in runs:
                sim.step(steps)
            assert_agree(runs[0], runs[1], drift, f"{driver}, constants vs table")


def test_a_simulation_per_thread_builds_its_lists_in_its_stepping_kernel(monkeypatch):
    # The first list, set_state's and neighbour_lists' refreshes: through the stepping kernel's
    # own rebuild (one_step's fresh mode), so that the patch's run needs no bin_current.
    calls = []
    stock = drivers.bin_current
    monkeypatch.setattr(drivers, "bin_current", lambda *a: calls.append(a) or stock(*a))
    sim = Simulation(Config(), driver="per_sim")
    sim.step(2)
    sim.set_state(sim.positions())
    assert len(sim.neighbour_lists()) == sim.n
    assert calls == []
    assert sim.list_rebuilds() >= 2  # the first list and set_state's, at least
    Simulation(Config(), driver="parallel")
    assert len(calls) == 1  # the other drivers build with bin_current


def test_kernels_compile_once_per_set_of_constants():
    kernel = drivers.advance_alone
    Simulation(Config()).step(1)
    seen = compiled(kernel)
    # Other scenes, gravity and solver keys outside COMPILED_IN: the same kernel.
    same = Config().replace({"sim.restitution": 0.7, "sim.clamp": -0.01, "gravity.angle": -60,
                             "scene.blocks": [{"origin": [1.0, 1.0], "count": [10, 10],
                                               "spacing": 0.25}]})
    Simulation(same).step(1)
    assert compiled(kernel) == seen
    Simulation(Config().replace({"sim.tensile_k": 0.0123})).step(1)  # new constants: one more
    assert compiled(kernel) == seen + 1
    # A varying key is read from the table: set_config changes it without a compile.
    sim = Simulation(Config(), varying=("sim.tensile_k",))
    sim.step(1)
    seen = compiled(kernel)
    sim.set_config(Config().replace({"sim.tensile_k": 0.0456}))
    sim.step(1)
    assert compiled(kernel) == seen
    # A compiled-in one recompiles once, at the next step, and the run goes on from its state.
    sim.set_config(Config().replace({"sim.tensile_k": 0.0456, "sim.mass": 0.26}))
    assert sim.constants["mass"] == np.float32(0.26)
    sim.step(1)
    sim.step(1)
    assert compiled(kernel) == seen + 1 and sim.steps == 4


# --- the list's skin (lists.steer_skin) ------------------------------------------------------

def narrow(sim: Simulation, b: int = 0) -> int:
    return int(sim._simi.to_numpy()[b, tables.INT.narrow])


@pytest.mark.bits
def test_a_settled_pool_narrows_its_list_to_half_the_skin_and_keeps_every_bit():
    # Without XSPH or vorticity every neighbour sum of a step is a pass's, exact, so the
    # list's radius changes no bit; the narrow list is shorter and still holds every pair.
    from taichi_pbf.solver.lists import LIST_MARGIN
    from taichi_pbf.solver.tables import IDS, PARAM, STATE, WIDTH_EPOCH

    adaptive = Simulation(Config())
    fixed = Simulation(Config().replace({"sim.skin_adapt": False}))
    for sim in (adaptive, fixed):
        sim.step(3 * WIDTH_EPOCH)
    assert narrow(adaptive) == 1 and narrow(fixed) == 0
    # The narrower table is another vector loop: the same bits under strict math; under fast
    # math the two runs drift apart over these 768 steps like any two roundings
    # (tests/agreement.py), and what makes the narrow list safe is checked below: it holds
    # every pair within its radius, and the pass sees exactly the pairs within h.
    if strict():
        assert_agree(adaptive, fixed, None, "narrow vs full skin")
    entries = [sim._ids.to_numpy()[IDS.count].mean() for sim in (adaptive, fixed)]
    assert entries[0] < 0.9 * entries[1], entries
    # Each count is the particles within h (1 + skin / 2) of the build position, by brute force.
    st, ids, simf = adaptive._st.to_numpy(), adaptive._ids.to_numpy(), adaptive._simf.to_numpy()
    lx = np.stack([st[STATE.lx], st[STATE.ly]], axis=1)
    rl = (np.float32(0.5) * (simf[0, PARAM.h] + simf[0, PARAM.cell])
          * np.float32(LIST_MARGIN))
    within = brute_force_neighbours(lx, rl)
    borderline = np.abs(squared_distances(lx) - rl * rl) < 1e-5 * rl * rl
    for k in range(adaptive.n):
        assert abs(ids[IDS.count][k] - len(within[k])) <= borderline[k].sum(), f"slot {k}"
    # ...and the pass's loop finds exactly the pairs within h at the current positions.
    got = adaptive.neighbour_lists()
    want = brute_force_neighbours(adaptive.positions(), 1.0)
    for i in range(adaptive.n):
        np.testing.assert_array_equal(got[i], want[i], err_msg=f"particle {i}")
    # Turned off live, the list is at the full skin again from the next step.
    adaptive.set_config(Config().replace({"sim.skin_adapt": False}))
    for sim in (adaptive, fixed):
        sim.step(5)
    assert narrow(adaptive) == 0
    if strict():
        assert_agree(adaptive, fixed, None, "after turning the skin back to full")


def test_a_splash_widens_its_list_within_steps_and_tries_less_and_less_often():
    from pathlib import Path

    from taichi_pbf.config import load_config
    from taichi_pbf.solver.tables import INT, WIDTH_EPOCH

    # The patch with the splashy constants of an earlier tune (its trial 85, docs/tune.md):
    # XSPH on, no velocity clamp, so drops fly fast enough to outrun a narrow list.
    cfg = load_config(Path(__file__).resolve().parents[1] / "configs" / "patch.yaml").replace({
        "sim.h": 0.852182, "sim.tensile_k": 1.50117e-06, "sim.tensile_n": 3,
        "sim.tensile_dq": 0.213026, "sim.restitution": 0.338351, "sim.xsph": 0.00935695,
        "sim.reynolds": 73.2946})
    adaptive, fixed = Simulation(cfg), Simulation(cfg.replace({"sim.skin_adapt": False}))
    narrowed = 0
    for _ in range(12):
        for _step in range(WIDTH_EPOCH // 8):
            adaptive.step(8)
            narrowed += narrow(adaptive)
        fixed.step(WIDTH_EPOCH)
    status = adaptive._simi.to_numpy()[0]
    # Tries after 1, 2 and 4 epochs at the full skin, each over within a few steps (its
    # narrow lists rebuild about every step, the full skin's about every 30th).
    assert status[INT.narrow_backoff] >= 8, status[INT.narrow_backoff]
    assert 1 <= narrowed <= 12, narrowed  # eighth-epochs found narrow, of 384
    assert adaptive.list_rebuilds() < 1.1 * fixed.list_rebuilds() + 10
    assert adaptive.failure() is None


@pytest.mark.bits
def test_every_driver_and_a_batch_narrow_alike():
    # With XSPH and vorticity a sum of the finish follows the list, so its radius changes the
    # last bits; every driver and a batch must still narrow at the same step, to the same bits.
    from taichi_pbf.solver.tables import WIDTH_EPOCH

    cfgs = [Config(), Config().replace({"sim.xsph": 0.05, "sim.vorticity": 0.05})]
    runs = [Simulation(cfgs, driver=d) for d in DRIVERS]
    alone = Simulation(cfgs[1])
    for sim in (*runs, alone):
        sim.step(2 * WIDTH_EPOCH + 40)
    assert [narrow(runs[0], b) for b in range(2)] == [1, 1]
    # Under fast math each kernel rounds its own way and 552 steps of the patch amplify that
    # (tests/agreement.py): there every driver and the lone run must still have narrowed.
    for other in runs[1:]:
        assert [narrow(other, b) for b in range(2)] == [1, 1]
        if strict():
            for b in range(2):
                assert_agree(runs[0], other, None, f"{other} member {b}", sim_a=b, sim_b=b)
    assert narrow(alone) == 1
    if strict():
        assert_agree(alone, runs[0], None, "alone vs batch member 1", sim_b=1)
