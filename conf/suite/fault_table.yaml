# The estimators of the fault-injection table (python -m armtrak_bench.commands.fault_table,
# results/tables/faults.md): every estimator config except averaging_lookup, whose lookup table
# costs more to build than the whole table and which is 'averaging' otherwise.
# In the order of conf/estimator/ (the table's row order).
#   armtrak-bench suite=fault_table faults=all     the same estimators through the runner
defaults:
  - /estimator@estimators.averaging: averaging
  - /estimator@estimators.beam_search: beam_search
  - /estimator@estimators.beam_search_online: beam_search_online
  - /estimator@estimators.double_integration: double_integration
  - /estimator@estimators.fixed_lag_viterbi: fixed_lag_viterbi
  - /estimator@estimators.fixed_lag_viterbi_instant: fixed_lag_viterbi_instant
  - /estimator@estimators.particle_filter: particle_filter
  - /estimator@estimators.particle_filter_joint: particle_filter_joint
  - /estimator@estimators.smoother: smoother
  - /estimator@estimators.smoother_fixed_lag: smoother_fixed_lag
  - /estimator@estimators.viterbi: viterbi
  - /estimator@estimators.viterbi_reference: viterbi_reference
