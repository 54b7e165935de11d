# averaging tuned on mocap with orientation=complementary: the setting of conf/tune/averaging.yaml
# (12 settings, from conf/estimator/averaging.yaml) with the lowest mean_median_p90
# (mean of the elbow and wrist medians and 90th percentiles) over all 9 users' pooled steps: elbow median 14.04 / p90 22.30 cm, wrist median 16.15 / p90 30.99 cm (in-sample).
# The cross-validated (held-out users) errors: results/tables/tune_mocap_complementary_mean_median_p90_mixture.md
# Made by (docs/tuning.md):
#   python -m armtrak_bench.commands.tuning dataset=mocap orientation=complementary --estimators averaging smoother_tail smoother_mixture --grid averaging.cloud_softness_deg=0,5,10 --criterion mean_median_p90 --tag mixture --no-progress
# Use:
#   armtrak-bench estimator=tuned/mocap_complementary_mean_median_p90_mixture/averaging dataset=mocap orientation=complementary
_target_: armtrak_bench.estimators.averaging.Averaging
cloud_softness_deg: 5   # differs: tuned on mocap/complementary
