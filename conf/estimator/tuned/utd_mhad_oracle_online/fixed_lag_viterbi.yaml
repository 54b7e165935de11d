# fixed_lag_viterbi tuned on utd_mhad with orientation=oracle: the setting of conf/tune/fixed_lag_viterbi.yaml
# (3 settings, from conf/estimator/fixed_lag_viterbi.yaml) with the lowest mean_median
# (mean of the median elbow and median wrist error) over all 4 users' pooled steps: elbow median 13.89 / p90 26.23 cm, wrist median 14.33 / p90 27.50 cm (in-sample).
# The cross-validated (held-out users) errors: results/tables/tune_utd_mhad_oracle_online.md
# Made by (docs/tuning.md):
#   python -m armtrak_bench.commands.tuning dataset=utd_mhad orientation=oracle --estimators averaging fixed_lag_viterbi beam_search --grid beam_search.cloud_tolerance_deg=0.0,25.0 --tag online --no-progress
# Use:
#   armtrak-bench estimator=tuned/utd_mhad_oracle_online/fixed_lag_viterbi dataset=utd_mhad orientation=oracle
_target_: armtrak_bench.estimators.fixed_lag_viterbi.FixedLagViterbi
