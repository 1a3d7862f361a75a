# What the seed's author asked for: "a little more splashy" -- more separated particles thrown
# into the air when the fluid moves, visible on the LEDs -- while it stays a liquid with a
# smooth surface and still runs on the patch's STM32F401 (84 MHz) at 60 fps with 20% to spare.
#   taichi-pbf tune configs/tune_splash.yaml       # -> runs/tune_splash/ (docs/tune.md)
#   taichi-pbf tune report runs/tune_splash         # the report again, from the folder alone
# Every trial runs the patch's whole 7 s tilt script (420 frames, the base's output.frames) at
# the patch's own time step (0.01 s), in 8 realisations at once (one batched simulation): the
# config itself and starts jittered by 1e-4 of the spacing with seeds 1..7, the same for
# every trial. The objective is the mean splash rate over the 8; every constraint must hold in
# all 8 (quantile 1). The solver is chaotic: one realisation's figures are one draw. With 4
# realisations the chosen trial broke a bound in 2 of 10 fresh starts (docs/tune.md).
# The splash the wearer sees (led_splash, on the LED view) is checked, not constrained: two
# first studies that required led_splash >= 0.4 in every realisation found no such trial
# within the other bounds (docs/tune.md); `taichi-pbf tune check` compares it with the patch's.
base: patch.yaml
# The patch's 2 Jacobi passes: 1 squishes (squish 0.04-0.08 in every trial of a first study
# that allowed it), 3 leaves no room in the frame budget for anything else. Vorticity is a
# loop of its own on the chip (about +8 ms a frame at h = 1, whatever its strength), so it is
# searched as choices that include 0; the cost model then rules out what does not fit.
set:
  sim.iterations: 2
params:
  sim.tensile_k: {range: [0.0, 0.05]}
  sim.tensile_dq: {range: [0.1, 0.4]}
  sim.tensile_n: {range: [2, 6]}
  sim.h: {range: [0.8, 1.1]}
  sim.restitution: {range: [0.1, 0.9]}
  sim.xsph: {range: [0.0, 0.05]}
  sim.vorticity: {choices: [0.0, 1.0, 3.0, 6.0]}
  sim.reynolds: {log_range: [50, 2000]}
objectives:                                # one objective: TPE
  - {metric: splash_rate, goal: max, stat: mean}   # separated drops per second of sloshing
constraints:                               # each in every realisation (quantile: 1)
  - {metric: regime, equals: liquid}
  - {metric: frame_ms, board: blackpill-f401, max: 13.3}   # 16.7 ms x 0.8: known unrun
  - {metric: squish, max: 0.03}
  - {metric: surface_noise, max: 8.0}     # smooth: the default patch measures 5.1-6.2 here
  - {metric: runtime_h, min: 1.0}
realisations: {count: 8, seed: 0, jitter: 1.0e-4}
sampler: auto
seed: 0
trials: 96
batch_size: 16                             # 16 trials x 8 realisations: 128 simulations a batch
front: {count: 8, height: 96}
contact: {size: 96, frames: 45}
check: {replicas: 8, seed: 1000, jitter: 1.0e-4}   # the shown trials on seeds 1001..1008
