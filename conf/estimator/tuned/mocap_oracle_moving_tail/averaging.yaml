# averaging tuned on mocap with orientation=oracle: the setting of conf/tune/averaging.yaml
# (13 settings, from conf/estimator/averaging.yaml) with the lowest mean_median
# (mean of the median elbow and median wrist error) over the moving traces of the 9 users' pooled steps: elbow median 13.36 / p90 19.68 cm, wrist median 13.36 / p90 19.68 cm (in-sample).
# The cross-validated (held-out users) errors: results/tables/tune_mocap_oracle_moving_tail.md
# Made by (docs/tuning.md):
#   python -m armtrak_bench.commands.tuning dataset=mocap orientation=oracle --estimators averaging smoother_tail --grid averaging.cloud_softness_deg=0,5,10 --traces moving --tag tail --no-progress
# Use:
#   armtrak-bench estimator=tuned/mocap_oracle_moving_tail/averaging dataset=mocap orientation=oracle
_target_: armtrak_bench.estimators.averaging.Averaging
