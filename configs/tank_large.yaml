# A large dam break: 10^5 particles, in physical units (SI). Water 0.8 m wide and 0.5 m deep
# (400 x 250 particles at dx = 2 mm) at the left of a tank 1.6 m x 0.6 m collapses to the right.
# h = 1.8 dx, mass = rho0 dx^2, dt = 0.2 h / sqrt(2 g 0.5 m), and the validated solver settings
# (validation/, `taichi-pbf validate`). 1 s at 60 frames per second: about 4,350 steps (on the
# 2-core development machine about 2 minutes with previews: 35 steps/s).
sim:
  box: [1.6, 0.6]             # m
  h: 0.0036                   # 1.8 dx, m
  mass: 0.004                 # rho0 dx^2, kg (per metre of depth)
  rest_density: 1000.0        # kg/m^2; fill spacing sqrt(mass / rest_density) = 2 mm
  dt: 2.3e-4                  # s
  iterations: 6
  clamp: 0.0
  eps: 1.0e-6
  tensile_k: 0.0
  restitution: 0.0
  xsph: 0.01
  wall_density: true          # walls lend half-plane density: no film clinging to them
  reynolds: 0.0               # the firmware's per-step decay is a patch-units rule; off
scene:
  blocks: []
  fills:
    - {lower: [0.0, 0.0], upper: [0.8, 0.5], n: 100000}
gravity:
  source: constant
  magnitude: 9.81             # m/s^2
  angle: -90
leds:
  width: 48                   # the box is 8:3
  height: 18
  start: bottom-left
  major: rows
  serpentine: true
  mode: density
render:
  fps: 60
  height: 512
output:
  frames: 60                  # 1 s
