# smoother_tail tuned on mocap with orientation=oracle: the setting of conf/tune/smoother_tail.yaml
# (15 settings, from conf/estimator/smoother.yaml) with the lowest mean_median
# (mean of the median elbow and median wrist error) over all 9 users' pooled steps: elbow median 11.77 / p90 19.55 cm, wrist median 11.77 / p90 19.55 cm (in-sample).
# The cross-validated (held-out users) errors: results/tables/tune_mocap_oracle_tail.md
# Made by (docs/tuning.md):
#   python -m armtrak_bench.commands.tuning dataset=mocap orientation=oracle --estimators averaging smoother_tail --grid averaging.cloud_softness_deg=0,5,10 --traces all --tag tail --no-progress
# Use:
#   armtrak-bench estimator=tuned/mocap_oracle_tail/smoother_tail dataset=mocap orientation=oracle
_target_: armtrak_bench.estimators.smoother.Smoother
sigma_accel: 4.0   # differs: tuned on mocap/oracle
project_to_sphere: false   # differs: tuned on mocap/oracle
cloud_softness_deg: 5.0   # differs: tuned on mocap/oracle
