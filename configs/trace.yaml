# Gravity from an accelerometer trace: the SYNTHETIC MPU-6050 recording written by
# scripts/make_synthetic_trace.py (standing, walking at ~2 Hz with a tilt sway, then lying flat,
# where gravity is normal to the patch and the fluid floats free). Raw counts at +-2 g; the
# default axis mapping of the post (sim +x = IMU +X, sim +y = IMU +Z, gravity = -acceleration).
# The 8 Hz zero-phase low-pass takes out sensor noise and keeps the walk. See docs/gravity.md.
gravity:
  source: trace
  trace: traces/walk_synthetic.csv   # relative to this file
  trace_units: raw
  trace_lowpass: 8
output:
  frames: 960                 # 16 s (the whole trace) at render.fps = 60
