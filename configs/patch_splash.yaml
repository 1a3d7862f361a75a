# The patch, a little more splashy on its LEDs: `taichi-pbf tune configs/tune_splash.yaml`
# (2026-12-25, study seed 0, TPE, 96 trials in batches of 16). Every trial ran the patch's
# whole 7 s tilt script (420 frames, dt 0.01) in K = 16 realisations with common random
# numbers: the config itself and starts jittered by 1e-4 of the spacing with seeds 1..15, the
# same for every trial. Objective: led_splash (stray lit LEDs while the fluid moves), mean over
# the 16. Constraints in all 16 (quantile 1): liquid, squish <= 0.03 and surface_noise <= 8
# (each with the mean 2 sd inside the bound), runtime >= 1 h, frame cost <= 13.3 ms on the F401.
# Chosen: of the 8 best, run again in 16 more realisations (seeds 1001..1016), the one with the
# most LED splash over all 32 among those that held every constraint and margin (3 did).
# Checked on 120 starts the study never saw (seeds 9001..9030, 8001..8030, 7001..7030,
# 6001..6030; docs/tune.md), and on the ten of the issue:
#   taichi-pbf tune check configs/patch_splash.yaml --against configs/patch.yaml \
#       --tune configs/tune_splash.yaml --draws 10 --seed 9000
# The velocity clamp (max_speed 21.5) is a look constant here, not only a guard: it keeps the
# fluid's crash back down at the script's end calm enough for the surface-noise bound.
# taichi-pbf tune tune_splash: trial 17 (led_splash mean 0.6646 over 16 realisations: this config and seeds 1..15, jitter 0.0001)
#   sim.tensile_k: 0.0237116
#   sim.tensile_dq: 0.221918
#   sim.tensile_n: 4
#   sim.h: 0.658906
#   sim.restitution: 0.362737
#   sim.vorticity: 0
#   sim.reynolds: 13.5783
#   sim.max_speed: 21.4802
# run it: taichi-pbf run THIS.yaml; put it on the patch: taichi-pbf firmware THIS.yaml --out fw
sim:
  arch: cpu
  box:
  - 8.0
  - 8.0
  h: 0.6589055815049986
  mass: 0.25
  rest_density: 1.0
  dt: 0.01
  iterations: 2
  clamp: -0.005
  eps: 1.0e-06
  tensile_k: 0.023711578341088353
  tensile_n: 4
  tensile_dq: 0.22191782053902087
  restitution: 0.36273730278557437
  xsph: 0.0
  vorticity: 0.0
  wall_density: false
  max_speed: 21.480241919165554
  reynolds: 13.578331265109208
  skin: 0.2
  skin_adapt: true
  constants: folded
scene:
  blocks:
  - origin:
    - 1.0
    - 1.0
    count:
    - 16
    - 8
    spacing: 0.25
    jitter: 0.0
  fills: []
  obstacles: []
  seed: 0
gravity:
  source: keyframes
  magnitude: 100.0
  angle: -90.0
  keyframes:
  - t: 0.0
    angle: -90.0
    magnitude: null
  - t: 1.0
    angle: -90.0
    magnitude: null
  - t: 1.4
    angle: -135.0
    magnitude: null
  - t: 2.2
    angle: -135.0
    magnitude: null
  - t: 2.8
    angle: -45.0
    magnitude: null
  - t: 3.6
    angle: -45.0
    magnitude: null
  - t: 4.4
    angle: 90.0
    magnitude: null
  - t: 5.2
    angle: 90.0
    magnitude: null
  - t: 6.0
    angle: 270.0
    magnitude: null
  interpolation: smooth
  period: 4.0
  shake_amplitude: 30.0
  shake_frequency: 2.0
  trace: ''
  trace_units: g
  trace_lsb_per_g: 16384.0
  trace_x: +X
  trace_y: +Z
  trace_lowpass: 0.0
  imu_tau: 0.05
  trace_filter: zero-phase
  trace_loop: true
  recorded: ''
interaction:
  pushes: []
leds:
  width: 8
  height: 8
  start: bottom-left
  major: rows
  serpentine: true
  ledmap: ''
  shape: rect
  rotate: 0
  flip_x: false
  flip_y: false
  margin: 0.0
  mode: density
  splat: kernel
  on_level: 0.5
  off_level: 0.2
  count_full: 2
  smoothing: 0.0
  palette: solid
  color:
  - 0
  - 90
  - 255
  colors:
  - - 0
    - 0
    - 80
  - - 0
    - 120
    - 255
  - - 180
    - 240
    - 255
  speed_max: 10.0
  gamma: 2.6
  brightness: 255
  color_order: GRB
  ma_per_channel: 20.0
  idle_ma: 1.0
  max_ma: 0.0
  voltage: 5.0
  battery_mah: 1000.0
render:
  fps: 60.0
  height: 320
  threshold: 0.5
  dots: false
  color_by_speed: false
  led_dot: 0.7
  led_glow: 0.35
  led_as_light: true
  wiring: false
  stride: 2
  gif: true
  mp4: false
output:
  frames: 420
  dir: ''
  particles: false
  leds: true
  look: true
firmware:
  board: blackpill-f401
  i2c_scl: ''
  i2c_sda: ''
  led_pin: ''
  imu_dlpf: 3
  imu_timeout_us: 1000
  imu_retry_max: 64
