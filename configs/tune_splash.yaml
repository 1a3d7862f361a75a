# What the seed's author asked for: "a little more splashy" -- more separated particles thrown
# into the air when the fluid moves, seen on the LEDs -- while it stays a liquid with a smooth
# surface and still runs on the patch's STM32F401 (84 MHz) at 60 fps with 20% to spare.
#   taichi-pbf tune configs/tune_splash.yaml       # -> runs/tune_splash/ (docs/tune.md)
#   taichi-pbf tune report runs/tune_splash         # the report again, from the folder alone
# Every trial runs the patch's whole 7 s tilt script (420 frames, the base's output.frames) at
# the patch's own time step (0.01 s), in 16 realisations at once (one batched simulation): the
# config itself and starts jittered by 1e-4 of the spacing with seeds 1..15, the same for
# every trial. The solver is chaotic: one realisation's figures are one draw.
# The objective is what the wearer sees: led_splash, the stray lit LEDs while the fluid
# moves (docs/metrics.md), mean over the 16. Every constraint must hold in all 16 (quantile 1),
# and the look bounds with their mean 2 sd inside them: surface noise and squish have tails
# (the fluid's crash back down at the end of the script, docs/tune.md), which 8 realisations
# and no margin let through in 1-3 of 30 fresh starts.
base: patch.yaml
# The patch's 2 Jacobi passes: 1 squishes (squish 0.04-0.08 in every trial of a first study
# that allowed it), 3 leaves no room in the frame budget for anything else. XSPH stays off:
# with it on, the firmware's C and the Taichi solver part by more than their golden test
# allows on these splashy constants (docs/tune.md), so such a trial could not be put on the
# patch as it was measured. Vorticity is a loop of its own on the chip, so it is searched as
# choices that include 0; the cost model then rules out what does not fit. max_speed (the
# velocity clamp, 0 = none) is searched from 20 (a drop thrown 2 units up needs sqrt(2 g 2) =
# 20) to 80 (twice the speed of the fluid falling the whole box): it is what keeps the final
# crash's noise inside its bound.
set:
  sim.iterations: 2
  sim.xsph: 0.0
params:
  sim.tensile_k: {range: [0.0, 0.1]}
  sim.tensile_dq: {range: [0.1, 0.4]}
  sim.tensile_n: {range: [2, 6]}
  sim.h: {range: [0.6, 1.0]}
  sim.restitution: {range: [0.1, 1.0]}
  sim.vorticity: {choices: [0.0, 1.0, 3.0, 6.0]}
  sim.reynolds: {log_range: [2, 2000]}
  sim.max_speed: {range: [20.0, 80.0]}
objectives:                                # one objective: TPE
  - {metric: led_splash, goal: max, stat: mean}    # stray lit LEDs while the fluid moves
constraints:                               # each in every realisation (quantile: 1)
  - {metric: regime, equals: liquid}
  - {metric: frame_ms, board: blackpill-f401, max: 13.3}   # 16.7 ms x 0.8: known unrun
  - {metric: squish, max: 0.03, margin_sd: 2.0}
  - {metric: surface_noise, max: 8.0, margin_sd: 2.0}   # the default patch: 5.1-6.2 here
  - {metric: runtime_h, min: 1.0}
realisations: {count: 16, seed: 0, jitter: 1.0e-4}
sampler: auto
seed: 0
trials: 96
batch_size: 16                             # 16 trials x 16 realisations: 256 simulations a batch
front: {count: 8, height: 96}
contact: {size: 96, frames: 45}
check: {replicas: 16, seed: 1000, jitter: 1.0e-4}   # the shown trials on seeds 1001..1016
