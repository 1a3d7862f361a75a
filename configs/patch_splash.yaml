# taichi-pbf tune tune_splash: trial 195 (splash_rate 18.77)
#   sim.tensile_k: 0.0171871
#   sim.tensile_dq: 0.296179
#   sim.tensile_n: 6
#   sim.iterations: 2
#   sim.h: 0.831722
#   sim.restitution: 0.434535
#   sim.xsph: 0.045947
#   sim.vorticity: 3.93975
#   sim.reynolds: 58.6162
# run it: taichi-pbf run THIS.yaml; put it on the patch: taichi-pbf firmware THIS.yaml --out fw
# (copied from runs/tune_splash/best.yaml as it is: its trial ran the patch's whole 7 s script, 420 frames)
sim:
  arch: cpu
  box:
  - 8.0
  - 8.0
  h: 0.83172170387809
  mass: 0.25
  rest_density: 1.0
  dt: 0.01
  iterations: 2
  clamp: -0.005
  eps: 1.0e-06
  tensile_k: 0.017187080258237716
  tensile_n: 6
  tensile_dq: 0.2961793966159051
  restitution: 0.4345351386401486
  xsph: 0.04594702053092719
  vorticity: 3.9397450197642643
  wall_density: false
  max_speed: 0.0
  reynolds: 58.61620212130875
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
firmware:
  board: blackpill-f401
  i2c_scl: ''
  i2c_sda: ''
  led_pin: ''
  imu_dlpf: 3
  imu_timeout_us: 1000
  imu_retry_max: 64
