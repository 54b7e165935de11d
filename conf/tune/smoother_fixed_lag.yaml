# The fixed-lag smoother (online: emits step k - 5 at step k, 1 s latency) over the wide grid that
# won offline on UTD-MHAD (smoother_wide.yaml), so that an online estimator is also compared at
# its own best setting (docs/tuning.md, "The online smoother"). Its defaults are
# conf/estimator/smoother_fixed_lag.yaml's. Run it with --criterion mean_median_p90.
estimator: smoother_fixed_lag
grid:
  sigma_accel: [4.0, 8.0]
  cloud_tolerance_deg: [25.0, 35.0]
  project_to_sphere: [true, false]
settings:
  - {sigma_accel: 4.0, cloud_tolerance_deg: 25.0, cloud_softness_deg: 5.0, project_to_sphere: false}
