# My orientation source (template, docs/contributing/orientation.md): gyro integration from a TRIAD
# start with the gyro bias of the first still seconds removed, then the facing step.
# Every knob is a field of armtrak_bench.orientation.my_orientation.MyOrientation, with its docstring;
# orientation.fdm.KNOB sets those of the facing detector (armtrak_bench.orientation.facing.FacingDetector).
# This file sets only what deliberately differs from the class (# differs: why).
_target_: armtrak_bench.orientation.my_orientation.MyOrientation
