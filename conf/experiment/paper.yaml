# @package _global_
# What the paper's figures and tables need, on sim_paper (8 users, 3-min free-form and
# below-shoulder sessions, 9 gestures x 10 repetitions):
#   Fig. 2   double integration diverges         double_integration
#   Fig. 10  error CDFs, offline HMM vs averaging viterbi, averaging, averaging_lookup
#   Fig. 11/12 per user / per gesture            (the same cells)
#   Fig. 13  error over time, instant traceback  fixed_lag_L0 vs viterbi
#   Fig. 14, Table 2  accuracy / latency / compute   viterbi, fixed_lag_L*, beam_online, averaging
#   Fig. 15  wrist trajectories                   (recomputed for one trace by the report)
# The gesture numbers with priors from the other users are experiment paper_priors. Run both and
# write the report:
#   armtrak-bench -m experiment=paper,paper_priors
#   armtrak-bench-report paper results/runs/cells
# A reduced version (docs/experiments.md) for a 2-core machine:
#   armtrak-bench -m experiment=paper,paper_priors dataset.n_users=3 dataset.free_form_s=60 \
#       dataset.below_shoulder_s=60 dataset.gesture_repetitions=2
defaults:
  - /estimator@suite.estimators.double_integration: double_integration
  - /estimator@suite.estimators.averaging: averaging
  - /estimator@suite.estimators.averaging_lookup: averaging_lookup
  - /estimator@suite.estimators.viterbi: viterbi
  - /estimator@suite.estimators.fixed_lag_L0: fixed_lag_viterbi
  - /estimator@suite.estimators.fixed_lag_L5: fixed_lag_viterbi
  - /estimator@suite.estimators.fixed_lag_L10: fixed_lag_viterbi
  - /estimator@suite.estimators.beam_online_K200_L10: beam_search_online
  - override /dataset: sim_paper
  - override /suite: null
  - _self_

paper_grid_cm: 4.0      # elbow grid spacing of the cloud estimators, cm (the paper's accuracy)

suite:
  estimators:
    averaging: {grid_spacing_cm: "${paper_grid_cm}"}
    averaging_lookup: {grid_spacing_cm: "${paper_grid_cm}"}
    viterbi: {grid_spacing_cm: "${paper_grid_cm}", decoder: fast}
    fixed_lag_L0: {grid_spacing_cm: "${paper_grid_cm}", lag_steps: 0}
    fixed_lag_L5: {grid_spacing_cm: "${paper_grid_cm}", lag_steps: 5}
    fixed_lag_L10: {grid_spacing_cm: "${paper_grid_cm}", lag_steps: 10}
    beam_online_K200_L10: {grid_spacing_cm: "${paper_grid_cm}"}
