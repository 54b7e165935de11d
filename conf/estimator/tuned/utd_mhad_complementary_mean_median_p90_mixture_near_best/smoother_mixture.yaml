# smoother_mixture tuned on utd_mhad with orientation=complementary: the setting of conf/tune/smoother_mixture.yaml
# (10 settings, from conf/estimator/smoother.yaml) with the lowest mean_median_p90
# (mean of the elbow and wrist medians and 90th percentiles) over all 4 users' pooled steps: elbow median 9.82 / p90 17.67 cm, wrist median 12.53 / p90 24.57 cm (in-sample).
# The cross-validated (held-out users) errors: results/tables/tune_utd_mhad_complementary_mean_median_p90_mixture_near_best.md
# Made by (docs/tuning.md):
#   python -m armtrak_bench.commands.tuning dataset=utd_mhad orientation=complementary --estimators averaging smoother_wide smoother_mixture --grid averaging.cloud_softness_deg=0,5 --grid smoother_mixture.sigma_accel=2.0,3.0 --grid smoother_mixture.accel_outlier_weight=0.3,0.6 --grid smoother_mixture.accel_outlier_scale=2.0,4.0 --grid smoother_mixture.cloud_tolerance_deg=25.0 --grid smoother_mixture.cloud_softness_deg=5.0 --criterion mean_median_p90 --tag mixture_near_best --no-progress
# Use:
#   armtrak-bench estimator=tuned/utd_mhad_complementary_mean_median_p90_mixture_near_best/smoother_mixture dataset=utd_mhad orientation=complementary
_target_: armtrak_bench.estimators.smoother.Smoother
sigma_accel: 2.0   # differs: tuned on utd_mhad/complementary
accel_outlier_weight: 0.6   # differs: tuned on utd_mhad/complementary
project_to_sphere: false   # differs: tuned on utd_mhad/complementary
cloud_tolerance_deg: 25.0   # differs: tuned on utd_mhad/complementary
cloud_softness_deg: 5.0   # differs: tuned on utd_mhad/complementary
