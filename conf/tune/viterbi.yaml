# Tuning grid of full Viterbi (docs/tuning.md). sigma_accel is left out on purpose: without a
# posture prior it scales every path's score alike and cannot change the MAP path (issue 14).
estimator: viterbi
grid:
  cloud_tolerance_deg: [0.0, 15.0, 25.0]
  v_max: [2.0, 3.0]
