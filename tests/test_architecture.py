"""The import structure: no circles, and every arrow points down the floors that
docs/architecture.md draws (commands above the run, the run above its stages, the stages above
the config and the foundations). Imports inside functions count as arrows too."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("taichi_pbf", "render")

# Floors, top down. A module stands on the floor of its longest listed prefix. A module may
# import modules on its own floor or below; `SIDEWAYS` names the arrows between commands.
FLOORS = [
    ("command line", ["taichi_pbf.cli", "taichi_pbf.__main__"]),
    ("commands", ["taichi_pbf.live", "taichi_pbf.tune", "taichi_pbf.sweep",
                  "taichi_pbf.validate", "taichi_pbf.firmware", "taichi_pbf.stream",
                  "taichi_pbf.web"]),
    ("a run", ["taichi_pbf.run"]),
    ("a run's parts", ["taichi_pbf.previews", "taichi_pbf.preview_worker", "taichi_pbf.metrics",
                       "taichi_pbf.look", "taichi_pbf.outputs", "taichi_pbf.progress"]),
    ("stages", ["taichi_pbf.solver", "taichi_pbf.sampler", "taichi_pbf.leds",
                "taichi_pbf.netout", "render"]),
    # The board table (names, clocks, pins; it imports only errors) stands below the config
    # that names its boards, though its file lives beside the firmware that uses it: so the
    # config, and the run above it, reach no command (no exception needed, test below).
    ("the config", ["taichi_pbf.config", "taichi_pbf.gravity", "taichi_pbf.scene",
                    "taichi_pbf.resources", "taichi_pbf.machine",
                    "taichi_pbf.firmware.boards"]),
    ("foundations", ["taichi_pbf.params", "taichi_pbf.inputs", "taichi_pbf.errors",
                     "taichi_pbf.geometry", "taichi_pbf.atomic", "taichi_pbf.runtime",
                     "taichi_pbf.frontend",
                     "taichi_pbf.lazy", "taichi_pbf", "render.atomic"]),
]
# Commands built on other commands' parts.
SIDEWAYS = {("taichi_pbf.tune", "taichi_pbf.sweep"), ("taichi_pbf.tune", "taichi_pbf.firmware"),
            # web compiles the firmware's own C and headers to WebAssembly (no second solver)
            ("taichi_pbf.web", "taichi_pbf.firmware")}
# Choice lists declared beside the code that implements them (the LED stage's modes and
# corners), which the config names in its declarations; none of them reaches back to the
# config (test_no_circles). Nothing else points up: no arrow reaches a command from below.
DECLARED_BESIDE_CODE = {("taichi_pbf.config", "taichi_pbf.leds.layout"),
                        ("taichi_pbf.config", "taichi_pbf.leds.pipeline")}


def _modules() -> dict[str, Path]:
    mods = {}
    for pkg in PACKAGES:
        for p in (ROOT / pkg).rglob("*.py"):
            parts = p.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            mods[name] = p
    return mods


def _imports(mods: dict[str, Path]) -> dict[str, set[str]]:
    edges: dict[str, set[str]] = {}
    for name, path in mods.items():
        is_pkg = path.name == "__init__.py"
        out = set()
        for node in ast.walk(ast.parse(path.read_text())):
            targets = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = name.split(".")
                if node.level:
                    base = base[:len(base) - node.level + (1 if is_pkg else 0)]
                    mod = ".".join(base + ([node.module] if node.module else []))
                else:
                    mod = node.module
                targets = [f"{mod}.{a.name}" if f"{mod}.{a.name}" in mods else mod
                           for a in node.names]
            for t in targets:
                while t and t not in mods:
                    t = t.rpartition(".")[0]
                # A package's own __init__ and its parents are not arrows of their children.
                if t and t != name and not name.startswith(t + "."):
                    out.add(t)
        edges[name] = out
    return edges


def _floor(name: str) -> int:
    best, floor = -1, None
    for i, (_, prefixes) in enumerate(FLOORS):
        for p in prefixes:
            if (name == p or name.startswith(p + ".")) and len(p) > best:
                best, floor = len(p), i
    assert floor is not None, f"{name} stands on no floor: add it to FLOORS and the docs"
    return floor


def _command(name: str) -> str | None:
    for p in FLOORS[1][1]:
        if name == p or name.startswith(p + "."):
            return p
    return None


def test_no_circles():
    edges = _imports(_modules())
    index, low, stack, on, cycles = {}, {}, [], set(), []

    def visit(v):  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(edges[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    assert cycles == []


def test_every_arrow_points_down():
    edges = _imports(_modules())
    up = []
    for src, dsts in sorted(edges.items()):
        for dst in sorted(dsts):
            if (src, dst) in DECLARED_BESIDE_CODE:
                continue
            fs, fd = _floor(src), _floor(dst)
            if fd < fs:
                up.append(f"{src} ({FLOORS[fs][0]}) -> {dst} ({FLOORS[fd][0]})")
            elif fd == fs == 1:
                a, b = _command(src), _command(dst)
                if a != b and (a, b) not in SIDEWAYS:
                    up.append(f"{src} -> {dst}: one command reaching into another")
    assert up == []


def test_nothing_below_the_commands_reaches_a_command():
    """(Rebuilt after an accidental truncation: see the commit message.) No module below the
    commands floor imports a command; the firmware's board table, which the config reads,
    stands on the config's floor itself."""
    edges = _imports(_modules())
    for src, dsts in sorted(edges.items()):
        if _floor(src) <= 1:
            continue
        assert not any(d.startswith("taichi_pbf.firmware") and d != "taichi_pbf.firmware.boards"
                       for d in dsts), src
        assert not any(_command(d) and _floor(d) == 1 for d in dsts), src


def test_render_knows_nothing_of_the_simulator():
    edges = _imports(_modules())
    bad = [(s, d) for s, ds in edges.items() if s.startswith("render")
           for d in ds if d.startswith("taichi_pbf")]
    assert bad == []


def test_solver_knows_nothing_of_leds_or_pictures():
    edges = _imports(_modules())
    bad = [(s, d) for s, ds in edges.items() if s.startswith("taichi_pbf.solver")
           for d in ds if d.split(".")[:2] in (["taichi_pbf", "leds"], ["render"],
                                               ["taichi_pbf", "sampler"], ["render", "field"])
           or d == "render"]
    assert bad == []
