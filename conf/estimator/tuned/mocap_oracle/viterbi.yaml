# viterbi tuned on mocap with orientation=oracle: the setting of conf/tune/viterbi.yaml
# (3 settings, from conf/estimator/viterbi.yaml) with the lowest mean_median
# (mean of the median elbow and median wrist error) over all 9 users' pooled steps: elbow median 14.37 / p90 30.52 cm, wrist median 14.37 / p90 30.52 cm (in-sample).
# The cross-validated (held-out users) errors: results/tables/tune_mocap_oracle.md
# Made by (docs/tuning.md):
#   python -m armtrak_bench.commands.tuning dataset=mocap orientation=oracle --estimators averaging smoother viterbi particle_filter
# Use:
#   armtrak-bench estimator=tuned/mocap_oracle/viterbi dataset=mocap orientation=oracle
_target_: armtrak_bench.estimators.viterbi.Viterbi
