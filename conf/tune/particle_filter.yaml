# Tuning grid of the sphere particle filter (docs/tuning.md): cloud width and the acceleration
# likelihood's sigma. It is the slowest estimator (about 2 min per UTD-MHAD pass here), so small.
estimator: particle_filter
grid:
  cloud_tolerance_deg: [0.0, 15.0, 25.0]
  sigma_accel: [1.0, 4.0]
