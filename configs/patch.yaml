# The wearable fluid patch: the reference firmware's solver settings (macmv/fluid-sim defaults:
# 8 x 8 box, 128 particles from a 16 x 8 block at spacing 0.25, h 1, m 0.25, dt 0.01,
# 2 iterations, tensile k 0.01) on an 8 x 8 serpentine matrix wired from the bottom-left.
# The wearer tilts the patch left, then right, then turns it upside down and back, so the
# preview shows the fluid sloshing. Every other parameter keeps its default: see README.md.
sim:
  box: [8.0, 8.0]
  h: 1.0
  mass: 0.25
  rest_density: 1.0
  dt: 0.01
  iterations: 2
  clamp: -0.005
  eps: 1.0e-6
  tensile_k: 0.01
  tensile_n: 4
  tensile_dq: 0.3
  restitution: 0.4
scene:
  blocks:
    - {origin: [1.0, 1.0], count: [16, 8], spacing: 0.25}
gravity:
  source: keyframes
  magnitude: 100.0
  interpolation: smooth
  keyframes:
    - {t: 0.0, angle: -90}
    - {t: 1.0, angle: -90}
    - {t: 1.4, angle: -135}   # tilt left: the fluid runs to the left wall
    - {t: 2.2, angle: -135}
    - {t: 2.8, angle: -45}    # tilt right
    - {t: 3.6, angle: -45}
    - {t: 4.4, angle: 90}     # upside down
    - {t: 5.2, angle: 90}
    - {t: 6.0, angle: 270}    # back down, the long way round
leds:
  width: 8
  height: 8
  start: bottom-left
  major: rows
  serpentine: true
  mode: density
  color: [0, 90, 255]
  gamma: 2.6
  brightness: 255
render:
  fps: 60
  height: 320
output:
  frames: 420
