# Interaction: the patch with a paddle that stirs the pool (an oscillating solid box) and a
# push like the post's mouse poke at t = 2 s. Obstacles move as lower/upper + amplitude *
# sin(2 pi frequency t); pushes accelerate particles outward within `radius` of `center`.
sim:
  iterations: 3
scene:
  blocks:
    - {origin: [0.25, 0.25], count: [16, 8], spacing: 0.5}
  obstacles:
    - {lower: [3.7, 2.0], upper: [4.3, 4.5], amplitude: [1.5, 0.0], frequency: 0.5}
    - {lower: [0.0, 5.5], upper: [2.0, 6.0]}
interaction:
  pushes:
    - {t0: 2.0, t1: 2.3, center: [6.0, 1.0], radius: 2.0, strength: 1500}
render:
  dots: true
output:
  frames: 240
