# Real-time averaging (paper section 4.2, eq. 22-23): mean of each step's exact point cloud,
# wrist by the static forearm shift. Online, zero latency.
# The knobs and their defaults are the fields of armtrak_bench.estimators.averaging.Averaging (docs/estimators.md);
# this file sets only what deliberately differs (# differs: why).
_target_: armtrak_bench.estimators.averaging.Averaging
