# Tuning grid of full Viterbi (docs/tuning.md). sigma_accel is left out on purpose: without a
# posture prior it scales every path's score alike and cannot change the MAP path (issue 14).
# A wider v_max (e.g. v_max: [2.0, 3.0]) triples the transitions; add it where time allows.
estimator: viterbi
grid:
  cloud_tolerance_deg: [0.0, 15.0, 25.0]
