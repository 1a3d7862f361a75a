# Tensile instability term (s_corr, Macklin & Mueller 2013) against solver iterations, on the
# default wearable patch: which k keeps the LEDs calm (least flicker) without clumping?
#   taichi-pbf sweep configs/sweep_tensile.yaml      # -> runs/sweep_tensile/ (about a minute)
# 6 x 3 = 18 runs of 3 s (180 frames), all in one batched simulation. See docs/sweeps.md.
base: patch.yaml
set:
  output.frames: 180      # the tilt-left part of the patch's gravity script
  render.height: 96       # small previews: each run's GIFs feed the contact sheet
  render.stride: 2        # every 2nd frame into the GIFs (30 fps)
grid:
  sim.tensile_k: [0, 0.005, 0.01, 0.02, 0.05, 0.1]
  sim.iterations: [2, 3, 4]
metrics: [flicker, lit_mean, compression_mean, compression_max, kinetic_energy_mean,
          mean_ma, peak_ma, runtime_h]
objective: {metric: flicker, goal: min}
contact: {size: 96, frames: 45}
