# beam_search tuned on utd_mhad with orientation=oracle: the setting of conf/tune/beam_search.yaml
# (4 settings, from conf/estimator/beam_search.yaml) with the lowest mean_median
# (mean of the median elbow and median wrist error) over all 4 users' pooled steps: elbow median 16.03 / p90 36.97 cm, wrist median 16.59 / p90 36.95 cm (in-sample).
# The cross-validated (held-out users) errors: results/tables/tune_utd_mhad_oracle_online.md
# Made by (docs/tuning.md):
#   python -m armtrak_bench.commands.tuning dataset=utd_mhad orientation=oracle --estimators averaging fixed_lag_viterbi beam_search --grid beam_search.cloud_tolerance_deg=0.0,25.0 --tag online --no-progress
# Use:
#   armtrak-bench estimator=tuned/utd_mhad_oracle_online/beam_search dataset=utd_mhad orientation=oracle
_target_: armtrak_bench.estimators.beam_search.BeamSearch
