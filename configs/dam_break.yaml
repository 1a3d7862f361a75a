# Dam break in physical units (SI): the Martin & Moyce (1952) column, a = 2.25 in = 0.05715 m wide
# and 2a high, released at the left wall of a tank 6a long and 3a high; water, g = 9.81 m/s^2.
# R = 40 particles across the column: dx = a / 40 = 1.42875 mm, mass = rho0 dx^2, h = 1.8 dx,
# dt = 0.2 h / sqrt(2 g 2a). Solver settings are the validated ones (validation/dam_break/,
# `taichi-pbf validate`): no tensile term, no cohesion clamp, 6 iterations, XSPH 0.01, walls that
# stop the normal motion. Here the lattice is released at t = 0 as it is (the validation case
# first settles it behind a gate). The surge reaches the far wall after about 0.25 s and
# sloshes back; 1 s at 100 frames per second.
sim:
  box: [0.3429, 0.17145]      # 6a x 3a, m
  h: 0.00257175               # 1.8 dx, m
  mass: 0.0020413265625       # rho0 dx^2, kg (per metre of depth)
  rest_density: 1000.0        # kg/m^2
  dt: 3.4347e-4               # s
  iterations: 6
  clamp: 0.0
  eps: 1.0e-6
  tensile_k: 0.0
  restitution: 0.0
  xsph: 0.01
  wall_density: true          # walls lend half-plane density: no film clinging to them
  reynolds: 0.0               # the firmware's per-step decay is a patch-units rule; off
scene:
  blocks:
    - {origin: [0.000714375, 0.000714375], count: [40, 80], spacing: 0.00142875}
gravity:
  source: constant
  magnitude: 9.81             # m/s^2
  angle: -90
leds:
  width: 32                   # the box is 2:1
  height: 16
  start: bottom-left
  major: rows
  serpentine: true
  mode: density
render:
  fps: 100
  height: 320
output:
  frames: 100                 # 1 s
