# averaging tuned on utd_mhad with orientation=complementary: the setting of conf/tune/averaging.yaml
# (8 settings, from conf/estimator/averaging.yaml) with the lowest mean_median_p90
# (mean of the elbow and wrist medians and 90th percentiles) over all 4 users' pooled steps: elbow median 12.72 / p90 21.65 cm, wrist median 14.67 / p90 27.37 cm (in-sample).
# The cross-validated (held-out users) errors: results/tables/tune_utd_mhad_complementary_mean_median_p90_mixture.md
# Made by (docs/tuning.md):
#   python -m armtrak_bench.commands.tuning dataset=utd_mhad orientation=complementary --estimators averaging smoother_wide smoother_mixture --grid averaging.cloud_softness_deg=0,5 --grid smoother_mixture.cloud_tolerance_deg=25.0 --grid smoother_mixture.cloud_softness_deg=5.0 --criterion mean_median_p90 --tag mixture --no-progress
# Use:
#   armtrak-bench estimator=tuned/utd_mhad_complementary_mean_median_p90_mixture/averaging dataset=utd_mhad orientation=complementary
_target_: armtrak_bench.estimators.averaging.Averaging
cloud_tolerance_deg: 20.0   # differs: tuned on utd_mhad/complementary
