# @package _global_
# The paper's gesture numbers with posture priors fitted on the OTHER users (leave one user out),
# for the two estimators the report compares: real-time averaging weighted by the prior density,
# and the offline HMM (full Viterbi) with the prior's log density in its path score (the paper's
# "HMM with priors", 4.5 / 5.7 cm). Run with experiment paper (see paper.yaml):
#   armtrak-bench -m experiment=paper,paper_priors
#   armtrak-bench-report paper results/runs/cells --notes results/paper/notes.md
# It runs on the whole sim_paper (not only the gesture session): the priors are fitted on every
# trace of the other users, as for the averaging+prior cell of the first report, and the report
# reads the gesture session's aggregate.
# viterbi.prior_weight was chosen by a short check on users u01-u02 of a reduced sim_paper
# gesture set (docs/experiments.md, "HMM with priors"), not on the reported numbers.
defaults:
  - /estimator@suite.estimators.averaging: averaging
  - /estimator@suite.estimators.viterbi: viterbi
  - override /dataset: sim_paper
  - override /suite: null
  - _self_

paper_grid_cm: 4.0

prior: leave_one_user_out
paper_prior_weight: 0.1    # the HMM's weight on the prior's log density (chosen on u01-u02, see above)

suite:
  estimators:
    averaging: {grid_spacing_cm: "${paper_grid_cm}"}
    viterbi: {grid_spacing_cm: "${paper_grid_cm}", decoder: fast, prior_weight: "${paper_prior_weight}"}
