# smoother_mixture tuned on utd_mhad with orientation=oracle: the setting of conf/tune/smoother_mixture.yaml
# (14 settings, from conf/estimator/smoother.yaml) with the lowest mean_median_p90
# (mean of the elbow and wrist medians and 90th percentiles) over all 4 users' pooled steps: elbow median 9.28 / p90 17.75 cm, wrist median 9.49 / p90 19.25 cm (in-sample).
# The cross-validated (held-out users) errors: results/tables/tune_utd_mhad_oracle_mean_median_p90_mixture.md
# Made by (docs/tuning.md):
#   python -m armtrak_bench.commands.tuning dataset=utd_mhad orientation=oracle --estimators averaging smoother_wide smoother_mixture --grid averaging.cloud_softness_deg=0,5 --grid smoother_mixture.cloud_tolerance_deg=35.0 --grid smoother_mixture.project_to_sphere=true --criterion mean_median_p90 --tag mixture --no-progress
# Use:
#   armtrak-bench estimator=tuned/utd_mhad_oracle_mean_median_p90_mixture/smoother_mixture dataset=utd_mhad orientation=oracle
_target_: armtrak_bench.estimators.smoother.Smoother
sigma_accel: 1.5   # differs: tuned on utd_mhad/oracle
accel_outlier_weight: 0.3   # differs: tuned on utd_mhad/oracle
cloud_tolerance_deg: 35.0   # differs: tuned on utd_mhad/oracle
