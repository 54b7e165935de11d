# Tuning grid of fixed-lag Viterbi (docs/tuning.md); sigma_accel left out as for viterbi.
estimator: fixed_lag_viterbi
grid:
  cloud_tolerance_deg: [0.0, 15.0, 25.0]
