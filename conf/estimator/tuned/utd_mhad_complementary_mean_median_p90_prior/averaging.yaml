# averaging with a posture prior on utd_mhad, orientation=complementary: the knobs the
# run without a prior chose on all users (tune_utd_mhad_complementary_mean_median_p90_folds.csv, criterion mean_median_p90),
# with the prior's weight fixed in advance (nothing chosen on a result with a prior).
# It needs prior=leave_one_user_out (each user's prior fitted on the other users).
# The held-out errors: results/tables/tune_utd_mhad_complementary_mean_median_p90_prior.md
# Made by (docs/tuning.md):
#   python -m armtrak_bench.commands.tuning dataset=utd_mhad orientation=complementary --prior-at results/tables/tune_utd_mhad_complementary_mean_median_p90_folds.csv --estimators averaging smoother_wide --prior-weight 1.0 --no-progress
# Use:
#   armtrak-bench estimator=tuned/utd_mhad_complementary_mean_median_p90_prior/averaging dataset=utd_mhad orientation=complementary prior=leave_one_user_out
_target_: armtrak_bench.estimators.averaging.Averaging
cloud_tolerance_deg: 20.0   # differs: chosen without a prior on all users of utd_mhad/complementary
