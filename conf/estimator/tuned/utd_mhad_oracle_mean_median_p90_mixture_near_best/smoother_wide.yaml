# smoother_wide tuned on utd_mhad with orientation=oracle: the setting of conf/tune/smoother_wide.yaml
# (10 settings, from conf/estimator/smoother.yaml) with the lowest mean_median_p90
# (mean of the elbow and wrist medians and 90th percentiles) over all 4 users' pooled steps: elbow median 8.47 / p90 17.27 cm, wrist median 8.72 / p90 19.08 cm (in-sample).
# The cross-validated (held-out users) errors: results/tables/tune_utd_mhad_oracle_mean_median_p90_mixture_near_best.md
# Made by (docs/tuning.md):
#   python -m armtrak_bench.commands.tuning dataset=utd_mhad orientation=oracle --estimators averaging smoother_wide smoother_mixture --grid averaging.cloud_softness_deg=0,5 --grid smoother_mixture.sigma_accel=2.0,3.0 --grid smoother_mixture.accel_outlier_weight=0.3,0.6 --grid smoother_mixture.accel_outlier_scale=2.0,4.0 --grid smoother_mixture.cloud_tolerance_deg=35.0 --grid smoother_mixture.project_to_sphere=true --criterion mean_median_p90 --tag mixture_near_best --no-progress
# Use:
#   armtrak-bench estimator=tuned/utd_mhad_oracle_mean_median_p90_mixture_near_best/smoother_wide dataset=utd_mhad orientation=oracle
_target_: armtrak_bench.estimators.smoother.Smoother
sigma_accel: 4.0   # differs: tuned on utd_mhad/oracle
cloud_tolerance_deg: 35.0   # differs: tuned on utd_mhad/oracle
