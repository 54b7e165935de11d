# averaging tuned on utd_mhad with orientation=oracle: the setting of conf/tune/averaging.yaml
# (4 settings, from conf/estimator/averaging.yaml) with the lowest mean_median
# (mean of the median elbow and median wrist error) over all 4 users' pooled steps: elbow median 12.68 / p90 21.25 cm, wrist median 12.92 / p90 22.56 cm (in-sample).
# The cross-validated (held-out users) errors: results/tables/tune_utd_mhad_oracle_online.md
# Made by (docs/tuning.md):
#   python -m armtrak_bench.commands.tuning dataset=utd_mhad orientation=oracle --estimators averaging fixed_lag_viterbi beam_search --grid beam_search.cloud_tolerance_deg=0.0,25.0 --tag online --no-progress
# Use:
#   armtrak-bench estimator=tuned/utd_mhad_oracle_online/averaging dataset=utd_mhad orientation=oracle
_target_: armtrak_bench.estimators.averaging.Averaging
cloud_tolerance_deg: 20.0   # differs: tuned on utd_mhad/oracle
