# The fixed-lag smoother (online, 1 s latency) over smoother_tail.yaml's grid, the one that won
# offline on motion capture (docs/tuning.md, "The online smoother"): the acceleration term's
# weight, the posterior mean on or off the sphere, soft or widened clouds at sigma_accel 4.
# Run it with --criterion mean_median_p90.
estimator: smoother_fixed_lag
grid:
  sigma_accel: [0.7, 2.0, 4.0, 8.0, 16.0, 32.0]
  project_to_sphere: [true, false]
settings:
  - {sigma_accel: 4.0, project_to_sphere: false, cloud_softness_deg: 5.0}
  - {sigma_accel: 4.0, project_to_sphere: false, cloud_softness_deg: 10.0}
  - {sigma_accel: 4.0, project_to_sphere: false, cloud_tolerance_deg: 15.0}
