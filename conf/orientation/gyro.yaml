# Plain gyro integration from a TRIAD start (drifts with the gyro bias), then the facing step.
# Every knob is a field of armtrak_bench.orientation.sources.GyroOrientation, with its docstring;
# orientation.fdm.KNOB sets those of the facing detector (armtrak_bench.orientation.facing.FacingDetector).
# This file sets only what deliberately differs from the class (# differs: why).
_target_: armtrak_bench.orientation.sources.GyroOrientation
