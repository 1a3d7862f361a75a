"""The look metrics (taichi_pbf/look.py, docs/metrics.md): constructed cases with known answers,
the solver's fluid on cases whose answer is known (a resting pool does not splash, a dropped blob
does, tensile_k 0.1 is spray), and the seed post's two claims: tensile correction lowers surface
noise, and the gradient-sum lambda lowers squish (against a numpy oracle of the plain density
error, which the solver cannot select)."""

import json
from pathlib import Path

import numpy as np
import pytest
import reference_oracle as oracle

from taichi_pbf.config import Config, load_config
from taichi_pbf.errors import ConfigError
from taichi_pbf.look import (
    FRAME_KEYS,
    SUMMARY,
    LookMeter,
    LookSettings,
    add_frames,
    bodies,
    densities,
    pairs_within,
    regime_of,
    stray_leds,
    stray_leds_batch,
    surely_not,
)
from taichi_pbf.metrics import SUMMARY_METRICS
from taichi_pbf.run import run_batch

F = np.float32
PATCH = Path(__file__).resolve().parents[1] / "configs" / "patch.yaml"
DOWN = (0.0, -100.0)


def lattice(nx, ny, spacing=0.5, origin=(3.0, 3.0)):
    ix, iy = np.meshgrid(np.arange(nx), np.arange(ny))
    return np.stack([origin[0] + ix.ravel() * spacing, origin[1] + iy.ravel() * spacing], 1)


def meter(n, box=(14.0, 14.0), **settings):
    return LookMeter(n=n, h=1.0, mass=0.25, rest_density=1.0, box=box,
                     settings=LookSettings(**settings))


# --- geometry against brute force ------------------------------------------------------------


def test_pairs_densities_and_bodies_match_brute_force():
    rng = np.random.default_rng(3)
    pos = rng.uniform(0, 6, size=(300, 2))
    i, j, r = pairs_within(pos, 1.0)
    d = np.linalg.norm(pos[:, None] - pos[None], axis=2)
    want = {(a, b) for a, b in zip(*np.nonzero(d < 1.0), strict=True) if a < b}
    got = [(min(a, b), max(a, b)) for a, b in zip(i.tolist(), j.tolist(), strict=True)]
    assert len(got) == len(set(got)) and set(got) == want  # each pair once
    np.testing.assert_allclose(r, d[i, j])
    rho = densities(len(pos), i, j, r, 1.0, 0.25)
    np.testing.assert_allclose(rho, (0.25 * oracle.poly6((d * d).astype(F), 1.0)).sum(1),
                               rtol=1e-5)
    lab = bodies(len(pos), i, j)
    reach = d < 1.0  # transitive closure: two particles share a body iff linked by a chain
    for _ in range(12):
        reach = (reach.astype(np.int32) @ reach.astype(np.int32)) > 0
    assert np.array_equal(lab[:, None] == lab[None, :], reach)


def test_a_batch_of_meters_gets_the_numbers_each_gets_alone():
    rng = np.random.default_rng(1)
    frames = [[rng.uniform(0, 6, size=(n, 2)) for n in (40, 64, 50)] for _ in range(4)]
    hs = (1.0, 0.8, 1.2)
    def make():
        return [LookMeter(n=len(p), h=h, mass=0.25, rest_density=1.0, box=(8.0, 8.0),
                          settings=LookSettings(settle_s=0.0, warmup_s=0.0))
                for p, h in zip(frames[0], hs, strict=True)]
    alone, together = make(), make()
    for f, pos in enumerate(frames):
        vel = [np.sin(p) for p in pos]
        rows = add_frames(together, f / 60, pos, vel, [DOWN] * 3)
        assert rows == [m.add(f / 60, p, v, DOWN) for m, p, v in
                        zip(alone, pos, vel, strict=True)]
    assert [m.summary() for m in together] == [m.summary() for m in alone]


def test_a_mixed_batch_gets_the_numbers_each_gets_alone():
    """Different boxes, settings, gravity (one meter steady, one tilting, one weightless), LED
    views given to some: each meter's rows and summary are those it gets alone."""
    rng = np.random.default_rng(2)
    specs = [((8.0, 8.0), 1.0, LookSettings(settle_s=0.0, warmup_s=0.0)),
             ((6.0, 10.0), 0.9, LookSettings(settle_s=0.1, warmup_s=0.05, column=0.4, small=2)),
             ((8.0, 8.0), 1.1, LookSettings(settle_s=0.0, warmup_s=0.0, close=0.4))]
    def make():
        return [LookMeter(n=60, h=h, mass=0.25, rest_density=1.0, box=box, settings=st)
                for box, h, st in specs]
    alone, together = make(), make()
    pos = [rng.uniform(0.2, 5.8, size=(60, 2)) for _ in specs]
    for f in range(30):
        pos = [np.clip(p + rng.normal(0, 0.05, p.shape), 0.05, 5.9) for p in pos]
        vel = [rng.normal(0, 2, p.shape) for p in pos]
        grav = [DOWN, (30.0 * np.sin(f / 5), -90.0), (0.0, 0.0)]
        lits = [rng.random((16, 8)) < 0.2, None, rng.random((8, 8)) < 0.5]
        rows = add_frames(together, f / 60, pos, vel, grav, lits)
        assert rows == [m.add(f / 60, p, v, g, lit=lt) for m, p, v, g, lt in
                        zip(alone, pos, vel, grav, lits, strict=True)]
    assert [m.summary() for m in together] == [m.summary() for m in alone]
    assert any(r["squish"] is not None for r in alone[0].rows)  # the steady parts ran
    assert all(r["squish"] is None and not r["steady"] for r in alone[2].rows)


# --- constructed cases -----------------------------------------------------------------------


def test_a_lattice_at_rest_density_is_not_squished():
    pos = lattice(16, 8)  # spacing 0.5 = sqrt(m / rho0): exactly rest density
    m = meter(len(pos), settle_s=0.0)
    row = m.add(0.0, pos, np.zeros_like(pos), DOWN)
    assert row["steady"] and row["squish"] == 0.0
    assert row["area_ratio"] == pytest.approx(1.0, abs=0.02)
    assert row["density_ratio"] == pytest.approx(1.0, abs=0.02)
    assert row["surface_vrms"] == 0.0 and row["surface_close"] == 0.0 and row["detached"] == 0


def test_a_column_compressed_at_the_bottom_is_squished_by_its_density_ratio():
    # Rows 0-7 at vertical spacing 0.4 (density 1.25), rows 8-15 at 0.5 (density 1.0).
    ys = np.concatenate([np.arange(8) * 0.4, 8 * 0.4 + np.arange(8) * 0.5])
    ix, iy = np.meshgrid(np.arange(16), np.arange(16))
    pos = np.stack([2 + ix.ravel() * 0.5, 2 + ys[iy.ravel()]], 1)
    m = meter(len(pos), settle_s=0.0)
    row = m.add(0.0, pos, np.zeros_like(pos), DOWN)
    # The deepest interior third sits in the dense part, the shallowest in the rest part.
    assert row["squish"] == pytest.approx(0.25, abs=0.04)
    assert row["area_ratio"] < 0.95  # the compressed fluid takes up less space
    flipped = m.add(0.1, pos, np.zeros_like(pos), (0.0, 100.0))  # gravity up: dense on top
    assert flipped["squish"] == pytest.approx(1 / 1.25 - 1, abs=0.04)
    late = meter(len(pos))  # settle_s 0.5: steady only once gravity has held for 0.5 s
    assert [late.add(t, pos, np.zeros_like(pos), DOWN)["steady"] for t in (0, 0.3, 0.5)] == [
        False, False, True]


def test_surface_noise_is_jitter_of_the_top_and_crowding_of_its_pairs():
    pos = lattice(16, 8)
    rng = np.random.default_rng(0)
    calm, still = meter(len(pos), settle_s=0.0), np.zeros_like(pos)
    wave = np.tile([2.0, 0.0], (len(pos), 1))  # everything moving together is not noise
    assert calm.add(0.0, pos, wave, DOWN)["surface_vrms"] == pytest.approx(0.0, abs=1e-9)
    noisy = meter(len(pos), settle_s=0.0)
    vel = still.copy()
    top = pos[:, 1] == pos[:, 1].max()
    vel[top] = rng.normal(0, 3.0, size=(top.sum(), 2))
    crowded = pos.copy()
    crowded[top, 0] = 3 + np.arange(top.sum()) * 0.2  # 0.2 h apart: below close = 0.25 h
    row = noisy.add(0.0, crowded, vel, DOWN)
    assert row["surface_vrms"] > 2.0
    assert row["surface_close"] > 0.05  # the lattice's own surface pairs: none crowded


def test_a_drop_counts_as_a_splash_after_hold_frames_with_its_height():
    pool = lattice(16, 4)  # top row at y = 4.5
    n = len(pool) + 1
    m = meter(n, warmup_s=0.0)
    for f in range(6):  # a drop 2 units above the pool's top for 6 frames, then back in
        drop = [8.0, 6.5] if f < 5 else [8.0, 4.5]
        pos = np.vstack([pool, drop])
        m.add(f / 60, pos, np.zeros_like(pos), DOWN)
    s = m.summary()
    assert s["splash_count"] == 1 and s["splash_height"] == pytest.approx(2.0)
    brief = meter(n, warmup_s=0.0)
    for f in range(4):  # detached for 2 frames only: not a splash
        drop = [8.0, 6.5] if f in (1, 2) else [8.0, 4.5]
        pos = np.vstack([pool, drop])
        brief.add(f / 60, pos, np.zeros_like(pos), DOWN)
    assert brief.summary()["splash_count"] == 0


def test_stray_leds_are_the_lit_leds_outside_the_largest_blob():
    lit = np.zeros((16, 8), bool)
    assert stray_leds(lit) == 0
    lit[10:, :] = True  # the fluid: 48 LEDs
    assert stray_leds(lit) == 0
    lit[2, 2] = True  # a drop alone
    lit[4, 5] = lit[5, 6] = True  # a drop of two touching by a corner: one blob
    assert stray_leds(lit) == 3
    lit[9, 0] = True  # touching the fluid by its side: part of the fluid
    assert stray_leds(lit) == 3
    rng = np.random.default_rng(1)  # against a brute-force labelling (scipy-free)
    for _ in range(20):
        m = rng.random((8, 16)) < 0.3
        lab = -np.ones(m.shape, int)
        k = 0
        for y, x in zip(*np.nonzero(m), strict=True):
            if lab[y, x] >= 0:
                continue
            stack = [(y, x)]
            lab[y, x] = k
            while stack:
                a, b = stack.pop()
                for dy in (-1, 0, 1):
                    for dx in (-1, 0, 1):
                        p, q = a + dy, b + dx
                        if 0 <= p < 8 and 0 <= q < 16 and m[p, q] and lab[p, q] < 0:
                            lab[p, q] = k
                            stack.append((p, q))
            k += 1
        sizes = np.bincount(lab[m]) if m.any() else np.zeros(1, int)
        assert stray_leds(m) == int(m.sum() - sizes.max())
    # Many matrices at once, of different sizes, some empty or full: each its own count (no
    # blob reaches from one matrix into the next, whatever touches their edges).
    mats = [rng.random((int(rng.integers(1, 17)), int(rng.integers(1, 17))))
            < rng.uniform(0, 1) for _ in range(40)]
    mats += [np.ones((8, 16), bool), np.zeros((16, 8), bool)]
    assert stray_leds_batch(mats).tolist() == [stray_leds(m) for m in mats]


def test_led_splash_is_the_mean_of_stray_leds_while_sloshing():
    pool = lattice(16, 4)
    n = len(pool)
    m = meter(n, warmup_s=0.0, settle_s=0.5)
    lit = np.zeros((8, 8), bool)
    lit[5:, :] = True
    strays = []
    for f in range(60):  # gravity turning for the first 0.5 s (sloshing), then still
        g = (-100 * np.sin(f / 59), -100 * np.cos(f / 59)) if f < 30 else (
            -100 * np.sin(29 / 59), -100 * np.cos(29 / 59))
        frame = lit.copy()
        k = f % 3  # 0, 1 or 2 stray LEDs, apart from the fluid and from each other
        for x in range(k):
            frame[0, 3 * x] = True
        strays.append(k)
        row = m.add(f / 60, pool, np.zeros_like(pool), g, lit=frame)
        assert row["led_stray"] == k
    s = m.summary()
    # Frame f counts the 1/60 s since the previous frame; the frames within settle_s of
    # gravity's last change (frame 29) are the sloshing ones (the pool itself is still).
    want = [k for f, k in enumerate(strays) if f >= 1 and f / 60 - 29 / 60 < 0.5 - 1e-9]
    assert s["sloshing_s"] == pytest.approx(len(want) / 60)
    assert s["led_splash"] == pytest.approx(np.mean(want))
    assert meter(n).summary()["led_splash"] is None  # no LED view given: not measured


def test_the_bounds_contain_every_summary_the_run_can_still_reach(tmp_path):
    """LookMeter.bounds(frames_left), taken at every frame of real runs (the patch in two
    realisations), holds the summary that the run ends with: what a tune's pruner relies on
    to stop only trials that cannot meet a constraint."""
    from taichi_pbf.run import Record, led_stage, record_frames
    from taichi_pbf.solver import Simulation
    from taichi_pbf.tune.spec import realisation

    base = load_config(PATCH, ["output.frames=75", "render.gif=false"])
    cfgs = [base, realisation(base, 1, 1e-4)]
    sim = Simulation(cfgs)
    records = [Record(c, led_stage(c), None, previews=False) for c in cfgs]
    seen = [[] for _ in cfgs]

    def each(f, recs):
        for b, r in enumerate(recs):
            seen[b].append(r.look.bounds(75 - f - 1))

    clock = {k: 0.0 for k in ("simulate", "readback", "leds")}
    record_frames(cfgs, sim, records, clock, each_frame=each)
    checked = 0
    for b, r in enumerate(records):
        final = r.look.summary()
        assert len(seen[b]) == 75
        for bounds in seen[b]:
            for metric, (lo, hi) in bounds.items():
                if final[metric] is not None:
                    assert lo - 1e-12 <= final[metric] <= hi + 1e-12, (metric, lo, hi)
                    checked += 1
            if surely_not("liquid", bounds):
                assert final["regime"] != "liquid"
        last = seen[b][-1]  # no frame left: the bounds are the figures themselves
        for metric, (lo, hi) in last.items():
            assert lo == pytest.approx(hi) == pytest.approx(final[metric])
    assert checked > 200


def test_big_runs_skip_the_look_metrics(monkeypatch):
    import taichi_pbf.look as look

    monkeypatch.setattr(look, "MAX_PARTICLES", 100)
    pos = lattice(16, 8)
    m = meter(len(pos), settle_s=0.0)
    assert set(m.add(0.0, pos, np.zeros_like(pos), DOWN).values()) == {None}
    assert set(m.summary().values()) == {None} and set(m.summary()) == set(SUMMARY)


def test_regime_thresholds():
    assert regime_of(1.0, 0.0) == "liquid"
    assert regime_of(0.7, 0.0) == "spray"
    assert regime_of(1.0, 0.5) == "spray"  # many drops
    assert regime_of(1.4, 0.5) == "clumped"
    assert regime_of(None, None) is None


def test_the_look_metrics_are_summary_metrics_a_sweep_collects_and_ranks_by():
    from taichi_pbf.sweep import load_spec

    assert set(SUMMARY) <= set(SUMMARY_METRICS)
    sw = load_spec({"base": str(PATCH), "grid": {"sim.tensile_k": [0.0, 0.01]},
                    "metrics": ["splash_rate", "surface_noise", "squish", "regime"],
                    "objective": {"metric": "surface_noise", "goal": "min"}})
    assert sw.metrics == ["splash_rate", "surface_noise", "squish", "regime"]
    with pytest.raises(ConfigError, match="objective.metric: 'regime' is not one of"):
        load_spec({"base": str(PATCH), "grid": {"sim.tensile_k": [0.0]},
                   "objective": {"metric": "regime"}})


# --- the solver's fluid ----------------------------------------------------------------------

QUIET = {"render": {"gif": False}, "output": {"leds": False}}
POOL = {"scene": {"blocks": [], "fills": [{"lower": [0, 0], "upper": [8, 2], "n": 64}]},
        "output": {"frames": 120, "leds": False}, "render": {"gif": False}}
BLOB = {"sim": {"box": [8, 24]}, "leds": {"height": 24},
        "scene": {"blocks": [], "fills": [{"lower": [0, 0], "upper": [8, 1], "n": 32},
                                          {"lower": [3, 17], "upper": [5, 19], "n": 16}]},
        "output": {"frames": 120, "leds": False}, "render": {"gif": False}}


@pytest.fixture(scope="module")
def solver_runs(tmp_path_factory):
    """One batched simulation of the patch's first 3 s (tensile_k 0.01, 0 and 0.1), and one of
    a pool at rest and a blob dropped into a shallow pool (2 s each)."""
    tmp = tmp_path_factory.mktemp("look")
    patch = load_config(PATCH, ["output.frames=180", "render.gif=false", "output.leds=false"])
    cases = {"patch": patch, "no_tensile": patch.replace({"sim.tensile_k": 0.0}),
             "spray": patch.replace({"sim.tensile_k": 0.1})}
    out = {}
    results = run_batch(list(cases.values()), [tmp / k for k in cases], progress=False,
                        previews=False)
    out.update({k: r.metrics for k, r in zip(cases, results, strict=True)})
    pair = {"pool": Config(POOL), "blob": Config(BLOB)}
    for k, c in pair.items():  # different boxes: one batch each is still one simulation
        out[k] = run_batch([c], [tmp / k], progress=False, previews=False)[0].metrics
    out["dir"] = tmp
    return out


def test_a_run_writes_the_look_metrics(solver_runs):
    saved = json.loads((solver_runs["dir"] / "patch" / "metrics.json").read_text())
    assert set(SUMMARY) <= set(saved["summary"])
    assert set(FRAME_KEYS) <= set(saved["frames"][5])
    assert any(f["steady"] for f in saved["frames"]) and not saved["frames"][0]["steady"]


def test_a_resting_pool_does_not_splash(solver_runs):
    s = solver_runs["pool"]["summary"]
    assert s["splash_count"] == 0 and s["splash_rate"] == 0.0
    assert s["regime"] == "liquid" and s["detached_share"] == 0.0
    assert s["surface_noise"] < 2.0  # units/s, against sqrt(g h) = 10


def test_a_dropped_blob_splashes(solver_runs):
    s = solver_runs["blob"]["summary"]
    assert s["splash_count"] >= 3 and s["splash_rate"] > 1.0
    assert s["splash_height"] > 0.5
    assert s["regime"] == "liquid"


def test_tensile_k_0_1_is_spray_and_the_patch_is_liquid(solver_runs):
    assert solver_runs["spray"]["summary"]["regime"] == "spray"
    assert solver_runs["spray"]["summary"]["density_ratio"] < 0.8
    assert solver_runs["patch"]["summary"]["regime"] == "liquid"


def test_seed_claim_tensile_correction_lowers_surface_noise(solver_runs):
    """'The surface is constantly moving around ... particles along the top are all quite
    noisy, and are allowed to get quite close to each other': the patch's tensile_k 0.01
    against none, same settings otherwise."""
    on, off = solver_runs["patch"]["summary"], solver_runs["no_tensile"]["summary"]
    assert on["surface_noise"] < 0.9 * off["surface_noise"]
    assert on["surface_close"] < 0.25 * off["surface_close"]


# --- the gradient-sum lambda against the plain density error ----------------------------------


def plain_pass(xs, rules, step):
    """The seed's first density error: lambda_i = -step * C_i (no gradient-sum denominator);
    everything else as the reference oracle's pass."""
    m, rho0 = F(rules.mass), F(rules.rest_density)
    d = xs[:, None, :] - xs[None, :, :]
    r2 = (d * d).sum(axis=2)
    w = oracle.poly6(r2, rules.h)
    grad = oracle.spiky_grad(d, np.sqrt(r2), rules.h)
    c = np.maximum((m * w).sum(axis=1) / rho0 - F(1), F(rules.clamp))
    lam = (-F(step) * c).astype(F)
    wdq = oracle.poly6(np.array(F(rules.tensile_dq * rules.h) ** 2), rules.h)
    scorr = (-F(rules.tensile_k) * (w / wdq) ** rules.tensile_n).astype(F)
    dx = (((lam[:, None] + lam[None, :]) + scorr)[..., None] * m * grad).sum(axis=1)
    return oracle.clamp_box((xs + dx / rho0).astype(F), rules.box)


def settle(step=None, steps=200):
    """A pool at rest density on the floor, 2 s under constant gravity, on the reference
    oracle's tick with the plain error at `step` (None: the oracle's own gradient-sum pass)."""
    rules = oracle.Rules()
    x = POOL_START.copy()
    xprev = x.copy()
    m = LookMeter(n=len(x), h=1.0, mass=0.25, rest_density=1.0, box=(8.0, 8.0))
    dt = F(rules.dt)
    for s in range(1, steps + 1):
        xs = oracle.clamp_box((x + (x - xprev) + np.asarray(DOWN, F) * dt * dt).astype(F),
                              rules.box)
        for _ in range(rules.iterations):
            xs = oracle.jacobi_pass(xs, rules) if step is None else plain_pass(xs, rules, step)
        v = ((xs - x) / dt).astype(F)
        for axis in (0, 1):
            out = (((xs[:, axis] <= 0) & (v[:, axis] < 0))
                   | ((xs[:, axis] >= rules.box[axis]) & (v[:, axis] > 0)))
            v[out, axis] *= F(-rules.restitution)
        v *= F(1) - dt / F(rules.reynolds)
        x, xprev = xs, (xs - v * dt).astype(F)
        if s % 2 == 0:
            m.add(s * rules.dt, x, v, DOWN)
    return m.summary()


_k = np.arange(128)
POOL_START = np.stack([(_k % 16 + 0.5) * 0.5, (_k // 16 + 0.5) * 0.5], 1).astype(F)
DEEP = {"scene": {"blocks": [], "fills": [{"lower": [0, 0], "upper": [8, 4], "n": 128}]},
        "output": {"frames": 100, "leds": False}, "render": {"fps": 50, "gif": False}}


def test_seed_claim_gradient_sum_lambda_lowers_squish(tmp_path):
    """'The particles at the bottom ... are being squished by the particles above': the same
    128-particle pool settling for 2 s, on the solver (gradient-sum lambda) and on the plain
    error at the seed's own step (1) and at two gentler steps. The plain error is squishier
    where it stays a liquid, and at the seed's step it collapses to a fraction of its area.
    (At step 0.5 the two are close: docs/metrics.md has the figures.)"""
    solver = run_batch([Config(DEEP)], [tmp_path / "g"], progress=False,
                       previews=False)[0].metrics["summary"]
    assert solver["regime"] == "liquid" and solver["squish"] < 0.01
    grad_sum = settle()
    assert grad_sum["regime"] == "liquid" and grad_sum["squish"] < 0.005
    seed_step = settle(1.0)
    assert seed_step["area_ratio"] < 0.5 * grad_sum["area_ratio"]  # collapsed into clumps
    assert seed_step["regime"] == "clumped"
    for step in (0.25, 0.1):
        plain = settle(step)
        assert plain["regime"] == "liquid"
        assert plain["squish"] > 3 * grad_sum["squish"]
        assert plain["area_ratio"] < grad_sum["area_ratio"]
