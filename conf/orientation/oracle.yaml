# Ground-truth watch orientation in TCS with an optional smooth error (simulation and mocap only).
# Every knob is a field of armtrak_bench.orientation.sources.OracleOrientation, with its docstring.
# This file sets only what deliberately differs from the class (# differs: why).
_target_: armtrak_bench.orientation.sources.OracleOrientation
