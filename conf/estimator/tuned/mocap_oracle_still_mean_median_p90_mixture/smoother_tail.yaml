# smoother_tail tuned on mocap with orientation=oracle: the setting of conf/tune/smoother_tail.yaml
# (15 settings, from conf/estimator/smoother.yaml) with the lowest mean_median_p90
# (mean of the elbow and wrist medians and 90th percentiles) over the still traces of the 2 users' pooled steps: elbow median 6.61 / p90 13.20 cm, wrist median 6.61 / p90 13.20 cm (in-sample).
# The cross-validated (held-out users) errors: results/tables/tune_mocap_oracle_still_mean_median_p90_mixture.md
# Made by (docs/tuning.md):
#   python -m armtrak_bench.commands.tuning dataset=mocap orientation=oracle --estimators averaging smoother_tail smoother_mixture --grid averaging.cloud_softness_deg=0,5,10 --criterion mean_median_p90 --tag mixture --traces still --no-progress
# Use:
#   armtrak-bench estimator=tuned/mocap_oracle_still_mean_median_p90_mixture/smoother_tail dataset=mocap orientation=oracle
_target_: armtrak_bench.estimators.smoother.Smoother
