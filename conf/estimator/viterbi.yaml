# Full pair-state Viterbi (paper section 4.1), exact MAP path over the whole trace (offline).
# The knobs and their defaults are the fields of armtrak_bench.estimators.viterbi.Viterbi (docs/estimators.md);
# this file sets only what deliberately differs (# differs: why).
_target_: armtrak_bench.estimators.viterbi.Viterbi
