# The dam break of ../dam_break/case.yaml (its settings, relative to dx) at R = finest,
# finest/2, finest/4, ... down to min_resolution. --resolution sets `finest`.
convergence:
  finest: 80
  levels: 4
  min_resolution: 8
  tol_change: 0.03        # grid-independence check between the two finest levels
