# Fixed-lag forward-backward smoother (L = 5 steps): posterior-mean elbow with 1 s latency.
# The knobs and their defaults are the fields of armtrak_bench.estimators.smoother.Smoother (docs/estimators.md);
# this file sets only what deliberately differs (# differs: why).
_target_: armtrak_bench.estimators.smoother.Smoother
lag_steps: 5                # differs: fixed-lag, emit step k - 5 at step k (1 s latency)
