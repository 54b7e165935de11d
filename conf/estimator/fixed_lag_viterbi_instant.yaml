# Fixed-lag Viterbi with L = 0: the paper's "instantaneous" traceback (Fig. 13), zero latency.
# The knobs and their defaults are the fields of armtrak_bench.estimators.fixed_lag_viterbi.FixedLagViterbi (docs/estimators.md);
# this file sets only what deliberately differs (# differs: why).
_target_: armtrak_bench.estimators.fixed_lag_viterbi.FixedLagViterbi
lag_steps: 0                # differs: the instantaneous traceback (Fig. 13)
