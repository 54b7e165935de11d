# smoother_tail tuned on mocap with orientation=complementary: the setting of conf/tune/smoother_tail.yaml
# (15 settings, from conf/estimator/smoother.yaml) with the lowest mean_median_p90
# (mean of the elbow and wrist medians and 90th percentiles) over all 9 users' pooled steps: elbow median 12.83 / p90 22.17 cm, wrist median 15.39 / p90 31.33 cm (in-sample).
# The cross-validated (held-out users) errors: results/tables/tune_mocap_complementary_mean_median_p90_mixture.md
# Made by (docs/tuning.md):
#   python -m armtrak_bench.commands.tuning dataset=mocap orientation=complementary --estimators averaging smoother_tail smoother_mixture --grid averaging.cloud_softness_deg=0,5,10 --criterion mean_median_p90 --tag mixture --no-progress
# Use:
#   armtrak-bench estimator=tuned/mocap_complementary_mean_median_p90_mixture/smoother_tail dataset=mocap orientation=complementary
_target_: armtrak_bench.estimators.smoother.Smoother
sigma_accel: 4.0   # differs: tuned on mocap/complementary
project_to_sphere: false   # differs: tuned on mocap/complementary
cloud_softness_deg: 10.0   # differs: tuned on mocap/complementary
