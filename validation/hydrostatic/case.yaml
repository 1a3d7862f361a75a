# A tank at rest: density with depth, interior density error, centre-of-mass drift.
# Definitions in README.md beside this file; keys declared in taichi_pbf/validate/cases.py.
hydrostatic:
  columns: 80
  rows: 40                # nominal depth D = 40 dx = 0.1 m
  spacing: 0.0025         # m
  tank_height_ratio: 2.0
  gravity: 9.81
  rest_density: 1000.0
  settle_time: 1.0        # s (about 10 sqrt(D/g))
  window: 0.5             # s
  samples: 50
  bin_width: 2.0          # dx
  tol_interior_mean: 0.01 # docs/validation.md: PBF holds |rho/rho0 - 1| under 1-2 %
  tol_interior_max: 0.05
  tol_drift: 1.0e-3       # centre-of-mass speed below 1e-3 sqrt(g D) = 1 mm/s here
  study_columns: 40
  study_rows: 20
  study_spacing: 0.005
  variants:
    - {label: "dt halved (cfl 0.1)", cfl: 0.1}
    - {label: "clamp -0.005 (package default)", clamp: -0.005}
    - {label: "clamp -0.005, dt halved", clamp: -0.005, cfl: 0.1}
    - {label: "tensile k = 0.01 h^2", tensile_k_over_h2: 0.01}
    - {label: "h = 2 dx", h_over_dx: 2.0}
    - {label: "plain clamped walls (the firmware's; sim.wall_density off)", wall_density: false}
    - {label: "h = 2.5 dx", h_over_dx: 2.5}
    - {label: "2 iterations (package default)", iterations: 2}
    - {label: "XSPH 0 (package default)", xsph: 0.0}
    - {label: "restitution 0.4 (package default)", restitution: 0.4}
solver:
  h_over_dx: 1.8
  cfl: 0.2
  iterations: 6
  xsph: 0.01
  tensile_k_over_h2: 0.0
  tensile_n: 4
  tensile_dq: 0.3
  clamp: 0.0
  restitution: 0.0
  wall_density: true      # walls lend density: no film of particles on the walls
