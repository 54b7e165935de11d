# A tuning grid of the smoother's heavy-tailed acceleration residual (docs/tuning.md, "A
# heavy-tailed acceleration residual"): the narrow component's sigma_accel (what the still clips
# want) x the wide component's weight w and scale k, off the sphere (the tail runs' best), and
# the tail runs' best Gaussian (w = 0, sigma_accel 4, off the sphere) for the folds to choose
# against. Run it with --criterion mean_median_p90.
estimator: smoother
grid:
  sigma_accel: [0.7, 1.0, 1.5]
  accel_outlier_weight: [0.1, 0.3]
  accel_outlier_scale: [4.0, 8.0]
  project_to_sphere: [false]
settings:
  - {sigma_accel: 4.0, project_to_sphere: false}
