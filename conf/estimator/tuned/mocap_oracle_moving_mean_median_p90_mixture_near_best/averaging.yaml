# averaging tuned on mocap with orientation=oracle: the setting of conf/tune/averaging.yaml
# (12 settings, from conf/estimator/averaging.yaml) with the lowest mean_median_p90
# (mean of the elbow and wrist medians and 90th percentiles) over the moving traces of the 9 users' pooled steps: elbow median 13.36 / p90 19.68 cm, wrist median 13.36 / p90 19.68 cm (in-sample).
# The cross-validated (held-out users) errors: results/tables/tune_mocap_oracle_moving_mean_median_p90_mixture_near_best.md
# Made by (docs/tuning.md):
#   python -m armtrak_bench.commands.tuning dataset=mocap orientation=oracle --estimators averaging smoother_tail smoother_mixture --grid averaging.cloud_softness_deg=0,5,10 --grid smoother_mixture.sigma_accel=2.0,3.0 --grid smoother_mixture.accel_outlier_weight=0.3,0.6 --grid smoother_mixture.accel_outlier_scale=2.0,4.0 --criterion mean_median_p90 --tag mixture_near_best --traces moving --no-progress
# Use:
#   armtrak-bench estimator=tuned/mocap_oracle_moving_mean_median_p90_mixture_near_best/averaging dataset=mocap orientation=oracle
_target_: armtrak_bench.estimators.averaging.Averaging
