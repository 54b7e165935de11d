# smoother tuned on mocap with orientation=oracle: the setting of conf/tune/smoother.yaml
# (9 settings, from conf/estimator/smoother.yaml) with the lowest mean_median
# (mean of the median elbow and median wrist error) over all 9 users' pooled steps: elbow median 11.95 / p90 34.50 cm, wrist median 11.95 / p90 34.50 cm (in-sample).
# The cross-validated (held-out users) errors: results/tables/tune_mocap_oracle.md
# Made by (docs/tuning.md):
#   python -m armtrak_bench.commands.tuning dataset=mocap orientation=oracle --estimators averaging smoother viterbi particle_filter
# Use:
#   armtrak-bench estimator=tuned/mocap_oracle/smoother dataset=mocap orientation=oracle
_target_: armtrak_bench.estimators.smoother.Smoother
cloud_tolerance_deg: 15.0   # differs: tuned on mocap/oracle
