# ahrs.filters.Mahony through armtrak_bench.orientation.ahrs_adapter (ENU already; scalar-first -> last).
# Every knob is a field of armtrak_bench.orientation.ahrs_adapter.MahonyOrientation, with its docstring;
# orientation.fdm.KNOB sets those of the facing detector (armtrak_bench.orientation.facing.FacingDetector).
# This file sets only what deliberately differs from the class (# differs: why).
_target_: armtrak_bench.orientation.ahrs_adapter.MahonyOrientation
