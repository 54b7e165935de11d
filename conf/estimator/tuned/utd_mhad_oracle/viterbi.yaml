# viterbi tuned on utd_mhad with orientation=oracle: the setting of conf/tune/viterbi.yaml
# (3 settings, from conf/estimator/viterbi.yaml) with the lowest mean_median
# (mean of the median elbow and median wrist error) over all 4 users' pooled steps: elbow median 13.89 / p90 26.19 cm, wrist median 14.35 / p90 27.49 cm (in-sample).
# The cross-validated (held-out users) errors: results/tables/tune_utd_mhad_oracle.md
# Made by (docs/tuning.md):
#   python -m armtrak_bench.commands.tuning dataset=utd_mhad orientation=oracle --estimators averaging smoother viterbi particle_filter
# Use:
#   armtrak-bench estimator=tuned/utd_mhad_oracle/viterbi dataset=utd_mhad orientation=oracle
_target_: armtrak_bench.estimators.viterbi.Viterbi
