# The wearable patch with twice the fluid: 256 particles in the same 8 x 8 box, each half the
# mass of configs/patch.yaml's and h scaled by 1/sqrt(2) so every particle keeps its ~12.6
# neighbours within h at rest density (the fluid fills the same half of the box). The start is
# a 16 x 16 block at twice rest density (spacing 0.25 against the rest spacing 0.354), so the
# first frames settle it. The same tilts as the patch, the same 8 x 8 serpentine matrix;
# 2 solver iterations at dt 0.01, 60 fps. Its firmware: `taichi-pbf firmware
# configs/patch_256.yaml --out DIR` (docs/firmware.md gives its worst frame).
sim:
  box: [8.0, 8.0]
  h: 0.70710678
  mass: 0.125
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
    - {origin: [2.0, 0.5], count: [16, 16], spacing: 0.25}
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
