"""`run_sweep`: plan -> skip finished runs -> execute the rest -> summary, ranking, plots,
contact sheet. And `main`, what `taichi-pbf sweep` calls."""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import ConfigError
from ..outputs import as_path, claim
from ..progress import Progress
from .contact import write_contact
from .execute import check_sweep_resources, choose_executor, execute, finished
from .report import counts, make_row, rank_rows, write_plots, write_ranking, write_summary
from .spec import Sweep, load_spec


@dataclass
class SweepResult:
    out: Path
    sweep: Sweep
    executor: str
    rows: list[dict]  # best first (ranked), then failed, then pending
    skipped: int  # runs found finished in the folder and not redone
    ran: int  # runs executed now
    timings: dict = field(default_factory=dict)  # seconds: plan, execute, report, total
    files: list[str] = field(default_factory=list)

    @property
    def counts(self) -> dict:
        return counts(self.rows)

    @property
    def best(self) -> dict | None:
        return self.rows[0] if self.rows and self.rows[0]["rank"] == 1 else None

    @property
    def all_failed(self) -> bool:
        c = self.counts
        return c["total"] > 0 and c["failed"] == c["total"]

    def line(self) -> str:
        c, obj = self.counts, self.sweep.objective
        text = (f"{c['total']} runs: {c['done']} done, {c['failed']} failed"
                + (f" ({self.skipped} finished earlier, skipped)" if self.skipped else "")
                + f" in {self.timings.get('total', 0):.1f} s -> {self.out}")
        if self.best:
            text += (f"; best {obj['metric']} ({obj['goal']}): {self.best['run']} = "
                     f"{self.best['metrics'][obj['metric']]:.4g}")
        return text


def default_out(sweep: Sweep) -> Path:
    return Path("runs") / sweep.name


def run_sweep(spec: Sweep | str | Path, out: str | Path | None = None, *,
              executor: str | None = None, workers: int | None = None,
              scheduler: str | None = None, progress: bool = True,
              log=None) -> SweepResult:
    """Run a sweep (a spec file or a loaded `Sweep`) into `out` (default runs/<name>).

    Every run is validated before any starts (ConfigError otherwise). Runs already finished
    in `out` with the same resolved config are skipped; summary.csv/.json are rewritten after
    every batch; ranking.md, plots/ and contact.png/.gif at the end. `log` (e.g. print) gets a
    start line."""
    t0 = time.perf_counter()
    if not isinstance(spec, (Sweep, str, Path, dict)):
        raise ConfigError(f"sweep: expected a spec file, a mapping or a Sweep, got "
                          f"{type(spec).__name__}")
    sweep = spec if isinstance(spec, Sweep) else load_spec(spec)
    executor = choose_executor(sweep, executor, workers, scheduler)
    out = as_path(out) if out is not None else default_out(sweep)

    rows, todo = {}, []
    for r in sweep.runs:
        outcome = finished(out / r.run_id, r.canonical())
        rows[r.run_id] = make_row(r, outcome, sweep)
        if outcome is None:
            todo.append(r)
    with claim([out]):
        need = check_sweep_resources(sweep, todo, out, executor, workers, scheduler)
        return _run_sweep(sweep, out, rows, todo, need, executor, workers, scheduler,
                          progress, log, t0)


def _run_sweep(sweep, out, rows, todo, need, executor, workers, scheduler, progress, log, t0):
    skipped = len(sweep.runs) - len(todo)
    extra = {"executor": executor, "out": str(out)}
    t_plan = time.perf_counter()
    if log:
        log(f"sweep {sweep.name}: {len(sweep.runs)} runs"
            + (f", {skipped} finished earlier" if skipped else "")
            + f", executor {executor} -> {out}")
        for note in sweep.notes:
            log(f"note: {note}")
    write_summary(out, sweep, list(rows.values()), extra)

    bar = Progress(len(sweep.runs), progress, "runs", skipped=skipped)

    def tally():
        c = counts(list(rows.values()))
        bar.update(c["done"] + c["failed"], f"{c['failed']} failed  ({need.note()})")

    try:
        for pairs in execute(sweep, todo, out, executor, workers, scheduler):
            for run, outcome in pairs:
                rows[run.run_id] = make_row(run, outcome, sweep)
            ranked = rank_rows(list(rows.values()), sweep.objective)
            write_summary(out, sweep, ranked, extra)
            tally()
    finally:
        bar.close()
        # Interrupted or not, the summary on disk says what is finished: a signal can land
        # after a run's folder is complete but before its row was updated, so look again.
        for r in todo:
            if rows[r.run_id]["status"] == "pending":
                outcome = finished(out / r.run_id, r.canonical())
                if outcome is not None:
                    rows[r.run_id] = make_row(r, outcome, sweep)
        write_summary(out, sweep, rank_rows(list(rows.values()), sweep.objective), extra)
    t_exec = time.perf_counter()

    ranked = rank_rows(list(rows.values()), sweep.objective)
    files = ["summary.csv", "summary.json"]
    write_summary(out, sweep, ranked, extra)
    write_ranking(out, sweep, ranked)
    files.append("ranking.md")
    files += write_plots(out, sweep, ranked)
    files += write_contact(out, sweep, ranked)
    t_end = time.perf_counter()
    timings = {"plan": round(t_plan - t0, 3), "execute": round(t_exec - t_plan, 3),
               "report": round(t_end - t_exec, 3), "total": round(t_end - t0, 3)}
    extra["timings_s"] = timings
    write_summary(out, sweep, ranked, extra)
    return SweepResult(out, sweep, executor, ranked, skipped, len(todo), timings, files)


def main(args) -> int:
    """`taichi-pbf sweep SPEC [--out DIR] [--executor E] [--workers N] [--scheduler ADDR]
    [--quiet]`. Exit 0 when at least one run is done (failed runs are in the summary), 1 when
    every run failed, 2 on bad input (a ConfigError, printed by the CLI as one line)."""
    quiet = getattr(args, "quiet", False)
    result = run_sweep(args.spec, getattr(args, "out", None),
                       executor=getattr(args, "executor", None),
                       workers=getattr(args, "workers", None),
                       scheduler=getattr(args, "scheduler", None),
                       progress=not quiet, log=None if quiet else print)
    if not quiet:
        print(result.line())
    if result.all_failed:
        print(f"taichi-pbf: every run of the sweep failed (see {result.out / 'ranking.md'})",
              file=sys.stderr)
        return 1
    return 0
