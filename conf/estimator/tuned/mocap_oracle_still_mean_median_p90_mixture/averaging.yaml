# averaging tuned on mocap with orientation=oracle: the setting of conf/tune/averaging.yaml
# (12 settings, from conf/estimator/averaging.yaml) with the lowest mean_median_p90
# (mean of the elbow and wrist medians and 90th percentiles) over the still traces of the 2 users' pooled steps: elbow median 12.90 / p90 20.05 cm, wrist median 12.90 / p90 20.05 cm (in-sample).
# The cross-validated (held-out users) errors: results/tables/tune_mocap_oracle_still_mean_median_p90_mixture.md
# Made by (docs/tuning.md):
#   python -m armtrak_bench.commands.tuning dataset=mocap orientation=oracle --estimators averaging smoother_tail smoother_mixture --grid averaging.cloud_softness_deg=0,5,10 --criterion mean_median_p90 --tag mixture --traces still --no-progress
# Use:
#   armtrak-bench estimator=tuned/mocap_oracle_still_mean_median_p90_mixture/averaging dataset=mocap orientation=oracle
_target_: armtrak_bench.estimators.averaging.Averaging
