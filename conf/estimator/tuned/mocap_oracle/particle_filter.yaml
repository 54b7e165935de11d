# particle_filter tuned on mocap with orientation=oracle: the setting of conf/tune/particle_filter.yaml
# (4 settings, from conf/estimator/particle_filter.yaml) with the lowest mean_median
# (mean of the median elbow and median wrist error) over all 9 users' pooled steps: elbow median 13.30 / p90 28.26 cm, wrist median 13.30 / p90 28.25 cm (in-sample).
# The cross-validated (held-out users) errors: results/tables/tune_mocap_oracle.md
# Made by (docs/tuning.md):
#   python -m armtrak_bench.commands.tuning dataset=mocap orientation=oracle --estimators averaging smoother viterbi particle_filter
# Use:
#   armtrak-bench estimator=tuned/mocap_oracle/particle_filter dataset=mocap orientation=oracle
_target_: armtrak_bench.estimators.particle_filter.ParticleFilter
