"""What the live page may tune, and the controls it offers for it.

These keys keep the particle count, the cell grid and the frame/step mapping, so a change re-packs
the solver's tables (or rebuilds the LED stage) and the fluid goes on. (lo, hi, step) is the
slider's range, and it is also exactly what the server accepts: `param(key)` is the parameter's
declaration with these bounds (always inside the declared ones, which may have no upper bound), so
a value is checked by the declarations' own validation and what the page offers is what the
server takes.
"""

from __future__ import annotations

import dataclasses
from functools import cache

from ..config import SECTIONS, Config
from ..params import Param, check_value

SOLVER_TUNABLES = {
    "sim.iterations": (1, 10, 1),
    "sim.tensile_k": (0.0, 0.1, 0.001),
    "sim.tensile_n": (1, 8, 1),
    "sim.tensile_dq": (0.0, 0.9, 0.01),
    "sim.restitution": (0.0, 1.0, 0.01),
    "sim.xsph": (0.0, 0.2, 0.002),
    "sim.vorticity": (0.0, 20.0, 0.1),
    "sim.reynolds": (0.0, 1000.0, 5.0),
    "sim.clamp": (-0.1, 0.0, 0.001),
    "sim.max_speed": (0.0, 100.0, 1.0),
    "sim.wall_density": None,
    "gravity.magnitude": (0.0, 400.0, 1.0),
}
LED_TUNABLES = {
    "leds.mode": None,
    "leds.palette": None,
    "leds.color": None,
    "leds.gamma": (1.0, 3.5, 0.05),
    "leds.brightness": (0, 255, 1),
    "leds.max_ma": (0.0, 4000.0, 10.0),
    "leds.smoothing": (0.0, 0.95, 0.01),
    "leds.battery_mah": (50.0, 5000.0, 50.0),
}
PAGE_TUNABLES = {"render.threshold": (0.1, 1.5, 0.01)}  # the page draws the field itself
TUNABLES = SOLVER_TUNABLES | LED_TUNABLES | PAGE_TUNABLES


def declaration(key: str) -> Param:
    section, name = key.split(".")
    return next(s for s in SECTIONS if s.name == section).param(name)


@cache
def param(key: str) -> Param:
    """Tunable `key`'s declaration, bounded to the live range (KeyError if not tunable)."""
    rng, p = TUNABLES[key], declaration(key)
    if rng is None:
        return p
    lo, hi, _ = rng
    assert (p.lo is None or lo >= p.lo) and (p.hi is None or hi <= p.hi), key
    return dataclasses.replace(p, lo=lo, hi=hi)


def check(key: str, raw):
    """`raw` validated for tunable `key` (finite, within the live range, one of the choices);
    ConfigError naming the key otherwise."""
    return check_value(param(key), raw, key)


def value(cfg: Config, key: str):
    """The current value of tunable `key` in `cfg`."""
    section, name = key.split(".")
    return getattr(getattr(cfg, section), name)


def tunable_specs(cfg: Config) -> list[dict]:
    """The page's controls, from the parameter declarations (description, choices, bounds)."""
    group = {**{k: "solver" for k in SOLVER_TUNABLES}, **{k: "leds" for k in LED_TUNABLES},
             **{k: "view" for k in PAGE_TUNABLES}}
    out = []
    for key, rng in TUNABLES.items():
        p = param(key)
        spec = {"key": key, "kind": p.kind, "help": p.doc, "unit": p.unit, "group": group[key],
                "value": value(cfg, key)}
        if p.kind == "choice":
            spec["choices"] = list(p.choices)
        if rng is not None:
            spec["lo"], spec["hi"], spec["step"] = p.lo, p.hi, rng[2]
        out.append(spec)
    return out


__all__ = ["LED_TUNABLES", "PAGE_TUNABLES", "SOLVER_TUNABLES", "TUNABLES", "check", "param",
           "tunable_specs", "value"]
