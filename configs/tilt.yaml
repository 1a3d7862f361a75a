# The patch tilted 30 degrees to the left (its top leaning left) over 0.5 s, held, then turned
# upside down the same way round.
#
# Gravity is what the fluid feels in the patch's own frame: turning the patch counter-clockwise
# turns gravity clockwise, from -90 (down) to -120 (down and to the left: the left side is now
# lower). Keyframes interpolate the angle itself, so going on to upside down is -120 -> -270
# (= +90, up), passing -180 (the left wall is the floor half-way); -120 -> 90 would turn the
# other way, through 0 (the right wall).
gravity:
  source: keyframes
  interpolation: smooth
  keyframes:
    - {t: 1.0, angle: -90}    # 1 s upright: the starting block settles
    - {t: 1.5, angle: -120}   # tilted 30 degrees left
    - {t: 3.0, angle: -120}   # held
    - {t: 4.0, angle: -270}   # upside down, held to the end
output:
  frames: 360                 # 6 s at render.fps = 60
