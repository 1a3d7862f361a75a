# Dam break against Martin & Moyce (1952): definitions and reasons in README.md beside this file.
# Keys are declared (type, unit, range, meaning) in taichi_pbf/validate/cases.py.
dam_break:
  a: 0.05715              # m: 2.25 in, the smaller of Martin & Moyce's columns
  height_ratio: 2.0       # column height 2a (n^2 = 2)
  tank_length: 6.0        # tank 6a long (the front reaches about 4.6a by T = 3.4)
  tank_height: 3.0
  gravity: 9.81
  rest_density: 1000.0
  resolution: 80          # particles across a; --resolution overrides
  settle: true            # settle behind a gate first, like the experiment
  settle_time: 0.25       # s
  resettle_time: 0.15     # s, after matching the column height
  settle_xsph: 0.3
  match_height: true
  front_density: 0.6       # lone 0.39, pair 0.52, line of three 0.65 at h = 1.8 dx
  sample_dT: 0.02
  T_end: 3.4
  window: [0.4, 3.0]
  gate_shift: 0.175
  tol_mean_shifted: 0.10
  tol_max_shifted: 0.20
  study_resolution: 40
  variants:
    - {label: "lattice released unsettled (2R^2 particles)", settle: false}
    - {label: "dt halved (cfl 0.1)", cfl: 0.1}
    - {label: "clamp -0.005 (package default)", clamp: -0.005}
    - {label: "clamp -0.005, dt halved", clamp: -0.005, cfl: 0.1}
    - {label: "tensile k = 0.01 h^2", tensile_k_over_h2: 0.01}
    - {label: "h = 2 dx", h_over_dx: 2.0}
    - {label: "plain clamped walls (the firmware's; sim.wall_density off)", wall_density: false}
solver:
  h_over_dx: 1.8          # 2.0 and more: the resting tank jitters (README.md)
  cfl: 0.2
  iterations: 6
  xsph: 0.01
  tensile_k_over_h2: 0.0   # 0.01 h^2 sprays the falling column apart (README.md)
  tensile_n: 4
  tensile_dq: 0.3
  clamp: 0.0
  restitution: 0.0
  wall_density: true      # walls lend density: no film of particles on the walls
