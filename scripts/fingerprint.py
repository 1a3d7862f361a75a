"""The solver's bits on this CPU: a sha256 of positions and velocities after a fixed number of
steps, for the code paths that docs/reproducibility.md makes promises about.

    python scripts/fingerprint.py [--steps N] [--json OUT] [--check] [--compare A.json ...]

Each case prints `case sha256[:16]`. Run it on two CPUs (natively and under
`qemu-x86_64 -cpu Nehalem`, say) and compare the JSON files (--compare): with
TAICHI_PBF_MATH=strict every case must agree between CPUs, and --check also demands that the
paths of each group agree with each other (docs/reproducibility.md); with the default fast math
only the same CPU and thread count is promised to agree.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _sha(sim, b: int = 0) -> str:
    h = hashlib.sha256()
    h.update(sim.positions(b).tobytes())
    h.update(sim.velocities(b).tobytes())
    return h.hexdigest()[:16]


def cases(steps: int) -> dict[str, str]:
    from taichi_pbf.config import Config
    from taichi_pbf.solver import Simulation, drivers, tables
    from taichi_pbf.solver.tables import INT

    out = {}
    patch = Config()
    # The team needs two threads or more (TI_CPU_MAX_NUM_THREADS=1 has none).
    team = ("team",) if drivers.team_size() > 1 else ()
    for driver in ("per_sim", *team, "parallel"):
        sim = Simulation(patch, driver=driver)
        sim.step(steps)
        out[f"patch/{driver}"] = _sha(sim)
    every = tuple(sorted({f"sim.{k}" for keys in (*tables.COMPILED_IN.values(),
                                                  *tables.COMPILED_IN_INT.values())
                          for k in keys}))
    sim = Simulation(patch, varying=every)
    sim.step(steps)
    out["patch/no-constants"] = _sha(sim)
    sim = Simulation(patch)
    simi = sim._simi.to_numpy()
    simi[:, INT.width] = 2  # nearly every particle scans its cells instead of the table
    sim._simi.from_numpy(simi)
    drivers.relist(sim._width, *sim._arrays())
    sim.step(min(steps, 200))
    out[f"patch/cell-scan@{min(steps, 200)}"] = _sha(sim)
    ref = Simulation(patch)
    ref.step(min(steps, 200))
    out[f"patch/table@{min(steps, 200)}"] = _sha(ref)
    batch = Simulation([patch, patch.replace({"sim.tensile_k": 0.05})])
    batch.step(steps)
    out["batch/member0"] = _sha(batch, 0)
    flows = patch.replace({"sim.xsph": 0.05, "sim.vorticity": 0.05})
    sim = Simulation(flows)
    sim.step(steps)
    out["patch+xsph+vorticity"] = _sha(sim)
    return out


# Cases that must give the same bits under strict math: every path of the patch computes the
# same IEEE operations in the same order (docs/reproducibility.md).
SAME_UNDER_STRICT = [("patch/per_sim", "patch/team", "patch/parallel", "patch/no-constants",
                      "batch/member0"),
                     ("patch/cell-scan@{n}", "patch/table@{n}")]


def check_groups(got: dict[str, str], steps: int) -> list[str]:
    n = min(steps, 200)
    bad = []
    for group in SAME_UNDER_STRICT:
        names = [g.format(n=n) for g in group if g.format(n=n) in got]
        if len({got[k] for k in names}) != 1:
            bad.append("paths differ: " + ", ".join(f"{k}={got[k]}" for k in names))
    return bad


def compare(paths: list[Path]) -> list[str]:
    runs = [json.loads(p.read_text()) for p in paths]
    bad = []
    if len({(r["math"], r["steps"]) for r in runs}) != 1:
        return ["the fingerprints were taken with different math modes or steps"]
    for name, sha in runs[0]["cases"].items():
        for p, other in zip(paths[1:], runs[1:], strict=True):
            # A case one run could not take (the team on one thread) is left out.
            if other["cases"].get(name, sha) != sha:
                bad.append(f"{name}: {paths[0]} {sha}, {p} {other['cases'][name]}")
    return bad


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--json", type=Path)
    ap.add_argument("--check", action="store_true",
                    help="also require the paths of each group to agree (strict math)")
    ap.add_argument("--compare", type=Path, nargs="+", metavar="JSON",
                    help="compare earlier --json outputs case by case instead of running")
    args = ap.parse_args()
    if args.compare:
        bad = compare(args.compare)
        print("\n".join(bad) or f"{len(args.compare)} fingerprints agree")
        return 1 if bad else 0
    from taichi_pbf import runtime

    runtime.init("cpu")
    got = cases(args.steps)
    for name, sha in got.items():
        print(f"{name} {sha}")
    if args.json:
        args.json.write_text(json.dumps({"math": runtime.math_mode(), "steps": args.steps,
                                         "cases": got}, indent=1))
    bad = check_groups(got, args.steps) if args.check else []
    print("\n".join(bad) or f"math {runtime.math_mode()}, {args.steps} steps")
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
