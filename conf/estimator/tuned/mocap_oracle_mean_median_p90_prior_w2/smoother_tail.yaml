# smoother_tail with a posture prior on mocap, orientation=oracle: the knobs the
# run without a prior chose on all users (tune_mocap_oracle_mean_median_p90_folds.csv, criterion mean_median_p90),
# with the prior's weight fixed in advance (nothing chosen on a result with a prior).
# It needs prior=leave_one_user_out (each user's prior fitted on the other users).
# The held-out errors: results/tables/tune_mocap_oracle_mean_median_p90_prior_w2.md
# Made by (docs/tuning.md):
#   python -m armtrak_bench.commands.tuning dataset=mocap orientation=oracle --prior-at results/tables/tune_mocap_oracle_mean_median_p90_folds.csv --estimators averaging smoother_tail smoother --prior-weight 2.0 --no-progress
# Use:
#   armtrak-bench estimator=tuned/mocap_oracle_mean_median_p90_prior_w2/smoother_tail dataset=mocap orientation=oracle prior=leave_one_user_out
_target_: armtrak_bench.estimators.smoother.Smoother
sigma_accel: 4.0   # differs: chosen without a prior on all users of mocap/oracle
project_to_sphere: false   # differs: chosen without a prior on all users of mocap/oracle
prior_weight: 2.0   # differs: the prior's weight, fixed in advance
