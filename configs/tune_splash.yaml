# What the seed's author asked for: "a little more splashy" -- more separated particles thrown
# into the air when the fluid moves -- while it stays a liquid with a smooth surface and still
# runs on the patch's STM32F401 (84 MHz) at 60 fps with 20% to spare.
#   taichi-pbf tune configs/tune_splash.yaml       # -> runs/tune_splash/ (docs/tune.md)
# Every trial runs the patch's whole 7 s tilt script (420 frames, the base's output.frames) at
# the patch's own time step (0.01 s: two solver steps in the worst frame), so the constraints
# are judged on the run a maker watches. Trials write nothing; the front is run again with
# previews.
base: patch.yaml
params:
  sim.tensile_k: {range: [0.0, 0.05]}
  sim.tensile_dq: {range: [0.1, 0.4]}
  sim.tensile_n: {range: [2, 6]}
  sim.iterations: {range: [1, 3]}
  sim.h: {range: [0.8, 1.2]}
  sim.restitution: {range: [0.1, 0.9]}
  sim.xsph: {range: [0.0, 0.05]}
  sim.vorticity: {range: [0.0, 20.0]}
  sim.reynolds: {log_range: [50, 2000]}
objectives:                                # one objective: TPE
  - {metric: splash_rate, goal: max}       # separated drops per second of sloshing
constraints:
  - {metric: regime, equals: liquid}
  - {metric: frame_ms, board: blackpill-f401, max: 13.3}   # 16.7 ms x 0.8
  - {metric: squish, max: 0.03}
  - {metric: surface_noise, max: 8.0}     # smooth: the default patch measures 5.2 here
  - {metric: runtime_h, min: 1.0}
sampler: auto
seed: 0
trials: 256
batch_size: 64
front: {count: 8, height: 96}
contact: {size: 96, frames: 45}
check: {replicas: 4, jitter: 1.0e-4}      # the shown trials in 3 more realisations (docs/tune.md)
