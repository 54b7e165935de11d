# @package _global_
# Grid-spacing sweep (accuracy against cost): full Viterbi (fast exact decoder) and real-time
# averaging at elbow-grid spacings of 3 to 10 cm. One job per (estimator, spacing, seed): 10 cells.
#   armtrak-bench -m experiment=grid
#   armtrak-bench -m experiment=grid hydra/launcher=joblib hydra.launcher.n_jobs=2
#   armtrak-bench -m experiment=grid 'estimator.grid_spacing_cm=6,8,10' seed=0,1,2   # any sweep
defaults:
  - override /estimator: viterbi
  - _self_

# The sweep below sets grid_spacing_cm in every job. The key is named here (at the class default)
# only so that the sweeper's plain estimator.grid_spacing_cm override finds it: estimator yamls
# carry only what differs from the class. (Viterbi's decoder is fast by default; a decoder key
# here would be refused by averaging, which has none.)
estimator:
  grid_spacing_cm: 4.0

hydra:
  sweeper:
    params:
      estimator: viterbi,averaging
      estimator.grid_spacing_cm: 3,4,6,8,10
