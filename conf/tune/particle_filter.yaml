# Tuning grid of the sphere particle filter (docs/tuning.md): cloud width and the acceleration
# likelihood's sigma. It is the slowest estimator (a UTD-MHAD pass costs about 7x the centroid's),
# so the grid is small.
estimator: particle_filter
grid:
  cloud_tolerance_deg: [0.0, 20.0]
  sigma_accel: [1.0, 4.0]
