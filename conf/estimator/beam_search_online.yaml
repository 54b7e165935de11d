# Online beam search: K best pair states per step, fixed-lag traceback (L = 10 steps).
# The knobs and their defaults are the fields of armtrak_bench.estimators.beam_search.BeamSearch (docs/estimators.md);
# this file sets only what deliberately differs (# differs: why).
_target_: armtrak_bench.estimators.beam_search.BeamSearch
lag_steps: 10               # differs: online, emit step k - 10 at step k (2 s latency)
