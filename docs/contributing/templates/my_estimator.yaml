# My estimator (template, docs/contributing/estimator.md): the elbow in the relaxed hang, the wrist
# placed by the watch orientation. Every knob is a field of armtrak_bench.estimators.my_estimator.MyEstimator,
# with its docstring; this file sets only what deliberately differs from the class (# differs: why).
#   armtrak-bench estimator=my_estimator estimator.rate_hz=10
_target_: armtrak_bench.estimators.my_estimator.MyEstimator
