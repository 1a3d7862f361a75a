"""A sweep's runs from its swept values: the grid's product, then the zip rows, random rows
and repeat seeds as further axes; one PlannedRun per distinct config, named by its values.
What the values are and whether they are valid is the spec's business (spec.py)."""

from __future__ import annotations

import hashlib
import itertools
import json
import re
from collections.abc import Callable, Iterator
from dataclasses import dataclass

from ..config import Config

SEED_KEY = "scene.seed"  # what repeats sweep


@dataclass
class PlannedRun:
    """One run of a sweep: its swept values, its validated config and its folder name."""

    index: int
    params: dict  # swept key path -> value, in sweep order
    label: str  # readable, folder-safe: "tensile_k=0.05,iterations=3"
    digest: str  # sha256 of the canonical JSON of the resolved config
    config: Config

    @property
    def run_id(self) -> str:
        return f"{self.label}-{self.digest[:8]}"

    def canonical(self) -> dict:
        return self.config.to_dict()


def format_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, (list, tuple)):
        return "x".join(format_value(v) for v in value)
    if value is None:
        return "null"
    return str(value)


def folder_safe(text: str, limit: int = 96) -> str:
    text = re.sub(r"[^A-Za-z0-9._,=+-]+", "_", text).strip("._") or "run"
    return text[:limit].rstrip("._,=") or "run"


def short_names(keys: list[str]) -> dict[str, str]:
    """Last path component where that is unambiguous, else the whole path."""
    lasts = [k.split(".")[-1] for k in keys]
    return {k: (last if lasts.count(last) == 1 else k) for k, last in zip(keys, lasts, strict=True)}


def digest_of(canonical: dict) -> str:
    text = json.dumps(canonical, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


def combinations(grid, zipped, random_rows, repeats) -> tuple[list[str], list[int], Iterator]:
    """The swept keys, the sizes of the nested loops, and every combination of values in sweep
    order. `grid`: [(key, values, where)]; `zipped`, `random_rows`: (keys, rows); `repeats`:
    seeds."""
    axes = [len(v) for _, v, _ in grid]
    loops = [list(itertools.product(*[v for _, v, _ in grid]))] if grid else [[()]]
    loops.append(zipped[1] if zipped[0] else [()])
    loops.append(random_rows[1] if random_rows[0] else [()])
    loops.append([(s,) for s in repeats] if repeats else [()])
    axes += [len(x) for x in loops[1:] if x != [()]]
    keys = ([k for k, _, _ in grid] + zipped[0] + random_rows[0]
            + ([SEED_KEY] if repeats else []))
    combos = (tuple(v for part in combo for v in part) for combo in itertools.product(*loops))
    return keys, axes, combos


def plan_runs(keys: list[str], combos, config_of: Callable[[dict], Config]
              ) -> tuple[list[PlannedRun], int]:
    """A PlannedRun per combination whose config (`config_of(params)`) no earlier run has, and
    how many were dropped as duplicates."""
    names = short_names(keys)
    runs, digests, dupes = [], set(), 0
    for values in combos:
        params = dict(zip(keys, values, strict=True))
        cfg = config_of(params)
        label = folder_safe(",".join(f"{names[k]}={format_value(v)}" for k, v in params.items())
                            or "base")
        digest = digest_of(cfg.to_dict())
        if digest in digests:
            dupes += 1
            continue
        digests.add(digest)
        runs.append(PlannedRun(len(runs), params, label, digest, cfg))
    return runs, dupes
