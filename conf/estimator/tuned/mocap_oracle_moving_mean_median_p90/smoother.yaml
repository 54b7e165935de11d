# smoother tuned on mocap with orientation=oracle: the setting of conf/tune/smoother.yaml
# (9 settings, from conf/estimator/smoother.yaml) with the lowest mean_median_p90
# (mean of the elbow and wrist medians and 90th percentiles) over the moving traces of the 9 users' pooled steps: elbow median 12.46 / p90 20.70 cm, wrist median 12.46 / p90 20.70 cm (in-sample).
# The cross-validated (held-out users) errors: results/tables/tune_mocap_oracle_moving_mean_median_p90.md
# Made by (docs/tuning.md):
#   python -m armtrak_bench.commands.tuning dataset=mocap orientation=oracle --estimators averaging smoother smoother_tail --grid averaging.cloud_softness_deg=0,5,10 --criterion mean_median_p90 --traces moving --no-progress
# Use:
#   armtrak-bench estimator=tuned/mocap_oracle_moving_mean_median_p90/smoother dataset=mocap orientation=oracle
_target_: armtrak_bench.estimators.smoother.Smoother
sigma_accel: 4.0   # differs: tuned on mocap/oracle
