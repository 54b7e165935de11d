# @package _global_
# Grid-spacing sweep (accuracy against cost): full Viterbi (fast exact decoder) and real-time
# averaging at elbow-grid spacings of 3 to 10 cm. One job per (estimator, spacing, seed): 10 cells.
#   armtrak-bench -m experiment=grid
#   armtrak-bench -m experiment=grid hydra/launcher=joblib hydra.launcher.n_jobs=2
#   armtrak-bench -m experiment=grid 'estimator.grid_spacing_cm=6,8,10' seed=0,1,2   # any sweep
defaults:
  - override /estimator: viterbi
  - _self_

estimator:
  decoder: fast

hydra:
  sweeper:
    params:
      estimator: viterbi,averaging
      estimator.grid_spacing_cm: 3,4,6,8,10
