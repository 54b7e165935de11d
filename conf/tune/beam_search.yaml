# Tuning grid of beam search (docs/tuning.md).
estimator: beam_search
grid:
  cloud_tolerance_deg: [0.0, 15.0, 25.0]
  sigma_accel: [0.7, 4.0]
