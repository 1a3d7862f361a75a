"""One `ti.init` per process, with the arch chosen explicitly (never `ti.gpu` auto-probing)."""

from __future__ import annotations

from .errors import ConfigError

ARCHS = ("cpu", "cuda", "vulkan")
GPU_ARCHS = ("cuda", "vulkan")
# What to install where Taichi finds no device of the arch (it then falls back to the CPU).
MISSING = {
    "cuda": "Taichi found no CUDA device: it needs an NVIDIA GPU and its driver",
    "vulkan": "Taichi found no Vulkan driver: install one (Debian/Ubuntu: apt-get install "
              "mesa-vulkan-drivers libvulkan1, a software Vulkan device on any CPU)",
}
# TAICHI_PBF_MATH=strict: IEEE arithmetic as written (docs/reproducibility.md). The default,
# fast, lets LLVM reassociate and fuse float operations, which makes the last bits depend on
# the CPU's vector width and on how each kernel was compiled; strict gives the same bits on
# every x64 CPU and on every code path, at about half the solver's speed.
MATH_MODES = ("fast", "strict")
MATH_ENV = "TAICHI_PBF_MATH"
_current: str | None = None


def math_mode() -> str:
    """The float mode this process runs (or will run) the solver in: fast or strict."""
    import os

    mode = os.environ.get(MATH_ENV, "fast") or "fast"
    if mode not in MATH_MODES:
        raise ConfigError(f"{MATH_ENV}: {mode!r} is not one of {', '.join(MATH_MODES)}")
    return mode


def init(arch: str = "cpu") -> str:
    """Initialise Taichi for `arch` once; later calls must ask for the same arch."""
    global _current
    if arch not in ARCHS:
        raise ConfigError(f"sim.arch: {arch!r} is not one of {', '.join(ARCHS)}")
    if _current is not None:
        if arch != _current:
            raise ConfigError(f"sim.arch: {arch!r} requested, but this process already runs "
                              f"Taichi on {_current!r} (one arch per process)")
        return _current
    import taichi as ti

    from . import frontend

    frontend.install()  # before any kernel is built (frontend.py)
    wanted = {"cpu": ti.cpu, "cuda": ti.cuda, "vulkan": ti.vulkan}[arch]
    fast = math_mode() == "fast"
    # fast_math: the solver is about 2x slower without it (docs/reproducibility.md).
    # cfg_optimization off: Taichi's control-flow-graph pass is super-linear in kernel size;
    # on the solver's one-launch-per-frame kernel it took 10 of 12 s of compiling, and the
    # kernels run as fast without it (LLVM optimises them anyway; docs/performance.md).
    ti.init(arch=wanted, default_fp=ti.f32, fast_math=fast, offline_cache=True,
            cfg_optimization=False, log_level=ti.WARN, random_seed=0)
    got = ti.lang.impl.current_cfg().arch
    if arch != "cpu" and got != wanted:
        # Taichi falls back to the CPU silently; a user who asked for a GPU must know.
        raise ConfigError(f"sim.arch: {arch!r} is not available on this machine "
                          f"({MISSING[arch]}); use arch cpu")
    _current = arch
    return arch


def current() -> str | None:
    return _current


def finish() -> None:
    """End this process's Taichi program, if one was started: Taichi writes the offline cache
    when its program is destroyed, and a process that ends with a frozen heap (cli.main) never
    destroys it."""
    global _current
    if _current is None:
        return
    import taichi as ti

    ti.reset()
    _current = None
