# taichi-pbf tune tune_splash: trial 5 (splash_rate 11.6)
#   sim.tensile_k: 0.0285098
#   sim.tensile_dq: 0.209113
#   sim.tensile_n: 4
#   sim.iterations: 1
#   sim.h: 1.06826
#   sim.restitution: 0.203141
#   sim.xsph: 0.00510224
#   sim.vorticity: 19.7675
#   sim.reynolds: 160.068
# run it: taichi-pbf run THIS.yaml; put it on the patch: taichi-pbf firmware THIS.yaml --out fw
# (copied from runs/tune_splash/best.yaml; output.frames 180 -> 420: the patch's whole script)
sim:
  arch: cpu
  box:
  - 8.0
  - 8.0
  h: 1.0682551478472637
  mass: 0.25
  rest_density: 1.0
  dt: 0.0166666667
  iterations: 1
  clamp: -0.005
  eps: 1.0e-06
  tensile_k: 0.028509838520893983
  tensile_n: 4
  tensile_dq: 0.2091132312827868
  restitution: 0.20314103812388265
  xsph: 0.005102240537401404
  vorticity: 19.767476761184525
  wall_density: false
  max_speed: 0.0
  reynolds: 160.06823105040158
  skin: 0.2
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
