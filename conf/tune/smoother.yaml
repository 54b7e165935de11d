# Tuning grid of the forward-backward smoother (docs/tuning.md): the acceleration term's weight
# and the cloud width, then the posterior mean left off the sphere at the widest cloud (issue 14
# found that combination best on UTD-MHAD). A pass at a 25-degree cloud costs about 2x one at 0.
estimator: smoother
grid:
  sigma_accel: [0.7, 4.0]
  cloud_tolerance_deg: [0.0, 15.0, 25.0]
settings:
  - {sigma_accel: 4.0, cloud_tolerance_deg: 25.0, project_to_sphere: false}
  # Beyond the product's edge (sigma_accel 4 and the 25-degree cloud won on UTD-MHAD):
  - {sigma_accel: 8.0, cloud_tolerance_deg: 25.0}
  - {sigma_accel: 4.0, cloud_tolerance_deg: 35.0}
