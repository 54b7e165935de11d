# Fixed-lag pair-state Viterbi (online): at step k emit step k - L; latency L * dt_s.
# L = 0 is the paper's Fig. 13 instantaneous traceback; L >= trace steps is full Viterbi.
# The knobs and their defaults are the fields of armtrak_bench.estimators.fixed_lag_viterbi.FixedLagViterbi (docs/estimators.md);
# this file sets only what deliberately differs (# differs: why).
_target_: armtrak_bench.estimators.fixed_lag_viterbi.FixedLagViterbi
