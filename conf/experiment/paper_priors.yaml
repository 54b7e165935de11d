# @package _global_
# The paper's gesture session with posture priors fitted on the OTHER users (leave one user out):
# real-time averaging weighted by the prior density. Run with experiment paper (see paper.yaml):
#   armtrak-bench -m experiment=paper,paper_priors
# The HMM family cannot take a runner-fitted prior from the command line yet: its prior_weight
# must be > 0 for the prior to count, and HmmKnobs refuses prior_weight > 0 while the configured
# prior is null (the runner sets the prior only later). See docs/experiments.md.
defaults:
  - override /dataset: sim_paper
  - override /estimator: averaging
  - _self_

paper_grid_cm: 4.0

prior: leave_one_user_out
estimator:
  grid_spacing_cm: "${paper_grid_cm}"
