# A3-style fusion: gyro first; accelerometer/magnetometer corrections only when trustworthy.
# Every knob is a field of armtrak_bench.orientation.sources.A3Orientation, with its docstring;
# orientation.fdm.KNOB sets those of the facing detector (armtrak_bench.orientation.facing.FacingDetector).
# This file sets only what deliberately differs from the class (# differs: why).
_target_: armtrak_bench.orientation.sources.A3Orientation
