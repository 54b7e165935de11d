# smoother tuned on utd_mhad with orientation=oracle: the setting of conf/tune/smoother.yaml
# (9 settings, from conf/estimator/smoother.yaml) with the lowest mean_median
# (mean of the median elbow and median wrist error) over all 4 users' pooled steps: elbow median 8.47 / p90 17.27 cm, wrist median 8.72 / p90 19.08 cm (in-sample).
# The cross-validated (held-out users) errors: results/tables/tune_utd_mhad_oracle.md
# Made by (docs/tuning.md):
#   python -m armtrak_bench.commands.tuning dataset=utd_mhad orientation=oracle --estimators averaging smoother viterbi particle_filter
# Use:
#   armtrak-bench estimator=tuned/utd_mhad_oracle/smoother dataset=utd_mhad orientation=oracle
_target_: armtrak_bench.estimators.smoother.Smoother
sigma_accel: 4.0   # differs: tuned on utd_mhad/oracle
cloud_tolerance_deg: 35.0   # differs: tuned on utd_mhad/oracle
