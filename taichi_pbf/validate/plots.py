"""The report's figures (matplotlib's Agg canvas, no pyplot state): PNG files, one per figure."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import NullFormatter

from ..atomic import atomic_path


def _save(fig: Figure, path: Path) -> str:
    FigureCanvasAgg(fig)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    return path.name


def _experiment(ax, T_ref, Z_ref, window):
    ax.axvspan(window[0], window[1], color="0.93", zorder=0, label="scored T range")
    ax.plot(T_ref, Z_ref, "o", color="k", mfc="none", ms=6,
            label="Martin & Moyce 1952 (a = 2.25 in)")
    ax.set_xlabel("T = t sqrt(2g/a)")
    ax.set_ylabel("Z = x_front / a")
    ax.grid(alpha=0.3)


def dam_break_front(path: Path, run, T_ref, Z_ref, case) -> str:
    fig = Figure(figsize=(11, 4.4))
    shift = case.gate_shift
    for k, (title, dT, key) in enumerate((("without shift", 0.0, "noshift"),
                                          (f"simulated curve shifted by +{shift:g} in T", shift,
                                           "shift"))):
        ax = fig.add_subplot(1, 2, k + 1)
        _experiment(ax, T_ref, Z_ref, case.window)
        e = run.errors[key]
        ax.plot(run.T + dT, run.Z, "-", color="C0", lw=2,
                label=f"PBF, R = {run.resolution} (mean {100 * e['mean']:.1f} %, "
                      f"max {100 * e['max']:.1f} %)")
        ax.set_xlim(0, case.T_end + shift)
        ax.set_ylim(0.9, max(float(run.Z.max()), float(Z_ref.max())) + 0.3)
        ax.set_title(f"Surge front, {title}")
        ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def dam_break_study(path: Path, runs, T_ref, Z_ref, case) -> str:
    fig = Figure(figsize=(7.5, 4.6))
    ax = fig.add_subplot(1, 1, 1)
    _experiment(ax, T_ref, Z_ref, case.window)
    for k, run in enumerate(runs):
        e = run.errors["shift"]
        ax.plot(run.T + case.gate_shift, run.Z, "-" if k == 0 else "--", color=f"C{k}",
                lw=2 if k == 0 else 1.2,
                label=f"{run.label} (mean {100 * e['mean']:.1f} %)")
    top = max(float(Z_ref.max()), *(float(np.interp(case.T_end, r.T, r.Z)) for r in runs))
    ax.set_xlim(0, case.T_end + case.gate_shift)
    ax.set_ylim(0.9, min(top, case.tank_length) + 0.3)
    ax.set_title(f"Parameter study at R = {runs[0].resolution} (shifted by +{case.gate_shift:g})",
                 fontsize=10)
    ax.legend(loc="upper left", fontsize=7)
    fig.tight_layout()
    return _save(fig, path)


def dam_break_snapshots(path: Path, run, case) -> str:
    times = sorted(run.snapshots)
    cols = 2 if len(times) > 1 else 1
    rows = -(-len(times) // cols)
    panel_w = 11.5 / cols
    panel_h = panel_w * case.height_ratio * 1.05 / case.tank_length + 0.55
    fig = Figure(figsize=(12, 0.3 + rows * panel_h), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    sc = None
    for ax, T in zip(axes, times, strict=False):
        p, rho = run.snapshots[T]
        sc = ax.scatter(p[:, 0], p[:, 1], c=rho, s=max(0.2, 30.0 / run.resolution),
                        cmap="viridis", vmin=0.5, vmax=1.05, linewidths=0)
        ax.set_xlim(0, case.tank_length)
        ax.set_ylim(0, case.height_ratio * 1.05)
        ax.set_aspect("equal")
        ax.set_xlabel("x / a", fontsize=8)
        ax.set_ylabel("y / a", fontsize=8)
        ax.set_title(f"T = {T:g}   (R = {run.resolution})", fontsize=9, loc="left")
    for ax in axes[len(times):]:
        ax.set_visible(False)
    if sc is not None:
        fig.colorbar(sc, ax=list(axes), fraction=0.02, pad=0.01, label="rho / rho0")
    return _save(fig, path)


def convergence(path: Path, runs, diffs, T_ref, Z_ref, case) -> str:
    fig = Figure(figsize=(12, 4.6))
    ax = fig.add_subplot(1, 2, 1)
    _experiment(ax, T_ref, Z_ref, case.window)
    for k, run in enumerate(runs):
        ax.plot(run.T + case.gate_shift, run.Z, "-", color=f"C{k}", lw=1.5,
                label=f"R = {run.resolution}")
    ax.set_xlim(0, case.T_end + case.gate_shift)
    ax.set_title(f"Front at each resolution (shifted by +{case.gate_shift:g})")
    ax.legend(loc="upper left", fontsize=8)
    ax = fig.add_subplot(1, 2, 2)
    R = np.array([r.resolution for r in runs], float)
    ax.loglog(R, [100 * r.errors["noshift"]["mean"] for r in runs], "s-", label="vs experiment, "
              "no shift")
    ax.loglog(R, [100 * r.errors["shift"]["mean"] for r in runs], "o-", label="vs experiment, "
              "with shift")
    if diffs:
        ax.loglog([d["R"] for d in diffs], [100 * d["diff"] for d in diffs], "^-",
                  label="|Z(R) - Z(R/2)| / Z (self-convergence)")
        ref = diffs[0]
        Rs = np.array([d["R"] for d in diffs], float)
        ax.loglog(Rs, 100 * ref["diff"] * (Rs / ref["R"]) ** -1.0, ":", color="0.5",
                  label="first order")
    ax.set_xticks(R)
    ax.set_xticklabels([str(int(r)) for r in R])
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_xlabel("R = particles across a")
    ax.set_ylabel("mean relative error of Z on the scored T range (%)")
    ax.set_title("Front error against resolution")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def hydrostatic(path: Path, run, case) -> str:
    fig = Figure(figsize=(12, 4.8))
    ax = fig.add_subplot(1, 2, 1)
    prof = np.array([r[:6] for r in run.profile], float)
    mid = 0.5 * (prof[:, 0] + prof[:, 1])
    ax.axvspan(1 - case.tol_interior_mean, 1 + case.tol_interior_mean, color="0.9",
               label=f"+-{100 * case.tol_interior_mean:g} %")
    ax.errorbar(prof[:, 2], mid, xerr=prof[:, 3], fmt="o-", color="C0", ms=4, capsize=2,
                label="kernel density rho/rho0 (mean +- std)")
    lo, hi = 0.94, 1.06
    pk = prof[:, 5]
    ax.plot(np.clip(pk, lo, hi), mid, "s--", color="C3", ms=3, lw=1,
            label="particles per dx^2 (packing; clipped)")
    for x, y in zip(pk, mid, strict=True):
        if np.isfinite(x) and not lo <= x <= hi:
            ax.annotate(f"{x:.2f}", (np.clip(x, lo, hi), y), textcoords="offset points",
                        xytext=(-28 if x > hi else 4, 3), fontsize=7, color="C3")
    ax.set_xlim(lo, hi)
    hdx = run.h / run.dx
    ax.axhline(hdx, color="0.5", ls=":", lw=1)
    ax.axhline(run.depth / run.dx - hdx, color="0.5", ls=":", lw=1,
               label="h from the surface / floor")
    ax.set_ylim(run.depth / run.dx, 0)
    ax.set_xlabel("rho / rho0")
    ax.set_ylabel("depth below the free surface (dx)")
    ax.set_title(f"Settled tank {run.columns} x {run.rows}: density with depth "
                 "(away from the side walls)", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    ax = fig.add_subplot(1, 2, 2)
    if run.positions is not None:
        p = run.positions / run.dx
        sc = ax.scatter(p[:, 0], p[:, 1], c=run.rho, s=3, cmap="coolwarm", vmin=0.95, vmax=1.05,
                        linewidths=0)
        fig.colorbar(sc, ax=ax, fraction=0.03, label="rho/rho0")
        ax.set_aspect("equal")
        ax.set_xlabel("x / dx")
        ax.set_ylabel("y / dx")
        ax.set_title("rho/rho0 (clipped to +-5 %)", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def hydrostatic_com(path: Path, run) -> str:
    fig = Figure(figsize=(7, 3.6))
    ax = fig.add_subplot(1, 1, 1)
    t = run.com_t - run.com_t[0]
    for k, name in enumerate(("x", "y")):
        c = (run.com[:, k] - run.com[0, k]) / run.dx
        ax.plot(t, c, "-", label=f"{name}_com - {name}_com(start)")
    ax.set_xlabel("t after settling (s)")
    ax.set_ylabel("centre-of-mass displacement (dx)")
    ax.set_title(f"Centre of mass over the window: drift {run.drift[0]:.2e}, {run.drift[1]:.2e} "
                 "m/s", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, path)
