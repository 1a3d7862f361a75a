"""`Simulation`: B independent PBF simulations advanced together, and their `Diagnostics`.

The particles of all simulations share one set of arrays (simulation b owns the index range
[offset_b, offset_b + n_b)), and every parameter lives in per-simulation tables (tables.py), so
a sweep of small patches is one set of kernel launches and a run is B = 1. All state is held in
Taichi ndarrays passed to module-level kernels as arguments: kernels compile once per set of
the batch's constants (tables.COMPILED_IN: the Jacobi pass's parameters every simulation
shares, a template argument; `constants`, `varying`) and come from the offline cache after
that, whatever the other parameters, particle counts or number of Simulation objects (a
`@ti.data_oriented` class or a Python global read inside a kernel would recompile or, worse,
freeze values; docs/performance.md).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import taichi as ti

from .. import runtime
from ..errors import ConfigError, SimulationError
from ..geometry import grid_shape, particle_count, rest_neighbours
from ..gravity import direction
from ..scene import initial_positions
from . import drivers
from .sph import vec2
from .tables import (
    DIAG,
    IDS,
    INT,
    KIND_NONFINITE,
    NEVER,
    NO_CONSTANTS,
    NO_FAIL,
    OBSTACLE,
    PARAM,
    PUSH,
    STATE,
    WIDTH_EPOCH,
    constants,
    int_row,
    obstacle_row,
    param_row,
    push_row,
)
from .team import TEAM_WORDS

# Steps per launch of the per-simulation and team drivers (gravity rows sent): their launches
# end at the width epochs (tables.WIDTH_EPOCH), as long as a launch may run: a launch costs
# 20 us on a quiet machine and over a millisecond on a loaded one (64-step epochs cost the patch
# a third of its rate here). A lone simulation on one thread, with no other driver to choose,
# gets the whole call's steps in one launch, which stops early only at an epoch where its width
# changes or it failed (drivers.advance_alone).
GRAVITY_CHUNK = WIDTH_EPOCH


class DriverChoice:
    """Which driver runs each launch. Every driver computes the same bits, so a simulation may
    switch between launches. With several to choose from (the CPU's default for simulations of
    more than TEAM_MIN particles where the machine runs a team: the team, then per_sim or
    parallel) it starts with the first; once it has stepped for TRY_AFTER seconds, within a
    call of `step` of at least TRY_STEPS steps, it times the others over a few launches, then
    runs the fastest and tries the others again every RETRY-th launch of such calls. A team of
    spinning threads is the fastest on an idle machine and the slowest where another process
    takes one of its cores (docs/performance.md), and which it is can change during a run. A
    caller stepping a frame at a time (the main job, live mode) wants steady frames, not the
    pause of compiling a second driver's kernel (about a second), and never gets it; short
    runs neither."""

    TRY_AFTER = 0.5  # seconds of stepping before trying the other drivers
    TRY_STEPS = 256  # steps a call of `step` asks for before its launches may try them
    RETRY = 16
    TIMED = 2  # launches timed per driver (after the first, which may compile)

    def __init__(self, choices: tuple[str, ...]):
        self.choices = choices
        self.current = choices[0]
        self._stepped = 0.0
        self._launches = {c: 0 for c in choices}
        self._cost = {}  # seconds per particle-step, a moving average of the timed launches
        self._picks = 0

    def pick(self, steps: int) -> str:
        """The driver for the next launch of a call of `step` for `steps` steps."""
        if (len(self.choices) > 1 and self._stepped >= self.TRY_AFTER
                and steps >= self.TRY_STEPS):
            self._picks += 1
            untimed = [c for c in self.choices if self._launches[c] <= self.TIMED]
            if untimed:
                self.current = untimed[0]
            else:
                best = min(self._cost, key=self._cost.get)
                others = [c for c in self.choices if c != best]
                turn = self._picks // self.RETRY
                self.current = (others[turn % len(others)] if self._picks % self.RETRY == 0
                                else best)
        return self.current

    def took(self, driver: str, seconds: float, particle_steps: int) -> None:
        self._stepped += seconds
        self._launches[driver] += 1
        if self._launches[driver] > 1:  # the first may have compiled the kernel
            cost = seconds / max(particle_steps, 1)
            old = self._cost.get(driver)
            self._cost[driver] = cost if old is None else 0.7 * old + 0.3 * cost


@dataclass(frozen=True)
class Diagnostics:
    """State of one simulation after the last step. Densities are measured afresh from the
    positions. `compression_*` is the violated part of the constraint, max(rho/rho0 - 1, 0): PBF
    enforces rho <= rho0, and free-surface particles sit below rest density by design."""

    step: int
    time: float
    compression_mean: float
    compression_max: float
    density_mean: float  # mean rho/rho0 over all particles (surface included)
    abs_error_max: float  # max |rho/rho0 - 1| over all particles (surface included)
    kinetic_energy: float
    on_wall: int  # particles touching a wall or an obstacle
    center_of_mass: tuple[float, float]
    iterations: int
    neighbours_mean: float  # particles within h, per particle

    def to_dict(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}


class Simulation:
    """B simulations advanced together (B = 1 for `Simulation(config)`).

    >>> sim = Simulation(Config())
    >>> sim.step(100); sim.positions().shape
    (128, 2)
    """

    def __init__(self, configs, *, arch: str | None = None, driver: str | None = None,
                 checked: bool = False, varying: tuple[str, ...] = ()):
        """`driver`: "per_sim" (each simulation on one thread, many steps a launch), "team"
        (every loop shared by a team of threads, many steps a launch) or "parallel" (every
        phase a parallel loop over all particles, launches per step); default: on the CPU,
        per_sim when every simulation has at most TEAM_MIN particles, else team where this
        machine runs one (drivers.team_size; else per_sim up to PER_SIM_MAX, then parallel);
        on a GPU (cuda, vulkan) always parallel, the only driver GPUs run
        (docs/performance.md). All three give the same bits.
        `checked`: the caller has already checked these configs' memory as one batch
        (resources.check_run).
        `varying`: `sim` keys (e.g. "sim.tensile_k") never compiled into the kernels, even
        where every simulation shares their value (`constants`): keys a caller will change
        with set_config (live mode's) or vary between batches, so that no change recompiles."""
        configs = list(configs) if isinstance(configs, (list, tuple)) else [configs]
        if not configs:
            raise ConfigError("Simulation: needs at least one config")
        if isinstance(varying, str) or not all(isinstance(k, str) for k in varying):
            raise ConfigError(f"varying: {varying!r:.60} is not a sequence of keys "
                              "(e.g. ('sim.tensile_k',))")
        if driver not in (None, *drivers.DRIVERS):
            raise ConfigError(f"driver: {driver!r} is not one of {', '.join(drivers.DRIVERS)}")
        if not checked:
            from .. import resources

            resources.check_simulation(configs)  # before anything is allocated
        self.arch = runtime.init(arch or configs[0].sim.arch)
        gpu = self.arch in runtime.GPU_ARCHS
        if gpu and driver in ("per_sim", "team"):
            raise ConfigError(f"driver: {driver} runs on the CPU only (arch {self.arch!r} runs "
                              "the parallel driver; docs/performance.md says why)")
        self.configs = configs
        self.nsim = len(configs)
        self._varying = tuple(k.removeprefix("sim.") for k in varying)
        starts = [initial_positions(c) for c in configs]
        self.counts = np.array([len(p) for p in starts], np.int64)
        self.offsets = np.concatenate([[0], np.cumsum(self.counts)]).astype(np.int64)
        self.n = int(self.offsets[-1])
        self._pushes = [[push_row(p.t0, p.t1, *p.center, p.radius, p.strength)
                         for p in c.interaction.pushes] for c in configs]
        largest = int(self.counts.max())
        if driver is not None:
            choices = (driver,)
        elif gpu:
            choices = ("parallel",)
        else:
            alone = "per_sim" if largest <= drivers.PER_SIM_MAX else "parallel"
            if largest > drivers.TEAM_MIN and drivers.team_size() > 1:
                choices = ("team", alone)
            else:
                # Up to TEAM_MIN particles a simulation keeps a thread: a batch is parallel
                # over its simulations already, and a team's 8 barriers a step weigh on a
                # 128-particle patch (docs/performance.md: 39-45 k steps/s in one sitting,
                # 25-39 k in another, 14-22 k with a core taken, against 30-35 k alone).
                choices = (alone,)
        self._team = drivers.team_size() if "team" in choices else 0
        if "team" in choices and self._team < 2:
            raise ConfigError("driver: team needs a thread pool of at least 2 threads that "
                              "runs every member at once (drivers.team_size found none)")
        self._choice = DriverChoice(choices)
        # Observing is nearly free in a per-simulation launch: the default where it comes first.
        self._per_sim = choices[0] == "per_sim"
        # Taichi runs a parallel loop of <= 512 iterations on one thread, and balances a few
        # thousand well: the per-simulation loop gets idle iterations between simulations.
        self._spread = 1 if self.nsim == 1 else -(-drivers.TASKS // self.nsim)
        self._advance = drivers.advance_alone if self.nsim == 1 else drivers.advance_per_sim
        # One launch a call (GRAVITY_CHUNK): where no other driver is timed against it.
        self._spans_epochs = self.nsim == 1 and choices == ("per_sim",)

        # Room for a fluid at rest density: pi (h (1 + skin))^2 rho0 / m list neighbours; denser
        # spots scan their cells instead, and each simulation's width follows its own lists.
        self._base_widths = [base_width(c) for c in configs]
        simi = self._upload_tables(np.zeros((self.nsim, len(INT)), np.int32), fresh=True)
        pos = np.concatenate(starts, axis=0).astype(np.float32)
        st = np.zeros((len(STATE), self.n), np.float32)
        st[STATE.x], st[STATE.y] = pos[:, 0], pos[:, 1]
        st[STATE.px], st[STATE.py] = pos[:, 0], pos[:, 1]
        st[STATE.lx], st[STATE.ly] = NEVER, NEVER
        ids = np.zeros((len(IDS), self.n), np.int32)
        ids[IDS.id] = np.arange(self.n)
        ids[IDS.sim] = np.repeat(np.arange(self.nsim), self.counts)
        self._st = _upload(ti.f32, st)
        self._ids = _upload(ti.i32, ids)
        self._simi = _upload(ti.i32, simi)
        self._width = max(self._base_widths)  # the table's stride: the widest simulation's
        self._nbr = ti.ndarray(ti.i32, (self.n * self._width,))
        # What a measurement reads out: a row per simulation (DIAG), then a row per particle
        # (x, y, vx, vy, rho), in one array so that a launch hands over one argument.
        self._obs = np.zeros((self.nsim + self.n, max(len(DIAG), 5)), np.float32)
        self._out = self._obs[:self.nsim]
        self._part = self._obs[self.nsim:]
        # On a GPU the kernels get Taichi ndarrays only: numpy arrays handed to a Vulkan kernel
        # came back with stray words (docs/performance.md, Taichi traps).
        self._device_obs = ti.ndarray(ti.f32, self._obs.shape) if gpu else None
        self._device_gravity = ti.ndarray(vec2, (1, self.nsim)) if gpu else None
        self._gravity = np.array([c.gravity.magnitude * direction(c.gravity.angle)
                                  for c in configs], np.float32).reshape(self.nsim, 2)
        self._steps = 0
        self._failed = 0
        self._observed = False
        self._bin(moved=False)

    # --- tables ------------------------------------------------------------------------------

    def _upload_tables(self, simi: np.ndarray, fresh: bool = False) -> np.ndarray:
        """Pack every configuration into the parameter, obstacle and push tables; keeps the
        status columns of `simi` unless `fresh`. Returns the int table (the caller uploads
        it). Reallocates the cell table when the grids changed size."""
        simf, obst = [], []
        new = np.zeros_like(simi)
        cell_offset = 0
        # One table: the simulations' parameter rows, then every obstacle's, then every push's.
        push_first = self.nsim + sum(len(c.scene.obstacles) for c in self.configs)
        for b, c in enumerate(self.configs):
            nx, ny = grid_shape(c.sim)
            simf.append(param_row(c.sim))
            new[b] = int_row(c.sim, n=int(self.counts[b]), offset=int(self.offsets[b]),
                             cell_offset=cell_offset,
                             obstacles=(self.nsim + len(obst), len(c.scene.obstacles)),
                             pushes=(push_first, len(self._pushes[b])),
                             base_width=self._base_widths[b])
            cell_offset += nx * ny + 1  # the grid's cells and its sentinel
            push_first += len(self._pushes[b])
            obst += [obstacle_row(o) for o in c.scene.obstacles]
        if not fresh:
            new[:, INT.steps:] = simi[:, INT.steps:]  # the status block, written by the kernels
        self.ncell = cell_offset
        if (getattr(self, "_cells", None) is None
                or self._cells.shape[0] != cell_offset + TEAM_WORDS):
            # Then the team driver's barrier words (team.py).
            self._cells = _upload(ti.i32, np.zeros(cell_offset + TEAM_WORDS, np.int32))
        rows = [*simf, *obst, *sum(self._pushes, [])]
        wide = max(len(PARAM), len(OBSTACLE), len(PUSH))
        self._simf = _upload(ti.f32, np.array([r + [0.0] * (wide - len(r)) for r in rows],
                                              np.float32))
        self.max_iters = int(new[:, INT.iterations].max())
        # GPUs compile none in (tables.py says why).
        table = any(c.sim.constants == "table" for c in self.configs)
        self._known = (NO_CONSTANTS if table or self.arch in runtime.GPU_ARCHS
                       else constants(simf, new, self._varying))
        return new

    def set_config(self, cfg, sim: int = 0) -> None:
        """Replace simulation `sim`'s parameters (solver, box, obstacles, pushes, gravity) by a
        validated Config's, keeping its particles, their velocities and its step count: live
        tuning. A change of a value compiled in (`constants`) compiles the kernels for the new
        set once, at the next step (about a second; keys made `varying` never do). The
        particle count must stay the same."""
        if particle_count(cfg) != self.counts[sim]:
            raise ConfigError(f"set_config: simulation {sim} has {self.counts[sim]} particles, "
                             f"the new config {particle_count(cfg)}")
        old = self.configs[sim]
        self.configs = [*self.configs[:sim], cfg, *self.configs[sim + 1:]]
        self._base_widths[sim] = base_width(cfg)
        self._pushes[sim] = [push_row(p.t0, p.t1, *p.center, p.radius, p.strength)
                             for p in cfg.interaction.pushes]
        if cfg.gravity.to_dict() != old.gravity.to_dict():
            self._gravity[sim] = cfg.gravity.magnitude * direction(cfg.gravity.angle)
        # A new cell size (h or skin) invalidates the list and the cells even where the grid
        # keeps its shape.
        regrid = (grid_shape(cfg.sim) != grid_shape(old.sim) or cfg.sim.skin != old.sim.skin
                  or cfg.sim.h != old.sim.h)
        simi = self._upload_tables(self._simi.to_numpy())
        if regrid:
            simi[:, INT.stale] = 1  # every simulation's cells moved within the cell table
        self._simi.from_numpy(simi)
        if regrid:
            self._bin(moved=False)
        self._observed = False

    def set_pushes(self, pushes, sim: int = 0) -> None:
        """Replace simulation `sim`'s pushes: (t0, t1, cx, cy, radius, strength) each, in
        simulation time (s, compare `time`) and units; a live click is one push from now."""
        self._pushes[sim] = [push_row(*map(float, p)) for p in pushes]
        self._simi.from_numpy(self._upload_tables(self._simi.to_numpy()))

    # --- stepping ----------------------------------------------------------------------------

    def set_gravity(self, gx: float, gy: float, sim: int | None = None) -> None:
        """Gravity (sim units/s^2, y-up) used by the following steps; for all sims or one."""
        if sim is None:
            self._gravity[:] = (gx, gy)
        else:
            self._gravity[sim] = (gx, gy)

    def step(self, n: int = 1, gravity: np.ndarray | None = None,
             observe: bool | None = None) -> None:
        """Advance every simulation by n steps. `gravity`, if given, is one vector per step:
        shape (n, 2) for all sims or (n, B, 2) per sim; it overrides set_gravity for these steps
        and the last row becomes the current gravity. `observe` measures and reads out the
        state in the same launch (default: for small simulations, where it is nearly free), so
        positions(), velocities(), densities() and diagnostics() launch nothing."""
        if n <= 0:
            return
        if gravity is None:
            g = np.broadcast_to(self._gravity, (n, self.nsim, 2))
        else:
            g = np.asarray(gravity, np.float32)
            g = np.broadcast_to(g.reshape(n, 1, 2) if g.ndim == 2 else g, (n, self.nsim, 2))
            self._gravity[:] = g[-1]
        g = np.ascontiguousarray(g, np.float32)  # handed to the kernels without a copy
        observe = self._per_sim if observe is None else observe
        done = 0
        observed = False
        while done < n:
            driver = self._choice.pick(n)
            began = time.perf_counter()
            if driver == "team":
                chunk = g[done:done + min(GRAVITY_CHUNK, WIDTH_EPOCH - self._steps % WIDTH_EPOCH)]
                failed, resize, stall = drivers.advance_team(
                    self._team, self.max_iters, self._steps, self._steps + len(chunk),
                    self._width, self._known, *self._arrays(), chunk)
                if stall:
                    raise RuntimeError("the team driver's threads did not all run at once "
                                       "(a barrier timed out): use driver='per_sim' or "
                                       "'parallel'")
                ran = len(chunk)
            elif driver == "per_sim":
                rows = (n - done if self._spans_epochs
                        else min(GRAVITY_CHUNK, WIDTH_EPOCH - self._steps % WIDTH_EPOCH))
                chunk = g[done:done + rows]
                last = done + len(chunk) >= n
                failed, resize, reached = self._advance(
                    self._spread, self._steps, self._steps + len(chunk), int(observe and last), 0,
                    self._width, self._known, *self._arrays(), chunk, self._obs)
                ran = int(reached) - self._steps
            else:
                failed, resize = self._step_parallel(g[done:done + 1])
                ran = 1
            self._choice.took(driver, time.perf_counter() - began, ran * self.n)
            observed = driver == "per_sim" and observe
            done += ran
            self._steps += ran
            self._failed = int(failed)
            if resize:
                self._retable()
                observed = False
        self._observed = bool(observed)
        if observe:
            self._observe()
        if self._failed and self.nsim == 1:
            raise SimulationError(self.failure(0), step=self._fail_step(0))

    def _arrays(self):
        return self._st, self._ids, self._nbr, self._cells, self._simf, self._simi

    def _step_parallel(self, gravity: np.ndarray):
        st, ids, nbr, cells, simf, simi = self._arrays()
        if self._device_gravity is not None:
            self._device_gravity.from_numpy(gravity)
            gravity = self._device_gravity
        stale = drivers.predict_parallel(st, ids, cells, simf, simi, gravity)
        for it in range(self.max_iters):
            if stale:
                drivers.rebuild_parallel(it, self._width, st, ids, nbr, cells, simf, simi)
            stale = drivers.jacobi_parallel(it, self._width, self._known, *self._arrays())
        if stale:  # the finish's XSPH or vorticity read the list (lists.flag_if_outran)
            drivers.rebuild_parallel(self.max_iters, self._width, st, ids, nbr, cells, simf, simi)
        return drivers.finish_parallel(self.max_iters, self._width, *self._arrays())

    def _retable(self) -> None:
        """At a width epoch: every simulation's new list width (drivers.new_width), the table
        reallocated when the widest changed, the lists laid out again from the same builds."""
        if self._steps % WIDTH_EPOCH:
            return
        self._observed = False  # relisting reuses no read-out, but measure again to be plain
        widest = drivers.set_widths(self._simi)
        if widest != self._width:
            self._width = widest
            self._nbr = ti.ndarray(ti.i32, (self.n * self._width,))
        drivers.relist(self._width, self._st, self._ids, self._nbr, self._cells, self._simf,
                       self._simi)

    def _bin(self, moved: bool) -> None:
        """Rebuild the stale lists (moved: also those the current positions outran). The
        per-simulation driver does it in its stepping kernel (drivers.one_step), so that a run
        of small simulations compiles and loads one kernel fewer."""
        if self._per_sim:
            _failed, resize, _reached = self._advance_in_place(observe=0, fresh=1 + int(moved))
        else:
            _failed, resize = drivers.bin_current(int(moved), self._width, self._st, self._ids,
                                                  self._nbr, self._cells, self._simf,
                                                  self._simi)
        if resize:
            self._retable()

    def _advance_in_place(self, observe: int, fresh: int):
        """A launch of the per-simulation stepping kernel that makes no step: it measures
        (observe) or refreshes the stale lists (fresh, drivers.one_step)."""
        return self._advance(self._spread, self._steps, self._steps, observe, fresh,
                             self._width, self._known, *self._arrays(),
                             np.zeros((1, self.nsim, 2), np.float32), self._obs)

    # --- failures ----------------------------------------------------------------------------

    def _fail_step(self, sim: int) -> int:
        return int(self._simi.to_numpy()[sim, INT.fail_step])

    def failure(self, sim: int = 0) -> str | None:
        """Why simulation `sim` failed (None if it did not)."""
        row = self._simi.to_numpy()[sim]
        step, kind, who = int(row[INT.fail_step]), int(row[INT.fail_kind]), int(row[INT.fail_who])
        if step == NO_FAIL:
            return None
        who -= int(self.offsets[sim])  # the index in this simulation's scene, not the batch's
        t = step * float(self.configs[sim].sim.dt)
        what = ("a position or velocity became NaN/inf" if kind == KIND_NONFINITE
                else "a particle left the box")
        return f"simulation diverged at step {step} (t = {t:.4g} s): {what} (particle {who})"

    def failed(self) -> np.ndarray:
        """Boolean per simulation: has it failed?"""
        if not self._failed:
            return np.zeros(self.nsim, bool)
        return self._simi.to_numpy()[:, INT.fail_step] != NO_FAIL

    # --- reading state -----------------------------------------------------------------------

    @property
    def time(self) -> float:
        return self._steps * float(self.configs[0].sim.dt)

    @property
    def steps(self) -> int:
        return self._steps

    def times(self) -> np.ndarray:
        return np.array([self._steps * c.sim.dt for c in self.configs])

    def _range(self, sim: int) -> slice:
        return slice(int(self.offsets[sim]), int(self.offsets[sim + 1]))

    @property
    def constants(self) -> dict[str, float | int]:
        """The parameters compiled into the kernels as constants (tables.py: those every
        simulation of the batch shares, but for `varying` keys'; none on a GPU), by column.
        Kernels are compiled once per set of these values (then come from the offline cache),
        and runs with the same set compute the same bits whatever their batch."""
        floats, ints = self._known
        return {**{n: v for n, v in zip(PARAM.names, floats, strict=True) if v is not None},
                **{n: v for n, v in zip(INT.names, ints, strict=True) if v is not None}}

    @property
    def driver(self) -> str:
        """The driver that ran the last launch (or will run the next): see DriverChoice."""
        return self._choice.current

    @property
    def drivers(self) -> tuple[str, ...]:
        """The drivers this simulation may run (DriverChoice), the first its first choice."""
        return self._choice.choices

    def _observe(self) -> None:
        if self._observed:
            return
        if self._per_sim:
            self._advance_in_place(observe=1, fresh=0)
        elif self._device_obs is not None:
            drivers.observe_parallel(*self._arrays(), self._device_obs)
            self._obs[:] = self._device_obs.to_numpy()
        else:
            drivers.observe_parallel(*self._arrays(), self._obs)
        self._observed = True

    def positions(self, sim: int = 0) -> np.ndarray:
        """(N, 2) float32 positions of simulation `sim`, in the scene's particle order."""
        self._observe()
        return self._part[self._range(sim), 0:2].copy()

    def velocities(self, sim: int = 0) -> np.ndarray:
        """(N, 2) float32 velocities (x - x_prev) / dt."""
        self._observe()
        return self._part[self._range(sim), 2:4].copy()

    def densities(self, sim: int = 0) -> np.ndarray:
        """(N,) float32 densities measured at the current positions."""
        self._observe()
        return self._part[self._range(sim), 4].copy()

    def diagnostics(self, sim: int = 0) -> Diagnostics:
        self._observe()
        d = self._out[sim].astype(np.float64)
        n = float(self.counts[sim])
        return Diagnostics(
            step=self._steps, time=self._steps * float(self.configs[sim].sim.dt),
            compression_mean=d[DIAG.compression_sum] / n,
            compression_max=d[DIAG.compression_max],
            density_mean=d[DIAG.density_sum] / n, abs_error_max=d[DIAG.abs_error_max],
            kinetic_energy=d[DIAG.kinetic], on_wall=int(d[DIAG.on_wall]),
            center_of_mass=(d[DIAG.com_x] / n, d[DIAG.com_y] / n),
            iterations=int(self.configs[sim].sim.iterations),
            neighbours_mean=d[DIAG.neighbours_sum] / n)

    def list_rebuilds(self, sim: int = 0) -> int:
        """How many times simulation `sim`'s neighbour list was rebuilt so far."""
        return int(self._simi.to_numpy()[sim, INT.rebuilds])

    def set_state(self, positions: np.ndarray, velocities: np.ndarray | None = None,
                  sim: int = 0) -> None:
        """Replace simulation `sim`'s particles (scene order, (N, 2), y-up) and velocities
        (default: at rest), e.g. to release a settled column in another tank. Positions must
        lie in the box; the particle count is fixed at construction."""
        r = self._range(sim)
        pos = np.asarray(positions, np.float32)
        vel = np.zeros_like(pos) if velocities is None else np.asarray(velocities, np.float32)
        n = r.stop - r.start
        if pos.shape != (n, 2) or vel.shape != (n, 2):
            raise ConfigError(f"set_state: simulation {sim} has {n} particles: positions and "
                             f"velocities must be ({n}, 2), got {pos.shape} and {vel.shape}")
        w, h = self.configs[sim].sim.box
        if not (np.isfinite(pos).all() and np.isfinite(vel).all()):
            raise ConfigError("set_state: positions and velocities must be finite")
        if (pos < 0).any() or (pos[:, 0] > w).any() or (pos[:, 1] > h).any():
            raise ConfigError(f"set_state: positions must lie in the {w:g} x {h:g} box")
        state = ti.ndarray(vec2, (n, 2))  # a Taichi array: the same on every backend
        state.from_numpy(np.ascontiguousarray(np.stack([pos, vel], 1)))
        drivers.scatter_state(self._st, state, r.start, float(self.configs[sim].sim.dt))
        simi = self._simi.to_numpy()
        simi[sim, INT.stale] = 1
        self._simi.from_numpy(simi)
        self._bin(moved=False)
        self._observed = False

    def neighbour_lists(self, sim: int = 0) -> list[np.ndarray]:
        """For each particle (scene order), the particles within h of it (scene order, sorted),
        found by the Jacobi pass's own neighbour loop after the check a pass makes (the list is
        rebuilt first if the current positions outran it)."""
        self._bin(moved=True)
        slots = int(self._ids.to_numpy()[IDS.count].max()) + 1
        found = _upload(ti.i32, np.full(self.n * slots, -1, np.int32))
        count = ti.ndarray(ti.i32, (self.n,))
        drivers.collect_within_h(slots, self._width, self._st, self._ids, self._nbr,
                                 self._cells, self._simf, self._simi, found, count)
        found, count = found.to_numpy().reshape(self.n, slots), count.to_numpy()
        r = self._range(sim)
        return [np.sort(found[i, :count[i]]) - r.start for i in range(r.start, r.stop)]

    def memory_bytes(self) -> int:
        """Bytes held by this simulation's Taichi arrays."""
        arrays = [self._st, self._ids, self._nbr, self._cells, self._simf, self._simi]
        return sum(int(np.prod(a.shape)) * 4 for a in arrays)


def base_width(cfg) -> int:
    """List entries for a fluid at rest density, pi (h (1 + skin))^2 rho0 / m: the narrowest
    list width (at least 2, the rebuild's scratch)."""
    return max(2, math.ceil(rest_neighbours(cfg.sim)))


def _upload(dtype, array: np.ndarray):
    a = ti.ndarray(dtype, array.shape)
    a.from_numpy(array)
    return a
