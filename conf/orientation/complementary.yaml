# Gyro integration pulled toward accelerometer tilt and magnetometer heading at every sample.
# Every knob is a field of armtrak_bench.orientation.sources.ComplementaryOrientation, with its docstring;
# orientation.fdm.KNOB sets those of the facing detector (armtrak_bench.orientation.facing.FacingDetector).
# This file sets only what deliberately differs from the class (# differs: why).
_target_: armtrak_bench.orientation.sources.ComplementaryOrientation
