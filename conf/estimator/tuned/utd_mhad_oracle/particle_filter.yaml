# particle_filter tuned on utd_mhad with orientation=oracle: the setting of conf/tune/particle_filter.yaml
# (4 settings, from conf/estimator/particle_filter.yaml) with the lowest mean_median
# (mean of the median elbow and median wrist error) over all 4 users' pooled steps: elbow median 18.99 / p90 40.47 cm, wrist median 19.58 / p90 40.77 cm (in-sample).
# The cross-validated (held-out users) errors: results/tables/tune_utd_mhad_oracle.md
# Made by (docs/tuning.md):
#   python -m armtrak_bench.commands.tuning dataset=utd_mhad orientation=oracle --estimators averaging smoother viterbi particle_filter
# Use:
#   armtrak-bench estimator=tuned/utd_mhad_oracle/particle_filter dataset=utd_mhad orientation=oracle
_target_: armtrak_bench.estimators.particle_filter.ParticleFilter
cloud_tolerance_deg: 20.0   # differs: tuned on utd_mhad/oracle
