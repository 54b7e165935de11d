# averaging with a posture prior on mocap, orientation=complementary: the knobs the
# run without a prior chose on all users (tune_mocap_complementary_moving_mean_median_p90_folds.csv, criterion mean_median_p90),
# with the prior's weight fixed in advance (nothing chosen on a result with a prior).
# It needs prior=leave_one_user_out (each user's prior fitted on the other users).
# The held-out errors: results/tables/tune_mocap_complementary_moving_mean_median_p90_prior_w0.5.md
# Made by (docs/tuning.md):
#   python -m armtrak_bench.commands.tuning dataset=mocap orientation=complementary --prior-at results/tables/tune_mocap_complementary_moving_mean_median_p90_folds.csv --estimators averaging smoother_tail --prior-weight 0.5 --no-progress
# Use:
#   armtrak-bench estimator=tuned/mocap_complementary_moving_mean_median_p90_prior_w0.5/averaging dataset=mocap orientation=complementary prior=leave_one_user_out
_target_: armtrak_bench.estimators.averaging.Averaging
cloud_tolerance_deg: 10.0   # differs: chosen without a prior on all users of mocap/complementary
