"""A tune's outputs: trials.csv, the Pareto front (pareto.png and its table in report.md), the
optimisation history (history.png), the parameters' importances (importances.png), the
front's run folders with previews and their contact sheet (the sweep's: the fluid beside the
LED view), the check of the shown trials in fresh realisations (check.json), best.yaml for the
chosen trial and best/trial-NNNN.yaml for every shown trial, and report.md. Written after a
tune, and again from its folder alone by `taichi-pbf tune report DIR`."""

from __future__ import annotations

import csv
import io
import time
import warnings
from pathlib import Path

import numpy as np
import yaml

from ..atomic import write_bytes, write_json, write_text
from ..config import Config
from ..sweep.expand import PlannedRun, digest_of, format_value
from ..sweep.report import cell_text
from ..sweep.spec import Sweep
from .spec import (
    CONSTRAINTS_KEY,
    DUPLICATE_KEY,
    METRICS_KEY,
    PRUNED_KEY,
    REALISATIONS_KEY,
    TuneSpec,
    best_config,
    metric_value,
    objective_name,
    trial_values,
)

PATH_KEYS = (("gravity", "trace"), ("gravity", "recorded"), ("leds", "ledmap"))


class _FrontRun(PlannedRun):
    """A front trial as the sweep's contact sheet reads runs: its folder is its label."""

    @property
    def run_id(self) -> str:
        return self.label


def feasible(t) -> bool:
    return t.state.name == "COMPLETE" and all(v <= 0 for v in t.user_attrs.get(CONSTRAINTS_KEY,
                                                                               []))


def pareto(spec: TuneSpec, trials) -> list:
    """The feasible complete trials that no other feasible trial dominates, by number."""
    pts = [(t, np.array([(-1 if o["goal"] == "max" else 1) * v
                         for o, v in zip(spec.objectives, t.values, strict=True)]))
           for t in trials if feasible(t)]
    front = []
    for t, p in pts:
        if not any(np.all(q <= p) and np.any(q < p) for _, q in pts):
            front.append(t)
    # Equal points: keep the first trial only.
    seen, out = set(), []
    for t in sorted(front, key=lambda t: t.number):
        key = tuple(t.values)
        if key not in seen:
            seen.add(key)
            out.append(t)
    return out


def choose(spec: TuneSpec, front: list):
    """The front's trial nearest the ideal point, each objective scaled to [0, 1] over the
    front (one objective: simply the best)."""
    if not front:
        return None
    vals = np.array([[(-1 if o["goal"] == "max" else 1) * v
                      for o, v in zip(spec.objectives, t.values, strict=True)] for t in front])
    lo, hi = vals.min(axis=0), vals.max(axis=0)
    scaled = (vals - lo) / np.where(hi > lo, hi - lo, 1.0)
    dist = np.sqrt((scaled ** 2).sum(axis=1))
    return front[int(np.argmin(dist))]


def config_yaml(cfg: Config, comment: str) -> str:
    """A full config that `taichi-pbf run` and `taichi-pbf firmware` take as it is, from any
    folder: file paths made absolute, output.dir emptied."""
    raw = cfg.to_dict()
    for section, key in PATH_KEYS:
        if raw[section].get(key):
            raw[section][key] = str(cfg.resolve_path(raw[section][key]).resolve())
    raw["output"]["dir"] = ""
    lines = "".join(f"# {line}\n" for line in comment.splitlines())
    return lines + yaml.safe_dump(raw, sort_keys=False)


def write_report(result, study, check) -> None:
    """`result`: the study's TuneResult (its front and chosen trial are filled in here);
    `check(shown)`: the shown trials measured again in jittered realisations (study.py)."""
    spec, out = result.spec, result.out
    trials = sorted(study.get_trials(deepcopy=False), key=lambda t: t.number)
    front = pareto(spec, trials)
    first = choose(spec, front)
    result.front = [t.number for t in front]
    files = ["study.db"] if result.storage.startswith("sqlite:///") and \
        Path(result.storage[len("sqlite:///"):]).parent.resolve() == out.resolve() else []
    if len(spec.objectives) == 1:  # one objective: the front is the best; show the top few
        sign = -1 if spec.objectives[0]["goal"] == "max" else 1
        ranked = sorted((t for t in trials if feasible(t)),
                        key=lambda t: (sign * t.values[0], t.number))
        shown = ranked[:spec.front["count"]]
    else:
        shown = _shown(spec, _layers(spec, trials, spec.front["count"]), first)
    t_check = time.perf_counter()
    checked = check(shown)
    result.checked = checked
    result.timings["check_s"] = round(time.perf_counter() - t_check, 3)
    chosen = choose_checked(spec, shown, first, checked)
    result.chosen = chosen.number if chosen is not None else None
    if checked:
        write_json(out / "check.json", {"replicas": spec.check["replicas"],
                                        "seed": spec.check["seed"],
                                        "jitter": spec.check["jitter"],
                                        "trials": {str(n): c for n, c in checked.items()}})
        files.append("check.json")
    files += _write_trials(out, spec, trials, front)
    files += _plot(out, spec, trials, front, chosen)
    files += _history(out, spec, trials)
    files += _importances(out, spec, study)
    files += _write_best(out, spec, shown, chosen)
    files += _front_runs(out, spec, shown)
    _write_md(out, spec, result, trials, front, shown, chosen, checked, files)
    files.append("report.md")
    result.files = files


def choose_checked(spec: TuneSpec, shown: list, first, checked: dict):
    """best.yaml's trial. Without a check: `first` (choose). With one: among the shown trials
    that held every constraint in every fresh realisation, the best by the objective's
    statistic over all its realisations, the trial's own and the check's (one objective), or
    the nearest to the ideal point (several); none held: `first`, flagged in report.md."""
    if not checked:
        return first
    ok = [t for t in shown if checked.get(t.number) and
          checked[t.number]["held"] == checked[t.number]["of"]
          and not checked[t.number].get("margin_short")]
    if not ok:
        return first
    if len(spec.objectives) > 1:
        return choose(spec, ok)
    sign = -1 if spec.objectives[0]["goal"] == "max" else 1

    def score(t):
        v = checked[t.number]["objectives"][0]["all"]
        return (sign * v if v is not None else float("inf"), t.number)

    return min(ok, key=score)


def _columns(spec):
    metrics = [objective_name(o) for o in spec.objectives]
    for c in spec.constraints:
        n = objective_name(c)
        if n not in metrics:
            metrics.append(n)
    return metrics


def _value(t, name):
    m = t.user_attrs.get(METRICS_KEY) or {}
    metric, _, board = name.partition("@")
    return metric_value(m, metric, board or None)


def _write_trials(out: Path, spec: TuneSpec, trials, front) -> list[str]:
    on_front = {t.number for t in front}
    cols = _columns(spec)
    header = ["trial", "state", "feasible", "front"] + spec.keys + cols + ["wall_s", "error"]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    rows = []
    for t in trials:
        values = trial_values(spec, t.params) if len(t.params) == len(spec.space) else {}
        clock = (t.user_attrs.get(METRICS_KEY) or {}).get("clock") or {}
        row = {"trial": t.number, "state": t.state.name, "feasible": feasible(t),
               "front": t.number in on_front, "params": values,
               "values": list(t.values) if t.values else None,
               "metrics": {c: _value(t, c) for c in cols},
               "constraints": t.user_attrs.get(CONSTRAINTS_KEY),
               "realisations": [{k: r.get(k) for k in ("r", "seed", "status", "objectives",
                                                       "constraints")}
                                for r in t.user_attrs.get(REALISATIONS_KEY, [])],
               "wall_s": clock.get("total"),
               "error": t.user_attrs.get("error") or t.user_attrs.get(PRUNED_KEY),
               "duplicate_of": t.user_attrs.get(DUPLICATE_KEY),
               "worker": (t.user_attrs.get(METRICS_KEY) or {}).get("worker")}
        rows.append(row)
        w.writerow([t.number, t.state.name, row["feasible"], row["front"]]
                   + [format_value(values.get(k)) if k in values else "" for k in spec.keys]
                   + ["" if row["metrics"][c] is None else row["metrics"][c] for c in cols]
                   + ["" if row["wall_s"] is None else round(row["wall_s"], 4),
                      row["error"] or ""])
    write_text(out / "trials.csv", buf.getvalue())
    write_json(out / "trials.json", {"tune": spec.name, "objectives": spec.objectives,
                                     "constraints": spec.constraints, "params": spec.keys,
                                     "realisations": spec.realisations, "seeds": spec.seeds(),
                                     "trials": rows})
    return ["trials.csv", "trials.json"]


def _plot(out, spec, trials, front, chosen) -> list[str]:
    from matplotlib.figure import Figure

    done = [t for t in trials if t.state.name == "COMPLETE"]
    if not done:
        return []
    names = [objective_name(o) for o in spec.objectives]
    arrows = [" (higher is better)" if o["goal"] == "max" else " (lower is better)"
              for o in spec.objectives]
    ok = [t for t in done if feasible(t)]
    bad = [t for t in done if not feasible(t)]
    fig = Figure(figsize=(6.0, 4.4), dpi=100)
    ax = fig.add_subplot()
    if len(names) == 1:
        xs = [t.number for t in done]
        ax.scatter([t.number for t in bad], [t.values[0] for t in bad], marker="x", s=14,
                   color="0.7", label="infeasible")
        ax.scatter([t.number for t in ok], [t.values[0] for t in ok], s=14, color="C0",
                   label="feasible")
        best, line = None, []
        sign = -1 if spec.objectives[0]["goal"] == "max" else 1
        for t in sorted(ok, key=lambda t: t.number):
            if best is None or sign * t.values[0] < sign * best:
                best = t.values[0]
            line.append((t.number, best))
        if line:
            ax.step(*zip(*line, strict=True), where="post", color="C1", label="best so far")
        ax.set_xlabel("trial")
        ax.set_ylabel(names[0] + arrows[0])
        ax.set_xlim(min(xs) - 1, max(xs) + 1)
    else:
        i, j = 0, 1
        ax.scatter([t.values[i] for t in bad], [t.values[j] for t in bad], marker="x", s=14,
                   color="0.7", label="infeasible (constraints)")
        ax.scatter([t.values[i] for t in ok], [t.values[j] for t in ok], s=14, color="C0",
                   alpha=0.6, label="feasible")
        fr = sorted(front, key=lambda t: t.values[i])
        ax.plot([t.values[i] for t in fr], [t.values[j] for t in fr], "-o", color="C3", ms=5,
                label="Pareto front")
        if chosen is not None:
            ax.scatter([chosen.values[i]], [chosen.values[j]], marker="*", s=220, color="gold",
                       edgecolors="k", zorder=5, label=f"chosen: trial {chosen.number}")
        ax.set_xlabel(names[i] + arrows[i])
        ax.set_ylabel(names[j] + arrows[j])
        if len(names) > 2:
            ax.set_title(f"first two of {len(names)} objectives", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title(f"tune {spec.name}: {len(done)} complete trials", fontsize=10)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    write_bytes(out / "pareto.png", buf.getvalue())
    return ["pareto.png"]


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def _history(out, spec, trials) -> list[str]:
    """history.png: each objective by trial number: every realisation's figure (small dots:
    the spread a trial's statistic hides), the statistic of feasible and infeasible trials,
    the best feasible so far, and where trials were pruned or failed."""
    from matplotlib.figure import Figure

    done = [t for t in trials if t.state.name == "COMPLETE"]
    if not done:
        return []
    k = len(spec.objectives)
    fig = Figure(figsize=(7.0, 2.2 + 2.0 * k), dpi=100)
    axes = fig.subplots(k, 1, squeeze=False)[:, 0]
    for i, (ax, o) in enumerate(zip(axes, spec.objectives, strict=True)):
        xs, ys = [], []
        for t in done:
            for r in t.user_attrs.get(REALISATIONS_KEY, []):
                v = (r.get("objectives") or [None] * k)[i]
                if v is not None:
                    xs.append(t.number)
                    ys.append(v)
        ax.scatter(xs, ys, s=4, color="0.75", label="a realisation", zorder=1)
        ok = [t for t in done if feasible(t)]
        bad = [t for t in done if not feasible(t)]
        ax.scatter([t.number for t in bad], [t.values[i] for t in bad], marker="x", s=16,
                   color="0.45", label="infeasible", zorder=2)
        ax.scatter([t.number for t in ok], [t.values[i] for t in ok], s=16, color="C0",
                   label="feasible", zorder=3)
        sign = -1 if o["goal"] == "max" else 1
        best, line = None, []
        for t in sorted(ok, key=lambda t: t.number):
            if best is None or sign * t.values[i] < sign * best:
                best = t.values[i]
            line.append((t.number, best))
        if line:
            ax.step(*zip(*line, strict=True), where="post", color="C1", label="best so far",
                    zorder=4)
        lo = min(ys + [t.values[i] for t in done])
        for state, color in (("PRUNED", "C3"), ("FAIL", "k")):
            ns = [t.number for t in trials if t.state.name == state]
            if ns:
                ax.scatter(ns, [lo] * len(ns), marker="|", s=40, color=color,
                           label=state.lower(), zorder=2)
        ax.set_ylabel(f"{objective_name(o)} ({o['stat']})", fontsize=8)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6, ncol=3)
    axes[-1].set_xlabel("trial")
    axes[0].set_title(f"tune {spec.name}: history ({spec.realisations['count']} realisations "
                      "a trial)", fontsize=10)
    fig.tight_layout()
    write_bytes(out / "history.png", _png(fig))
    return ["history.png"]


def _importances(out, spec, study) -> list[str]:
    """importances.png: how much of each objective's variation over the complete trials each
    parameter explains (Optuna's default evaluator, PED-ANOVA). Left out with fewer than 4
    complete trials, or where the evaluator cannot rank them."""
    from matplotlib.figure import Figure

    optuna = __import__("optuna")
    done = [t for t in study.get_trials(deepcopy=False) if t.state.name == "COMPLETE"]
    if len(done) < 4:
        return []
    rows = []
    for i, o in enumerate(spec.objectives):
        try:
            sign = -1.0 if o["goal"] == "max" else 1.0  # the evaluator ranks for low targets
            with warnings.catch_warnings():  # its reminder of the low-target rule, heeded above
                warnings.simplefilter("ignore", UserWarning)
                imp = optuna.importance.get_param_importances(
                    study, target=lambda t, i=i, sign=sign: sign * t.values[i])
        except (ValueError, RuntimeError, ZeroDivisionError):
            return []
        rows.append((objective_name(o), imp))
    fig = Figure(figsize=(6.0, 1.2 + 0.35 * len(spec.keys) * len(rows)), dpi=100)
    axes = fig.subplots(len(rows), 1, squeeze=False)[:, 0]
    for ax, (name, imp) in zip(axes, rows, strict=True):
        keys = sorted(spec.keys, key=lambda k: imp.get(k, 0.0))
        ax.barh(keys, [imp.get(k, 0.0) for k in keys], color="C0")
        ax.set_xlim(0, 1)
        ax.set_title(f"importance for {name}", fontsize=9)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3, axis="x")
    fig.tight_layout()
    write_bytes(out / "importances.png", _png(fig))
    write_json(out / "importances.json", {name: imp for name, imp in rows})
    return ["importances.png", "importances.json"]


def _layers(spec, trials, count: int) -> list:
    """The front, then the front of the feasible trials left, and so on, each by the first
    objective, until `count` trials: a front of one or two still leaves the check candidates
    to choose from."""
    sign = -1 if spec.objectives[0]["goal"] == "max" else 1
    left, out = [t for t in trials if feasible(t)], []
    while left and len(out) < count:
        layer = pareto(spec, left) or left
        out += sorted(layer, key=lambda t: (sign * t.values[0], t.number))
        taken = {t.number for t in layer}
        left = [t for t in left if t.number not in taken]
    return out


def _shown(spec, candidates, chosen) -> list:
    """The trials given previews and best/*.yaml: the chosen one first, then the candidates
    in their order (_layers), at most front.count."""
    rest = [t for t in candidates if chosen is None or t.number != chosen.number]
    return ([chosen] if chosen is not None else []) + rest[:spec.front["count"] - 1
                                                           + (chosen is None)]


def _write_best(out, spec, shown, chosen) -> list[str]:
    files = []
    (out / "best").mkdir(exist_ok=True)
    for t in shown:
        cfg = best_config(spec, t)
        text = config_yaml(cfg, _comment(spec, t))
        write_text(out / "best" / f"trial-{t.number:04d}.yaml", text)
        files.append(f"best/trial-{t.number:04d}.yaml")
        if chosen is not None and t.number == chosen.number:
            write_text(out / "best.yaml", text)
            files.append("best.yaml")
    return files


def _comment(spec, t) -> str:
    vals = trial_values(spec, t.params)
    objs = ", ".join(f"{objective_name(o)} {o['stat']} {v:.4g}"
                     for o, v in zip(spec.objectives, t.values, strict=True))
    rz = spec.realisations
    return (f"taichi-pbf tune {spec.name}: trial {t.number} ({objs} over {rz['count']} "
            f"realisations: this config and seeds {rz['seed'] + 1}..{rz['seed'] + rz['count'] - 1}"
            f", jitter {rz['jitter']:g})\n"
            + "\n".join(f"  {k}: {format_value(v)}" for k, v in vals.items())
            + "\nrun it: taichi-pbf run THIS.yaml; put it on the patch: taichi-pbf firmware "
              "THIS.yaml --out fw")


def _front_runs(out, spec, shown) -> list[str]:
    """The front's trials run again with previews (same figures: the solver is deterministic)
    into front/<trial>/, and their contact sheet."""
    if not shown:
        return []
    from ..run import run_batch
    from ..sweep.contact import write_contact

    runs = []
    keys = spec.keys
    for idx, t in enumerate(shown):
        vals = trial_values(spec, t.params)
        cfg = best_config(spec, t).replace({"render.height": spec.front["height"],
                                            "render.gif": True})
        label = f"trial-{t.number:04d}"
        runs.append(_FrontRun(idx, vals, label, digest_of(cfg.to_dict()),
                               Config(cfg.to_dict(), name=label, base_dir=cfg.base_dir)))
    folder = out / "front"
    dirs = [folder / r.label for r in runs]
    by_key: dict = {}
    from ..run import batch_key

    for r, d in zip(runs, dirs, strict=True):
        by_key.setdefault(batch_key(r.config), []).append((r, d))
    results = {}
    for members in by_key.values():
        res = run_batch([r.config for r, _ in members], [d for _, d in members],
                        progress=False, previews=True)
        results.update({r.label: x for (r, _), x in zip(members, res, strict=True)})
    obj = spec.objectives[0]
    sweep = Sweep(name=f"{spec.name} front", path=None, base=spec.base, swept=keys,
                  runs=runs,
                  metrics=[obj["metric"]], objective={"metric": obj["metric"],
                                                      "goal": obj["goal"]},
                  previews=True, contact=spec.contact, batch_size=len(runs))
    sign = -1 if obj["goal"] == "max" else 1
    order = sorted(range(len(shown)), key=lambda k: (sign * shown[k].values[0], k))
    rank_of = {k: n for n, k in enumerate(order, start=1)}
    rows = []
    for k, r in enumerate(runs):
        rank = rank_of[k]
        summary = results[r.label].metrics["summary"]
        rows.append({"run": r.run_id, "index": r.index, "label": r.label, "status":
                     "done" if not results[r.label].error else "failed", "rank": rank,
                     "params": {k: r.params[k] for k in keys},
                     "metrics": {obj["metric"]: summary.get(obj["metric"])}})
    files = [f"front/{r.label}/" for r in runs]
    files += [f"front/{f}" for f in write_contact(folder, sweep, rows)]
    return files


def _write_md(out, spec, result, trials, front, shown, chosen, checked=None, files=()):
    c = result.counts()
    names = [objective_name(o) for o in spec.objectives]
    lines = [f"# Tune `{spec.name}`", ""]
    lines.append(f"Base: `{spec.base}`. Sampler {spec.sampler_name}, seed {spec.seed}, batches "
                 f"of {spec.batch_size} trials, each batch one batched simulation. Study: "
                 f"`{result.storage}` (`optuna-dashboard {result.storage}` opens it).")
    lines.append("")
    lines.append(f"{c['total']} trials: {c['complete']} complete, {c['feasible']} feasible, "
                 f"{c['pruned']} pruned, {c['fail']} failed"
                 + (f", {c['running']} running" if c["running"] else "") + ".")
    rz = spec.realisations
    seeds = ", ".join("the config's own" if x is None else str(x) for x in spec.seeds())
    dup = sum(1 for t in trials if DUPLICATE_KEY in t.user_attrs)
    lines += ["", f"Every trial ran in {rz['count']} realisations, one batched simulation: "
              f"starting seeds {seeds} (jitter {rz['jitter']:g} of the lattice spacing), the "
              "same for every trial (common random numbers). Objectives: "
              + ", ".join(f"`{objective_name(o)}` {o['stat']}" for o in spec.objectives)
              + " over the realisations; a constraint holds at its quantile (1: in every "
              "realisation). The pruner stopped a trial once a realisation could no longer "
              f"meet a constraint; {dup} trials repeated an earlier one's parameters and took "
              "its figures."]
    lines += ["", "## What was asked", ""]
    lines += [f"- {'maximise' if o['goal'] == 'max' else 'minimise'} `{objective_name(o)}`"
              for o in spec.objectives]
    for x in spec.constraints:
        if x["equals"] is not None:
            lines.append(f"- subject to `{x['metric']}` = {x['equals']}")
        else:
            rng = " and ".join(t for t in (
                f">= {x['min']:g}" if x["min"] is not None else "",
                f"<= {x['max']:g}" if x["max"] is not None else "") if t)
            lines.append(f"- subject to `{objective_name(x)}` {rng}")
        if x["quantile"] < 1:
            lines[-1] += f" in at least {x['quantile']:g} of the realisations"
        if x["margin_sd"] > 0:
            lines[-1] += (f", with the realisations' mean {x['margin_sd']:g} sd inside the "
                          "bound")
    lines.append("- searching " + ", ".join(f"`{s.key}` {_space_text(s)}" for s in spec.space))
    lines += ["", "## The Pareto front" if len(names) > 1 else "## The best trials", ""]
    lines.append("![Pareto front](pareto.png)" if len(names) > 1 else "![trials](pareto.png)")
    lines.append("")
    if "history.png" in files:
        lines += ["![history](history.png)", ""]
    if "importances.png" in files:
        lines += ["![parameter importances](importances.png)", ""]
    cols = _columns(spec)
    head = ["trial"] + [f"`{k}`" for k in spec.keys] + [f"**{n}**" if n in names else n
                                                       for n in cols]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    listed = front if len(names) > 1 else sorted(
        [t for t in trials if feasible(t)],
        key=lambda t: (-1 if spec.objectives[0]["goal"] == "max" else 1) * t.values[0])[:10]
    for t in listed:
        vals = trial_values(spec, t.params)
        star = " ★" if chosen is not None and t.number == chosen.number else ""
        cells = ([f"{t.number}{star}"] + [cell_text(vals[k]) for k in spec.keys]
                 + [cell_text(_value(t, n)) for n in cols])
        lines.append("| " + " | ".join(cells) + " |")
    if not listed:
        lines.append("| no feasible trial | " + " | ".join("" for _ in head[1:]) + " |")
    lines += ["", "## The choice", ""]
    if chosen is None:
        lines.append("No trial met every constraint: nothing was chosen. Widen the ranges or "
                     "loosen a constraint (trials.csv shows how far each trial missed).")
    else:
        why = ("the best feasible trial" if len(names) == 1 else
               "of the shown trials that held every constraint in the check below, the one "
               "nearest the ideal point once each objective is scaled to [0, 1] over them (no "
               "objective favoured)" if checked and chosen.number in checked
               and checked[chosen.number]["held"] == checked[chosen.number]["of"] else
               "the trial of the front nearest the ideal point once each objective is scaled "
               "to [0, 1] over the front (no objective favoured)")
        vals = trial_values(spec, chosen.params)
        lines.append(f"`best.yaml` is trial {chosen.number}, {why}:")
        lines.append("")
        lines += [f"- `{k}`: {format_value(v)}" for k, v in vals.items()]
        lines.append("")
        lines.append("    taichi-pbf run best.yaml          # its run folder: GIFs, LEDs, metrics")
        lines.append("    taichi-pbf firmware best.yaml --out fw && make -C fw test")
        lines.append("")
        which = ("the front's, then the next fronts'" if len(names) > 1 else
                 "the best feasible")
        lines.append(f"Each trial shown ({len(shown)}: {which}) has its config in "
                     "`best/trial-NNNN.yaml` and its run folder with previews in "
                     "`front/trial-NNNN/`; `front/contact.png` shows them side by side.")
        lines += ["", "![the front's runs](front/contact.png)"]
    if checked:
        lines += _check_md(spec, shown, chosen, checked)
    t = result.timings
    lines += ["", "## Time", ""]
    if t.get("trials_per_s"):
        lines.append(f"This call ran {result.ran} trials in {t.get('batches', 0)} batches "
                     f"({t.get('simulations', 0)} simulations; {t.get('duplicates', 0)} "
                     f"duplicates and {t.get('not_run', 0)} over the frame budget not run): "
                     f"{t['evaluate_s']:.1f} s evaluating ({t['trials_per_s']:.2f} trials/s), "
                     f"{t['ask_tell_s']:.2f} s asking and telling Optuna.")
    if checked and t.get("check_s") is not None:
        lines.append(f"The check ran {sum(c['of'] for c in checked.values())} more "
                     f"realisations in {t['check_s']:.1f} s (in this process).")
    split = _clock_split(trials)
    if split:
        lines.append("Per trial (mean over trials, a batch's time shared out): "
                     + ", ".join(f"{k} {v * 1e3:.1f} ms" for k, v in split.items()) + ".")
    lines.append("")
    write_text(out / "report.md", "\n".join(lines))


def _check_md(spec, shown, chosen, checked) -> list[str]:
    reps = spec.check["replicas"]
    names = [objective_name(o) for o in spec.objectives]
    lines = ["", "## Checked in fresh realisations", "",
             f"The solver is chaotic: a trial's figures are draws. Each shown trial was run "
             f"again in {reps} realisations the search never saw (seeds "
             f"{spec.check['seed'] + 1}..{spec.check['seed'] + reps}, jitter "
             f"{spec.check['jitter']:g} of the spacing; `check.json`). best.yaml is the best "
             "shown trial that held every constraint in all of them, and every margin "
             "(margin_sd) over all its realisations, its own and the check's.", "",
             "| trial | " + " | ".join(f"{n}: trial / check / all (mean ± sd)" for n in names)
             + " | constraints held in the check |", "|---|" + "---|" * len(names) + "---|"]
    for t in shown:
        c = checked.get(t.number)
        if not c:
            continue
        cells = []
        for st in c["objectives"]:
            own = [v for v in st.get("trial", []) if v is not None]
            new = [v for v in st["values"] if v is not None]
            sd = f" ± {st['sd']:.3g}" if st["sd"] is not None else ""
            cells.append(f"{cell_text(float(np.mean(own)) if own else None)} / "
                         f"{cell_text(float(np.mean(new)) if new else None)} / "
                         f"{cell_text(st['mean'])}{sd}")
        star = " ★" if chosen is not None and t.number == chosen.number else ""
        held = f"{c['held']} of {c['of']}" + (f" (broke {', '.join(c['broken'])})"
                                              if c["broken"] else "")
        if c.get("margin_short"):
            held += f"; margin short over all: {', '.join(c['margin_short'])}"
        lines.append(f"| {t.number}{star} | " + " | ".join(cells) + f" | {held} |")
    c = checked.get(chosen.number) if chosen is not None else None
    if c and (c["held"] < c["of"] or c.get("margin_short")):
        lines += ["", f"**Flag:** the chosen trial {chosen.number} breaks "
                      f"{', '.join(c['broken'] + c.get('margin_short', [])) or 'nothing'} "
                      f"in {c['of'] - c['held']} of its {c['of']} fresh realisations (or "
                      "misses a margin over all of them), and no shown trial held: its "
                      "constraints hold in some draws only. Tighten the constraint, raise "
                      "realisations.count, or widen front.count."]
    return lines


def _space_text(s) -> str:
    if s.how == "choices":
        return "in " + ", ".join(format_value(v) for v in s.values)
    return f"{s.how} [{s.lo:g}, {s.hi:g}]"


def _clock_split(trials) -> dict:
    clocks = [(t.user_attrs.get(METRICS_KEY) or {}).get("clock") for t in trials]
    clocks = [c for c in clocks if c]
    if not clocks:
        return {}
    keys = ["setup", "simulate", "readback", "leds", "look", "summary", "total"]
    return {k: float(np.mean([c.get(k, 0.0) for c in clocks])) for k in keys
            if all(isinstance(c.get(k, 0.0), (int, float)) for c in clocks)}

