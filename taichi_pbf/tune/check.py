"""`taichi-pbf tune check CONFIG --against BASE --tune SPEC`: a tuned config against the config it
was tuned from, on fresh starts that no tune saw: per draw, the splash (by the particles and by
the LED view), the regime, the bounds of the tune spec's constraints and the firmware's frame
cost, and how many draws meet each (docs/tune.md, "Checking a tuned config").

    from taichi_pbf.tune.check import check_draws
    table = check_draws(tuned_cfg, base_cfg, spec, draws=10, seed=9000)   # a dict; .md beside

Each draw r = 1..draws starts both configs from scene.seed = seed + r with their lattice
jittered by `jitter` of its spacing (tune.spec.realisation), so the tuned config and its base
meet the same dice; all 2 x draws simulations run as one batched simulation.
"""

from __future__ import annotations

import math
from pathlib import Path

from ..config import Config
from ..errors import ConfigError
from .spec import FIRMWARE_METRICS, TuneSpec, finite, objective_name, realisation

SPLASH = ("splash_rate", "led_splash")  # by the particles, by the LED view (docs/metrics.md)
SHOWN = ("splash_rate", "led_splash", "regime", "surface_noise", "squish")
DEFAULT_SEED = 9000  # far from a tune's realisations (seed 0: 1..) and its check's (1000: 1001..)


def check_draws(cfg: Config, base: Config, spec: TuneSpec | None = None, *, draws: int = 10,
                seed: int = DEFAULT_SEED, jitter: float = 1e-4, need: int | None = None) -> dict:
    """Run `cfg` and `base` on `draws` fresh starts and compare them (module docstring).
    `need`: draws of `draws` in which `cfg` must be splashier than `base` (by each splash
    metric) for `passed` (default: 9 of 10, i.e. all but a tenth rounded down); the regime,
    the constraints of `spec` and the frame budget must hold in every draw."""
    from .. import runtime
    from ..firmware.cost import frame_ms
    from .study import constraint_values, evaluate, firmware_costs

    if isinstance(draws, bool) or not isinstance(draws, int) or not 1 <= draws <= 1000:
        raise ConfigError(f"--draws: {draws!r} is out of range: allowed is an integer in "
                          "[1, 1000]")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"--seed: {seed!r} is out of range: allowed is an integer >= 0")
    if not (isinstance(jitter, (int, float)) and 0 < jitter <= 0.5):
        raise ConfigError(f"--jitter: {jitter!r} is out of range: allowed is (0, 0.5]")
    need = draws - draws // 10 if need is None else need
    if isinstance(need, bool) or not isinstance(need, int) or not 0 <= need <= draws:
        raise ConfigError(f"--need: {need!r} is out of range: allowed is an integer in "
                          f"[0, {draws}]")
    mine = [realisation(cfg, r, jitter, seed) for r in range(1, draws + 1)]
    theirs = [realisation(base, r, jitter, seed) for r in range(1, draws + 1)]
    runtime.init(cfg.sim.arch)
    outcomes = evaluate(mine + theirs)
    ours, base_out = outcomes[:draws], outcomes[draws:]
    constraints = [c for c in (spec.constraints if spec else [])
                   if c["metric"] not in FIRMWARE_METRICS]
    boards = sorted({c["board"] for c in (spec.constraints if spec else [])
                     if c["metric"] in FIRMWARE_METRICS} | {cfg.firmware.board})
    cost = {b: frame_ms(cfg, board=b) for b in boards}
    budget_rules = [c for c in (spec.constraints if spec else [])
                    if c["metric"] in FIRMWARE_METRICS]
    fw = firmware_costs(spec, cfg) if spec else {}
    budget_held = [constraint_values(_only(spec, c), {"firmware": fw})[0] <= 0
                   for c in budget_rules]
    rows = []
    for r, (a, b) in enumerate(zip(ours, base_out, strict=True), start=1):
        row = {"draw": r, "seed": seed + r, "status": a["status"], "base_status": b["status"]}
        sa, sb = a.get("summary") or {}, b.get("summary") or {}
        for k in SHOWN:
            row[k] = sa.get(k)
            row["base_" + k] = sb.get(k)
        for k in SPLASH:
            row["splashier_" + k] = (finite(sa.get(k)) and finite(sb.get(k))
                                     and sa[k] > sb[k])
        row["liquid"] = sa.get("regime") == "liquid"
        held = {}
        for c in constraints:
            v = constraint_values(_only(spec, c), dict(sa))[0] if a["status"] == "done" else 1.0
            held[objective_name(c)] = v <= 0
        row["held"] = held
        row["error"] = a.get("error") or b.get("error")
        rows.append(row)
    counts = {"splashier_" + k: sum(r["splashier_" + k] for r in rows) for k in SPLASH}
    counts["liquid"] = sum(r["liquid"] for r in rows)
    counts["held"] = {objective_name(c): sum(r["held"][objective_name(c)] for r in rows)
                      for c in constraints}
    budget = {b: {"worst_ms": round(v["worst_ms"], 3), "budget_ms": round(v["budget_ms"], 3),
                  "within": v["worst_ms"] <= v["budget_ms"]} for b, v in cost.items()}
    passed = (all(counts["splashier_" + k] >= need for k in SPLASH)
              and counts["liquid"] == draws
              and all(n == draws for n in counts["held"].values())
              and all(v["within"] for v in budget.values()) and all(budget_held))
    return {"config": cfg.name, "against": base.name, "draws": draws, "seeds":
            [seed + r for r in range(1, draws + 1)], "jitter": jitter, "need": need,
            "rows": rows, "counts": counts, "frame_budget": budget,
            "budget_constraints": {objective_name(c): ok for c, ok in
                                   zip(budget_rules, budget_held, strict=True)},
            "passed": bool(passed)}


def _only(spec, c) -> TuneSpec:
    """`spec` with the one constraint `c` (constraint_values of one)."""
    import copy

    s = copy.copy(spec)
    s.constraints = [c]
    return s


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.3g}" if math.isfinite(v) else str(v)
    return str(v)


def table_md(res: dict) -> str:
    """The check as Markdown: one row a draw, then the counts."""
    held = list(res["counts"]["held"])
    head = (["draw", "seed", "splash_rate (base)", "led_splash (base)", "regime",
             "surface_noise", "squish"] + [f"{h} held" for h in held])
    lines = [f"# `{res['config']}` against `{res['against']}` on {res['draws']} fresh starts",
             "", f"Seeds {res['seeds'][0]}..{res['seeds'][-1]}, the starting lattice jittered "
             f"by {res['jitter']:g} of its spacing; both configs meet the same starts.", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in res["rows"]:
        cells = [str(r["draw"]), str(r["seed"]),
                 f"{_fmt(r['splash_rate'])} ({_fmt(r['base_splash_rate'])})",
                 f"{_fmt(r['led_splash'])} ({_fmt(r['base_led_splash'])})",
                 _fmt(r["regime"]), _fmt(r["surface_noise"]), _fmt(r["squish"])]
        cells += [_fmt(r["held"][h]) for h in held]
        lines.append("| " + " | ".join(cells) + " |")
    c, n = res["counts"], res["draws"]
    lines += ["", f"- splashier than `{res['against']}` by the particles (splash_rate): "
              f"{c['splashier_splash_rate']} of {n}",
              f"- splashier by the LED view (led_splash): {c['splashier_led_splash']} of {n}",
              f"- liquid: {c['liquid']} of {n}"]
    lines += [f"- {h} held: {k} of {n}" for h, k in c["held"].items()]
    for b, v in res["frame_budget"].items():
        lines.append(f"- frame cost on {b}: {v['worst_ms']:.2f} ms worst, budget "
                     f"{v['budget_ms']:.2f} ms at the config's fps: "
                     f"{'within' if v['within'] else 'OVER'}")
    for name, ok in res["budget_constraints"].items():
        lines.append(f"- the tune's {name} constraint: {'holds' if ok else 'BROKEN'}")
    lines += ["", f"**{'Passed' if res['passed'] else 'Not passed'}**: splashier in at least "
              f"{res['need']} of {n} by both metrics, liquid and inside every bound in all "
              f"{n}, within the frame budget.", ""]
    return "\n".join(lines)


def main(args) -> int:
    """`taichi-pbf tune check CONFIG --against BASE [--tune SPEC] [--draws N] [--seed S]
    [--jitter J] [--need K] [--out DIR] [--quiet]`: 0 when passed, 1 when not."""
    from ..atomic import write_json, write_text
    from ..config import load_config
    from ..outputs import as_path, claim
    from .spec import load_tune_spec

    more = list(getattr(args, "more", []) or [])
    if len(more) != 1:
        raise ConfigError("tune check: give one CONFIG (taichi-pbf tune check CONFIG --against "
                          "BASE [--tune SPEC])")
    if not getattr(args, "against", None):
        raise ConfigError("tune check: --against BASE is required (the config it was tuned "
                          "from, e.g. configs/patch.yaml)")
    cfg = load_config(more[0])
    base = load_config(args.against)
    spec = load_tune_spec(args.tune) if getattr(args, "tune", None) else None
    out = as_path(args.out) if getattr(args, "out", None) else \
        Path("runs") / f"check-{Path(more[0]).stem}"
    with claim([out]):
        res = check_draws(cfg, base, spec, draws=args.draws if args.draws is not None else 10,
                          seed=args.seed if args.seed is not None else DEFAULT_SEED,
                          jitter=args.jitter if args.jitter is not None else 1e-4,
                          need=args.need)
        text = table_md(res)
        write_json(out / "check.json", res)
        write_text(out / "check.md", text)
    if not getattr(args, "quiet", False):
        print(text)
        print(f"-> {out / 'check.md'}")
    return 0 if res["passed"] else 1
