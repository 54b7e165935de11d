# Forward-backward smoothing over the pair-state lattice (beyond the paper): posterior-mean elbow.
# The knobs and their defaults are the fields of armtrak_bench.estimators.smoother.Smoother (docs/estimators.md);
# this file sets only what deliberately differs (# differs: why).
_target_: armtrak_bench.estimators.smoother.Smoother
