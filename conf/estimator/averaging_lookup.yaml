# Real-time averaging (paper section 4.2) on the lookup table of Algorithm 1, as on the watch.
# Same as averaging.yaml otherwise.
# The knobs and their defaults are the fields of armtrak_bench.estimators.averaging.Averaging (docs/estimators.md);
# this file sets only what deliberately differs (# differs: why).
_target_: armtrak_bench.estimators.averaging.Averaging
cloud_method: lookup        # differs: the lookup table of Algorithm 1 instead of the exact cloud
