"""The report of benchmarks/bench.py: rates from the workers' records, the text table and the
markdown page (BENCHMARKS.md), from a suite's JSON."""

from __future__ import annotations

from bench_workers import BATCH

ROOFLINE_LOW = 25e6  # particle-steps/s, low end of docs/performance.md (10^5, 5 iterations)
RUST_PATCH_STEPS = 5474.0  # steps/s, Rust firmware, 128 particles, 1 core (docs/performance.md)
DESIGN_PEER = {1200: 0.59e6, 100000: 1.40e6, 1000000: 1.30e6}  # docs/performance.md
TARGETS = {  # the project's goals (the solver-throughput issue), checked in the table
    1200: ("ratio", 5.0), 10_000: ("ratio", 5.0), 100_000: ("ratio", 5.0),
    1_000_000: ("ratio", 5.0), "patch": ("steps_per_s", 50000.0), "batch": ("rate", 10e6),
    "startup_warm": ("s", 1.5),
}


def traffic_bytes(iterations: int, entries: float, rebuilds: float) -> float:
    """Bytes a particle-step of the solver streams at least: every per-particle row a loop
    touches, read or written once by that loop, and the entries of its neighbour list (4 bytes
    each); a neighbour's rows are counted as found in cache (the particles are in cell order).
    Counted from the loops of solver/phases.py and solver/lists.py (docs/performance.md,
    "Roofline"): predict 40, a pass's lambda loop 28 + 4 e and correction loop 44 + 4 e, the
    finish 84, a rebuild 112 + 4 e."""
    return 40 + iterations * (72 + 8 * entries) + 84 + rebuilds * (112 + 4 * entries)


def roofline(case: dict, bandwidth: dict | None, clock_mhz: float | None) -> dict | None:
    """The size case's memory traffic at its measured rate against the measured bandwidth,
    and its cycles per particle-step at the nominal clock (None without the figures)."""
    o = case.get("ours") or {}
    r = rates(o)
    if not r or "list_entries_mean" not in o:
        return None
    per_step = traffic_bytes(int(o["config"]["iterations"]), o["list_entries_mean"],
                             o["rebuilds_per_step"])
    out = {"working_set_mb": o["working_set_bytes"] / 1e6, "entries": o["list_entries_mean"],
           "rebuilds": o["rebuilds_per_step"], "bytes": per_step,
           "gb_per_s": r["rate"] * per_step / 1e9}
    if bandwidth and "memory_gb_per_s" in bandwidth:
        level = "cache" if o["working_set_bytes"] < 0.5 * bandwidth.get("llc_bytes", 0) \
            else "memory"
        out["level"] = level
        out["bandwidth"] = bandwidth[f"{level}_gb_per_s"]
        out["share"] = out["gb_per_s"] / out["bandwidth"]
        out["bound"] = out["bandwidth"] * 1e9 / per_step
    if clock_mhz:
        threads = (bandwidth or {}).get("threads") or 1
        out["cycles"] = threads * clock_mhz * 1e6 / r["rate"]
    return out


def rates(rec: dict, particles: int | None = None) -> dict:
    """Best-chunk and mean particle-steps/s (and steps/s) of a worker record."""
    if not rec or "chunk_seconds" not in rec:
        return {}
    n = particles or rec["n"]
    per = [k / t for k, t in zip(rec["chunk_steps"], rec["chunk_seconds"], strict=True) if t > 0]
    total = sum(rec["chunk_steps"]) / sum(rec["chunk_seconds"])
    return {"steps_per_s": max(per), "steps_per_s_mean": total, "rate": max(per) * n,
            "rate_mean": total * n}


# ---------------------------------------------------------------------------------------------
# Reporting


def _fmt_rate(v) -> str:
    if v is None:
        return "—"
    if v >= 1e6:
        return f"{v / 1e6:.2f} M"
    if v >= 1e3:
        return f"{v / 1e3:.1f} k"
    return f"{v:.0f}"


def _fmt_s(v) -> str:
    return "—" if v is None else f"{v:.2f} s"


def _brief(case: dict) -> str:
    o, p = case.get("ours_rates") or {}, case.get("peer_rates") or {}
    errs = [f"{who}: {case[who]['error']}" for who in ("ours", "peer")
            if isinstance(case.get(who), dict) and "error" in case[who]]
    ratio = case.get("ratio")
    s = (f"{case['case']}: taichi-pbf {_fmt_rate(o.get('rate'))} p-steps/s, peer "
         f"{_fmt_rate(p.get('rate'))}, ratio " + ("—" if ratio is None else f"{ratio:.2f}"))
    if len(case.get("rounds") or []) > 1:
        s += "  (rounds, ours / peer: " + ", ".join(
            f"{_fmt_rate(r.get('ours'))} / {_fmt_rate(r.get('peer'))}"
            for r in case["rounds"]) + ")"
    return s + ("  [" + "; ".join(errs) + "]" if errs else "")


def _target(case: dict) -> str:
    key = case["n"] if case["kind"] == "size" else case["kind"]
    if case["kind"] == "batch" and case.get("batch") != BATCH:
        return "—"
    if key not in TARGETS:
        return "—"
    what, goal = TARGETS[key]
    o = case.get("ours_rates") or {}
    if what == "ratio":
        have, text = case.get("ratio"), f">= {goal:g}x peer"
    elif what == "steps_per_s":
        have, text = o.get("steps_per_s"), f">= {goal:,.0f} steps/s"
    else:
        have, text = o.get("rate"), f">= {goal / 1e6:g} M"
    if have is None:
        return text
    return f"{text}: {'met' if have >= goal else 'not met'}"


def table_rows(result: dict) -> list[list[str]]:
    rows = []
    for c in result["cases"]:
        o, p = c.get("ours_rates") or {}, c.get("peer_rates") or {}
        ours_rec, peer_rec = c.get("ours") or {}, c.get("peer") or {}
        if c["kind"] == "patch":
            peer_cell = f"{_fmt_rate(RUST_PATCH_STEPS * 128)} (Rust ref., documented)"
        else:
            peer_cell = _fmt_rate(p.get("rate")) if "peer" in c else "—"
        ratio = c.get("ratio")
        frac = c.get("roofline_fraction")
        rho = (ours_rec.get("stats") or {}).get("density_mean")
        nb_o = (ours_rec.get("stats") or {}).get("neighbours_mean")
        nb_p = (peer_rec.get("stats") or {}).get("neighbours_mean")
        first = [ours_rec.get("first_step_s"), peer_rec.get("first_step_s")]
        rows.append([
            c["case"], f"{c['n']:,}", f"{c['steps']:,}",
            _fmt_rate(o.get("rate")) + (" ERR" if "error" in ours_rec else ""),
            _fmt_rate(o.get("steps_per_s")),
            peer_cell + (" ERR" if "error" in peer_rec else ""),
            "—" if ratio is None else f"{ratio:.2f}x",
            "—" if frac is None else f"{100 * frac:.0f}%",
            " / ".join("—" if v is None else f"{v:.1f}" for v in nb_o_p(nb_o, nb_p, c)),
            "—" if rho is None else f"{rho:.2f}",
            " / ".join("—" if v is None else f"{v:.2f}" for v in first[: 2 if "peer" in c else 1]),
            _target(c),
        ])
    return rows


def nb_o_p(nb_o, nb_p, case):
    return [nb_o, nb_p] if "peer" in case else [nb_o]


HEADER = ["case", "N", "steps", "taichi-pbf p-steps/s", "taichi-pbf steps/s", "peer p-steps/s",
          "ratio", "of roofline (25 M)", "neighbours ours / peer", "rho/rho0 ours",
          "first step s ours / peer",
          "target"]


def text_table(result: dict) -> str:
    rows = [HEADER] + table_rows(result)
    widths = [max(len(r[i]) for r in rows) for i in range(len(HEADER))]
    lines = ["  ".join(v.ljust(w) for v, w in zip(r, widths, strict=True)) for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    for key, what in (("startup", "Simulation(Config()).step(1), process start -> first step"),
                      ("startup_cli", "taichi-pbf run configs/patch.yaml --frames 2, "
                                      "process start -> exit")):
        st = result.get(key)
        if not st:
            continue
        if "error" in st:
            lines.append(f"start-up ({what}): {st['error']} {' | '.join(st.get('tail', []))}")
            continue
        line = (f"start-up ({what}): cold {_fmt_s(st['cold_s'])}, warm {_fmt_s(st['warm_s'])} "
                f"(median of {len(st['runs']) - 1}; best {_fmt_s(st['warm_best_s'])})")
        if key == "startup":
            line += f"; target warm < 1.5 s: {'met' if st['warm_s'] < 1.5 else 'not met'}"
        lines += ["" if key == "startup" else None, line]
    lines = [ln for ln in lines if ln is not None]
    for c in result["cases"]:
        for who in ("ours", "peer"):
            rec = c.get(who)
            if isinstance(rec, dict) and "error" in rec:
                tail = " | ".join(rec.get("tail", []))
                lines.append(f"{c['case']} ({who}): {rec['error']} {tail}")
    return "\n".join(lines)


def _target_line(t: dict) -> str:
    """What Taichi's LLVM compiled for on the machine (benchmarks/llvm_target.py)."""
    cpu = (f"{t.get('vendor')} family {t.get('family')} model {t.get('model')}, "
           f"{'AVX-512' if t.get('avx512f') else 'AVX2' if t.get('avx2') else 'no AVX2'}")
    if t.get("vector_bits") is None:
        return f"- **LLVM target**: {cpu}; the probe did not run"
    return (f"- **LLVM target** (benchmarks/llvm_target.py): {cpu}; Taichi's LLVM vectorised "
            f"{t['vector_bits']}-bit float vectors, "
            f"{'with' if t.get('gathers') else 'no'} gathers for indexed loads "
            "(docs/performance.md, \"Per CPU\")")


def markdown(result: dict) -> str:
    m = result["machine"]
    rows = [HEADER] + table_rows(result)
    md = ["# Benchmarks", "",
          "Generated by `benchmarks/bench.py` from its JSON output; do not edit by hand "
          "(regenerate with `python benchmarks/bench.py --from-json benchmarks/results.json "
          "--markdown BENCHMARKS.md`). Method and caveats: `benchmarks/README.md`.", "",
          "GPU backends: the Vulkan tests run on Mesa's software Vulkan driver (lavapipe), a "
          "correctness device; no speed is claimed from it, and `--arch vulkan` figures measured "
          "on it mean nothing about a GPU. No CUDA device was available for these figures.", "",
          f"- **Date**: {result['date']}",
          f"- **Command**: `{result['command']}`",
          f"- **Machine**: {m['nproc']} usable cores (nproc), {m['cpu_model']}, "
          f"{m.get('mem_total_gib')} GiB; {m['platform']}",
          f"- **Software**: taichi {m['taichi']}, numpy {m['numpy']}, Python {m['python']}; "
          f"arch `{result['arch']}`",
          *([_target_line(m["llvm_target"])] if m.get("llvm_target") else []),
          f"- **Code**: commit {result['git'].get('commit')}"
          + (" with uncommitted changes in taichi_pbf/" if result["git"].get("solver_modified")
             else ""),
          f"- **Load average** before / after: "
          f"{' '.join(f'{v:.2f}' for v in result['load_average_before'])} / "
          f"{' '.join(f'{v:.2f}' for v in result['load_average_after'])} "
          "(the machine is shared; rates are the best of the timed chunks)", ""]
    md.append("| " + " | ".join(rows[0]) + " |")
    md.append("|" + "|".join(" --- " for _ in rows[0]) + "|")
    md += ["| " + " | ".join(r) + " |" for r in rows[1:]]
    rounds = [c for c in result["cases"] if len(c.get("rounds") or []) > 1]
    if rounds:
        md += ["", "Each size ran in alternating rounds (peer, then taichi-pbf, each a process of "
               "its own); the table gives each side's best round. Rounds, taichi-pbf / peer "
               "particle-steps/s:", ""]
        md += [f"- {c['case']}: " + ", ".join(
            f"{_fmt_rate(r.get('ours'))} / {_fmt_rate(r.get('peer'))}" for r in c["rounds"])
            for c in rounds]
    md.append("")
    st, cli = result.get("startup"), result.get("startup_cli")
    if st and "error" not in st:
        md += ["**Start-up**: process start to first step completed of", "",
               f"    {st['command']}", ""]
        if cli and "error" not in cli:
            md += ["and, the CLI, process start to exit (it also reads the YAML, samples, "
                   "renders and writes a run folder):", "", f"    {cli['command']}", ""]
        md += ["| offline cache | python -c ... step(1) |"
               + (" taichi-pbf run, 2 frames |" if cli and "error" not in cli else ""),
               "| --- | --- |" + (" --- |" if cli and "error" not in cli else "")]
        for label, k in (("cold (empty `TI_OFFLINE_CACHE_FILE_PATH`)", "cold_s"),
                         (f"warm (same cache, median of {len(st['runs']) - 1})", "warm_s")):
            row = f"| {label} | {st[k]:.2f} s |"
            if cli and "error" not in cli:
                row += f" {cli[k]:.2f} s |"
            md.append(row)
        md += ["", f"Target warm < 1.5 s (first step): "
               f"{'met' if st['warm_s'] < 1.5 else 'not met'}.", ""]
    md += ["**Columns.** p-steps/s = particle-steps per second (particles x steps / s), best "
           "timed chunk. *ratio* = taichi-pbf / peer (for the patch: taichi-pbf steps/s over "
           f"the reference Rust firmware's documented {RUST_PATCH_STEPS:,.0f} steps/s on one "
           "core, docs/performance.md — quoted, not measured here). *of roofline* = taichi-pbf's "
           "rate over 25 M particle-steps/s, the low end of docs/performance.md's 25-65 M "
           "estimate, which "
           "was worked out for 10^5 particles at 5 iterations (applied to the other 5-iteration "
           "sizes as a yardstick). *neighbours* = mean neighbour-list length per particle at "
           "the end of the run (a measure of the work per particle: the two codes settle at "
           "different packings). *rho/rho0 ours* = taichi-pbf's mean density over rest density at "
           "the end (about 1 for a settled tank; far above 1 means the fluid collapsed). "
           "*first step* = the first step's time in its process, i.e. "
           "kernel compilation or offline-cache load.", ""]
    md += roofline_section(result)
    notes = case_notes(result)
    if notes:
        md += ["**Notes from this run.**", ""] + [f"- {n}" for n in notes] + [""]
    return "\n".join(md)


def roofline_section(result: dict) -> list[str]:
    bw, mhz = result.get("bandwidth"), (result.get("machine") or {}).get("cpu_mhz")
    rows = [(c, roofline(c, bw, mhz)) for c in result["cases"] if c["kind"] == "size"]
    rows = [(c, f) for c, f in rows if f]
    if not rows or not bw or "error" in bw:
        return []
    md = ["**Roofline** (memory). Bandwidth measured in this run by a parallel triad of "
          f"Taichi's own CPU code ({bw['threads']} threads; `bench_workers.py bandwidth`): "
          f"{bw['memory_gb_per_s']:.1f} GB/s from arrays far larger than the last-level cache "
          f"({bw['memory_bytes'] / 2**20:.0f} MiB), {bw['cache_gb_per_s']:.1f} GB/s from "
          f"arrays inside it ({bw['cache_bytes'] / 2**20:.0f} MiB). *bytes* = what a "
          "particle-step streams at least (bench_report.traffic_bytes: each per-particle row "
          "a loop touches once, and the list entries), from the run's list length and "
          "rebuilds; *bound* = bandwidth / bytes, against the working set's level; *cycles* = "
          f"{bw['threads']} threads x {mhz:.0f} MHz (nominal, /proc/cpuinfo) per "
          "particle-step.", "",
          "| case | working set | list entries | rebuilds/step | bytes/p-step | GB/s moved "
          "| of bandwidth | bandwidth bound | cycles/p-step |",
          "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for c, f in rows:
        md.append(f"| {c['case']} | {f['working_set_mb']:.1f} MB ({f.get('level', '?')}) | "
                  f"{f['entries']:.1f} | {f['rebuilds']:.2f} | {f['bytes']:.0f} | "
                  f"{f['gb_per_s']:.2f} | {100 * f.get('share', 0):.0f}% | "
                  f"{_fmt_rate(f.get('bound'))} p-steps/s | {f.get('cycles', 0):.0f} |")
    return md + [""]


def case_notes(result: dict) -> list[str]:
    notes = []
    for c in result["cases"]:
        o = c.get("ours") or {}
        p = c.get("peer") or {}
        so, sp = o.get("stats") or {}, p.get("stats") or {}
        if c["kind"] == "size":
            if so.get("density_mean") is not None and so["density_mean"] > 1.5:
                notes.append(f"{c['case']}: taichi-pbf's fluid is not at rest density at the "
                             f"end (mean rho/rho0 = {so['density_mean']:.2f}, "
                             f"{so.get('neighbours_mean') or 0:.0f} neighbours per particle): "
                             "it collapsed (at the peer's dt = 0.05 it does; this run's dt is "
                             "printed with the config), so its rate is for a much heavier "
                             "neighbour load than the peer's.")
            if sp.get("cell_overflow"):
                notes.append(f"{c['case']}: the peer's per-cell capacity overflowed "
                             f"({sp['cell_occupancy_max']} > 100), which it does not check.")
            if sp.get("at_neighbour_cap"):
                notes.append(f"{c['case']}: {sp['at_neighbour_cap']} peer particles hit its "
                             "100-neighbour cap (lists silently truncated).")
            if c["n"] in DESIGN_PEER and c.get("peer_rates"):
                notes.append(f"{c['case']}: peer measured {_fmt_rate(c['peer_rates']['rate'])}"
                             f" p-steps/s here vs {_fmt_rate(DESIGN_PEER[c['n']])} in "
                             "docs/performance.md.")
        for who, label in (("ours", "taichi-pbf"), ("peer", "peer")):
            rec = c.get(who) or {}
            if rec.get("chunk_seconds"):
                per = [k / t for k, t in zip(rec["chunk_steps"], rec["chunk_seconds"],
                                             strict=True)]
                if max(per) > 2 * min(per):
                    notes.append(f"{c['case']}: {label}'s steps/s changed over the timed chunks "
                                 f"({', '.join(f'{v:,.1f}' for v in per)}): the best chunk "
                                 "overstates the whole run (mean "
                                 f"{_fmt_rate(rates(rec, c['n'])['rate_mean'])} p-steps/s).")
        if c["kind"] == "patch" and c.get("ours_rates", {}).get("single_call_steps_per_s"):
            notes.append(f"{c['case']}: {c['ours_rates']['single_call_steps_per_s']:,.0f} "
                         "steps/s when called one step at a time (`step(1)` in a loop) vs "
                         f"{c['ours_rates']['steps_per_s']:,.0f} for `step(n)`.")
        if c["kind"] == "batch" and so.get("failed"):
            notes.append(f"{c['case']}: {so['failed']} of {c['batch']} simulations diverged.")
    return notes
