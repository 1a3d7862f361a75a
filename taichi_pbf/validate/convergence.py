"""Convergence: the dam break at successively halved resolutions R = finest, finest/2, ...,
compared with the experiment and with itself. The front should change less with every doubling
of R; the check is on the change between the two finest levels."""

from __future__ import annotations

import math

from ..errors import ConfigError
from . import plots
from .dam_break import scored_run
from .measure import curve_difference
from .results import CaseResult, Check


def convergence_levels(finest: int, levels: int, min_resolution: int) -> list[int]:
    rs = sorted({finest // 2**k for k in range(levels) if finest // 2**k >= min_resolution})
    if len(rs) < 2:
        raise ConfigError(f"--resolution: {finest} leaves fewer than two convergence levels "
                          f">= {min_resolution} (need at least {2 * min_resolution})")
    return rs


def run(ctx) -> CaseResult:
    """Self-convergence of the front over `ctx.levels` (checked by the runner beforehand)."""
    dam, conv = ctx.dam, ctx.conv
    ctx.log(f"convergence: R = {', '.join(map(str, ctx.levels))}")
    runs = [scored_run(ctx, R) for R in ctx.levels]
    diffs = []
    for coarse, fine in zip(runs[:-1], runs[1:], strict=True):
        d = curve_difference(coarse.T, coarse.Z, fine.T, fine.Z, tuple(dam.window))
        diffs.append({"R": fine.resolution, "coarse": coarse.resolution, "diff": d})
    for k in range(1, len(diffs)):  # observed order of the change between levels
        ratio = diffs[k - 1]["diff"] / max(diffs[k]["diff"], 1e-12)
        diffs[k]["order"] = math.log(ratio) / math.log(diffs[k]["R"] / diffs[k - 1]["R"])
    files = [plots.convergence(ctx.out / "convergence.png", runs, diffs, ctx.T_ref, ctx.Z_ref,
                               dam)]
    last = diffs[-1]
    checks = [Check("convergence", f"front change from R = {last['coarse']} to {last['R']} "
                    "(mean |Z(R) - Z(R/2)| / Z)", last["diff"], conv.tol_change,
                    last["diff"] <= conv.tol_change)]
    return CaseResult(checks, files, (runs, diffs))
