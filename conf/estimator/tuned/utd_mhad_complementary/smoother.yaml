# smoother tuned on utd_mhad with orientation=complementary: the setting of conf/tune/smoother.yaml
# (6 settings, from conf/estimator/smoother.yaml) with the lowest mean_median
# (mean of the median elbow and median wrist error) over all 4 users' pooled steps: elbow median 8.44 / p90 19.24 cm, wrist median 11.79 / p90 26.01 cm (in-sample).
# The cross-validated (held-out users) errors: results/tables/tune_utd_mhad_complementary.md
# Made by (docs/tuning.md):
#   python -m armtrak_bench.commands.tuning dataset=utd_mhad orientation=complementary --estimators averaging smoother --grid smoother.sigma_accel=4.0 --grid smoother.cloud_tolerance_deg=15.0,25.0
# Use:
#   armtrak-bench estimator=tuned/utd_mhad_complementary/smoother dataset=utd_mhad orientation=complementary
_target_: armtrak_bench.estimators.smoother.Smoother
sigma_accel: 4.0   # differs: tuned on utd_mhad/complementary
cloud_tolerance_deg: 35.0   # differs: tuned on utd_mhad/complementary
