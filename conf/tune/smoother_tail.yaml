# A second tuning grid of the smoother, for its tail on real data (docs/tuning.md, "The tail"):
# the acceleration term's weight up to where the smoother is a smoothed centroid (sigma_accel
# large), the posterior mean on or off the sphere, and soft or widened clouds at sigma_accel 4.
# Run it with --criterion mean_median_p90 to weigh the tail in the choice.
estimator: smoother
grid:
  sigma_accel: [0.7, 2.0, 4.0, 8.0, 16.0, 32.0]
  project_to_sphere: [true, false]
settings:
  - {sigma_accel: 4.0, project_to_sphere: false, cloud_softness_deg: 5.0}
  - {sigma_accel: 4.0, project_to_sphere: false, cloud_softness_deg: 10.0}
  - {sigma_accel: 4.0, project_to_sphere: false, cloud_tolerance_deg: 15.0}
