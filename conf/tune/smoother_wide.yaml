# A third tuning grid of the smoother, for the tail with an estimated orientation (docs/tuning.md):
# the wide clouds that won on UTD-MHAD (25 and 35 degrees) at the larger acceleration sigmas, the
# posterior mean on or off the sphere (off lowers the p90 on UTD-MHAD), and one soft cloud.
# Run it with --criterion mean_median_p90 to weigh the tail in the choice.
estimator: smoother
grid:
  sigma_accel: [4.0, 8.0]
  cloud_tolerance_deg: [25.0, 35.0]
  project_to_sphere: [true, false]
settings:
  - {sigma_accel: 4.0, cloud_tolerance_deg: 25.0, cloud_softness_deg: 5.0, project_to_sphere: false}
