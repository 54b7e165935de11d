# The estimators worth comparing on real data (dataset=mocap, dataset=utd_mhad): the centroid
# baseline (averaging, in every table), the offline HMM, its fixed-lag and beam variants, the
# forward-backward smoother and the particle filter. double_integration is left out: it diverges
# by construction (hundreds of metres within a minute on sim_paper, results/paper/report.md).
#   armtrak-bench suite=real dataset=mocap orientation=oracle
#   armtrak-bench suite=real dataset=utd_mhad orientation=complementary
# See docs/real_data.md for the tables and their exact commands.
defaults:
  - /estimator@estimators.averaging: averaging
  - /estimator@estimators.viterbi: viterbi
  - /estimator@estimators.fixed_lag_viterbi: fixed_lag_viterbi
  - /estimator@estimators.beam_search: beam_search
  - /estimator@estimators.smoother: smoother
  - /estimator@estimators.particle_filter: particle_filter
