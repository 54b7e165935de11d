# armtrak-bench main config. Command-line syntax: docs/running.md.
#   armtrak-bench                                  the default suite on sim_quick
#   armtrak-bench estimator=viterbi estimator.grid_spacing_cm=6 dataset=sim_quick
defaults:
  - dataset: sim_quick
  - orientation: oracle
  - faults: none        # a fault chain of conf/faults/ applied to the dataset (issue 7)
  - suite: default      # the estimators run when no single estimator is chosen
  - estimator: null     # estimator=NAME runs that one estimator instead of the suite
  - _self_
  - experiment: null    # a named experiment of conf/experiment/ (# @package _global_); after _self_ so it wins

seed: 0                 # base seed: trace rng = default_rng([seed, sha256(trace_id)[:8]])
prior: none             # none | leave_one_user_out (posture priors fitted on the other users)
results_dir: ${armtrak_root:}/results/runs/cells   # store of finished cells: re-runs skip them
rerun: false            # true: recompute cells even if they are in results_dir
progress: true          # tqdm progress bars on stderr
memory: rss             # peak memory: rss (sampled, ~free) | tracemalloc (exact Python heap, 2nd call) | none

hydra:
  run:
    dir: ${armtrak_root:}/results/runs/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: ${armtrak_root:}/results/runs/multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
