# Paper section 2.3 baseline: gyro-integrated orientation, gravity removed, acceleration
# integrated twice at the IMU rate from rest. Diverges by design (docs/estimators.md).
# The knobs and their defaults are the fields of armtrak_bench.estimators.double_integration.DoubleIntegration (docs/estimators.md);
# this file sets only what deliberately differs (# differs: why).
_target_: armtrak_bench.estimators.double_integration.DoubleIntegration
