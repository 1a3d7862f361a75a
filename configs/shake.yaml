# Walking with the patch upright: gravity straight down plus a sideways acceleration
# 30 sin(2 pi 2 t) units/s^2 (about 0.3 g at 2 steps per second; source shake adds it
# perpendicular to gravity.angle). Amplitude and frequency are the defaults, spelled out.
gravity:
  source: shake
  angle: -90
  shake_amplitude: 30
  shake_frequency: 2
output:
  frames: 300                 # 5 s at render.fps = 60
