# Two local worker processes (joblib/loky), the setting of the measured speed-up (docs/experiments.md):
#   armtrak-bench -m +experiment=grid hydra/launcher=local2
# Same as hydra/launcher=joblib hydra.launcher.n_jobs=2.
defaults:
  - joblib

n_jobs: 2
