# ahrs.filters.EKF in its ENU mode with a data-estimated field direction; needs a magnetometer.
# Every knob is a field of armtrak_bench.orientation.ahrs_adapter.EkfOrientation, with its docstring;
# orientation.fdm.KNOB sets those of the facing detector (armtrak_bench.orientation.facing.FacingDetector).
# This file sets only what deliberately differs from the class (# differs: why).
_target_: armtrak_bench.orientation.ahrs_adapter.EkfOrientation
