"""A sweep's tables and plots: summary.csv, summary.json, ranking.md, plots/<metric>_vs_<param>.png.
Everything is written atomically, so a sweep killed at any point leaves complete files."""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

from ..atomic import write_bytes, write_json, write_text
from .expand import PlannedRun, folder_safe, format_value
from .spec import Sweep

STATUSES = ("done", "failed", "pending")


def _finite(v):
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return v
    return v if math.isfinite(v) else None


def make_row(run: PlannedRun, outcome: dict | None, sweep: Sweep) -> dict:
    """One summary row; `outcome` is None for a run that has not finished."""
    if outcome is None:
        return {"run": run.run_id, "index": run.index, "label": run.label, "status": "pending",
                "error": None, "rank": None, "params": dict(run.params),
                "metrics": {m: None for m in sweep.metrics}, "wall_s": None, "batch_size": None}
    summary = outcome.get("summary") or {}
    wall = (outcome.get("wall_time_s") or {}).get("total")
    batch = outcome.get("batch_size") or 1
    return {
        "run": run.run_id, "index": run.index, "label": run.label,
        "status": outcome.get("status", "failed"), "error": outcome.get("error"), "rank": None,
        "params": dict(run.params),
        "metrics": {m: _finite(summary.get(m)) for m in sweep.metrics},
        # The wall time of the run's batch shared out over the batch (the batch's own total for
        # a run alone).
        "wall_s": round(wall / batch, 4) if isinstance(wall, (int, float)) else None,
        "batch_size": batch,
    }


def rank_rows(rows: list[dict], objective: dict) -> list[dict]:
    """Set `rank` (1 = best) on done runs with the objective metric; return rows best first,
    then done runs without it, failed, pending (each in sweep order)."""
    m, sign = objective["metric"], (1 if objective["goal"] == "min" else -1)
    scored = [r for r in rows if r["status"] == "done" and r["metrics"].get(m) is not None]
    scored.sort(key=lambda r: (sign * r["metrics"][m], r["index"]))
    for i, r in enumerate(scored, start=1):
        r["rank"] = i
    ids = {id(r) for r in scored}
    rest = [r for r in rows if id(r) not in ids]
    rest.sort(key=lambda r: (STATUSES.index(r["status"]) if r["status"] in STATUSES else 3,
                             r["index"]))
    return scored + rest


def counts(rows: list[dict]) -> dict:
    return {s: sum(r["status"] == s for r in rows) for s in STATUSES} | {"total": len(rows)}


def _cell(v):
    if isinstance(v, (list, tuple, dict)):
        return json.dumps(v)
    if isinstance(v, bool):
        return "true" if v else "false"
    return "" if v is None else v


def write_summary(out: Path, sweep: Sweep, rows: list[dict], extra: dict) -> None:
    """summary.csv (one row per run, sweep order) and summary.json (that plus the sweep)."""
    rows = sorted(rows, key=lambda r: r["index"])
    header = (["index", "run", "status", "rank"] + sweep.swept + sweep.metrics
              + ["wall_s", "batch_size", "error"])
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for r in rows:
        w.writerow([r["index"], r["run"], r["status"], _cell(r["rank"])]
                   + [_cell(r["params"].get(k)) for k in sweep.swept]
                   + [_cell(r["metrics"].get(m)) for m in sweep.metrics]
                   + [_cell(r["wall_s"]), _cell(r["batch_size"]), _cell(r["error"])])
    write_text(out / "summary.csv", buf.getvalue())
    doc = {
        "sweep": sweep.name,
        "spec": str(sweep.path) if sweep.path else None,
        "base": str(sweep.base) if sweep.base else None,
        "swept": sweep.swept,
        "metrics": sweep.metrics,
        "objective": sweep.objective,
        "counts": counts(rows),
        **extra,
        "runs": rows,
    }
    write_json(out / "summary.json", doc)


def cell_text(v) -> str:
    """A table cell: a dash for a missing value, 4 significant digits for a float."""
    if v is None:
        return "—"
    if isinstance(v, float):
        return f"{v:.4g}"
    return format_value(v)


def write_ranking(out: Path, sweep: Sweep, ranked: list[dict]) -> None:
    """ranking.md: the runs best first by the objective, as a Markdown table."""
    obj = sweep.objective
    names = sweep.short_names()
    others = [m for m in sweep.metrics if m != obj["metric"]]
    c = counts(ranked)
    lines = [f"# Sweep `{sweep.name}`: ranked by {obj['metric']} ({obj['goal']})", ""]
    lines.append(f"{c['total']} runs: {c['done']} done, {c['failed']} failed"
                 + (f", {c['pending']} pending" if c["pending"] else "") + ". "
                 + (f"Base: `{sweep.base}`. " if sweep.base else "")
                 + (f"Swept: {', '.join(f'`{k}`' for k in sweep.swept)}." if sweep.swept
                    else "Nothing swept."))
    lines.append("")
    head = (["rank", "run"] + [f"`{names[k]}`" for k in sweep.swept]
            + [f"**{obj['metric']}**"] + others + ["status"])
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in ranked:
        cells = ([str(r["rank"]) if r["rank"] else "—", f"[{r['run']}]({r['run']}/)"]
                 + [cell_text(r["params"].get(k)) for k in sweep.swept]
                 + [f"**{cell_text(r['metrics'].get(obj['metric']))}**"]
                 + [cell_text(r["metrics"].get(m)) for m in others] + [r["status"]])
        lines.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    failed = [r for r in ranked if r["status"] == "failed"]
    if failed:
        lines += ["", "## Failed runs", ""]
        lines += [f"- `{r['run']}`: {r['error']}" for r in failed]
    lines.append("")
    write_text(out / "ranking.md", "\n".join(lines))


# --- plots -----------------------------------------------------------------------------------


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def plot_name(metric: str, key: str, names: dict) -> str:
    return f"{metric}_vs_{folder_safe(names[key].replace('.', '_'))}.png"


def write_plots(out: Path, sweep: Sweep, rows: list[dict]) -> list[str]:
    """plots/<metric>_vs_<param>.png for every collected metric and swept parameter. Runs that
    differ only in that parameter are joined by a line (one line per combination of the other
    swept parameters, up to 8 of them); otherwise each run is a point."""
    if not sweep.swept:
        return []
    from matplotlib.figure import Figure  # Agg: no display, no pyplot global state

    names = sweep.short_names()
    done = [r for r in rows if r["status"] == "done"]
    folder = out / "plots"
    folder.mkdir(exist_ok=True)
    written = []
    for key in sweep.swept:
        values = [r["params"][key] for r in done]
        numeric = bool(values) and all(_is_number(v) for v in values)
        if numeric:
            pos = {v: v for v in values}
        else:
            cats = list(dict.fromkeys(format_value(v) for v in values))  # sweep order
            pos = {c: i for i, c in enumerate(cats)}
        others = [k for k in sweep.swept if k != key]
        by_group: dict = {}
        for r in done:
            g = tuple(format_value(r["params"][k]) for k in others)
            by_group.setdefault(g, []).append(r)
        lines = 1 < len(by_group) <= 8 or (len(by_group) == 1 and len(done) > 1)
        positive = numeric and all(v > 0 for v in values)
        for metric in sweep.metrics:
            fig = Figure(figsize=(5.0, 3.4), dpi=100)
            ax = fig.add_subplot()
            for g, members in by_group.items():
                pts = [(r["params"][key] if numeric else pos[format_value(r["params"][key])],
                        r["metrics"].get(metric)) for r in members]
                pts = sorted((x, y) for x, y in pts if _is_number(y))  # not the regime
                if not pts:
                    continue
                xs, ys = zip(*pts, strict=True)
                label = ", ".join(f"{names[k]}={v}" for k, v in zip(others, g, strict=True))
                if lines:
                    ax.plot(xs, ys, marker="o", ms=4, lw=1.4, label=label or None)
                else:
                    ax.scatter(xs, ys, s=16, color="C0")
            if not numeric:
                ax.set_xticks(list(pos.values()), list(pos.keys()))
            elif positive and max(values) / min(values) >= 100:
                ax.set_xscale("log")
            ax.set_xlabel(key)
            ax.set_ylabel(metric)
            ax.set_title(f"{metric} vs {names[key]}", fontsize=10)
            ax.grid(alpha=0.3)
            if lines and len(by_group) > 1:
                ax.legend(fontsize=7)
            fig.tight_layout()
            buf = io.BytesIO()
            fig.savefig(buf, format="png")
            name = plot_name(metric, key, names)
            write_bytes(folder / name, buf.getvalue())
            written.append(f"plots/{name}")
    return written
